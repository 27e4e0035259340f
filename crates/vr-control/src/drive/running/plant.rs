//! The plant's integration over one controller period: segment by segment between the PWM
//! edges, one RK4 step per segment unless the motor asks for shorter ones (`Integration::Segments`,
//! docs/MODEL.md), at constant speed by a kernel specialised to the model, and the exact
//! electrical input of each step.

use vr_core::tabulated::ConstantSpeedTabulated;
use vr_core::{math, ConstantSpeedRk4, Kernel, MagneticModel, Motor, MotorOde, OdeSystem, SpeedMode};

use super::stats::{most, Prev};
use super::{Drive, RunState};
use crate::drive::sim::{Integration, Load, Trace, MAX_TRACE_ROWS};
use crate::{ControlError, Result};

/// The constant-speed fast paths: the same RK4 as the generic one, specialized to the model.
// Kept boxed (`RunState::fast`): the variants' sizes do not matter where it is moved.
#[allow(clippy::large_enum_variant)]
pub(in crate::drive) enum Fast {
    Separable(ConstantSpeedRk4),
    Tabulated(ConstantSpeedTabulated),
}

impl Fast {
    /// The fast path for this drive at constant speed `w` from `x`, if there is one.
    pub(super) fn new<M: MagneticModel>(d: &Drive<M>, mode: SpeedMode, x: f64, w: f64) -> Option<Fast> {
        if !(matches!(d.integration, Integration::Rk4 | Integration::Segments) && mode == SpeedMode::Constant) {
            return None;
        }
        let (mag, layout, r) = (d.plant.magnetics(), d.plant.layout(), d.plant.resistance_ohm());
        match (mag.as_separable(), mag.as_tabulated()) {
            (Some(m), _) => ConstantSpeedRk4::new(m, layout, r, x, w, d.step_s).map(|mut f| {
                // The default path's Simpson sums take each step's midpoint from the kernel.
                if matches!(d.integration, Integration::Segments) {
                    f.keep_midpoints();
                }
                Fast::Separable(f)
            }),
            (None, Some(m)) => Some(Fast::Tabulated(ConstantSpeedTabulated::new(m, layout, r, x, w))),
            _ => None,
        }
    }
    /// Currents (11a) and torque (11b) at the kernel's position (a controller sample's).
    pub(super) fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        match self {
            Fast::Separable(f) => f.currents_and_torque(flux, current),
            Fast::Tabulated(f) => f.currents_and_torque(flux, current),
        }
    }
    /// [`Fast::currents_and_torque`] at a controller sample, the state the next period starts
    /// from: a flux map's kernel keeps its evaluation for the period's first step and the
    /// expected-ripple figure ([`ConstantSpeedTabulated::sample`]).
    pub(super) fn sample(&mut self, flux: &[f64], current: &mut [f64]) -> f64 {
        match self {
            Fast::Separable(f) => f.currents_and_torque(flux, current),
            Fast::Tabulated(f) => f.sample(flux, current),
        }
    }
}

/// The motor ODE with the acceleration scaled by `J / (J + J_load)`.
struct Scaled<'a, 'm, M> {
    inner: &'a MotorOde<'m, M>,
    scale: f64,
    p: usize,
}

impl<M: MagneticModel> OdeSystem for Scaled<'_, '_, M> {
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) {
        self.inner.rhs(t, y, dy);
        dy[self.p] *= self.scale;
    }
}

/// `dst = src`, element by element: `copy_from_slice` of a run-time length is a call to memmove,
/// which costs more than the few phases it copies.
#[inline(always)]
fn copy(dst: &mut [f64], src: &[f64]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
}

/// The longest `Integration::Segments` step the flux dynamics allow: a 20th of the shortest
/// electrical time constant `1 / (r dI/dPhi)`, over positions and fluxes up to the flux limit.
pub(super) fn flux_step_bound<M: MagneticModel>(plant: &Motor<M>) -> f64 {
    let (mag, r, lim) = (plant.magnetics(), plant.resistance_ohm(), plant.flux_limit_wb());
    let mut most = 0.0f64;
    for k in 0..64 {
        let x = plant.period() * k as f64 / 64.0;
        for f in [0.0, 0.25, 0.5, 0.75, 1.0] {
            let g = mag.dcurrent_dflux(x, f * lim);
            if g.is_finite() {
                most = most.max(g.abs());
            }
        }
    }
    if most * r > 0.0 {
        1.0 / (20.0 * r * most)
    } else {
        f64::INFINITY
    }
}

/// A step's midpoint from its ends (fluxes, currents, the voltage held over it): the flux by the
/// cubic Hermite interpolant, `Phi(h/2) = (Phi_0 + Phi_1) / 2 + h (Phi'_0 - Phi'_1) / 8` with
/// `Phi' = v - r i` (fourth-order, as RK4), a phase stopped at zero flux within the step on its
/// straight line clipped at zero.
pub(super) struct Midpoint<'a> {
    pub(super) h: f64,
    pub(super) x: f64,
    pub(super) flux0: &'a [f64],
    pub(super) current0: &'a [f64],
    pub(super) voltage: &'a [f64],
    pub(super) flux1: &'a [f64],
    pub(super) current1: &'a [f64],
}

impl Midpoint<'_> {
    /// `(r Σ i², T)` at the midpoint; its fluxes and currents into `flux`, `current` (the
    /// segment steps take the model there from their kernel instead: [`Kernel::previous_midpoint`]).
    pub(super) fn eval<M: MagneticModel>(
        &self,
        plant: &Motor<M>,
        r: f64,
        flux: &mut [f64],
        current: &mut [f64],
    ) -> (f64, f64) {
        for (j, f) in flux.iter_mut().enumerate() {
            *f = hermite_midpoint(
                self.h,
                self.flux0[j],
                self.flux1[j],
                self.voltage[j],
                self.current0[j],
                self.current1[j],
                r,
            );
        }
        let t = plant.currents_and_torque(self.x, flux, current);
        (r * current.iter().map(|i| i * i).sum::<f64>(), t)
    }
}

/// The flux at the midpoint of a step of `h` from `f0` (current `i0`) to `f1` (current `i1`) under
/// the held voltage `v`: [`Midpoint`]'s cubic Hermite interpolant, a phase stopped at zero flux
/// within the step on its straight line clipped at zero (`lanes.rs` has the same, branch-free).
#[inline(always)]
fn hermite_midpoint(h: f64, f0: f64, f1: f64, v: f64, i0: f64, i1: f64, r: f64) -> f64 {
    let (d0, d1) = (v - r * i0, v - r * i1);
    if v < 0.0 && f0 > 0.0 && f1 == 0.0 {
        (f0 + 0.5 * h * d0).max(0.0)
    } else {
        0.5 * (f0 + f1) + 0.125 * h * (d0 - d1)
    }
}

/// The end of a step of `h` under the held voltages `applied`, from the fluxes `start` and currents
/// `current` to `flux`: returns the electrical input `∫ Σ v_j i_j` over it and what the step's
/// trapezoidal `∫ r Σ i²` counted beyond a current's end (below).
///
/// The input is exact for the integrated trajectory: the voltage is held, so by (1)
/// `∫ v_j i_j = v_j ∫ i_j = v_j (v_j h - ΔPhi_j) / r`. A half-bridge phase driven down through
/// zero flux is set to zero flux at the end of the step, which is exact too: its diodes stopped it
/// at zero (`i(x, 0) = 0`, and at zero current the bridge applies nothing, so it stays there), and
/// the phases' flux equations are uncoupled, so this holds whatever the step's length. It crossed
/// zero at about `t_c = h Phi_0 / (Phi_0 - Phi_1)` (linear in between): its input is `v i_0 t_c / 2`,
/// and `(h - t_c) r i_0² / 2` is what the trapezoidal copper sum, which held `i_0` over the whole
/// step, counted beyond.
#[inline(always)]
fn end_of_step(half_bridge: bool, ends: Ends<'_>, flux: &mut [f64], h: f64, r: f64) -> (f64, f64) {
    let (mut e_in, mut cu_over) = (0.0, 0.0);
    let p = flux.len();
    let (applied, start, current) = (&ends.applied[..p], &ends.start[..p], &ends.current[..p]);
    let (pv, pf, pc) = (&mut ends.prev_voltage[..p], &mut ends.prev_flux[..p], &mut ends.prev_current[..p]);
    let inv_r = 1.0 / r;
    for j in 0..p {
        let (f0, v, i0, f) = (start[j], applied[j], current[j], flux[j]);
        if half_bridge && v < 0.0 && f0 > 0.0 && f < 0.0 {
            let t_c = h * f0 / (f0 - f);
            e_in += 0.5 * v * i0 * t_c;
            cu_over += 0.5 * (h - t_c) * r * i0 * i0;
            flux[j] = 0.0;
        } else if v != 0.0 {
            e_in += v * (v * h - (f - f0)) * inv_r;
        }
        // The step's start, for the next one's sums (its midpoint and the RMS current).
        (pv[j], pf[j], pc[j]) = (v, f0, i0);
    }
    (e_in, cu_over)
}

/// A step's start as [`end_of_step`] reads it (the held voltages, the fluxes and currents at the
/// start) and the buffers it keeps them in for the next step.
struct Ends<'a> {
    applied: &'a [f64],
    start: &'a [f64],
    current: &'a [f64],
    prev_voltage: &'a mut [f64],
    prev_flux: &'a mut [f64],
    prev_current: &'a mut [f64],
}

/// The integration steps of the PWM segment `[sa, sb]`: at most `step_s` each (RK4), the whole
/// segment (adaptive: its own steps inside), or the whole segment unless the motor's dynamics ask
/// for steps of at most `h_most` (segments). A speed so high that the rotor's steps exceed the run's
/// whole budget (or not a number) is an error, never a loop without end.
#[inline(always)]
pub(super) fn segment_steps<M: MagneticModel>(
    d: &Drive<M>,
    steps: usize,
    sa: f64,
    sb: f64,
    h_most: f64,
    speed: f64,
) -> Result<usize> {
    // The common case of the default path, first: a segment no longer than the dynamics' bound is
    // one step (what the general count below gives it too, without its two conversions).
    if matches!(d.integration, Integration::Segments) && sb - sa <= h_most && (steps as u64) < d.max_steps {
        return Ok(1);
    }
    let n = match d.integration {
        Integration::Adaptive { .. } => 1.0,
        Integration::Rk4 => (-math::floor_fast(-((sb - sa) / d.step_s - 1e-9))).max(1.0),
        Integration::Segments => (-math::floor_fast(-((sb - sa) / h_most - 1e-9))).max(1.0),
    };
    if !(steps as f64 + n <= d.max_steps as f64) {
        return Err(ControlError::out_of_range(
            "speed",
            speed,
            format!(
                "a speed whose integration steps fit the drive's max_steps ({}): at this speed one PWM \
                 segment alone takes {n:.3e} steps (1/256 of a tooth period each)",
                d.max_steps
            ),
        ));
    }
    Ok(n as usize)
}

/// The inverter's command of each phase over the segment whose midpoint is `mid` (relative time):
/// its pulse's level while on, zero while off.
#[inline(always)]
fn segment_commands(cmd: &mut [f64], on_at: &[(f64, f64, f64)], mid: f64) {
    for (c, &(level, a, b)) in cmd.iter_mut().zip(on_at) {
        *c = if mid >= a && mid < b { level } else { 0.0 };
    }
}

/// Each phase's `∫ i² dt` over the step `h` just closed: the trapezoidal rule on the currents at its
/// ends, or Simpson's with the midpoint's `mid`.
#[inline(always)]
fn add_isq(isq: &mut [f64], start: &[f64], end: &[f64], mid: Option<&[f64]>, h: f64) {
    match mid {
        Some(mc) => {
            let (we, wm) = (h / 6.0, 4.0 * h / 6.0);
            for j in 0..isq.len() {
                isq[j] += we * (start[j] * start[j] + end[j] * end[j]) + wm * (mc[j] * mc[j]);
            }
        }
        None => {
            for j in 0..isq.len() {
                isq[j] += 0.5 * h * (start[j] * start[j] + end[j] * end[j]);
            }
        }
    }
}

/// One row of the trace at a step's start.
struct Row<'a> {
    head: [f64; 4],
    flux: &'a [f64],
    current: &'a [f64],
    applied: &'a [f64],
    current_ref: &'a [f64],
    tq: f64,
    reference: Option<(f64, f64)>,
}

/// Push `row` onto the trace `tr` if the step `steps` is one of its (every `every`-th), up to the
/// cap; `truncated` once past it.
#[cold]
fn push_row(tr: &mut Trace, truncated: &mut bool, row: Row<'_>) {
    if tr.rows.len() >= MAX_TRACE_ROWS {
        *truncated = true;
        return;
    }
    let mut v = Vec::with_capacity(7 + 4 * row.flux.len());
    v.extend(row.head);
    v.extend_from_slice(row.flux);
    v.extend_from_slice(row.current);
    v.extend_from_slice(row.applied);
    v.extend_from_slice(row.current_ref);
    v.push(row.tq);
    v.push(row.reference.map_or(f64::NAN, |r| r.0));
    v.push(row.reference.map_or(f64::NAN, |r| r.1));
    tr.rows.push(v);
}

/// The per-phase state of the segment steps for `N` phases (3 or 4), in arrays held through a
/// period (in registers, where they fit). What carries from one step to the next (the fluxes, the
/// last step's start, the averages, switchings and sums) is loaded from [`RunState`]'s buffers at
/// the period's start and stored back at its end; the rest is each step's scratch.
#[derive(Clone, Copy)]
struct Phases<const N: usize> {
    flux: [f64; N],
    prev_flux: [f64; N],
    prev_current: [f64; N],
    prev_voltage: [f64; N],
    avg: [f64; N],
    last: [f64; N],
    isq: [f64; N],
    changes: [usize; N],
    current: [f64; N],
    applied: [f64; N],
    flux_start: [f64; N],
    mid_flux: [f64; N],
    mid_current: [f64; N],
    cmd: [f64; N],
}

#[inline(always)]
fn arr<T: Copy + Default, const N: usize>(v: &[T]) -> [T; N] {
    let mut a = [T::default(); N];
    a.copy_from_slice(&v[..N]);
    a
}

impl<const N: usize> Phases<N> {
    #[inline(always)]
    fn load(s: &RunState) -> Self {
        Phases {
            flux: arr(&s.y),
            prev_flux: arr(&s.prev_flux),
            prev_current: arr(&s.prev_current),
            prev_voltage: arr(&s.prev_voltage),
            avg: arr(&s.avg_applied),
            last: arr(&s.last_level),
            isq: arr(&s.isq),
            changes: arr(&s.changes),
            current: [0.0; N],
            applied: [0.0; N],
            flux_start: [0.0; N],
            mid_flux: [0.0; N],
            mid_current: [0.0; N],
            cmd: [0.0; N],
        }
    }
    #[inline(always)]
    fn store(&self, s: &mut RunState) {
        s.y[..N].copy_from_slice(&self.flux);
        s.prev_flux[..N].copy_from_slice(&self.prev_flux);
        s.prev_current[..N].copy_from_slice(&self.prev_current);
        s.prev_voltage[..N].copy_from_slice(&self.prev_voltage);
        s.avg_applied[..N].copy_from_slice(&self.avg);
        s.last_level[..N].copy_from_slice(&self.last);
        s.isq[..N].copy_from_slice(&self.isq);
        s.changes[..N].copy_from_slice(&self.changes);
    }
}

impl RunState {
    /// The plant over one period at constant speed through the kernel `fast`, for `N` phases: the
    /// same steps, sums and figures as [`RunState::substeps`] (in the same order, so to the bit),
    /// with the phases in arrays of a length known at compile time, so that the loops over them
    /// unroll and their values stay in registers.
    ///
    /// On x86-64 processors with AVX (nearly all since 2011) the period runs in code compiled for
    /// it: the same operations in the same order (no fused multiply-adds, which would round
    /// differently), so the same results to the bit, in fewer instructions (three-operand forms
    /// instead of register copies, wider moves).
    pub(super) fn substeps_fixed<M: MagneticModel, K: Kernel, const N: usize>(
        &mut self,
        d: &Drive<M>,
        fast: &mut K,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        // The one exception to the workspace's `unsafe_code = "deny"`: calling code compiled for a
        // processor feature needs `unsafe`, and its one condition is checked on the line before.
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the processor has AVX (detected just now), all that the function enables.
            return unsafe { self.substeps_fixed_avx::<M, K, N>(d, fast, t0, tq, reference) };
        }
        self.substeps_fixed_body::<M, K, N>(d, fast, t0, tq, reference)
    }

    /// [`RunState::substeps_fixed`] compiled for AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    fn substeps_fixed_avx<M: MagneticModel, K: Kernel, const N: usize>(
        &mut self,
        d: &Drive<M>,
        fast: &mut K,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        self.substeps_fixed_body::<M, K, N>(d, fast, t0, tq, reference)
    }

    #[inline(always)]
    fn substeps_fixed_body<M: MagneticModel, K: Kernel, const N: usize>(
        &mut self,
        d: &Drive<M>,
        fast: &mut K,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        debug_assert_eq!(self.p, N);
        let mut ph = Phases::<N>::load(self);
        let r = self.period_fixed(d, fast, &mut ph, t0, tq, reference);
        ph.store(self);
        self.y[N + 1] = fast.position();
        r
    }

    #[inline(always)]
    fn period_fixed<M: MagneticModel, K: Kernel, const N: usize>(
        &mut self,
        d: &Drive<M>,
        fast: &mut K,
        ph: &mut Phases<N>,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        let s = self;
        let period = s.period;
        let r = d.plant.resistance_ohm();
        let in_stats = t0 >= s.t_stats;
        let c = s.recent_commands;
        let band = (c[0].min(c[1]).min(c[2]), c[0].max(c[1]).max(c[2]));
        let speed = s.y[N];
        let h_most = if speed != 0.0 { s.h_flux.min(s.tooth_period / (256.0 * speed.abs())) } else { s.h_flux };
        let (simpson, half_bridge, inv) = (s.simpson, s.half_bridge, &d.inverter);
        let st = &mut s.stats;
        let mut result = Ok(());
        'segments: for e in 0..s.edges.len() - 1 {
            let (sa, sb) = (s.edges[e], s.edges[e + 1]);
            if sb - sa <= 1e-15 {
                continue;
            }
            let n = match segment_steps(d, st.steps, sa, sb, h_most, speed) {
                Ok(n) => n,
                Err(err) => {
                    result = Err(err);
                    break 'segments;
                }
            };
            // `x / 1.0 == x`: a one-step segment skips the division.
            let h = if n == 1 { sb - sa } else { (sb - sa) / n as f64 };
            let h_share = h / period;
            segment_commands(&mut ph.cmd, &s.on_at, 0.5 * (sa + sb));
            let cmd = ph.cmd;
            for sub in 0..n {
                let x = fast.position();
                ph.flux_start = ph.flux;
                let torque = fast.substep_fixed(
                    &mut ph.flux,
                    |j, i| inv.apply_held(cmd[j], i),
                    h,
                    &mut ph.current,
                    &mut ph.applied,
                );
                // One pass over the phases: the averages and switchings, the peaks, and Simpson's
                // midpoint flux of the substep this one closes.
                let prev = st.prev;
                let simpson_mid = simpson && prev.is_some();
                let hp = prev.map_or(0.0, |pv| pv.h);
                let (mut isum, mut imax, mut vmax) = (0.0, 0.0f64, 0.0f64);
                for j in 0..N {
                    let (i1, v1) = (ph.current[j], ph.applied[j]);
                    isum += i1 * i1;
                    imax = most(imax, i1.abs());
                    vmax = most(vmax, v1.abs());
                    ph.avg[j] += v1 * h_share;
                    if in_stats && v1 != ph.last[j] && !ph.last[j].is_nan() {
                        ph.changes[j] += 1;
                    }
                    ph.last[j] = v1;
                    if simpson_mid {
                        ph.mid_flux[j] = hermite_midpoint(
                            hp,
                            ph.prev_flux[j],
                            ph.flux_start[j],
                            ph.prev_voltage[j],
                            ph.prev_current[j],
                            i1,
                            r,
                        );
                    }
                }
                let cu_now = r * isum;
                let mech_now = torque * speed;
                if let Some(pv) = prev {
                    // Not a closure: it inlines here, under the period's target features.
                    let mid = if simpson_mid {
                        let t = match fast.previous_midpoint_fixed(&ph.mid_flux, &mut ph.mid_current) {
                            Some(t) => t,
                            None => d.plant.currents_and_torque(0.5 * (pv.x + x), &ph.mid_flux, &mut ph.mid_current),
                        };
                        let mut cu = 0.0;
                        for i in &ph.mid_current {
                            cu += i * i;
                        }
                        Some((r * cu, t, 0.5 * (pv.speed + speed)))
                    } else {
                        None
                    };
                    st.close(&pv, cu_now, mech_now, torque, speed, mid);
                    if pv.in_stats {
                        add_isq(&mut ph.isq, &ph.prev_current, &ph.current, mid.map(|_| &ph.mid_current[..]), pv.h);
                    }
                }
                st.peaks(torque, imax, vmax, in_stats, band);
                if let (Some(tr), Some(every)) = (s.trace.as_mut(), s.decimate) {
                    if st.steps % every == 0 {
                        let t = t0 + sa + sub as f64 * h;
                        let row = Row {
                            head: [t, x, speed, torque],
                            flux: &ph.flux_start,
                            current: &ph.current,
                            applied: &ph.applied,
                            current_ref: &s.current_ref,
                            tq,
                            reference,
                        };
                        push_row(tr, &mut s.trace_truncated, row);
                    }
                }
                st.prev = Some(Prev { h, x, cu: cu_now, mech: mech_now, torque, speed, in_stats });
                st.steps += 1;
                let ends = Ends {
                    applied: &ph.applied,
                    start: &ph.flux_start,
                    current: &ph.current,
                    prev_voltage: &mut ph.prev_voltage,
                    prev_flux: &mut ph.prev_flux,
                    prev_current: &mut ph.prev_current,
                };
                let (e_in, cu_over) = end_of_step(half_bridge, ends, &mut ph.flux, h, r);
                st.e_in += e_in;
                st.e_in_abs += e_in.abs();
                st.e_cu -= cu_over;
            }
        }
        result
    }

    /// The plant over one period, segment by segment between the PWM edges.
    pub(super) fn substeps<M: MagneticModel, K: Kernel>(
        &mut self,
        d: &Drive<M>,
        ode: &mut MotorOde<'_, M>,
        mut fast: Option<&mut K>,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        let s = self;
        let p = s.p;
        let period = s.period;
        let r = d.plant.resistance_ohm();
        let in_stats = t0 >= s.t_stats;
        let st = &mut s.stats;
        let c = s.recent_commands;
        let band = (c[0].min(c[1]).min(c[2]), c[0].max(c[1]).max(c[2]));
        let y = &mut s.y;
        let h_most = if y[p] != 0.0 { s.h_flux.min(s.tooth_period / (256.0 * y[p].abs())) } else { s.h_flux };
        for e in 0..s.edges.len() - 1 {
            let (sa, sb) = (s.edges[e], s.edges[e + 1]);
            if sb - sa <= 1e-15 {
                continue;
            }
            let n = segment_steps(d, st.steps, sa, sb, h_most, y[p])?;
            let h = (sb - sa) / n as f64;
            let h_share = h / period;
            segment_commands(&mut s.seg_cmd, &s.on_at, 0.5 * (sa + sb));
            for sub in 0..n {
                let t = t0 + sa + sub as f64 * h;
                let x = y[p + 1];
                // The fused path (constant speed) steps here already: currents, inverter and RK4 in
                // one; the flux at the start is kept for the trace.
                let fused = fast.is_some();
                copy(&mut s.flux_start, &y[..p]);
                let torque = match fast.as_deref_mut() {
                    Some(f) => {
                        let (inv, cmd) = (&d.inverter, &s.seg_cmd);
                        f.substep(&mut y[..p], |j, i| inv.apply_held(cmd[j], i), h, &mut s.current, &mut s.applied)
                    }
                    None => d.plant.currents_and_torque(x, &y[..p], &mut s.current),
                };
                // One pass over the phases: the inverter (unfused), the averages and switchings,
                // the peaks, and Simpson's midpoint flux of the substep this one closes.
                let prev = st.prev;
                let simpson_mid = s.simpson && prev.is_some();
                let hp = prev.map_or(0.0, |pv| pv.h);
                let (mut isum, mut imax, mut vmax) = (0.0, 0.0f64, 0.0f64);
                {
                    let (cur, app) = (&s.current[..p], &mut s.applied[..p]);
                    let (avg, last, ch) = (&mut s.avg_applied[..p], &mut s.last_level[..p], &mut s.changes[..p]);
                    let (pf, pc, pvv, f1, mf) = (
                        &s.prev_flux[..p],
                        &s.prev_current[..p],
                        &s.prev_voltage[..p],
                        &s.flux_start[..p],
                        &mut s.mid_flux[..p],
                    );
                    for j in 0..p {
                        let i1 = cur[j];
                        if !fused {
                            app[j] = d.inverter.apply_held(s.seg_cmd[j], i1);
                        }
                        let v1 = app[j];
                        isum += i1 * i1;
                        imax = most(imax, i1.abs());
                        vmax = most(vmax, v1.abs());
                        avg[j] += v1 * h_share;
                        if in_stats && v1 != last[j] && !last[j].is_nan() {
                            ch[j] += 1;
                        }
                        last[j] = v1;
                        if simpson_mid {
                            mf[j] = hermite_midpoint(hp, pf[j], f1[j], pvv[j], pc[j], i1, r);
                        }
                    }
                }
                // Energy audit by the trapezoidal rule (Simpson's with the midpoint): the voltage
                // held over the last substep against the current at both of its ends.
                let cu_now = r * isum;
                let mech_now = torque * y[p];
                if let Some(pv) = prev {
                    let mid = simpson_mid.then(|| {
                        let xm = 0.5 * (pv.x + x);
                        let t = match fast
                            .as_deref_mut()
                            .and_then(|f| f.previous_midpoint(&s.mid_flux, &mut s.mid_current))
                        {
                            Some(t) => t,
                            None => d.plant.currents_and_torque(xm, &s.mid_flux, &mut s.mid_current),
                        };
                        (r * s.mid_current.iter().map(|i| i * i).sum::<f64>(), t, 0.5 * (pv.speed + y[p]))
                    });
                    st.close(&pv, cu_now, mech_now, torque, y[p], mid);
                    if pv.in_stats {
                        add_isq(&mut s.isq, &s.prev_current, &s.current, mid.map(|_| &s.mid_current[..]), pv.h);
                    }
                }
                st.peaks(torque, imax, vmax, in_stats, band);
                if let (Some(tr), Some(every)) = (s.trace.as_mut(), s.decimate) {
                    if st.steps % every == 0 {
                        let row = Row {
                            head: [t, x, y[p], torque],
                            flux: if fused { &s.flux_start } else { &y[..p] },
                            current: &s.current,
                            applied: &s.applied,
                            current_ref: &s.current_ref,
                            tq,
                            reference,
                        };
                        push_row(tr, &mut s.trace_truncated, row);
                    }
                }
                st.prev = Some(Prev { h, x, cu: cu_now, mech: mech_now, torque, speed: y[p], in_stats });
                st.steps += 1;
                // The fused kernel stepped already; the generic path steps the ODE here.
                match fast.as_deref() {
                    Some(f) => y[p + 1] = f.position(),
                    None => {
                        ode.voltages_v.copy_from_slice(&s.applied);
                        ode.load_torque = match d.load {
                            Load::ConstantSpeed { .. } => 0.0,
                            Load::Inertia { torque: lt, .. } => lt.at(t, x, y[p]),
                        };
                        let scaled = Scaled { inner: &*ode, scale: s.inertia_scale, p };
                        match s.dp.as_mut() {
                            Some(dp) => {
                                if let Err(e) = dp.integrate(&scaled, t, y, t + h) {
                                    return Err(ControlError::Diverged { t, reason: e.to_string() });
                                }
                            }
                            None if s.inertia_scale != 1.0 => s.rk.step(&scaled, t, y, h),
                            None => s.rk.step(&*ode, t, y, h),
                        }
                    }
                }
                let ends = Ends {
                    applied: &s.applied,
                    start: &s.flux_start,
                    current: &s.current,
                    prev_voltage: &mut s.prev_voltage,
                    prev_flux: &mut s.prev_flux,
                    prev_current: &mut s.prev_current,
                };
                let (e_in, cu_over) = end_of_step(s.half_bridge, ends, &mut y[..p], h, r);
                st.e_in += e_in;
                st.e_in_abs += e_in.abs();
                st.e_cu -= cu_over;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use alloc::boxed::Box;

    use crate::design::{design, ClassicShape, DesignPoint, Strategy};
    use crate::drive::{DeadbeatFlux, Drive, DriveBuilder, FluxObserver, Load, SlidingModeCurrent, TorqueCommand};
    use crate::{ProfileTable, TableFeedforward};
    use vr_core::{Geometry, Motor, MotorParams, SeparableModel};

    /// The RS-1410's model on `phases` phases.
    fn motor(phases: u32) -> Motor<SeparableModel> {
        let m = vr_rs1410::rs1410();
        Motor::new(MotorParams {
            name: "rs".into(),
            geometry: Geometry::rotating(150, phases).unwrap(),
            magnetics: m.magnetics().clone(),
            resistance_ohm: m.resistance_ohm(),
            flux_limit_wb: m.flux_limit_wb(),
            mechanics: m.mechanics(),
        })
        .unwrap()
    }

    fn drive(phases: u32, deadbeat: bool) -> Drive<SeparableModel> {
        let motor = motor(phases);
        let point = DesignPoint { torque: 120.0, speed: 3.0, samples: 360, bus_voltage_v: None };
        let table = ProfileTable::new(design(&motor, Strategy::Classic(ClassicShape::Cubic), &point).unwrap()).unwrap();
        let b = DriveBuilder::new(motor).feedforward(Box::new(TableFeedforward::new("cubic", table)));
        let b = if deadbeat {
            b.inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
        } else {
            b.inner_loop(Box::new(SlidingModeCurrent::new(50_000.0)))
        };
        b.load(Load::ConstantSpeed { speed: 3.0 })
            .torque_command(TorqueCommand::Constant(100.0))
            .duration_s(0.01)
            .build()
            .unwrap()
    }

    /// The segment steps specialised to three and four phases are the general ones, to the bit:
    /// every figure, the state after each period and every row of the trace, on PWM segments
    /// (deadbeat at 25 kHz) and on held levels (sliding mode).
    #[test]
    fn the_fixed_phase_steps_are_the_general_ones_to_the_bit() {
        for (phases, deadbeat) in [(3, true), (4, true), (3, false), (4, false)] {
            let (mut a, mut b) = (drive(phases, deadbeat), drive(phases, deadbeat));
            let (mut ra, mut rb) = (a.start(Some(3)).unwrap(), b.start(Some(3)).unwrap());
            rb.s.fixed_phases = false;
            let periods = ra.planned_periods();
            for _ in 0..periods {
                ra.step_period().unwrap();
                rb.step_period().unwrap();
                assert_eq!(ra.state(), rb.state(), "{phases} phases");
            }
            let ((mut sa, ta), (mut sb, tb)) = (ra.finish(), rb.finish());
            (sa.seconds, sb.seconds) = (0.0, 0.0);
            // PWM: two edges a phase in most periods, a step a segment at least.
            assert!(sa.steps >= if deadbeat { 2 * periods } else { periods }, "{sa:?}");
            assert_eq!(sa, sb, "{phases} phases, deadbeat {deadbeat}");
            let (ta, tb) = (ta.unwrap(), tb.unwrap());
            assert!(ta.rows.len() > 10);
            // Bit for bit (the trace's reference columns are NaN without a position loop).
            assert_eq!(ta.rows.len(), tb.rows.len());
            for (k, (a, b)) in ta.rows.iter().zip(&tb.rows).enumerate() {
                let bits = |r: &[f64]| r.iter().map(|v| v.to_bits()).collect::<alloc::vec::Vec<_>>();
                assert_eq!(bits(a), bits(b), "row {k}: {a:?} vs {b:?}");
            }
        }
    }
}

//! A drive advanced one controller period at a time: [`RunningDrive`]. [`Drive::run`] is a loop over
//! [`RunningDrive::step_period`]; co-simulation, hardware-in-the-loop and learning loops call it
//! themselves and change the command, the speed or the load between periods.

use core::borrow::BorrowMut;
use core::marker::PhantomData;
use std::time::Instant;

use vr_core::identify::{fit_running, RunningRecord};
use vr_core::math::{self, GaussianNoise};
use vr_core::tabulated::ConstantSpeedTabulated;
use vr_core::{
    AdaptiveOptions, ConstantSpeedRk4, DormandPrince, MagneticModel, Motor, MotorOde, OdeSystem, PhaseGeometry, Rk4,
    SpeedMode,
};

use super::loops::{Bridge, LoopInput, PhaseCommand};
use super::sim::{Drive, Integration, Load, SimSummary, TorqueCommand, Trace, MAX_TRACE_ROWS};
use super::validate;
use crate::profile::current_set_points;
use crate::{ControlError, Result};

/// The state of a running drive at a controller sample (the end of the last period).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct DriveState<'a> {
    /// Time since the start (s).
    pub time_s: f64,
    /// Position (rad or m).
    pub position: f64,
    /// Speed (rad/s or m/s).
    pub speed: f64,
    /// Phase fluxes (Wb).
    pub flux_wb: &'a [f64],
    /// Phase currents (A), of the plant (what the sensors measure before noise).
    pub current_a: &'a [f64],
    /// Phase voltages (V) the inverter applied, averaged over the last period.
    pub voltage_v: &'a [f64],
    /// Electromagnetic torque (N·m or N).
    pub torque: f64,
    /// The torque command of the last period (N·m or N).
    pub torque_command: f64,
    /// The current set points of the last period (A).
    pub current_ref_a: &'a [f64],
    /// Controller periods done.
    pub periods: usize,
}

/// A drive in the middle of a run, advanced by [`RunningDrive::step_period`] or
/// [`RunningDrive::advance`]; made by [`Drive::start`] (borrowing the drive) or
/// [`Drive::into_running`] (owning it).
///
/// Between periods the torque command, the speed and the load may change; every change is checked as
/// the builder checks it. The figures ([`RunningDrive::summary`]) are those of [`Drive::run`]: over
/// the run after the first quarter of the drive's `duration_s` (the statistics window), with the
/// energy audit over the whole run.
///
/// ```
/// use vr_control::drive::{DriveBuilder, Load, SlidingModeCurrent, TorqueCommand};
/// use vr_control::{design::min_copper, ProfileTable, TableFeedforward};
///
/// let motor = vr_rs1410::rs1410();
/// let profile = min_copper(&motor, 100.0, 360).unwrap();
/// let mut drive = DriveBuilder::new(motor)
///     .feedforward(Box::new(TableFeedforward::new("min-copper", ProfileTable::new(profile).unwrap())))
///     .inner_loop(Box::new(SlidingModeCurrent::new(50_000.0)))
///     .load(Load::ConstantSpeed { speed: 1.0 })
///     .torque_command(TorqueCommand::Constant(50.0))
///     .duration_s(0.02)
///     .build()
///     .unwrap();
/// let mut running = drive.start(None).unwrap();
/// running.advance(0.01).unwrap();
/// assert!((running.state().time_s - 0.01).abs() < 1e-12);
/// running.set_torque_command(TorqueCommand::Constant(80.0)).unwrap();
/// running.advance(0.01).unwrap();
/// let s = running.state();
/// assert!((s.torque - 80.0).abs() < 10.0, "{}", s.torque);
/// ```
pub struct RunningDrive<M, D = Drive<M>> {
    drive: D,
    s: RunState,
    _model: PhantomData<fn() -> M>,
}

/// The constant-speed fast paths: the same RK4 as the generic one, specialized to the model.
enum Fast {
    Separable(ConstantSpeedRk4),
    Tabulated(ConstantSpeedTabulated),
}

impl Fast {
    /// The fast path for this drive at constant speed `w` from `x`, if there is one.
    fn new<M: MagneticModel>(d: &Drive<M>, mode: SpeedMode, x: f64, w: f64) -> Option<Fast> {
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
    fn position(&self) -> f64 {
        match self {
            Fast::Separable(f) => f.position(),
            Fast::Tabulated(f) => f.position(),
        }
    }
    /// Currents and torque at the midpoint of the step before the last, if the kernel keeps it.
    #[inline]
    fn previous_midpoint(&self, flux: &[f64], current: &mut [f64]) -> Option<f64> {
        match self {
            Fast::Separable(f) => f.previous_midpoint(flux, current),
            Fast::Tabulated(f) => f.previous_midpoint(flux, current),
        }
    }
    fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        match self {
            Fast::Separable(f) => f.currents_and_torque(flux, current),
            Fast::Tabulated(f) => f.currents_and_torque(flux, current),
        }
    }
    #[inline]
    fn substep<A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64],
        apply: A,
        h: f64,
        current: &mut [f64],
        applied: &mut [f64],
    ) -> f64 {
        match self {
            Fast::Separable(f) => f.substep(flux, apply, h, current, applied),
            Fast::Tabulated(f) => f.substep(flux, apply, h, current, applied),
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

fn quantize(v: f64, q: f64) -> f64 {
    if q > 0.0 {
        (v / q).round() * q
    } else {
        v
    }
}

impl Stats {
    /// Nothing counted yet; `steps` integration steps done.
    fn fresh(steps: usize) -> Stats {
        Stats {
            tmin: f64::INFINITY,
            tmax: f64::NEG_INFINITY,
            tsum: 0.0,
            wsum: 0.0,
            lsum: 0.0,
            span: 0.0,
            ipk: 0.0,
            vpk: 0.0,
            ipk_all: 0.0,
            e_in: 0.0,
            e_in_abs: 0.0,
            e_cu: 0.0,
            e_mech: 0.0,
            cmd_sum: 0.0,
            dev_min: f64::INFINITY,
            dev_max: f64::NEG_INFINITY,
            prev: None,
            steps,
        }
    }
}

/// The running sums of the figures (a `Copy` block, held in locals through a period).
#[derive(Clone, Copy)]
struct Stats {
    tmin: f64,
    tmax: f64,
    tsum: f64,
    wsum: f64,
    lsum: f64,
    span: f64,
    ipk: f64,
    vpk: f64,
    ipk_all: f64,
    e_in: f64,
    e_in_abs: f64,
    e_cu: f64,
    e_mech: f64,
    cmd_sum: f64,
    /// Range of the torque's distance from the band of the last three periods' commands.
    dev_min: f64,
    dev_max: f64,
    /// The last substep's start, closed by the next one's (the trapezoidal rule).
    prev: Option<Prev>,
    steps: usize,
}

/// What the trapezoidal sums need of a substep's start: its length, `r Σ i²`, `T w`, `T`, the
/// speed, and whether it is in the statistics window.
#[derive(Clone, Copy)]
struct Prev {
    h: f64,
    x: f64,
    cu: f64,
    mech: f64,
    torque: f64,
    speed: f64,
    in_stats: bool,
}

struct RunState {
    p: usize,
    period: f64,
    planned_periods: usize,
    /// Periods done.
    k: usize,
    t_stats: f64,
    /// `flux.., speed, position`.
    y: Vec<f64>,
    mode: SpeedMode,
    inertia_scale: f64,
    /// The ODE's voltage buffer, lent to a `MotorOde` for each period.
    ode_v: Vec<f64>,
    rk: Rk4,
    dp: Option<DormandPrince>,
    fast: Option<Fast>,
    noise: GaussianNoise,
    record: Option<RunningRecord>,
    adapt_samples: usize,
    adaptations: usize,
    adapt_done: bool,
    measured: Vec<f64>,
    pending: Vec<PhaseCommand>,
    cmds: Vec<PhaseCommand>,
    flux_ref: Vec<f64>,
    flux_next: Vec<f64>,
    flux_next2: Vec<f64>,
    pending_avg: Vec<f64>,
    current: Vec<f64>,
    current_ref: Vec<f64>,
    applied: Vec<f64>,
    avg_applied: Vec<f64>,
    last_level: Vec<f64>,
    changes: Vec<usize>,
    edges: Vec<f64>,
    on_at: Vec<(f64, f64, f64)>,
    seg_cmd: Vec<f64>,
    held: Vec<f64>,
    flux_start: Vec<f64>,
    /// `Integration::Segments`: the longest step the flux dynamics allow (s), and the plant's tooth
    /// period (the longest step at a speed is a 256th of it over the speed).
    h_flux: f64,
    tooth_period: f64,
    /// The figures by Simpson's rule, at each step's midpoint (`Integration::Segments`, whose steps
    /// are long), and what the midpoint needs: the last step's start and the held voltage.
    simpson: bool,
    prev_flux: Vec<f64>,
    prev_current: Vec<f64>,
    prev_voltage: Vec<f64>,
    mid_flux: Vec<f64>,
    mid_current: Vec<f64>,
    /// Each phase's `∫ i² dt` over the statistics window (A² s): the RMS current's trapezoidal, or
    /// Simpson's, sum with the currents at the last substep's end (`prev_current`).
    isq: Vec<f64>,
    /// The largest torque a command may ask ([`validate::torque_bound`]).
    torque_bound: f64,
    /// The bridge cannot drive a current below zero (a demagnetizing phase stops at zero flux).
    half_bridge: bool,
    /// The plant's currents and torque at `y` (the next sample).
    sample_current: Vec<f64>,
    sample_torque: f64,
    /// The plant's current limit (A), infinite without one.
    current_limit: f64,
    trace: Option<Trace>,
    decimate: Option<usize>,
    trace_truncated: bool,
    w0: f64,
    max_pos_err: f64,
    last_speed_err: f64,
    saturated: usize,
    clamped: usize,
    over_limit: usize,
    /// The largest torque ripple (p-p) the inner loop's own flux ripple gives at a sample.
    ripple_expected: f64,
    /// The commands of the last three periods (the present one first).
    recent_commands: [f64; 3],
    stats: Stats,
    /// The period the statistics started at (0, or the last `restart_statistics`).
    k_stats: usize,
    wall: Instant,
    failed: Option<ControlError>,
}

impl Stats {
    /// Close the substep `pv` with the values at its end: the energy audit's losses and work over the
    /// whole run, the means over the statistics window, by the trapezoidal rule, or by Simpson's
    /// with `mid = (r Σ i², T, w)` at the step's midpoint (the input is summed exactly at each step:
    /// `end_of_step`). The midpoint's torque counts among the ripple's samples.
    #[inline]
    fn close(
        &mut self,
        pv: &Prev,
        cu_end: f64,
        mech_end: f64,
        torque_end: f64,
        speed_end: f64,
        mid: Option<(f64, f64, f64)>,
    ) {
        let h = pv.h;
        // The weights of the ends and of the midpoint.
        let (we, wm, (cu_mid, t_mid, w_mid)) = match mid {
            Some(m) => (h / 6.0, 4.0 * h / 6.0, m),
            None => (0.5 * h, 0.0, (0.0, 0.0, 0.0)),
        };
        self.e_cu += we * (pv.cu + cu_end) + wm * cu_mid;
        self.e_mech += we * (pv.mech + mech_end) + wm * t_mid * w_mid;
        if pv.in_stats {
            self.tsum += we * (pv.torque + torque_end) + wm * t_mid;
            self.wsum += we * (pv.speed + speed_end) + wm * w_mid;
            self.lsum += we * (pv.cu + cu_end) + wm * cu_mid;
            self.span += h;
            if mid.is_some() {
                self.tmin = self.tmin.min(t_mid);
                self.tmax = self.tmax.max(t_mid);
            }
        }
    }
}

impl<M: MagneticModel> Drive<M> {
    /// Start a run that borrows the drive: steady state at the first command's set points, at the
    /// start position. `decimate = Some(n)` records every n-th integration step.
    pub fn start(&mut self, decimate: Option<usize>) -> Result<RunningDrive<M, &mut Drive<M>>> {
        let s = RunState::new(self, decimate)?;
        Ok(RunningDrive { drive: self, s, _model: PhantomData })
    }
    /// Start a run that owns the drive ([`RunningDrive::into_inner`] gives it back).
    pub fn into_running(mut self, decimate: Option<usize>) -> Result<RunningDrive<M>> {
        let s = RunState::new(&mut self, decimate)?;
        Ok(RunningDrive { drive: self, s, _model: PhantomData })
    }
}

impl RunState {
    fn new<M: MagneticModel>(d: &mut Drive<M>, decimate: Option<usize>) -> Result<RunState> {
        let wall = Instant::now();
        d.validate()?;
        let p = d.plant.n_phases();
        d.inner.prepare(p);
        let period = 1.0 / d.inner.sample_rate_hz();
        let subs = (period / d.step_s).round() as usize;
        let planned_periods = (d.duration_s / period).round().max(1.0) as usize;
        if let Some(n) = decimate {
            if n == 0 {
                return Err(ControlError::out_of_range("decimate", 0, "at least 1"));
            }
            let total_steps = planned_periods * subs;
            if total_steps / n > MAX_TRACE_ROWS {
                return Err(ControlError::out_of_range(
                    "decimate",
                    n,
                    format!(
                        "at least {} for a trace of at most {MAX_TRACE_ROWS} rows",
                        total_steps / MAX_TRACE_ROWS + 1
                    ),
                ));
            }
        }
        let mut y = vec![0.0; p + 2];
        y[p + 1] = d.start_position;
        let (mode, inertia_scale) = load_mode(&d.plant, &d.load, &mut y);
        // Start in steady state: the fluxes at their set points.
        let mut flux_ref = vec![0.0; p];
        let first = d.outer.torque(0.0, y[p + 1], y[p], 0.0);
        d.feedforward.flux_set_points(first, y[p + 1], y[p], &mut flux_ref);
        y[..p].copy_from_slice(&flux_ref);
        let fast = Fast::new(d, mode, y[p + 1], y[p]);
        let dp = match d.integration {
            Integration::Rk4 | Integration::Segments => None,
            Integration::Adaptive { rtol, atol } => {
                Some(DormandPrince::new(p + 2, AdaptiveOptions { rtol, atol, h_max: d.step_s, ..Default::default() }))
            }
        };
        // Online re-identification: the record of one window, allocated here.
        let adapt_samples = d.adaptation.as_ref().map_or(0, |a| (a.window_s / period).round().max(1.0) as usize);
        let record = d.adaptation.as_ref().map(|_| RunningRecord::with_capacity(p, period, adapt_samples + 1));
        let mut sample_current = vec![0.0; p];
        let sample_torque = match &fast {
            Some(f) => f.currents_and_torque(&y[..p], &mut sample_current),
            None => d.plant.currents_and_torque(y[p + 1], &y[..p], &mut sample_current),
        };
        let w0 = d.plant.magnetic_energy(y[p + 1], &y[..p]);
        Ok(RunState {
            p,
            period,
            planned_periods,
            k: 0,
            // The statistics window starts on a period boundary after the first quarter of the run.
            t_stats: (planned_periods / 4) as f64 * period,
            y,
            mode,
            inertia_scale,
            ode_v: vec![0.0; p],
            rk: Rk4::new(p + 2),
            dp,
            fast,
            noise: GaussianNoise::new(d.measurement.seed),
            record,
            adapt_samples,
            adaptations: 0,
            adapt_done: false,
            measured: vec![0.0; p],
            pending: vec![PhaseCommand::Level(0.0); p],
            cmds: vec![PhaseCommand::Level(0.0); p],
            flux_ref,
            flux_next: vec![0.0; p],
            flux_next2: vec![0.0; p],
            pending_avg: vec![0.0; p],
            current: vec![0.0; p],
            current_ref: vec![0.0; p],
            applied: vec![0.0; p],
            avg_applied: vec![0.0; p],
            last_level: vec![f64::NAN; p],
            changes: vec![0; p],
            edges: Vec::with_capacity(2 * p + 2),
            on_at: vec![(0.0, 0.0, 0.0); p],
            seg_cmd: vec![0.0; p],
            held: vec![0.0; p],
            flux_start: vec![0.0; p],
            h_flux: flux_step_bound(&d.plant),
            tooth_period: d.plant.period(),
            half_bridge: d.inverter.bridge == Bridge::AsymmetricHalfBridge,
            torque_bound: validate::torque_bound(&d.plant),
            simpson: matches!(d.integration, Integration::Segments),
            prev_flux: vec![0.0; p],
            prev_current: vec![0.0; p],
            prev_voltage: vec![0.0; p],
            mid_flux: vec![0.0; p],
            mid_current: vec![0.0; p],
            isq: vec![0.0; p],
            sample_current,
            sample_torque,
            current_limit: d.plant.current_limit_a().unwrap_or(f64::INFINITY),
            trace: decimate.map(|_| Trace { n_phases: p, rows: Vec::new() }),
            decimate,
            trace_truncated: false,
            w0,
            max_pos_err: 0.0,
            last_speed_err: 0.0,
            saturated: 0,
            clamped: 0,
            over_limit: 0,
            ripple_expected: 0.0,
            recent_commands: [first; 3],
            stats: Stats::fresh(0),
            k_stats: 0,
            wall,
            failed: None,
        })
    }
}

/// The torque ripple (p-p) the inner loop's own flux ripple gives at this sample: over the phases,
/// the range of the plant's phase torque with the flux within half the loop's expected ripple of
/// where it is (not below zero from a positive flux: the bridge holds the current at zero there).
fn expected_torque_ripple<M: MagneticModel>(d: &Drive<M>, x: f64, flux: &[f64]) -> f64 {
    let (mag, bus) = (d.plant.magnetics(), d.inverter.bus_voltage_v);
    let mut total = 0.0;
    for (j, &phi) in flux.iter().enumerate() {
        let xj = d.plant.phase_position(x, j);
        let l = 1.0 / mag.dcurrent_dflux(xj, phi);
        let half = 0.5 * d.inner.expected_flux_ripple_wb(bus, if l.is_finite() && l > 0.0 { l } else { 0.0 });
        if !(half.is_finite() && half > 0.0) {
            continue;
        }
        let (lo, hi) =
            if phi >= 0.0 { ((phi - half).max(0.0), phi + half) } else { (phi - half, (phi + half).min(0.0)) };
        let t = [mag.torque(xj, lo), mag.torque(xj, phi), mag.torque(xj, hi)];
        let range = t.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v)) - t.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if range.is_finite() {
            total += range;
        }
    }
    total
}

/// The longest `Integration::Segments` step the flux dynamics allow: a 20th of the shortest
/// electrical time constant `1 / (r dI/dPhi)`, over positions and fluxes up to the flux limit.
fn flux_step_bound<M: MagneticModel>(plant: &Motor<M>) -> f64 {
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
struct Midpoint<'a> {
    h: f64,
    x: f64,
    flux0: &'a [f64],
    current0: &'a [f64],
    voltage: &'a [f64],
    flux1: &'a [f64],
    current1: &'a [f64],
}

impl Midpoint<'_> {
    /// `(r Σ i², T)` at the midpoint; its fluxes and currents into `flux`, `current`. With `fast`,
    /// the step's kernel gives the model at its midpoint (it evaluated it for its own stages).
    #[inline]
    fn eval<M: MagneticModel>(
        &self,
        plant: &Motor<M>,
        fast: Option<&Fast>,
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
        let t = match fast.and_then(|f| f.previous_midpoint(flux, current)) {
            Some(t) => t,
            None => plant.currents_and_torque(self.x, flux, current),
        };
        (r * current.iter().map(|i| i * i).sum::<f64>(), t)
    }
}

/// The flux at the midpoint of a step of `h` from `f0` (current `i0`) to `f1` (current `i1`) under
/// the held voltage `v`: [`Midpoint`]'s cubic Hermite interpolant, a phase stopped at zero flux
/// within the step on its straight line clipped at zero.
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
#[inline]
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

/// The speed mode and inertia scale of a load; a held speed is written into `y`.
fn load_mode<M: MagneticModel>(plant: &Motor<M>, load: &Load, y: &mut [f64]) -> (SpeedMode, f64) {
    let p = y.len() - 2;
    match *load {
        Load::ConstantSpeed { speed } => {
            y[p] = speed;
            (SpeedMode::Constant, 1.0)
        }
        Load::Inertia { extra_inertia, .. } => {
            let j = plant.mechanics().inertia;
            (SpeedMode::Free, j / (j + extra_inertia))
        }
    }
}

impl<M: MagneticModel, D: BorrowMut<Drive<M>>> RunningDrive<M, D> {
    /// The drive (its fields as they are now: an adaptation may have rebuilt the controller).
    pub fn drive(&self) -> &Drive<M> {
        self.drive.borrow()
    }
    /// The drive back, the run abandoned.
    pub fn into_inner(self) -> D {
        self.drive
    }
    /// The controller period (s).
    pub fn period_s(&self) -> f64 {
        self.s.period
    }
    /// The periods in the drive's `duration_s` (what [`Drive::run`] takes).
    pub fn planned_periods(&self) -> usize {
        self.s.planned_periods
    }
    /// The state at the present sample.
    pub fn state(&self) -> DriveState<'_> {
        let (s, p) = (&self.s, self.s.p);
        DriveState {
            time_s: s.k as f64 * s.period,
            position: s.y[p + 1],
            speed: s.y[p],
            flux_wb: &s.y[..p],
            current_a: &s.sample_current,
            voltage_v: &s.avg_applied,
            torque: s.sample_torque,
            torque_command: s.recent_commands[0],
            current_ref_a: &s.current_ref,
            periods: s.k,
        }
    }
    /// The trace so far, if one is recorded.
    pub fn trace(&self) -> Option<&Trace> {
        self.s.trace.as_ref()
    }

    /// A new torque command from the next period on (an open command, or a velocity or position
    /// loop, starting afresh; its times are times of the run).
    pub fn set_torque_command(&mut self, c: TorqueCommand) -> Result<()> {
        validate::torque_command(&c, self.s.torque_bound)?;
        self.drive.borrow_mut().outer = c.into_outer();
        Ok(())
    }

    /// The speed from now on: the speed the dynamometer holds ([`Load::ConstantSpeed`]), or, on a free
    /// load, the rotor's present speed (the dynamics go on from it).
    pub fn set_speed(&mut self, speed: f64) -> Result<()> {
        let load = match self.drive().load {
            Load::ConstantSpeed { .. } => Load::ConstantSpeed { speed },
            free @ Load::Inertia { .. } => {
                if !speed.is_finite() {
                    return Err(ControlError::out_of_range("speed", speed, "a finite number"));
                }
                let p = self.s.p;
                self.s.y[p] = speed;
                free
            }
        };
        self.set_load(load)
    }

    /// A new load from now on, checked as the builder checks it (on a [`Load::ConstantSpeed`] the
    /// speed jumps to the one held; from a held speed to a free load the rotor goes on at its speed).
    pub fn set_load(&mut self, load: Load) -> Result<()> {
        let d = self.drive.borrow_mut();
        let old = core::mem::replace(&mut d.load, load);
        if let Err(e) = d.validate() {
            d.load = old;
            return Err(e);
        }
        let s = &mut self.s;
        let (mode, scale) = load_mode(&d.plant, &d.load, &mut s.y);
        s.mode = mode;
        s.inertia_scale = scale;
        let p = s.p;
        s.fast = Fast::new(d, mode, s.y[p + 1], s.y[p]);
        Ok(())
    }

    /// Advance by whole controller periods, the fewest that cover `dt_s` (to 1e-9 of a period);
    /// returns how many were taken.
    pub fn advance(&mut self, dt_s: f64) -> Result<usize> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ControlError::out_of_range("dt_s", dt_s, "a non-negative finite time in s"));
        }
        let n = (dt_s / self.s.period - 1e-9).ceil().max(0.0);
        // The drive's cap on integration steps bounds one call, as it bounds a run.
        let d = self.drive.borrow();
        let steps_per_period = (self.s.period / d.step_s).round().max(1.0);
        let most = (d.max_steps as f64 / steps_per_period).floor();
        if n > most {
            return Err(ControlError::out_of_range(
                "dt_s",
                dt_s,
                format!(
                    "at most {:.6e} s in one call ({most} periods of {} integration steps, the drive's max_steps)",
                    most * self.s.period,
                    steps_per_period
                ),
            ));
        }
        let n = n as usize;
        for _ in 0..n {
            self.step_period()?;
        }
        Ok(n)
    }

    /// Advance one controller period: sample, outer loop, feedforward, (11a), inner loop, then the
    /// plant through the inverter over the period.
    pub fn step_period(&mut self) -> Result<()> {
        if let Some(e) = &self.s.failed {
            return Err(e.clone());
        }
        let r = self.period_inner();
        if let Err(e) = &r {
            self.s.failed = Some(e.clone());
        }
        r
    }

    fn period_inner(&mut self) -> Result<()> {
        let d: &mut Drive<M> = self.drive.borrow_mut();
        let s = &mut self.s;
        let p = s.p;
        let period = s.period;
        let t0 = s.k as f64 * period;
        let (x, w) = (s.y[p + 1], s.y[p]);
        let tq = d.outer.torque(t0, x, w, period);
        s.recent_commands = [tq, s.recent_commands[0], s.recent_commands[1]];
        let reference = d.outer.reference(t0);
        let m = d.measurement;
        for (mi, ci) in s.measured.iter_mut().zip(&s.sample_current) {
            *mi = quantize(
                ci + m.current_noise_a * if m.current_noise_a > 0.0 { s.noise.gauss() } else { 0.0 },
                m.current_quantum_a,
            );
        }
        let xm = quantize(x, m.position_quantum);
        if let (Some(rec), false) = (s.record.as_mut(), s.adapt_done) {
            // The voltage of the period that just ended belongs to the previous sample.
            if rec.position.len() > rec.len() {
                rec.voltage_v.extend_from_slice(&s.avg_applied);
            }
            rec.position.push(xm);
            rec.current_a.extend_from_slice(&s.measured);
            if rec.len() + 1 >= s.adapt_samples {
                if let (Some(a), Some(guess)) = (d.adaptation.as_mut(), d.estimate.magnetics().as_separable()) {
                    let old_r = d.estimate.resistance_ohm();
                    let old: Vec<f64> =
                        core::iter::once(guess.airgap().r0()).chain(guess.airgap().cos().iter().copied()).collect();
                    if let Ok(fit) = fit_running(rec, d.estimate.layout().shift, guess, old_r) {
                        let new: Vec<f64> = core::iter::once(fit.model.airgap().r0())
                            .chain(fit.model.airgap().cos().iter().copied())
                            .collect();
                        let scale = old.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
                        let change = old
                            .iter()
                            .zip(&new)
                            .fold((fit.resistance_ohm - old_r).abs() / old_r, |m, (a, b)| m.max((a - b).abs() / scale));
                        let rebuilt = (a.rebuild)(&d.estimate, &fit)?;
                        d.estimate = rebuilt.estimate;
                        d.feedforward = rebuilt.feedforward;
                        if let Some(inner) = rebuilt.inner {
                            d.inner = inner;
                            d.inner.prepare(p);
                        }
                        s.adaptations += 1;
                        s.adapt_done = change < 1e-3;
                    }
                }
                rec.clear();
                rec.position.push(xm);
                rec.current_a.extend_from_slice(&s.measured);
            }
        }
        if s.sample_current.iter().any(|i| i.abs() > s.current_limit * (1.0 + 1e-9)) {
            s.over_limit += 1;
            // Angle control: past the flux map's data the run stops, never extrapolated in silence.
            if let (true, Some(table)) = (d.feedforward.angle_control(), d.plant.magnetics().current_limit_a()) {
                if let Some(i) = s.sample_current.iter().find(|i| i.abs() > table * (1.0 + 1e-9)) {
                    return Err(ControlError::Diverged {
                        t: t0,
                        reason: format!(
                            "a phase current of {i:.4} A ran past the flux map's largest current {table} A (a set \
                             point too close to it, or soft chopping while generating, which cannot hold the \
                             current): the model is not extrapolated"
                        ),
                    });
                }
            }
        }
        if t0 >= s.t_stats {
            s.stats.cmd_sum += tq * period;
        }
        if d.feedforward.flux_set_points(tq, xm, w, &mut s.flux_ref) {
            s.clamped += 1;
        }
        d.feedforward.flux_set_points(tq, xm + w * period, w, &mut s.flux_next);
        if d.computation_delay {
            d.feedforward.flux_set_points(tq, xm + 2.0 * w * period, w, &mut s.flux_next2);
        }
        current_set_points(&d.estimate, xm, &s.flux_ref, &mut s.current_ref);
        let bus = d.inverter.bus_voltage_v;
        let input = LoopInput {
            estimate: &d.estimate,
            t: t0,
            x: xm,
            speed: w,
            current_a: &s.measured,
            delayed: d.computation_delay,
            pending_v: &s.pending_avg,
            flux_ref_after_next: &s.flux_next2,
            flux_ref: &s.flux_ref,
            flux_ref_next: &s.flux_next,
            current_ref: &s.current_ref,
            applied_v: &s.avg_applied,
            bus_voltage_v: bus,
        };
        d.inner.step(&input, &mut s.cmds);
        if t0 >= s.t_stats && s.k % 4 == 0 {
            s.ripple_expected = s.ripple_expected.max(expected_torque_ripple(d, x, &s.y[..p]));
        }
        if s.cmds.iter().any(|c| match *c {
            PhaseCommand::Level(v) | PhaseCommand::Pwm(v) => !(v.abs() <= bus * (1.0 + 1e-9)),
        }) {
            s.saturated += 1;
        }
        if d.computation_delay {
            // What was computed last period acts now; what was computed now waits a period.
            core::mem::swap(&mut s.cmds, &mut s.pending);
            for (pa, c) in s.pending_avg.iter_mut().zip(&s.pending) {
                *pa = match *c {
                    PhaseCommand::Level(v) | PhaseCommand::Pwm(v) => v.clamp(-bus, bus),
                };
            }
        }
        // Each phase's pulse within the period: level, on at a, off at b (relative times).
        s.edges.clear();
        s.edges.push(0.0);
        for (j, c) in s.cmds.iter().enumerate() {
            s.on_at[j] = match *c {
                PhaseCommand::Level(v) => (v.clamp(-bus, bus), 0.0, period),
                PhaseCommand::Pwm(v) => {
                    let v = v.clamp(-bus, bus);
                    let duty = v.abs() / bus;
                    let (a, b) = (0.5 * period * (1.0 - duty), 0.5 * period * (1.0 + duty));
                    s.edges.push(a);
                    s.edges.push(b);
                    (bus * v.signum(), a, b)
                }
            };
            s.avg_applied[j] = 0.0;
        }
        s.edges.push(period);
        if s.edges.len() > 2 {
            s.edges.sort_by(f64::total_cmp);
            s.edges.dedup_by(|a, b| (*a - *b).abs() < 1e-15);
        }
        let d: &Drive<M> = d;
        let mut ode = MotorOde {
            motor: &d.plant,
            voltages_v: core::mem::take(&mut s.ode_v),
            load_torque: 0.0,
            speed_mode: s.mode,
        };
        let result = s.substeps(d, &mut ode, t0, tq, reference);
        s.ode_v = ode.voltages_v;
        result?;
        if let Some((pr, vr)) = reference {
            if pr.is_finite() {
                s.max_pos_err = s.max_pos_err.max((pr - s.y[p + 1]).abs());
            }
            s.last_speed_err = (vr - s.y[p]).abs();
        }
        s.k += 1;
        if s.y.iter().any(|v| !v.is_finite()) || s.y[..p].iter().any(|f| f.abs() > 100.0 * d.plant.flux_limit_wb()) {
            return Err(ControlError::Diverged { t: t0 + period, reason: format!("state {:?}", s.y) });
        }
        // The next sample's currents (the state's, and the closing point of the energy audit).
        s.sample_torque = match &s.fast {
            Some(f) => f.currents_and_torque(&s.y[..p], &mut s.sample_current),
            None => d.plant.currents_and_torque(s.y[p + 1], &s.y[..p], &mut s.sample_current),
        };
        Ok(())
    }

    /// Start the statistics afresh from the present sample: [`RunningDrive::summary`] then covers
    /// only the periods from here on (every figure, the shares of saturated, clamped and over-limit
    /// periods, the expected ripple and the energy audit, from the magnetic energy now), so that the
    /// transient of a command change is not counted against the steady state after it. Call it
    /// after the transient; a summary before it gives the segment before. The integration steps
    /// and the trace go on.
    ///
    /// ```
    /// use vr_control::drive::{DeadbeatFlux, DriveBuilder, FluxObserver, Load, TorqueCommand};
    /// use vr_control::design::{design, ClassicShape, DesignPoint, Strategy};
    /// use vr_control::{ProfileTable, TableFeedforward};
    /// let motor = vr_rs1410::rs1410();
    /// let point = DesignPoint { torque: 170.0, speed: 1.0, samples: 360, bus_voltage_v: None };
    /// let table = ProfileTable::new(design(&motor, Strategy::Classic(ClassicShape::Cubic), &point).unwrap()).unwrap();
    /// let mut drive = DriveBuilder::new(motor)
    ///     .feedforward(Box::new(TableFeedforward::new("cubic", table)))
    ///     .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
    ///     .load(Load::ConstantSpeed { speed: 1.0 })
    ///     .torque_command(TorqueCommand::Constant(50.0))
    ///     .build()
    ///     .unwrap();
    /// let mut running = drive.start(None).unwrap();
    /// // Count from the start (the run starts in steady state; by default the window opens after
    /// // a quarter of `duration_s`).
    /// running.restart_statistics();
    /// running.advance(0.004).unwrap();
    /// let before = running.summary();
    /// running.set_torque_command(TorqueCommand::Constant(120.0)).unwrap();
    /// running.advance(0.002).unwrap(); // the step's transient
    /// running.restart_statistics();
    /// running.advance(0.004).unwrap();
    /// let after = running.summary();
    /// assert!((before.torque_mean - 50.0).abs() < 1.0, "{before:?}");
    /// assert!((after.torque_mean - 120.0).abs() < 2.0, "{after:?}");
    /// assert!((after.torque_command_mean - 120.0).abs() < 1e-9);
    /// ```
    pub fn restart_statistics(&mut self) {
        let d = self.drive.borrow();
        let p = self.s.p;
        let s = &mut self.s;
        s.stats = Stats::fresh(s.stats.steps);
        s.k_stats = s.k;
        s.t_stats = s.k as f64 * s.period;
        s.saturated = 0;
        s.clamped = 0;
        s.over_limit = 0;
        s.changes.fill(0);
        s.isq.fill(0.0);
        s.ripple_expected = 0.0;
        s.max_pos_err = 0.0;
        s.w0 = d.plant.magnetic_energy(s.y[p + 1], &s.y[..p]);
    }

    /// The figures so far ([`Drive::run`]'s, on the periods done).
    pub fn summary(&self) -> SimSummary {
        self.s.summary(self.drive.borrow())
    }

    /// End the run: its figures and its trace.
    pub fn finish(mut self) -> (SimSummary, Option<Trace>) {
        let summary = self.summary();
        (summary, self.s.trace.take())
    }
}

impl RunState {
    /// The plant over one period, segment by segment between the PWM edges.
    fn substeps<M: MagneticModel>(
        &mut self,
        d: &Drive<M>,
        ode: &mut MotorOde<'_, M>,
        t0: f64,
        tq: f64,
        reference: Option<(f64, f64)>,
    ) -> Result<()> {
        let s = self;
        let p = s.p;
        let period = s.period;
        let r = d.plant.resistance_ohm();
        let in_stats = t0 >= s.t_stats;
        let mut st = s.stats;
        let c = s.recent_commands;
        let (band_lo, band_hi) = (c[0].min(c[1]).min(c[2]), c[0].max(c[1]).max(c[2]));
        let y = &mut s.y;
        let h_most = if y[p] != 0.0 { s.h_flux.min(s.tooth_period / (256.0 * y[p].abs())) } else { s.h_flux };
        for e in 0..s.edges.len() - 1 {
            let (sa, sb) = (s.edges[e], s.edges[e + 1]);
            if sb - sa <= 1e-15 {
                continue;
            }
            let mid = 0.5 * (sa + sb);
            // RK4: substeps of at most step_s; adaptive: the whole segment, its own steps inside;
            // segments: the whole segment unless the motor's dynamics ask for shorter steps.
            let n = match d.integration {
                Integration::Adaptive { .. } => 1.0,
                Integration::Rk4 => (-math::floor_fast(-((sb - sa) / d.step_s - 1e-9))).max(1.0),
                Integration::Segments => (-math::floor_fast(-((sb - sa) / h_most - 1e-9))).max(1.0),
            };
            // A speed so high that the rotor's steps exceed the run's whole budget (or not a number):
            // an error, never a loop without end.
            if !(st.steps as f64 + n <= d.max_steps as f64) {
                return Err(ControlError::out_of_range(
                    "speed",
                    y[p],
                    format!(
                        "a speed whose integration steps fit the drive's max_steps ({}): at this speed one PWM \
                         segment alone takes {n:.3e} steps (1/256 of a tooth period each)",
                        d.max_steps
                    ),
                ));
            }
            let n = n as usize;
            let h = (sb - sa) / n as f64;
            let h_share = h / period;
            // The inverter's command of each phase over this segment.
            for (sc, &(level, a, b)) in s.seg_cmd.iter_mut().zip(&s.on_at) {
                *sc = if mid >= a && mid < b { level } else { 0.0 };
            }
            for sub in 0..n {
                let t = t0 + sa + sub as f64 * h;
                let x = y[p + 1];
                // The fused path (constant speed) steps here already: currents, inverter and RK4 in
                // one; the flux at the start is kept for the trace.
                let fused = s.fast.is_some();
                copy(&mut s.flux_start, &y[..p]);
                let torque = match s.fast.as_mut() {
                    Some(f) => {
                        core::mem::swap(&mut s.applied, &mut s.held);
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
                        imax = imax.max(i1.abs());
                        vmax = vmax.max(v1.abs());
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
                        let t = match s.fast.as_ref().and_then(|f| f.previous_midpoint(&s.mid_flux, &mut s.mid_current))
                        {
                            Some(t) => t,
                            None => d.plant.currents_and_torque(xm, &s.mid_flux, &mut s.mid_current),
                        };
                        (r * s.mid_current.iter().map(|i| i * i).sum::<f64>(), t, 0.5 * (pv.speed + y[p]))
                    });
                    st.close(&pv, cu_now, mech_now, torque, y[p], mid);
                    if pv.in_stats {
                        let (we, wm) = if mid.is_some() { (pv.h / 6.0, 4.0 * pv.h / 6.0) } else { (0.5 * pv.h, 0.0) };
                        let (isq, pc, cur, mc) =
                            (&mut s.isq[..p], &s.prev_current[..p], &s.current[..p], &s.mid_current[..p]);
                        for j in 0..p {
                            let m2 = if mid.is_some() { mc[j] * mc[j] } else { 0.0 };
                            isq[j] += we * (pc[j] * pc[j] + cur[j] * cur[j]) + wm * m2;
                        }
                    }
                }
                st.ipk_all = st.ipk_all.max(imax);
                if in_stats {
                    st.tmin = st.tmin.min(torque);
                    st.tmax = st.tmax.max(torque);
                    let dev = torque - torque.clamp(band_lo, band_hi);
                    st.dev_min = st.dev_min.min(dev);
                    st.dev_max = st.dev_max.max(dev);
                    st.ipk = st.ipk.max(imax);
                    st.vpk = st.vpk.max(vmax);
                }
                if let (Some(tr), Some(every)) = (s.trace.as_mut(), s.decimate) {
                    if st.steps % every == 0 {
                        if tr.rows.len() < MAX_TRACE_ROWS {
                            let mut row = Vec::with_capacity(7 + 4 * p);
                            row.extend([t, x, y[p], torque]);
                            row.extend_from_slice(if fused { &s.flux_start } else { &y[..p] });
                            row.extend_from_slice(&s.current);
                            row.extend_from_slice(&s.applied);
                            row.extend_from_slice(&s.current_ref);
                            row.push(tq);
                            row.push(reference.map_or(f64::NAN, |r| r.0));
                            row.push(reference.map_or(f64::NAN, |r| r.1));
                            tr.rows.push(row);
                        } else {
                            s.trace_truncated = true;
                        }
                    }
                }
                st.prev = Some(Prev { h, x, cu: cu_now, mech: mech_now, torque, speed: y[p], in_stats });
                st.steps += 1;
                if let Some(f) = s.fast.as_ref() {
                    y[p + 1] = f.position();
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
                    continue;
                }
                ode.voltages_v.copy_from_slice(&s.applied);
                ode.load_torque = match d.load {
                    Load::ConstantSpeed { .. } => 0.0,
                    Load::Inertia { torque: lt, .. } => lt.at(t, x, y[p]),
                };
                let scaled = Scaled { inner: &*ode, scale: s.inertia_scale, p };
                match s.dp.as_mut() {
                    Some(dp) => {
                        if let Err(e) = dp.integrate(&scaled, t, y, t + h) {
                            s.stats = st;
                            return Err(ControlError::Diverged { t, reason: e.to_string() });
                        }
                    }
                    None if s.inertia_scale != 1.0 => s.rk.step(&scaled, t, y, h),
                    None => s.rk.step(&*ode, t, y, h),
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
        s.stats = st;
        Ok(())
    }

    fn summary<M: MagneticModel>(&self, d: &Drive<M>) -> SimSummary {
        let (s, p) = (self, self.p);
        let mut st = s.stats;
        let mut isq = s.isq.clone();
        // Close the sums with the last substep.
        if let Some(pv) = st.prev {
            let r = d.plant.resistance_ohm();
            let cu_end = r * s.sample_current.iter().map(|i| i * i).sum::<f64>();
            let mid = s.simpson.then(|| {
                let m = Midpoint {
                    h: pv.h,
                    x: 0.5 * (pv.x + s.y[p + 1]),
                    flux0: &s.prev_flux,
                    current0: &s.prev_current,
                    voltage: &s.prev_voltage,
                    flux1: &s.y[..p],
                    current1: &s.sample_current,
                };
                let (mut f, mut i) = (vec![0.0; p], vec![0.0; p]);
                let (cu, t) = m.eval(&d.plant, None, r, &mut f, &mut i);
                (cu, t, 0.5 * (pv.speed + s.y[p]))
            });
            st.close(&pv, cu_end, s.sample_torque * s.y[p], s.sample_torque, s.y[p], mid);
            if pv.in_stats {
                for (j, i) in s.sample_current.iter().enumerate() {
                    isq[j] += 0.5 * pv.h * (s.prev_current[j] * s.prev_current[j] + i * i);
                }
            }
        }
        // The RMS current of the phase that carries the most (the contract's `rms_current_a`).
        let rms_current_a =
            if st.span > 0.0 { isq.iter().map(|v| (v.max(0.0) / st.span).sqrt()).fold(0.0, f64::max) } else { 0.0 };
        let dw = d.plant.magnetic_energy(s.y[p + 1], &s.y[..p]) - s.w0;
        let energy_residual_percent = 100.0 * (st.e_in - (st.e_cu + dw + st.e_mech)).abs() / st.e_in_abs.max(1e-300);
        let span = st.span;
        let mean = if span > 0.0 { st.tsum / span } else { 0.0 };
        let periods = (s.k - s.k_stats).max(1);
        let pct = |n: usize| 100.0 * n as f64 / periods as f64;
        let command_mean = if span > 0.0 { st.cmd_sum / span } else { 0.0 };
        let bus = d.inverter.bus_voltage_v;
        let current_limit = s.current_limit;
        let mut warnings = Vec::new();
        // A period or two at the start (the loop catching its first set points) is not worth a warning.
        if pct(s.saturated) > 1.0 {
            warnings.push(format!(
                "bus saturated: the inner loop demanded more than the {bus} V bus in {:.1} % of controller periods, \
                 so the fluxes did not follow their set points there (raise the bus, lower the speed, or design the \
                 profile for this bus)",
                pct(s.saturated)
            ));
        }
        if s.clamped > 0 {
            warnings.push(format!(
                "command clamped: in {:.1} % of controller periods the torque command was above the feedforward's \
                 design torque and was clamped to it",
                pct(s.clamped)
            ));
        }
        let off = 100.0 * (mean - command_mean).abs() / command_mean.abs();
        if command_mean != 0.0 && (mean - command_mean).abs() > 0.01 * command_mean.abs() {
            // Every number a message prints is finite (an overflowing ratio is said in words).
            warnings.push(if off.is_finite() {
                format!("mean torque {mean:.4} is {off:.1} % off the mean command {command_mean:.4}")
            } else {
                format!("mean torque {mean:.4} is far off the mean command {command_mean:.4e}")
            });
        }
        if s.over_limit > 0 || st.ipk_all > current_limit * (1.0 + 1e-9) {
            warnings.push(format!(
                "current {:.3} A above the motor's current limit {current_limit} A (in {:.1} % of controller \
                 periods at the sample): beyond it a flux map has no data and the model is extrapolated",
                st.ipk_all,
                pct(s.over_limit)
            ));
        }
        if span > 0.0 && mean == 0.0 {
            warnings.push(
                "zero mean torque: the ripple in percent of the mean is not defined (null); torque_ripple_pp gives it \
                 in N·m or N"
                    .into(),
            );
        }
        let ripple_pp = if span > 0.0 { st.tmax - st.tmin } else { 0.0 };
        // The ripple about the command: the torque's distance from the band of the last three
        // periods' commands (for a constant command, the ripple itself).
        let about_command = if span > 0.0 { st.dev_max - st.dev_min } else { 0.0 };
        warnings.extend(d.feedforward.notes());
        if s.ripple_expected > 0.0 && about_command > 2.0 * s.ripple_expected && !d.feedforward.angle_control() {
            let unit = d.plant.geometry().kind().torque_unit();
            warnings.push(format!(
                "torque ripple about the command {about_command:.4} {unit} p-p is {:.1} times what the {} loop \
                 expects of its own switching ({:.4} {unit} p-p at {bus} V and {} Hz): the rest is not switching \
                 ripple (the loop's tracking lag, the feedforward, the controller's estimate of the motor, the bus)",
                about_command / s.ripple_expected,
                d.inner.name(),
                s.ripple_expected,
                d.inner.sample_rate_hz()
            ));
        }
        if s.trace_truncated {
            warnings.push(format!("trace truncated at {MAX_TRACE_ROWS} rows (decimate more)"));
        }
        SimSummary {
            torque_mean: mean,
            torque_ripple_pp_percent: if mean != 0.0 { 100.0 * (st.tmax - st.tmin) / mean.abs() } else { f64::NAN },
            torque_ripple_pp: ripple_pp,
            torque_ripple_expected_pp: s.ripple_expected,
            torque_ripple_about_command_pp: about_command,
            max_switching_hz: s.changes.iter().map(|c| *c as f64 / 2.0 / span.max(1e-300)).fold(0.0, f64::max),
            copper_loss_w: st.lsum / span.max(1e-300),
            rms_current_a,
            peak_current_a: st.ipk,
            peak_voltage_v: st.vpk,
            steps: st.steps,
            seconds: s.wall.elapsed().as_secs_f64(),
            speed_mean: st.wsum / span.max(1e-300),
            max_position_error: s.max_pos_err,
            final_speed_error: s.last_speed_err,
            energy_residual_percent,
            adaptations: s.adaptations,
            saturated_percent: pct(s.saturated),
            clamped_percent: pct(s.clamped),
            over_current_limit_percent: pct(s.over_limit),
            torque_command_mean: command_mean,
            warnings,
        }
    }
}

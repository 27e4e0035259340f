//! Lanes of drives run together ([`run_lanes`]): the operating points of a map, a sweep or a
//! Monte-Carlo run, each its own drive (its own command, speed, load), stepped period by period in
//! lockstep. Each lane's control step is its own (scalar); the plant's segment steps of a period
//! run for all lanes at once where they can, in structure-of-arrays form (each quantity of a phase
//! as an array of the lanes), so that one step of every lane is the scalar step's operations on
//! `L`-wide vectors ([`vr_core::KernelLanes`]).
//!
//! The lanes' switching instants differ (each lane's duty cycles are its own), so the lanes are
//! stepped **by step index**: each lane's period flattened into its own steps (its segments
//! between the PWM edges, several steps in a segment longer than the dynamics allow), and the
//! `k`-th step of every lane taken at once, each lane with its own step length and voltages. A
//! period is stepped together when every lane takes as many steps, on a separable three-phase
//! plant at constant speed on the default integration, without a trace, after the run's first
//! period; otherwise each lane takes its own scalar steps for that period (1.3 % of the lane-periods
//! of the 21 x 21 map of the best loop, its points grouped by speed). Each lane's arithmetic is the
//! scalar path's, operation for operation and in the same order, so every lane's figures are those
//! of [`Drive::run`] on that drive, to the bit (`seconds` aside: a lane's is its share of the
//! lanes' wall time); tests compare them.

// The lanes' loops index several arrays at once, lane by lane: that is their form.
#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use vr_core::{ConstantSpeedRk4, KernelLanes, MagneticModel};

use super::control::PeriodPlan;
use super::plant::{segment_steps, Fast};
use super::stats::{least, most, Prev};
use super::{Drive, RunState, RunningDrive};
use crate::drive::sim::{Integration, SimSummary};
use crate::Result;

/// The lanes stepped together: four (one AVX register of `f64`).
pub const LANES: usize = 4;

/// Run every drive of `drives` for its `duration_s`, as [`Drive::run`] does (no trace), in lanes of
/// [`LANES`] stepped together (the rest one by one): each result is [`Drive::run`]'s on that drive,
/// every figure to the bit (`seconds` is the drive's share of its lanes' wall time).
pub fn run_lanes<M: MagneticModel>(drives: &mut [Drive<M>]) -> Vec<Result<SimSummary>> {
    run_lanes_counted(drives).0
}

/// How [`run_lanes`] stepped its drives' periods: each lane's periods whose plant steps ran with
/// the other lanes', and those that ran alone (a lane's period counts once).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LaneCounts {
    /// Lane-periods stepped together.
    pub together: usize,
    /// Lane-periods stepped alone (the scalar path).
    pub alone: usize,
}

/// [`run_lanes`], with how its periods were stepped.
pub fn run_lanes_counted<M: MagneticModel>(drives: &mut [Drive<M>]) -> (Vec<Result<SimSummary>>, LaneCounts) {
    let mut out = Vec::with_capacity(drives.len());
    let mut counts = LaneCounts::default();
    for chunk in drives.chunks_mut(LANES) {
        if chunk.len() == LANES {
            out.extend(run_group::<M, LANES>(chunk, &mut counts));
        } else {
            for d in chunk.iter_mut() {
                counts.alone += planned(d);
                out.push(d.run(None).map(|(s, _)| s));
            }
        }
    }
    (out, counts)
}

/// The periods a run of `d` takes (for [`LaneCounts`] of a drive run alone).
fn planned<M: MagneticModel>(d: &Drive<M>) -> usize {
    let period = 1.0 / d.inner.sample_rate_hz();
    (d.duration_s / period).round().max(1.0) as usize
}

/// `L` drives in lockstep (each run alone where they cannot be: different periods or run lengths,
/// a progress callback, a drive that does not start).
fn run_group<M: MagneticModel, const L: usize>(
    drives: &mut [Drive<M>],
    counts: &mut LaneCounts,
) -> Vec<Result<SimSummary>> {
    let wall = Instant::now();
    if drives.iter().any(|d| d.progress.is_some()) {
        counts.alone += drives.iter().map(|d| planned(d)).sum::<usize>();
        return drives.iter_mut().map(|d| d.run(None).map(|(s, _)| s)).collect();
    }
    let starts: Vec<Result<RunningDrive<M, &mut Drive<M>>>> = drives.iter_mut().map(|d| d.start(None)).collect();
    let (periods, period) = match starts.first() {
        Some(Ok(r)) => (r.planned_periods(), r.period_s()),
        _ => (0, 0.0),
    };
    let lockstep =
        starts.iter().all(|r| r.as_ref().is_ok_and(|r| r.planned_periods() == periods && r.period_s() == period));
    if !lockstep {
        counts.alone += starts.iter().map(|r| r.as_ref().map_or(0, |r| r.planned_periods())).sum::<usize>();
        return starts
            .into_iter()
            .map(|r| {
                let mut r = r?;
                for _ in 0..r.planned_periods() {
                    r.step_period()?;
                }
                Ok(r.finish().0)
            })
            .collect();
    }
    let mut runs: Vec<RunningDrive<M, &mut Drive<M>>> = starts.into_iter().flatten().collect();
    // The lanes' plants step the same equations (the drives' own: checked once, here).
    let same = match runs.first().and_then(|r| separable(&r.s)) {
        Some(k0) => runs.iter().all(|r| separable(&r.s).is_some_and(|k| KernelLanes::<L>::same_equations(k0, k))),
        None => false,
    };
    // The lanes' kernel, kept for the run (its lanes loaded at each period stepped together).
    let mut kernel =
        if same { runs.first().and_then(|r| separable(&r.s)).and_then(KernelLanes::<L>::new) } else { None };
    let mut plans = [None::<PeriodPlan>; L];
    // The steps of a period, made again at each (one buffer for the run, not one a period).
    let mut steps = Box::new(Steps { n: 0, h: [[0.0; L]; MAX_STEPS], mid: [[0.0; L]; MAX_STEPS] });
    for _ in 0..periods {
        for (r, plan) in runs.iter_mut().zip(plans.iter_mut()) {
            *plan = None;
            if r.s.failed.is_none() {
                match r.period_control() {
                    Ok(p) => *plan = Some(p),
                    Err(e) => r.s.failed = Some(e),
                }
            }
        }
        let together = plans.iter().all(Option::is_some)
            && kernel.as_mut().is_some_and(|k| plant_lanes::<M, L>(&mut runs, &plans, &mut steps, k));
        let live = plans.iter().filter(|p| p.is_some()).count();
        if together {
            counts.together += live;
        } else {
            counts.alone += live;
        }
        for (r, plan) in runs.iter_mut().zip(&plans) {
            let Some(plan) = plan else { continue };
            let step = if together { Ok(()) } else { r.period_plant(plan) };
            if let Err(e) = step.and_then(|()| r.period_close(plan)) {
                r.s.failed = Some(e);
            }
        }
    }
    let share = wall.elapsed().as_secs_f64() / L as f64;
    runs.into_iter()
        .map(|r| match r.s.failed.clone() {
            Some(e) => Err(e),
            None => {
                let mut s = r.finish().0;
                s.seconds = share;
                Ok(s)
            }
        })
        .collect()
}

/// A run's constant-speed stepper of a separable plant, if it has one.
fn separable(s: &RunState) -> Option<&ConstantSpeedRk4> {
    match s.fast.as_deref() {
        Some(Fast::Separable(k)) => Some(k),
        _ => None,
    }
}

/// The most steps a period of the lanes takes together (the best loop takes about 7, up to 14 at
/// its top speed).
const MAX_STEPS: usize = 64;

/// The steps of a period of each lane: their count (the same in every lane), and each step's
/// length and the midpoint of its PWM segment (relative times, s).
struct Steps<const L: usize> {
    n: usize,
    h: [[f64; L]; MAX_STEPS],
    mid: [[f64; L]; MAX_STEPS],
}

/// The phases' state of the lanes through a period (`Phases` of each lane, as arrays of lanes).
struct Soa<const L: usize> {
    flux: [[f64; L]; 3],
    prev_flux: [[f64; L]; 3],
    prev_current: [[f64; L]; 3],
    prev_voltage: [[f64; L]; 3],
    avg: [[f64; L]; 3],
    last: [[f64; L]; 3],
    isq: [[f64; L]; 3],
    changes: [[usize; L]; 3],
}

/// The running sums of the lanes through a period (each lane's `Stats` and its last step's start).
#[derive(Clone, Copy)]
struct Sums<const L: usize> {
    tmin: [f64; L],
    tmax: [f64; L],
    tsum: [f64; L],
    wsum: [f64; L],
    lsum: [f64; L],
    span: [f64; L],
    ipk: [f64; L],
    vpk: [f64; L],
    ipk_all: [f64; L],
    e_in: [f64; L],
    e_in_abs: [f64; L],
    e_cu: [f64; L],
    e_mech: [f64; L],
    dev_min: [f64; L],
    dev_max: [f64; L],
    // The last step's start (`Prev`).
    ph: [f64; L],
    px: [f64; L],
    pcu: [f64; L],
    pmech: [f64; L],
    ptorque: [f64; L],
    pspeed: [f64; L],
}

/// The period's plant steps of all lanes together, if they can be (see the module's text; their
/// plants' equations the same: [`KernelLanes::same_equations`]); `false` (nothing done) otherwise.
fn plant_lanes<M: MagneticModel, const L: usize>(
    runs: &mut [RunningDrive<M, &mut Drive<M>>],
    plans: &[Option<PeriodPlan>; L],
    steps: &mut Steps<L>,
    kernel: &mut KernelLanes<L>,
) -> bool {
    if runs.len() != L {
        return false;
    }
    let first = &runs[0].s;
    let half_bridge = first.half_bridge;
    let in_stats = plans[0].is_some_and(|p| p.t0 >= first.t_stats);
    let prev_in_stats = first.stats.prev.map(|p| p.in_stats);
    steps.n = 0;
    for (l, r) in runs.iter().enumerate() {
        let (d, s) = (&*r.drive, &r.s);
        let Some(plan) = plans[l] else { return false };
        let Some(Fast::Separable(k)) = s.fast.as_deref() else { return false };
        let fits = s.p == 3
            && s.fixed_phases
            && s.simpson
            && matches!(d.integration, Integration::Segments)
            && s.trace.is_none()
            && s.half_bridge == half_bridge
            && (plan.t0 >= s.t_stats) == in_stats
            && s.stats.prev.map(|p| p.in_stats) == prev_in_stats
            && prev_in_stats.is_some();
        if !fits {
            return false;
        }
        // The lane's steps of the period, segment by segment (`period_fixed`): each lane may have
        // its own segments and its own steps in each, as long as every lane takes as many steps.
        let speed = s.y[3];
        let h_most = if speed != 0.0 { s.h_flux.min(s.tooth_period / (256.0 * speed.abs())) } else { s.h_flux };
        let mut k_l = 0;
        for w in s.edges.windows(2) {
            let (sa, sb) = (w[0], w[1]);
            if sb - sa <= 1e-15 {
                continue;
            }
            let Ok(n) = segment_steps(d, s.stats.steps + k_l, sa, sb, h_most, speed) else { return false };
            if k_l + n > MAX_STEPS {
                return false;
            }
            let h = if n == 1 { sb - sa } else { (sb - sa) / n as f64 };
            for _ in 0..n {
                (steps.h[k_l][l], steps.mid[k_l][l]) = (h, 0.5 * (sa + sb));
                k_l += 1;
            }
        }
        if l == 0 {
            steps.n = k_l;
        } else if k_l != steps.n {
            return false;
        }
        if !kernel.load_lane(l, k) {
            return false;
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the processor has AVX (detected just now), all that the function enables.
        unsafe { period_lanes_avx::<M, L>(runs, kernel, steps, in_stats, half_bridge) };
        return true;
    }
    period_lanes::<M, L>(runs, kernel, steps, in_stats, half_bridge);
    true
}

/// [`period_lanes`] compiled for AVX (four lanes of `f64` a register).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn period_lanes_avx<M: MagneticModel, const L: usize>(
    runs: &mut [RunningDrive<M, &mut Drive<M>>],
    kernel: &mut KernelLanes<L>,
    steps: &Steps<L>,
    in_stats: bool,
    half_bridge: bool,
) {
    period_lanes::<M, L>(runs, kernel, steps, in_stats, half_bridge)
}

/// The lanes' segment steps of one period: `RunState::period_fixed` for three phases of each
/// lane, with one step a segment, the same operations in the same order.
#[inline(always)]
fn period_lanes<M: MagneticModel, const L: usize>(
    runs: &mut [RunningDrive<M, &mut Drive<M>>],
    kernel: &mut KernelLanes<L>,
    steps: &Steps<L>,
    in_stats: bool,
    half_bridge: bool,
) {
    let z = [[0.0; L]; 3];
    let mut ph =
        Soa { flux: z, prev_flux: z, prev_current: z, prev_voltage: z, avg: z, last: z, isq: z, changes: [[0; L]; 3] };
    let zl = [0.0; L];
    let mut st = Sums {
        tmin: zl,
        tmax: zl,
        tsum: zl,
        wsum: zl,
        lsum: zl,
        span: zl,
        ipk: zl,
        vpk: zl,
        ipk_all: zl,
        e_in: zl,
        e_in_abs: zl,
        e_cu: zl,
        e_mech: zl,
        dev_min: zl,
        dev_max: zl,
        ph: zl,
        px: zl,
        pcu: zl,
        pmech: zl,
        ptorque: zl,
        pspeed: zl,
    };
    let (mut period, mut speed, mut lo, mut hi) = (zl, zl, zl, zl);
    let mut r = 0.0;
    for (l, run) in runs.iter().enumerate() {
        let s = &run.s;
        r = run.drive.plant.resistance_ohm();
        period[l] = s.period;
        speed[l] = s.y[3];
        let c = s.recent_commands;
        (lo[l], hi[l]) = (c[0].min(c[1]).min(c[2]), c[0].max(c[1]).max(c[2]));
        for j in 0..3 {
            ph.flux[j][l] = s.y[j];
            ph.prev_flux[j][l] = s.prev_flux[j];
            ph.prev_current[j][l] = s.prev_current[j];
            ph.prev_voltage[j][l] = s.prev_voltage[j];
            ph.avg[j][l] = s.avg_applied[j];
            ph.last[j][l] = s.last_level[j];
            ph.isq[j][l] = s.isq[j];
            ph.changes[j][l] = s.changes[j];
        }
        let t = &s.stats;
        (st.tmin[l], st.tmax[l], st.tsum[l], st.wsum[l], st.lsum[l]) = (t.tmin, t.tmax, t.tsum, t.wsum, t.lsum);
        (st.span[l], st.ipk[l], st.vpk[l], st.ipk_all[l]) = (t.span, t.ipk, t.vpk, t.ipk_all);
        (st.e_in[l], st.e_in_abs[l], st.e_cu[l], st.e_mech[l]) = (t.e_in, t.e_in_abs, t.e_cu, t.e_mech);
        (st.dev_min[l], st.dev_max[l]) = (t.dev_min, t.dev_max);
        if let Some(pv) = t.prev {
            (st.ph[l], st.px[l], st.pcu[l], st.pmech[l], st.ptorque[l], st.pspeed[l]) =
                (pv.h, pv.x, pv.cu, pv.mech, pv.torque, pv.speed);
        }
    }
    let mut prev_in = runs[0].s.stats.prev.is_some_and(|p| p.in_stats);
    let inv_r = 1.0 / r;
    // The period's switchings of each phase, counted in `f64` (exact: at most a few a period) so
    // that the lanes' loop stays in vector registers.
    let mut switches = z;
    let mut cmd = z;
    let (mut current, mut applied, mut mid_flux, mut mid_current) = (z, z, z, z);
    // Each phase's pulse (`on_at`: level, on at a, off at b), of each lane.
    let (mut level, mut on, mut off) = (z, z, z);
    for (l, run) in runs.iter().enumerate() {
        for (j, &(v, a, b)) in run.s.on_at.iter().enumerate().take(3) {
            (level[j][l], on[j][l], off[j][l]) = (v, a, b);
        }
    }
    for k in 0..steps.n {
        let (h, mid) = (steps.h[k], steps.mid[k]);
        let mut h_share = zl;
        for l in 0..L {
            h_share[l] = h[l] / period[l];
        }
        // `segment_commands`.
        for j in 0..3 {
            for l in 0..L {
                let live = (mid[l] >= on[j][l]) & (mid[l] < off[j][l]);
                cmd[j][l] = if live { level[j][l] } else { 0.0 };
            }
        }
        let x = kernel.positions();
        let flux_start = ph.flux;
        let torque = kernel.substep(&mut ph.flux, &cmd, half_bridge, &h, &mut current, &mut applied);
        // The averages and switchings, the peaks, Simpson's midpoint flux of the step this one closes.
        // Separate loops of lanes, each straight-line (so that each is a few vector operations).
        let (mut isum, mut imax, mut vmax) = (zl, zl, zl);
        for j in 0..3 {
            for l in 0..L {
                let (i1, v1) = (current[j][l], applied[j][l]);
                isum[l] += i1 * i1;
                imax[l] = most(imax[l], i1.abs());
                vmax[l] = most(vmax[l], v1.abs());
            }
        }
        for j in 0..3 {
            for l in 0..L {
                ph.avg[j][l] += applied[j][l] * h_share[l];
            }
        }
        if in_stats {
            for j in 0..3 {
                for l in 0..L {
                    let (v1, last) = (applied[j][l], ph.last[j][l]);
                    let switched = (v1 != last) & !last.is_nan();
                    switches[j][l] += if switched { 1.0 } else { 0.0 };
                }
            }
        }
        ph.last = applied;
        // `hermite_midpoint`. Its other case, a phase stopped at zero flux within the step, needs
        // a phase at zero flux now (rare): looked for first, so that the common case is one
        // straight loop.
        let mut at_zero = false;
        for j in 0..3 {
            for l in 0..L {
                at_zero |= flux_start[j][l] == 0.0;
            }
        }
        for j in 0..3 {
            for l in 0..L {
                let (hp, f0, f1, v) = (st.ph[l], ph.prev_flux[j][l], flux_start[j][l], ph.prev_voltage[j][l]);
                let (d0, d1) = (v - r * ph.prev_current[j][l], v - r * current[j][l]);
                mid_flux[j][l] = 0.5 * (f0 + f1) + 0.125 * hp * (d0 - d1);
            }
        }
        if at_zero {
            for j in 0..3 {
                for l in 0..L {
                    let (hp, f0, f1, v) = (st.ph[l], ph.prev_flux[j][l], flux_start[j][l], ph.prev_voltage[j][l]);
                    if v < 0.0 && f0 > 0.0 && f1 == 0.0 {
                        mid_flux[j][l] = (f0 + 0.5 * hp * (v - r * ph.prev_current[j][l])).max(0.0);
                    }
                }
            }
        }
        let t_mid = kernel.previous_midpoint(&mid_flux, &mut mid_current);
        let mut cu_mid = zl;
        for j in 0..3 {
            for l in 0..L {
                cu_mid[l] += mid_current[j][l] * mid_current[j][l];
            }
        }
        // `Stats::close` with the midpoint, then `Stats::peaks` (loops of lanes, the branches on
        // the window outside them).
        let (mut cu_now, mut mech_now, mut we, mut wm, mut cu_m, mut w_m) = (zl, zl, zl, zl, zl, zl);
        for l in 0..L {
            cu_now[l] = r * isum[l];
            mech_now[l] = torque[l] * speed[l];
            let hp = st.ph[l];
            (we[l], wm[l]) = (hp / 6.0, 4.0 * hp / 6.0);
            (cu_m[l], w_m[l]) = (r * cu_mid[l], 0.5 * (st.pspeed[l] + speed[l]));
            st.e_cu[l] += we[l] * (st.pcu[l] + cu_now[l]) + wm[l] * cu_m[l];
            st.e_mech[l] += we[l] * (st.pmech[l] + mech_now[l]) + wm[l] * t_mid[l] * w_m[l];
        }
        if prev_in {
            for l in 0..L {
                st.tsum[l] += we[l] * (st.ptorque[l] + torque[l]) + wm[l] * t_mid[l];
                st.wsum[l] += we[l] * (st.pspeed[l] + speed[l]) + wm[l] * w_m[l];
                st.lsum[l] += we[l] * (st.pcu[l] + cu_now[l]) + wm[l] * cu_m[l];
                st.span[l] += st.ph[l];
                st.tmin[l] = least(st.tmin[l], t_mid[l]);
                st.tmax[l] = most(st.tmax[l], t_mid[l]);
            }
            for j in 0..3 {
                for l in 0..L {
                    let (a, b, m) = (ph.prev_current[j][l], current[j][l], mid_current[j][l]);
                    ph.isq[j][l] += we[l] * (a * a + b * b) + wm[l] * (m * m);
                }
            }
        }
        for l in 0..L {
            st.ipk_all[l] = most(st.ipk_all[l], imax[l]);
        }
        if in_stats {
            for l in 0..L {
                let tq = torque[l];
                st.tmin[l] = least(st.tmin[l], tq);
                st.tmax[l] = most(st.tmax[l], tq);
                // `f64::clamp` (the band is ordered), without its check.
                let mut c = tq;
                if c < lo[l] {
                    c = lo[l];
                }
                if c > hi[l] {
                    c = hi[l];
                }
                let dev = tq - c;
                st.dev_min[l] = least(st.dev_min[l], dev);
                st.dev_max[l] = most(st.dev_max[l], dev);
                st.ipk[l] = most(st.ipk[l], imax[l]);
                st.vpk[l] = most(st.vpk[l], vmax[l]);
            }
        }
        (st.ph, st.px, st.pcu, st.pmech, st.ptorque, st.pspeed) = (h, x, cu_now, mech_now, torque, speed);
        // The step closed next is this one.
        prev_in = in_stats;
        // `end_of_step`: the exact input, a half-bridge phase stopped at zero flux.
        let (mut e_in, mut cu_over) = (zl, zl);
        // A half-bridge phase driven through zero flux is rare (the shipped profiles never let a
        // phase reach zero): looked for first, so that the common case is one straight loop.
        let mut stops = false;
        if half_bridge {
            for j in 0..3 {
                for l in 0..L {
                    let (f0, v, f) = (flux_start[j][l], applied[j][l], ph.flux[j][l]);
                    stops |= (v < 0.0) & (f0 > 0.0) & (f < 0.0);
                }
            }
        }
        if stops {
            for j in 0..3 {
                for l in 0..L {
                    let (f0, v, i0, f) = (flux_start[j][l], applied[j][l], current[j][l], ph.flux[j][l]);
                    if v < 0.0 && f0 > 0.0 && f < 0.0 {
                        let t_c = h[l] * f0 / (f0 - f);
                        e_in[l] += 0.5 * v * i0 * t_c;
                        cu_over[l] += 0.5 * (h[l] - t_c) * r * i0 * i0;
                        ph.flux[j][l] = 0.0;
                    } else if v != 0.0 {
                        e_in[l] += v * (v * h[l] - (f - f0)) * inv_r;
                    }
                }
            }
        } else {
            // Adding `+0.0` where the voltage is zero leaves the sum as it is (it starts at `+0.0`,
            // so it is never `-0.0`).
            for j in 0..3 {
                for l in 0..L {
                    let (f0, v, f) = (flux_start[j][l], applied[j][l], ph.flux[j][l]);
                    let e = v * (v * h[l] - (f - f0)) * inv_r;
                    e_in[l] += if v != 0.0 { e } else { 0.0 };
                }
            }
        }
        (ph.prev_voltage, ph.prev_flux, ph.prev_current) = (applied, flux_start, current);
        for l in 0..L {
            st.e_in[l] += e_in[l];
            st.e_in_abs[l] += e_in[l].abs();
            st.e_cu[l] -= cu_over[l];
        }
    }
    let x = kernel.positions();
    for (l, run) in runs.iter_mut().enumerate() {
        let s = &mut run.s;
        if let Some(Fast::Separable(k)) = s.fast.as_deref_mut() {
            kernel.store_lane(l, k);
        }
        for j in 0..3 {
            s.y[j] = ph.flux[j][l];
            s.prev_flux[j] = ph.prev_flux[j][l];
            s.prev_current[j] = ph.prev_current[j][l];
            s.prev_voltage[j] = ph.prev_voltage[j][l];
            s.avg_applied[j] = ph.avg[j][l];
            s.last_level[j] = ph.last[j][l];
            s.isq[j] = ph.isq[j][l];
            s.changes[j] = ph.changes[j][l] + switches[j][l] as usize;
        }
        s.y[4] = x[l];
        let t = &mut s.stats;
        (t.tmin, t.tmax, t.tsum, t.wsum, t.lsum) = (st.tmin[l], st.tmax[l], st.tsum[l], st.wsum[l], st.lsum[l]);
        (t.span, t.ipk, t.vpk, t.ipk_all) = (st.span[l], st.ipk[l], st.vpk[l], st.ipk_all[l]);
        (t.e_in, t.e_in_abs, t.e_cu, t.e_mech) = (st.e_in[l], st.e_in_abs[l], st.e_cu[l], st.e_mech[l]);
        (t.dev_min, t.dev_max) = (st.dev_min[l], st.dev_max[l]);
        t.prev = Some(Prev {
            h: st.ph[l],
            x: st.px[l],
            cu: st.pcu[l],
            mech: st.pmech[l],
            torque: st.ptorque[l],
            speed: st.pspeed[l],
            in_stats,
        });
        t.steps += steps.n;
    }
}

//! The period's control step: sample (with the sensors' noise and quantization), online
//! re-identification, outer loop, feedforward, current set points (11a), inner loop and the PWM
//! edges of the period; then the plant over it ([`super::plant`]).

use core::borrow::BorrowMut;

use vr_core::identify::fit_running;
use vr_core::tabulated::ConstantSpeedTabulated;
use vr_core::{ConstantSpeedRk4, MagneticModel, MotorOde};

use super::plant::Fast;
use super::{Drive, RunningDrive};
use crate::drive::loops::{ControllerModel, LoopInput, PeriodEstimate, PhaseCommand};
use crate::profile::current_set_points;
use crate::{ControlError, Result};

impl<M: MagneticModel, D: BorrowMut<Drive<M>>> RunningDrive<M, D> {
    pub(super) fn period_inner(&mut self) -> Result<()> {
        let plan = self.period_control()?;
        self.period_plant(&plan)?;
        self.period_close(&plan)
    }

    /// The period's control step: the sample, the outer and inner loops, and the PWM edges of the
    /// period (`RunState::edges`, `RunState::on_at`), with what the plant's steps need of it.
    // Inlined into `period_inner` (the one-function form it had: 3.7 % fewer instructions a
    // period than three calls).
    #[inline(always)]
    pub(super) fn period_control(&mut self) -> Result<PeriodPlan> {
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
        let mut xm = quantize(x, m.position_quantum);
        // A sample within rounding of where the last period looked ahead (the kernel sums the
        // period's steps, the look-ahead multiplies: the same position to about 1e-15) is taken as
        // that position, so that the set points, the estimate's reluctances and the look-ahead's
        // currents of one period serve the next.
        if let Some((_, xa, _, _)) = s.flux_next_at {
            if (xm - xa).abs() <= 1e-12 * (1.0 + xm.abs()) {
                xm = xa;
            }
        }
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
                        s.est_fast = PeriodEstimate::evaluations(&d.estimate);
                        d.feedforward = rebuilt.feedforward;
                        s.flux_next_at = None;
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
        // The sample's set points are last period's look-ahead ones when it is where that one
        // looked, at the same torque and speed; otherwise (a position quantum that moved it, a new
        // command or speed) they are looked up.
        let clamped = match s.flux_next_at {
            Some((t, xa, wa, c)) if t == tq && wa == w && xm == xa => {
                s.flux_ref.copy_from_slice(&s.flux_next);
                c
            }
            _ => d.feedforward.flux_set_points(tq, xm, w, &mut s.flux_ref),
        };
        if clamped {
            s.clamped += 1;
        }
        let x_next = xm + w * period;
        let c_next = d.feedforward.flux_set_points(tq, x_next, w, &mut s.flux_next);
        s.flux_next_at = Some((tq, x_next, w, c_next));
        if d.computation_delay {
            d.feedforward.flux_set_points(tq, xm + 2.0 * w * period, w, &mut s.flux_next2);
        }
        // The estimate's evaluations for this period (the set points' currents, the loop's calls).
        let estimate = PeriodEstimate { motor: &d.estimate, fast: s.est_fast.as_ref(), hints: Some(&s.est_hints) };
        match (estimate.fast, d.estimate.magnetics().as_tabulated()) {
            (None, None) => current_set_points(&d.estimate, xm, &s.flux_ref, &mut s.current_ref),
            _ => estimate.currents(xm, &s.flux_ref, &mut s.current_ref),
        }
        let bus = d.inverter.bus_voltage_v;
        let input = LoopInput {
            estimate: &estimate,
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
            let kernel = match s.fast.as_deref() {
                Some(Fast::Tabulated(k)) => Some(k),
                _ => None,
            };
            s.ripple_expected = s.ripple_expected.max(expected_torque_ripple(d, x, &s.y[..p], kernel));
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
        Ok(PeriodPlan { t0, tq, reference })
    }

    /// The plant over the period through the inverter (the scalar steps).
    // Inlined into `period_inner` (the one-function form it had: 3.7 % fewer instructions a
    // period than three calls).
    #[inline(always)]
    pub(super) fn period_plant(&mut self, plan: &PeriodPlan) -> Result<()> {
        let PeriodPlan { t0, tq, reference } = *plan;
        let d: &Drive<M> = self.drive.borrow();
        let s = &mut self.s;
        let p = s.p;
        let mut ode = MotorOde {
            motor: &d.plant,
            voltages_v: core::mem::take(&mut s.ode_v),
            load_torque: 0.0,
            speed_mode: s.mode,
        };
        // The segment steps specialised to the constant-speed kernel, if there is one.
        let mut fast = s.fast.take();
        // Three and four phases (the RS-1410, the 8/6) with their phases in fixed-length arrays.
        let result = match (fast.as_deref_mut(), if s.fixed_phases { p } else { 0 }) {
            (Some(Fast::Separable(k)), 3) => s.substeps_fixed::<M, _, 3>(d, k, t0, tq, reference),
            (Some(Fast::Separable(k)), 4) => s.substeps_fixed::<M, _, 4>(d, k, t0, tq, reference),
            (Some(Fast::Tabulated(k)), 3) => s.substeps_fixed::<M, _, 3>(d, k, t0, tq, reference),
            (Some(Fast::Tabulated(k)), 4) => s.substeps_fixed::<M, _, 4>(d, k, t0, tq, reference),
            (Some(Fast::Separable(k)), _) => s.substeps(d, &mut ode, Some(k), t0, tq, reference),
            (Some(Fast::Tabulated(k)), _) => s.substeps(d, &mut ode, Some(k), t0, tq, reference),
            (None, _) => s.substeps::<M, ConstantSpeedRk4>(d, &mut ode, None, t0, tq, reference),
        };
        s.fast = fast;
        s.ode_v = ode.voltages_v;
        result
    }

    /// The period's end: the reference's errors, the divergence check and the next sample's
    /// currents and torque.
    // Inlined into `period_inner` (the one-function form it had: 3.7 % fewer instructions a
    // period than three calls).
    #[inline(always)]
    pub(super) fn period_close(&mut self, plan: &PeriodPlan) -> Result<()> {
        let (t0, reference) = (plan.t0, plan.reference);
        let d: &Drive<M> = self.drive.borrow();
        let s = &mut self.s;
        let (p, period) = (s.p, s.period);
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
        s.sample_torque = match s.fast.as_deref_mut() {
            Some(f) => f.sample(&s.y[..p], &mut s.sample_current),
            None => d.plant.currents_and_torque(s.y[p + 1], &s.y[..p], &mut s.sample_current),
        };
        Ok(())
    }
}

/// What the plant's steps over a period need of its control step: the period's start (s), the
/// torque command and the outer loop's reference `(position, speed)`, if any.
#[derive(Clone, Copy)]
pub(super) struct PeriodPlan {
    pub(super) t0: f64,
    pub(super) tq: f64,
    pub(super) reference: Option<(f64, f64)>,
}

fn quantize(v: f64, q: f64) -> f64 {
    if q > 0.0 {
        (v / q).round() * q
    } else {
        v
    }
}

/// The torque ripple (p-p) the inner loop's own flux ripple gives at this sample: over the phases,
/// the range of the plant's phase torque with the flux within half the loop's expected ripple of
/// where it is (not below zero from a positive flux: the bridge holds the current at zero there).
/// A flux map's constant-speed `kernel`, when there is one, has just evaluated every phase here at
/// these fluxes ([`ConstantSpeedTabulated::sample`]): the slope and the torque are its, and the
/// torques at the band's ends start from its cells (the model's values to rounding).
fn expected_torque_ripple<M: MagneticModel>(
    d: &Drive<M>,
    x: f64,
    flux: &[f64],
    kernel: Option<&ConstantSpeedTabulated>,
) -> f64 {
    let (mag, bus) = (d.plant.magnetics(), d.inverter.bus_voltage_v);
    let separable = mag.as_separable();
    let mut total = 0.0;
    for (j, &phi) in flux.iter().enumerate() {
        let xj = d.plant.phase_position(x, j);
        // The separable model's `R` and `dR/dx` once for the slope and the three torques (the same
        // values, to the bit, as its `dcurrent_dflux` and `torque`, which evaluate them each time).
        let airgap = separable.map(|m| (m, m.airgap().value_and_slope(xj)));
        let sampled = kernel.and_then(|k| k.sample_slope_torque(j, phi));
        let torque = |f: f64| match (airgap, kernel) {
            (Some((_, (_, dr))), _) => -0.5 * dr * f * f,
            (None, Some(k)) if sampled.is_some() => k.sample_torque_at(j, f).unwrap_or_else(|| mag.torque(xj, f)),
            _ => mag.torque(xj, f),
        };
        let l = 1.0
            / match (airgap, sampled) {
                (Some((m, (r, _))), _) => m.iron().derivative(phi) + r,
                (None, Some((slope, _))) => slope,
                (None, None) => mag.dcurrent_dflux(xj, phi),
            };
        let half = 0.5 * d.inner.expected_flux_ripple_wb(bus, if l.is_finite() && l > 0.0 { l } else { 0.0 });
        if !(half.is_finite() && half > 0.0) {
            continue;
        }
        let (lo, hi) =
            if phi >= 0.0 { ((phi - half).max(0.0), phi + half) } else { (phi - half, (phi + half).min(0.0)) };
        let t_phi = match sampled {
            Some((_, t)) if airgap.is_none() => t,
            _ => torque(phi),
        };
        let t = [torque(lo), t_phi, torque(hi)];
        let range = t.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v)) - t.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if range.is_finite() {
            total += range;
        }
    }
    total
}

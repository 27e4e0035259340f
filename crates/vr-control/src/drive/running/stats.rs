//! The running sums of a run's figures (the trapezoidal or Simpson's rule over each substep) and
//! the summary made of them.

use vr_core::{MagneticModel, PhaseGeometry};

use super::plant::Midpoint;
use super::{Drive, RunState};
use crate::drive::sim::{SimSummary, MAX_TRACE_ROWS};

impl Stats {
    /// Nothing counted yet; `steps` integration steps done.
    pub(super) fn fresh(steps: usize) -> Stats {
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
pub(in crate::drive) struct Stats {
    pub(super) tmin: f64,
    pub(super) tmax: f64,
    pub(super) tsum: f64,
    pub(super) wsum: f64,
    pub(super) lsum: f64,
    pub(super) span: f64,
    pub(super) ipk: f64,
    pub(super) vpk: f64,
    pub(super) ipk_all: f64,
    pub(super) e_in: f64,
    pub(super) e_in_abs: f64,
    pub(super) e_cu: f64,
    pub(super) e_mech: f64,
    pub(super) cmd_sum: f64,
    /// Range of the torque's distance from the band of the last three periods' commands.
    pub(super) dev_min: f64,
    pub(super) dev_max: f64,
    /// The last substep's start, closed by the next one's (the trapezoidal rule).
    pub(super) prev: Option<Prev>,
    pub(super) steps: usize,
}

/// What the trapezoidal sums need of a substep's start: its length, `r Σ i²`, `T w`, `T`, the
/// speed, and whether it is in the statistics window.
#[derive(Clone, Copy)]
pub(super) struct Prev {
    pub(super) h: f64,
    pub(super) x: f64,
    pub(super) cu: f64,
    pub(super) mech: f64,
    pub(super) torque: f64,
    pub(super) speed: f64,
    pub(super) in_stats: bool,
}

impl Stats {
    /// Close the substep `pv` with the values at its end: the energy audit's losses and work over the
    /// whole run, the means over the statistics window, by the trapezoidal rule, or by Simpson's
    /// with `mid = (r Σ i², T, w)` at the step's midpoint (the input is summed exactly at each step:
    /// `end_of_step`). The midpoint's torque counts among the ripple's samples.
    #[inline(always)]
    pub(super) fn close(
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
                self.tmin = least(self.tmin, t_mid);
                self.tmax = most(self.tmax, t_mid);
            }
        }
    }
}

/// The larger of a running maximum `m` (never NaN) and `v`, a NaN `v` ignored: `m.max(v)` for
/// every such `m`, in one instruction (`f64::max` adds two to order NaNs, which cannot come here).
#[inline(always)]
pub(super) fn most(m: f64, v: f64) -> f64 {
    if v > m {
        v
    } else {
        m
    }
}

/// The smaller of a running minimum `m` (never NaN) and `v`, a NaN `v` ignored (see [`most`]).
#[inline(always)]
pub(super) fn least(m: f64, v: f64) -> f64 {
    if v < m {
        v
    } else {
        m
    }
}

impl Stats {
    /// A step's peaks: the largest current over the run; the torque's range, its distance from the
    /// band `(lo, hi)` of the last commands, the largest current and voltage in the window.
    #[inline(always)]
    pub(super) fn peaks(&mut self, torque: f64, imax: f64, vmax: f64, in_stats: bool, band: (f64, f64)) {
        self.ipk_all = most(self.ipk_all, imax);
        if in_stats {
            self.tmin = least(self.tmin, torque);
            self.tmax = most(self.tmax, torque);
            let dev = torque - torque.clamp(band.0, band.1);
            self.dev_min = least(self.dev_min, dev);
            self.dev_max = most(self.dev_max, dev);
            self.ipk = most(self.ipk, imax);
            self.vpk = most(self.vpk, vmax);
        }
    }
}

impl RunState {
    pub(super) fn summary<M: MagneticModel>(&self, d: &Drive<M>) -> SimSummary {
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
                let (cu, t) = m.eval(&d.plant, r, &mut f, &mut i);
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

#[cfg(test)]
mod tests {
    use super::{least, most};

    /// `most` and `least` are `f64::max` and `f64::min` for every running value the statistics hold
    /// (finite or infinite, never NaN) against every sample, NaN and infinities too (equal as
    /// numbers: of two zeros either may be returned, by `f64::max` as by these).
    #[test]
    fn the_one_instruction_extremes_are_the_std_ones_on_running_values() {
        let samples = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e300,
            f64::MIN_POSITIVE,
            169.99,
        ];
        for &m in samples.iter().filter(|m| !m.is_nan()) {
            for &v in &samples {
                let (a, b) = (most(m, v), m.max(v));
                assert!(a == b, "most({m}, {v}) = {a}, max {b}");
                let (a, b) = (least(m, v), m.min(v));
                assert!(a == b, "least({m}, {v}) = {a}, min {b}");
            }
        }
    }
}

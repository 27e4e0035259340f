//! The closed-loop drive: plant integrated between controller samples, the controller discrete.

use std::time::Instant;

use serde::Serialize;
use vr_core::identify::{fit_running, RunningFit, RunningRecord};
use vr_core::math::{self, GaussianNoise};
use vr_core::tabulated::ConstantSpeedTabulated;
use vr_core::{
    AdaptiveOptions, ConstantSpeedRk4, DormandPrince, MagneticModel, Motor, MotorOde, OdeSystem, Rk4, SpeedMode,
};

use super::loops::{InnerLoop, Inverter, LoopInput, PhaseCommand};
use super::outer::{OpenTorque, OuterLoop, PositionPid, Trajectory, VelocityPi};
use crate::profile::{current_set_points, FeedforwardStrategy};
use crate::{ControlError, Result};

/// What the moving part is coupled to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
pub enum Load {
    /// A dynamometer holds the speed (rad/s or m/s).
    ConstantSpeed {
        /// Speed held.
        speed: f64,
    },
    /// A free load: extra inertia and a load torque.
    Inertia {
        /// Load inertia added to the rotor's (kg·m² or kg).
        extra_inertia: f64,
        /// Load torque.
        torque: LoadTorque,
    },
}

/// Load torque (N·m or N), opposing positive motion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
pub enum LoadTorque {
    /// Constant.
    Constant(f64),
    /// `before` until `at_s`, then `after`.
    Step {
        /// Before the step.
        before: f64,
        /// After the step.
        after: f64,
        /// Time of the step (s).
        at_s: f64,
    },
    /// `coefficient * speed`.
    Viscous {
        /// N·m·s/rad or N·s/m.
        coefficient: f64,
    },
    /// Coulomb friction: `torque` against the motion, `torque * sign(speed)`, taken up linearly
    /// within `band` of standstill (a stiction band: at rest the friction holds a motor torque
    /// below it and cannot drive the rotor backwards, as a constant load would).
    Coulomb {
        /// Friction torque or force (N·m or N), non-negative.
        torque: f64,
        /// Speed band of the linear take-up (rad/s or m/s), positive.
        band: f64,
    },
    /// `amplitude * sin(2π x / wavelength)`: a position-dependent load (e.g. gravity on a link).
    Position {
        /// Peak (N·m or N).
        amplitude: f64,
        /// Wavelength (rad or m).
        wavelength: f64,
    },
}

impl LoadTorque {
    fn at(&self, t: f64, x: f64, w: f64) -> f64 {
        match *self {
            LoadTorque::Constant(v) => v,
            LoadTorque::Step { before, after, at_s } => {
                if t < at_s {
                    before
                } else {
                    after
                }
            }
            LoadTorque::Viscous { coefficient } => coefficient * w,
            LoadTorque::Coulomb { torque, band } => torque * (w / band).clamp(-1.0, 1.0),
            LoadTorque::Position { amplitude, wavelength } => {
                amplitude * (2.0 * std::f64::consts::PI * x / wavelength).sin()
            }
        }
    }
}

/// The torque command: open (constant or stepped) or from an outer loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
pub enum TorqueCommand {
    /// Constant (N·m or N).
    Constant(f64),
    /// `before` until `at_s`, then `after`.
    Step {
        /// Before.
        before: f64,
        /// After.
        after: f64,
        /// Time (s).
        at_s: f64,
    },
    /// Velocity PI on a speed step.
    Velocity {
        /// N·m·s/rad.
        kp: f64,
        /// N·m/rad.
        ki: f64,
        /// Speed before the step.
        before: f64,
        /// Speed after the step.
        after: f64,
        /// Step time (s).
        at_s: f64,
        /// Torque limit.
        torque_limit: f64,
    },
    /// Position PID with feedforward along a trajectory.
    Position {
        /// N·m/rad.
        kp: f64,
        /// N·m/(rad·s).
        ki: f64,
        /// N·m·s/rad.
        kd: f64,
        /// Inertia for the feedforward (the motor's plus the load's, as the controller knows them).
        inertia_ff: f64,
        /// Damping for the feedforward.
        damping_ff: f64,
        /// The reference.
        trajectory: Trajectory,
        /// Torque limit.
        torque_limit: f64,
    },
}

impl TorqueCommand {
    /// The outer loop that realizes this command.
    pub fn into_outer(self) -> Box<dyn OuterLoop> {
        match self {
            TorqueCommand::Constant(v) => Box::new(OpenTorque { before: v, after: v, at_s: 0.0 }),
            TorqueCommand::Step { before, after, at_s } => Box::new(OpenTorque { before, after, at_s }),
            TorqueCommand::Velocity { kp, ki, before, after, at_s, torque_limit } => {
                Box::new(VelocityPi::new(kp, ki, before, after, at_s, torque_limit))
            }
            TorqueCommand::Position { kp, ki, kd, inertia_ff, damping_ff, trajectory, torque_limit } => {
                Box::new(PositionPid::new(kp, ki, kd, inertia_ff, damping_ff, trajectory, torque_limit))
            }
        }
    }
}

/// A drive ready to run: plant, controller estimate, feedforward, inner loop, inverter, load.
pub struct Drive<M> {
    /// The plant.
    pub plant: Motor<M>,
    /// The controller's model of the motor (converts flux set points to current set points).
    pub estimate: Motor<M>,
    /// Feedforward compensator.
    pub feedforward: Box<dyn FeedforwardStrategy>,
    /// Inner loop.
    pub inner: Box<dyn InnerLoop>,
    /// Inverter.
    pub inverter: Inverter,
    /// Load.
    pub load: Load,
    /// The outer loop that gives the torque command.
    pub outer: Box<dyn OuterLoop>,
    /// Integration step (s).
    pub step_s: f64,
    /// Run length (s).
    pub duration_s: f64,
    /// Starting position (rad or m).
    pub start_position: f64,
    /// Sensor noise and quantization.
    pub measurement: Measurement,
    /// One control period of computation delay: the commands computed at a sample act over the next
    /// period.
    pub computation_delay: bool,
    /// How the plant is integrated between samples.
    pub integration: Integration,
    /// Online re-identification of the controller's model, if any.
    pub adaptation: Option<Adaptation<M>>,
    /// The most integration steps a run may take ([`super::MAX_STEPS`] unless raised).
    pub max_steps: u64,
    /// Called with the fraction of the run done, about every percent of it (a progress bar).
    pub progress: Option<Box<dyn FnMut(f64) + Send>>,
}

/// What the controller becomes on an identified model.
pub struct Rebuilt<M> {
    /// The controller's new model.
    pub estimate: Motor<M>,
    /// The feedforward designed on it.
    pub feedforward: Box<dyn FeedforwardStrategy>,
    /// The inner loop built on it.
    pub inner: Box<dyn InnerLoop>,
}

/// Builds the controller anew from a fitted model: the old estimate and the fit in, the new parts out.
pub type RebuildFn<M> = Box<dyn FnMut(&Motor<M>, &RunningFit) -> Result<Rebuilt<M>> + Send>;

/// Online re-identification: every `window_s` of run, the resistance and `R(x)` are fitted to what
/// the controller measured over the window ([`vr_core::identify::fit_running`]) and the controller is
/// rebuilt on the result, until a fit changes no parameter by more than 0.1 %.
pub struct Adaptation<M> {
    /// Seconds of data per fit.
    pub window_s: f64,
    /// Rebuilds estimate, feedforward and inner loop from a fit.
    pub rebuild: RebuildFn<M>,
}

/// What the controller's sensors add to the truth.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Measurement {
    /// Gaussian current noise, rms (A).
    #[serde(default)]
    pub current_noise_a: f64,
    /// Current quantization step (A); 0 for none.
    #[serde(default)]
    pub current_quantum_a: f64,
    /// Position quantization step (rad or m); 0 for none.
    #[serde(default)]
    pub position_quantum: f64,
    /// Seed of the noise.
    #[serde(default)]
    pub seed: u64,
}

/// The plant's integrator.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Deserialize, serde::Serialize)]
pub enum Integration {
    /// Fixed-step RK4 at `step_s`, the PWM edges resolved exactly.
    #[default]
    Rk4,
    /// Adaptive Dormand-Prince 5(4) between PWM edges, with these tolerances (`step_s` the largest step).
    Adaptive {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
}

fn quantize(v: f64, q: f64) -> f64 {
    if q > 0.0 {
        (v / q).round() * q
    } else {
        v
    }
}

/// Figures of a run (CONTRACT.md), over the run after its first quarter.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SimSummary {
    /// Time-weighted mean torque.
    pub torque_mean: f64,
    /// `100 (max T - min T) / |mean T|` (NaN, JSON null, when the mean is zero: see `warnings`).
    pub torque_ripple_pp_percent: f64,
    /// `max T - min T` (N·m or N).
    pub torque_ripple_pp: f64,
    /// Largest switching frequency over phases (Hz): changes of the applied voltage / 2 / time span.
    pub max_switching_hz: f64,
    /// Mean `r Σ i²` (W).
    pub copper_loss_w: f64,
    /// Largest phase current (A).
    pub peak_current_a: f64,
    /// Largest applied voltage (V).
    pub peak_voltage_v: f64,
    /// Integration steps.
    pub steps: usize,
    /// Wall time (s).
    pub seconds: f64,
    /// Mean speed.
    pub speed_mean: f64,
    /// Largest |position reference - position| over the whole run (0 without a position reference).
    pub max_position_error: f64,
    /// |speed reference - speed| at the end of the run (0 without a reference).
    pub final_speed_error: f64,
    /// Energy balance over the whole run: `100 |∫Σvi - (∫Σri² + ΔW + ∫T w)| / ∫|Σvi|`.
    pub energy_residual_percent: f64,
    /// How many times the controller was rebuilt on an identified model.
    pub adaptations: usize,
    /// Share of controller periods (whole run, percent) in which the inner loop demanded more than
    /// the bus from some phase (the inverter clipped it).
    pub saturated_percent: f64,
    /// Share of controller periods (percent) whose torque command the feedforward clamped to its
    /// design torque.
    pub clamped_percent: f64,
    /// Share of controller periods (percent) in which some phase's current was above the motor's
    /// current limit (for a flux map: beyond its data).
    pub over_current_limit_percent: f64,
    /// Time-weighted mean torque command over the statistics window.
    pub torque_command_mean: f64,
    /// What the run could not do, in words (empty when it did what it was asked).
    pub warnings: Vec<String>,
}

/// A recorded trace, one row per recorded integration step.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Phases.
    pub n_phases: usize,
    /// Rows: `time, position, velocity, torque, flux_0.., current_0.., voltage_0.., current_ref_0..,
    /// torque_command, position_ref, velocity_ref`.
    pub rows: Vec<Vec<f64>>,
}

impl Trace {
    /// Column names (the contract's, then the current set points).
    pub fn header(&self) -> Vec<String> {
        let mut h: Vec<String> = ["time_s", "position", "velocity", "torque"].iter().map(|s| s.to_string()).collect();
        for name in ["flux", "current", "voltage", "current_ref"] {
            h.extend((0..self.n_phases).map(|j| format!("{name}_{j}")));
        }
        h.push("torque_command".into());
        h.push("position_ref".into());
        h.push("velocity_ref".into());
        h
    }
    /// The column named `name` (one of [`Trace::header`]), one value per row; `None` for an unknown name.
    pub fn column(&self, name: &str) -> Option<impl Iterator<Item = f64> + '_> {
        let c = self.header().iter().position(|h| h == name)?;
        Some(self.rows.iter().map(move |r| r[c]))
    }
}

/// Most trace rows kept in memory.
pub const MAX_TRACE_ROWS: usize = 4_000_000;

impl<M: MagneticModel> Drive<M> {
    /// Integration steps a run takes (PWM edges can split some of them further).
    pub fn planned_steps(&self) -> u64 {
        let rate = self.inner.sample_rate_hz();
        let period = 1.0 / rate;
        let subs = (period / self.step_s).round();
        ((self.duration_s / period).round() * subs) as u64
    }

    /// Checked, or the error naming the field.
    pub(crate) fn validated(self) -> Result<Self> {
        self.validate()?;
        Ok(self)
    }

    /// Run; `decimate = Some(n)` records every n-th integration step.
    pub fn run(&mut self, decimate: Option<usize>) -> Result<(SimSummary, Option<Trace>)> {
        let wall = Instant::now();
        self.validate()?;
        let p = self.plant.n_phases();
        let rate = self.inner.sample_rate_hz();
        let period = 1.0 / rate;
        let subs = (period / self.step_s).round() as usize;
        let periods = (self.duration_s / period).round().max(1.0) as usize;
        let total_steps = periods * subs;
        if let Some(d) = decimate {
            if d == 0 {
                return Err(ControlError::out_of_range("decimate", 0, "at least 1"));
            }
            if total_steps / d > MAX_TRACE_ROWS {
                return Err(ControlError::out_of_range(
                    "decimate",
                    d,
                    format!(
                        "at least {} for a trace of at most {MAX_TRACE_ROWS} rows",
                        total_steps / MAX_TRACE_ROWS + 1
                    ),
                ));
            }
        }
        let mut ode = MotorOde::new(&self.plant);
        let mut y = vec![0.0; p + 2];
        y[p + 1] = self.start_position;
        let (mode, extra_inertia) = match self.load {
            Load::ConstantSpeed { speed } => {
                y[p] = speed;
                (SpeedMode::Constant, 0.0)
            }
            Load::Inertia { extra_inertia, .. } => (SpeedMode::Free, extra_inertia),
        };
        ode.speed_mode = mode;
        let inertia_scale = self.plant.mechanics().inertia / (self.plant.mechanics().inertia + extra_inertia);
        // Start in steady state: the fluxes at their set points.
        let mut flux_ref = vec![0.0; p];
        let mut flux_next = vec![0.0; p];
        let mut current_ref = vec![0.0; p];
        let first = self.outer.torque(0.0, y[p + 1], y[p], 0.0);
        self.feedforward.flux_set_points(first, y[p + 1], y[p], &mut flux_ref);
        y[..p].copy_from_slice(&flux_ref);
        let mut rk = Rk4::new(p + 2);
        // At constant speed with the separable model and fixed steps: the specialized RK4 (the same
        // integration, to rounding, at about half the cost).
        let mut fast = match (&self.integration, mode) {
            (Integration::Rk4, SpeedMode::Constant) => {
                let (mag, layout, r) = (self.plant.magnetics(), self.plant.layout(), self.plant.resistance_ohm());
                match (mag.as_separable(), mag.as_tabulated()) {
                    (Some(m), _) => {
                        ConstantSpeedRk4::new(m, layout, r, y[p + 1], y[p], self.step_s).map(Fast::Separable)
                    }
                    (None, Some(m)) => Some(Fast::Tabulated(ConstantSpeedTabulated::new(m, layout, r, y[p + 1], y[p]))),
                    _ => None,
                }
            }
            _ => None,
        };
        let mut dp = match self.integration {
            Integration::Rk4 => None,
            Integration::Adaptive { rtol, atol } => {
                if !(rtol > 0.0 && atol > 0.0) {
                    return Err(ControlError::out_of_range(
                        "integration.Adaptive",
                        format!("rtol {rtol}, atol {atol}"),
                        "positive tolerances",
                    ));
                }
                Some(DormandPrince::new(
                    p + 2,
                    AdaptiveOptions { rtol, atol, h_max: self.step_s, ..Default::default() },
                ))
            }
        };
        let mut noise = GaussianNoise::new(self.measurement.seed);
        // Online re-identification: the record of one window, allocated here.
        let adapt_samples = self.adaptation.as_ref().map_or(0, |a| (a.window_s / period).round().max(1.0) as usize);
        let mut record = self.adaptation.as_ref().map(|_| RunningRecord::with_capacity(p, period, adapt_samples + 1));
        let (mut adaptations, mut adapt_done) = (0usize, false);
        let mut measured = vec![0.0; p];
        let mut pending = vec![PhaseCommand::Level(0.0); p];
        let mut flux_next2 = vec![0.0; p];
        let mut pending_avg = vec![0.0; p];
        let mut current = vec![0.0; p];
        let mut applied = vec![0.0; p];
        let mut avg_applied = vec![0.0; p];
        let mut last_level = vec![f64::NAN; p];
        let mut changes = vec![0usize; p];
        let mut cmds = vec![PhaseCommand::Level(0.0); p];
        let mut trace = decimate.map(|_| Trace { n_phases: p, rows: Vec::new() });
        // The statistics window starts on a period boundary after the first quarter of the run.
        let t_stats = (periods / 4) as f64 * period;
        let (mut tmin, mut tmax, mut tsum, mut wsum, mut lsum, mut span) =
            (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0, 0.0, 0.0);
        let (mut ipk, mut vpk) = (0.0f64, 0.0f64);
        let mut step_count = 0usize;
        let (mut e_in, mut e_in_abs, mut e_cu, mut e_mech) = (0.0, 0.0, 0.0, 0.0);
        let w0 = self.plant.magnetic_energy(y[p + 1], &y[..p]);
        let (mut max_pos_err, mut last_speed_err) = (0.0f64, 0.0f64);
        let mut prev: Option<(f64, f64, f64, f64)> = None; // (h, Σ v i at start, r Σ i², T w) of the last substep
        let r = self.plant.resistance_ohm();
        let mut edges: Vec<f64> = Vec::with_capacity(2 * p + 2);
        let mut on_at = vec![(0.0, 0.0, 0.0); p];
        let mut seg_cmd = vec![0.0; p];
        let mut held = vec![0.0; p];
        let mut flux_start = vec![0.0; p];
        let bus = self.inverter.bus_voltage_v;
        let current_limit = self.plant.current_limit_a().unwrap_or(f64::INFINITY);
        let (mut saturated, mut clamped, mut over_limit) = (0usize, 0usize, 0usize);
        let (mut cmd_sum, mut ipk_all) = (0.0, 0.0f64);
        let report_every = (periods / 100).max(1);
        for k in 0..periods {
            if k % report_every == 0 {
                if let Some(p) = self.progress.as_mut() {
                    p(k as f64 / periods as f64);
                }
            }
            let t0 = k as f64 * period;
            let x = y[p + 1];
            let w = y[p];
            let tq = self.outer.torque(t0, x, w, period);
            let reference = self.outer.reference(t0);
            match &fast {
                Some(f) => {
                    f.currents_and_torque(&y[..p], &mut current);
                }
                None => {
                    self.plant.currents_and_torque(x, &y[..p], &mut current);
                }
            }
            let m = self.measurement;
            for (mi, ci) in measured.iter_mut().zip(&current) {
                *mi = quantize(
                    ci + m.current_noise_a * if m.current_noise_a > 0.0 { noise.gauss() } else { 0.0 },
                    m.current_quantum_a,
                );
            }
            let xm = quantize(x, m.position_quantum);
            if let (Some(rec), false) = (record.as_mut(), adapt_done) {
                // The voltage of the period that just ended belongs to the previous sample.
                if rec.position.len() > rec.len() {
                    rec.voltage_v.extend_from_slice(&avg_applied);
                }
                rec.position.push(xm);
                rec.current_a.extend_from_slice(&measured);
                if rec.len() + 1 >= adapt_samples {
                    if let (Some(a), Some(guess)) = (self.adaptation.as_mut(), self.estimate.magnetics().as_separable())
                    {
                        let old_r = self.estimate.resistance_ohm();
                        let old: Vec<f64> =
                            core::iter::once(guess.airgap().r0()).chain(guess.airgap().cos().iter().copied()).collect();
                        if let Ok(fit) = fit_running(rec, self.estimate.layout().shift, guess, old_r) {
                            let new: Vec<f64> = core::iter::once(fit.model.airgap().r0())
                                .chain(fit.model.airgap().cos().iter().copied())
                                .collect();
                            let scale = old.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
                            let change =
                                old.iter().zip(&new).fold((fit.resistance_ohm - old_r).abs() / old_r, |m, (a, b)| {
                                    m.max((a - b).abs() / scale)
                                });
                            let rebuilt = (a.rebuild)(&self.estimate, &fit)?;
                            self.estimate = rebuilt.estimate;
                            self.feedforward = rebuilt.feedforward;
                            self.inner = rebuilt.inner;
                            adaptations += 1;
                            adapt_done = change < 1e-3;
                        }
                    }
                    rec.clear();
                    rec.position.push(xm);
                    rec.current_a.extend_from_slice(&measured);
                }
            }
            if current.iter().any(|i| i.abs() > current_limit * (1.0 + 1e-9)) {
                over_limit += 1;
            }
            if t0 >= t_stats {
                cmd_sum += tq * period;
            }
            if self.feedforward.flux_set_points(tq, xm, w, &mut flux_ref) {
                clamped += 1;
            }
            self.feedforward.flux_set_points(tq, xm + w * period, w, &mut flux_next);
            if self.computation_delay {
                self.feedforward.flux_set_points(tq, xm + 2.0 * w * period, w, &mut flux_next2);
            }
            current_set_points(&self.estimate, xm, &flux_ref, &mut current_ref);
            let input = LoopInput {
                t: t0,
                x: xm,
                speed: w,
                current_a: &measured,
                delayed: self.computation_delay,
                pending_v: &pending_avg,
                flux_ref_after_next: &flux_next2,
                flux_ref: &flux_ref,
                flux_ref_next: &flux_next,
                current_ref: &current_ref,
                applied_v: &avg_applied,
                bus_voltage_v: self.inverter.bus_voltage_v,
            };
            self.inner.step(&input, &mut cmds);
            if cmds.iter().any(|c| match *c {
                PhaseCommand::Level(v) | PhaseCommand::Pwm(v) => !(v.abs() <= bus * (1.0 + 1e-9)),
            }) {
                saturated += 1;
            }
            if self.computation_delay {
                // What was computed last period acts now; what was computed now waits a period.
                std::mem::swap(&mut cmds, &mut pending);
                for (pa, c) in pending_avg.iter_mut().zip(&pending) {
                    *pa = match *c {
                        PhaseCommand::Level(v) | PhaseCommand::Pwm(v) => {
                            v.clamp(-self.inverter.bus_voltage_v, self.inverter.bus_voltage_v)
                        }
                    };
                }
            }
            // Each phase's pulse within the period: level, on at a, off at b (relative times).
            edges.clear();
            edges.push(0.0);
            for (j, c) in cmds.iter().enumerate() {
                on_at[j] = match *c {
                    PhaseCommand::Level(v) => {
                        (v.clamp(-self.inverter.bus_voltage_v, self.inverter.bus_voltage_v), 0.0, period)
                    }
                    PhaseCommand::Pwm(v) => {
                        let v = v.clamp(-self.inverter.bus_voltage_v, self.inverter.bus_voltage_v);
                        let d = v.abs() / self.inverter.bus_voltage_v;
                        let (a, b) = (0.5 * period * (1.0 - d), 0.5 * period * (1.0 + d));
                        edges.push(a);
                        edges.push(b);
                        (self.inverter.bus_voltage_v * v.signum(), a, b)
                    }
                };
                avg_applied[j] = 0.0;
            }
            edges.push(period);
            if edges.len() > 2 {
                edges.sort_by(f64::total_cmp);
                edges.dedup_by(|a, b| (*a - *b).abs() < 1e-15);
            }
            for e in 0..edges.len() - 1 {
                let (sa, sb) = (edges[e], edges[e + 1]);
                if sb - sa <= 1e-15 {
                    continue;
                }
                let mid = 0.5 * (sa + sb);
                // RK4: substeps of at most step_s; adaptive: the whole segment, its own steps inside.
                let n = if dp.is_some() {
                    1
                } else {
                    (-math::floor_fast(-((sb - sa) / self.step_s - 1e-9))).max(1.0) as usize
                };
                let h = (sb - sa) / n as f64;
                let h_share = h / period;
                // The inverter's command of each phase over this segment, and whether the segment
                // counts in the statistics (they start on a period boundary).
                for (sc, &(level, a, b)) in seg_cmd.iter_mut().zip(&on_at) {
                    *sc = if mid >= a && mid < b { level } else { 0.0 };
                }
                let in_stats = t0 >= t_stats;
                for s in 0..n {
                    let t = t0 + sa + s as f64 * h;
                    let x = y[p + 1];
                    // The fused path (constant speed, separable model) steps here already: currents,
                    // inverter and RK4 in one; the flux at the start is kept for the trace.
                    let fused = fast.is_some();
                    if fused && trace.is_some() {
                        flux_start.copy_from_slice(&y[..p]);
                    }
                    let torque = match fast.as_mut() {
                        Some(f) => {
                            std::mem::swap(&mut applied, &mut held);
                            let (inv, cmd) = (&self.inverter, &seg_cmd);
                            f.substep(&mut y[..p], |j, i| inv.apply_held(cmd[j], i), h, &mut current, &mut applied)
                        }
                        None => self.plant.currents_and_torque(x, &y[..p], &mut current),
                    };
                    // Energy audit by the trapezoidal rule: the voltage held over the last substep
                    // against the current at both of its ends.
                    let cu_now = r * current.iter().map(|i| i * i).sum::<f64>();
                    let mech_now = torque * y[p];
                    if let Some((hp, vi_start, cu_start, mech_start)) = prev {
                        let last = if fused { &held } else { &applied };
                        let vi_end: f64 = last.iter().zip(&current).map(|(v, i)| v * i).sum();
                        e_in += 0.5 * (vi_start + vi_end) * hp;
                        e_in_abs += 0.5 * (vi_start + vi_end).abs() * hp;
                        e_cu += 0.5 * (cu_start + cu_now) * hp;
                        e_mech += 0.5 * (mech_start + mech_now) * hp;
                    }
                    for j in 0..p {
                        if !fused {
                            applied[j] = self.inverter.apply_held(seg_cmd[j], current[j]);
                        }
                        avg_applied[j] += applied[j] * h_share;
                        if in_stats && applied[j] != last_level[j] && !last_level[j].is_nan() {
                            changes[j] += 1;
                        }
                        last_level[j] = applied[j];
                    }
                    ipk_all = current.iter().fold(ipk_all, |m, i| m.max(i.abs()));
                    if in_stats {
                        tmin = tmin.min(torque);
                        tmax = tmax.max(torque);
                        tsum += torque * h;
                        wsum += y[p] * h;
                        lsum += cu_now * h;
                        span += h;
                        ipk = current.iter().fold(ipk, |m, i| m.max(i.abs()));
                        vpk = applied.iter().fold(vpk, |m, v| m.max(v.abs()));
                    }
                    if let (Some(tr), Some(d)) = (trace.as_mut(), decimate) {
                        if step_count % d == 0 {
                            let mut row = Vec::with_capacity(4 + 4 * p);
                            row.extend([t, x, y[p], torque]);
                            row.extend_from_slice(if fused { &flux_start } else { &y[..p] });
                            row.extend_from_slice(&current);
                            row.extend_from_slice(&applied);
                            row.extend_from_slice(&current_ref);
                            row.push(tq);
                            row.push(reference.map_or(f64::NAN, |r| r.0));
                            row.push(reference.map_or(f64::NAN, |r| r.1));
                            tr.rows.push(row);
                        }
                    }
                    prev = Some((h, applied.iter().zip(&current).map(|(v, i)| v * i).sum(), cu_now, mech_now));
                    if let Some(f) = fast.as_ref() {
                        y[p + 1] = f.position();
                        step_count += 1;
                        continue;
                    }
                    ode.voltages_v.copy_from_slice(&applied);
                    ode.load_torque = match self.load {
                        Load::ConstantSpeed { .. } => 0.0,
                        Load::Inertia { torque: lt, .. } => lt.at(t, x, y[p]),
                    };
                    let scaled = Scaled { inner: &ode, scale: inertia_scale, p };
                    match dp.as_mut() {
                        Some(dp) => {
                            dp.integrate(&scaled, t, &mut y, t + h)
                                .map_err(|e| ControlError::Diverged { t, reason: e.to_string() })?;
                        }
                        None if inertia_scale != 1.0 => rk.step(&scaled, t, &mut y, h),
                        None => rk.step(&ode, t, &mut y, h),
                    }
                    step_count += 1;
                }
            }
            if let Some((pr, vr)) = reference {
                if pr.is_finite() {
                    max_pos_err = max_pos_err.max((pr - y[p + 1]).abs());
                }
                last_speed_err = (vr - y[p]).abs();
            }
            if y.iter().any(|v| !v.is_finite()) || y[..p].iter().any(|f| f.abs() > 100.0 * self.plant.flux_limit_wb()) {
                return Err(ControlError::Diverged { t: t0 + period, reason: format!("state {y:?}") });
            }
        }
        // Close the audit with the last substep.
        let torque_end = self.plant.currents_and_torque(y[p + 1], &y[..p], &mut current);
        if let Some((hp, vi_start, cu_start, mech_start)) = prev {
            let vi_end: f64 = applied.iter().zip(&current).map(|(v, i)| v * i).sum();
            e_in += 0.5 * (vi_start + vi_end) * hp;
            e_in_abs += 0.5 * (vi_start + vi_end).abs() * hp;
            e_cu += 0.5 * (cu_start + r * current.iter().map(|i| i * i).sum::<f64>()) * hp;
            e_mech += 0.5 * (mech_start + torque_end * y[p]) * hp;
        }
        let dw = self.plant.magnetic_energy(y[p + 1], &y[..p]) - w0;
        let energy_residual_percent = 100.0 * (e_in - (e_cu + dw + e_mech)).abs() / e_in_abs.max(1e-300);
        let mean = if span > 0.0 { tsum / span } else { 0.0 };
        let pct = |n: usize| 100.0 * n as f64 / periods as f64;
        let command_mean = if span > 0.0 { cmd_sum / span } else { 0.0 };
        let mut warnings = Vec::new();
        // A period or two at the start (the loop catching its first set points) is not worth a warning.
        if pct(saturated) > 1.0 {
            warnings.push(format!(
                "bus saturated: the inner loop demanded more than the {bus} V bus in {:.1} % of controller periods, \
                 so the fluxes did not follow their set points there (raise the bus, lower the speed, or design the \
                 profile for this bus)",
                pct(saturated)
            ));
        }
        if clamped > 0 {
            warnings.push(format!(
                "command clamped: in {:.1} % of controller periods the torque command was above the feedforward's \
                 design torque and was clamped to it",
                pct(clamped)
            ));
        }
        if command_mean != 0.0 && (mean - command_mean).abs() > 0.01 * command_mean.abs() {
            warnings.push(format!(
                "mean torque {mean:.4} is {:.1} % off the mean command {command_mean:.4}",
                100.0 * (mean - command_mean).abs() / command_mean.abs()
            ));
        }
        if over_limit > 0 || ipk_all > current_limit * (1.0 + 1e-9) {
            warnings.push(format!(
                "current {ipk_all:.3} A above the motor's current limit {current_limit} A (in {:.1} % of controller \
                 periods at the sample): beyond it a flux map has no data and the model is extrapolated",
                pct(over_limit)
            ));
        }
        let torque_ripple_pp_percent = if mean != 0.0 { 100.0 * (tmax - tmin) / mean.abs() } else { f64::NAN };
        if mean == 0.0 {
            warnings.push(
                "zero mean torque: the ripple in percent of the mean is not defined (null); torque_ripple_pp gives it \
                 in N·m or N"
                    .into(),
            );
        }
        let summary = SimSummary {
            torque_mean: mean,
            torque_ripple_pp_percent,
            torque_ripple_pp: if span > 0.0 { tmax - tmin } else { 0.0 },
            max_switching_hz: changes.iter().map(|c| *c as f64 / 2.0 / span.max(1e-300)).fold(0.0, f64::max),
            copper_loss_w: lsum / span.max(1e-300),
            peak_current_a: ipk,
            peak_voltage_v: vpk,
            steps: step_count,
            seconds: wall.elapsed().as_secs_f64(),
            speed_mean: wsum / span.max(1e-300),
            max_position_error: max_pos_err,
            final_speed_error: last_speed_err,
            energy_residual_percent,
            adaptations,
            saturated_percent: pct(saturated),
            clamped_percent: pct(clamped),
            over_current_limit_percent: pct(over_limit),
            torque_command_mean: command_mean,
            warnings,
        };
        Ok((summary, trace))
    }
}

/// The constant-speed fast paths: the same RK4 as the generic one, specialized to the model.
enum Fast {
    Separable(ConstantSpeedRk4),
    Tabulated(ConstantSpeedTabulated),
}

impl Fast {
    fn position(&self) -> f64 {
        match self {
            Fast::Separable(f) => f.position(),
            Fast::Tabulated(f) => f.position(),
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

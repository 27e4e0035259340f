//! The closed-loop drive: plant integrated between controller samples, the controller discrete.

use serde::Serialize;
use vr_core::identify::RunningFit;
use vr_core::{MagneticModel, Motor};

use super::loops::{InnerLoop, Inverter};
use super::outer::{OpenTorque, OuterLoop, PositionPid, Trajectory, VelocityPi};
use crate::profile::FeedforwardStrategy;
use crate::Result;

/// What the moving part is coupled to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
pub enum Load {
    /// A dynamometer holds the speed (rad/s or m/s).
    ConstantSpeed {
        /// Speed held (in a drive file a number, or `Rpm(n)` for a rotating motor).
        #[serde(deserialize_with = "super::units::speed")]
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
    pub(crate) fn at(&self, t: f64, x: f64, w: f64) -> f64 {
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
        /// Speed before the step (in a drive file a number, or `Rpm(n)`).
        #[serde(deserialize_with = "super::units::speed")]
        before: f64,
        /// Speed after the step (in a drive file a number, or `Rpm(n)`).
        #[serde(deserialize_with = "super::units::speed")]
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
    /// A new inner loop, or `None` to keep the present one (every loop reads the controller's model
    /// from its input, so the new estimate reaches it either way).
    pub inner: Option<Box<dyn InnerLoop>>,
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
    /// The default: each segment of constant inverter voltage (between the controller's samples and
    /// the PWM edges) in one RK4 step, split only where the motor's own dynamics ask for it (more
    /// than 1/256 of a tooth period at the present speed, or more than 1/20 of the fastest
    /// electrical time constant `1 / (r max dI/dPhi)`); a half-bridge's current reaching zero
    /// inside a segment ends that phase's flux at zero, as the bridge's diodes do. `step_s` is not the
    /// step here: it is the step of the reference this path matches (docs/MODEL.md, "Integrating the
    /// drive": mean torque within 0.01 % and ripple within 0.05 points of `Rk4` at 1 µs).
    #[default]
    Segments,
    /// Fixed-step RK4 at `step_s`, the PWM edges resolved exactly (the reference of `Segments`).
    Rk4,
    /// Adaptive Dormand-Prince 5(4) between PWM edges, with these tolerances (`step_s` the largest step).
    Adaptive {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
}

/// Figures of a run (docs/CONTRACT.md), over the run after its first quarter.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SimSummary {
    /// Time-weighted mean torque.
    pub torque_mean: f64,
    /// `100 (max T - min T) / |mean T|` (NaN, JSON null, when the mean is zero: see `warnings`).
    pub torque_ripple_pp_percent: f64,
    /// `max T - min T` (N·m or N).
    pub torque_ripple_pp: f64,
    /// The torque ripple (N·m or N, p-p) the inner loop expects of its own switching: the largest,
    /// over the samples of the statistics window, of `Σ_j` the range of the phase torque with the
    /// flux within half the loop's expected flux ripple (`InnerLoop::expected_flux_ripple_wb`).
    /// A run whose ripple about the command is more than twice it warns.
    pub torque_ripple_expected_pp: f64,
    /// The torque's ripple about the command (N·m or N, p-p): the range of its distance from the band
    /// of the last three periods' commands; for a constant command, `torque_ripple_pp`.
    pub torque_ripple_about_command_pp: f64,
    /// Largest switching frequency over phases (Hz): changes of the applied voltage / 2 / time span.
    pub max_switching_hz: f64,
    /// Mean `r Σ i²` (W).
    pub copper_loss_w: f64,
    /// Each phase's RMS current over the statistics window, the largest over the phases (A).
    pub rms_current_a: f64,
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

/// A recorded trace, one row per recorded integration step; read it by column name
/// ([`Trace::column`]) or row by row ([`Trace::iter`]).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Phases.
    pub n_phases: usize,
    /// Rows: `time, position, velocity, torque, flux_0.., current_0.., voltage_0.., current_ref_0..,
    /// torque_command, position_ref, velocity_ref`.
    pub rows: Vec<Vec<f64>>,
}

/// One row of a [`Trace`], by name. Per-phase values are `None` for a phase the motor does not have.
#[derive(Debug, Clone, Copy)]
pub struct TraceRow<'a> {
    n: usize,
    row: &'a [f64],
}

impl<'a> TraceRow<'a> {
    fn at(&self, c: usize) -> f64 {
        self.row.get(c).copied().unwrap_or(f64::NAN)
    }
    fn phase(&self, block: usize, j: usize) -> Option<f64> {
        (j < self.n).then(|| self.at(4 + block * self.n + j))
    }
    /// Time (s).
    pub fn time_s(&self) -> f64 {
        self.at(0)
    }
    /// Position (rad or m).
    pub fn position(&self) -> f64 {
        self.at(1)
    }
    /// Speed (rad/s or m/s).
    pub fn velocity(&self) -> f64 {
        self.at(2)
    }
    /// Electromagnetic torque (N·m or N).
    pub fn torque(&self) -> f64 {
        self.at(3)
    }
    /// Flux of phase `j` (Wb).
    pub fn flux_wb(&self, j: usize) -> Option<f64> {
        self.phase(0, j)
    }
    /// Current of phase `j` (A).
    pub fn current_a(&self, j: usize) -> Option<f64> {
        self.phase(1, j)
    }
    /// Voltage applied to phase `j` (V).
    pub fn voltage_v(&self, j: usize) -> Option<f64> {
        self.phase(2, j)
    }
    /// Current set point of phase `j` (A).
    pub fn current_ref_a(&self, j: usize) -> Option<f64> {
        self.phase(3, j)
    }
    /// The torque command (N·m or N).
    pub fn torque_command(&self) -> f64 {
        self.at(4 + 4 * self.n)
    }
    /// The position reference (NaN without one).
    pub fn position_ref(&self) -> f64 {
        self.at(5 + 4 * self.n)
    }
    /// The speed reference (NaN without one).
    pub fn velocity_ref(&self) -> f64 {
        self.at(6 + 4 * self.n)
    }
    /// The values, in the order of [`Trace::header`].
    pub fn values(&self) -> &'a [f64] {
        self.row
    }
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
        Some(self.rows.iter().map(move |r| r.get(c).copied().unwrap_or(f64::NAN)))
    }
    /// The rows, each read by name.
    pub fn iter(&self) -> impl Iterator<Item = TraceRow<'_>> + '_ {
        self.rows.iter().map(move |r| TraceRow { n: self.n_phases, row: r })
    }
    /// Rows recorded.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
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

    /// Run for `duration_s`; `decimate = Some(n)` records every n-th integration step. A loop over
    /// [`RunningDrive::step_period`](super::RunningDrive::step_period), calling `progress` about every
    /// percent.
    pub fn run(&mut self, decimate: Option<usize>) -> Result<(SimSummary, Option<Trace>)> {
        let mut progress = self.progress.take();
        let result = (|| {
            let mut running = self.start(decimate)?;
            let periods = running.planned_periods();
            let report_every = (periods / 100).max(1);
            for k in 0..periods {
                if k % report_every == 0 {
                    if let Some(p) = progress.as_mut() {
                        p(k as f64 / periods as f64);
                    }
                }
                running.step_period()?;
            }
            Ok(running.finish())
        })();
        self.progress = progress;
        result
    }
}

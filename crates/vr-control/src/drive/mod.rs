//! The closed-loop torque drive of the paper's Fig. 2: feedforward, (11a), inner loop, inverter, plant.
//!
//! Build one in code with [`DriveBuilder`] (consuming setters), or from a drive file ([`DriveFile`],
//! RON), which goes through the same builder.

pub mod angles;
#[cfg(feature = "std")]
mod cache;
#[cfg(feature = "std")]
mod file;
mod loops;
mod outer;
#[cfg(feature = "std")]
mod running;
#[cfg(feature = "std")]
mod sim;
#[cfg(feature = "std")]
mod tunable;
#[cfg(feature = "std")]
mod units;
#[cfg(feature = "std")]
mod validate;

pub use angles::{AngleFeedforward, AngleTable, Angles};
#[cfg(feature = "std")]
pub use cache::{
    clear_profile_cache, design_cached, design_cached_by, profile_cache_counts, profile_key, set_profile_store,
    ProfileStore, MAX_CACHED_PROFILES,
};
#[cfg(feature = "std")]
pub use file::{
    parse_drive_file, AdaptationFile, DriveFile, EstimateFile, FeedforwardFile, InnerLoopFile, InverterFile,
    MotorSource,
};
pub use loops::{
    Bridge, Chopping, ControllerModel, DeadbeatFlux, FluxObserver, HysteresisCurrent, InnerLoop, Inverter, LoopInput,
    PhaseCommand, PiCurrent, PredictiveSlidingMode, SlidingModeCurrent,
};
pub use outer::{OpenTorque, OuterLoop, PositionPid, Trajectory, VelocityPi};
#[cfg(feature = "std")]
pub use running::{run_lanes, run_lanes_counted, DriveState, LaneCounts, RunningDrive, LANES};
#[cfg(feature = "std")]
pub use sim::{
    Adaptation, Drive, Integration, Load, LoadTorque, Measurement, RebuildFn, Rebuilt, SimSummary, TorqueCommand,
    Trace, TraceRow, MAX_TRACE_ROWS,
};
#[cfg(feature = "std")]
pub use validate::{torque_bound, MAX_STEPS};

#[cfg(feature = "std")]
use alloc::boxed::Box;
#[cfg(feature = "std")]
use vr_core::{MagneticModel, Motor};

#[cfg(feature = "std")]
use crate::profile::FeedforwardStrategy;
#[cfg(feature = "std")]
use crate::{ControlError, Result};

#[cfg(feature = "std")]
/// Assembles a [`Drive`]: every setter consumes and returns the builder; [`DriveBuilder::build`]
/// checks what is missing.
#[must_use]
pub struct DriveBuilder<M> {
    plant: Motor<M>,
    estimate: Option<Motor<M>>,
    feedforward: Option<Box<dyn FeedforwardStrategy>>,
    inner: Option<Box<dyn InnerLoop>>,
    inverter: Inverter,
    load: Load,
    outer: Box<dyn OuterLoop>,
    step_s: f64,
    duration_s: f64,
    start_position: f64,
    measurement: Measurement,
    computation_delay: bool,
    integration: Integration,
    adaptation: Option<Adaptation<M>>,
    /// The first invalid field given to a setter that cannot fail (reported by `build`).
    invalid: Option<ControlError>,
    max_steps: u64,
}

#[cfg(feature = "std")]
impl<M: MagneticModel + Clone> DriveBuilder<M> {
    /// Start from the plant. Everything but the feedforward and the inner loop (which `build`
    /// requires) has a default:
    ///
    /// | setter | default |
    /// |---|---|
    /// | `estimate` | the plant itself |
    /// | `inverter` | [`Inverter::default`]: 300 V, asymmetric half-bridges |
    /// | `load` | `Load::ConstantSpeed { speed: 0.0 }` (a locked rotor) |
    /// | `torque_command` | `TorqueCommand::Constant(0.0)` |
    /// | `step_s` | 1e-6 s (RK4) |
    /// | `duration_s` | 0.05 s |
    /// | `start_position` | 0 |
    /// | `measurement` | [`Measurement::default`]: no noise, no quantization |
    /// | `computation_delay` | off |
    /// | `integration` | `Integration::Segments` |
    /// | `adaptation` | none |
    /// | `max_steps` | [`MAX_STEPS`] |
    pub fn new(plant: Motor<M>) -> Self {
        DriveBuilder {
            plant,
            estimate: None,
            feedforward: None,
            inner: None,
            inverter: Inverter::default(),
            load: Load::ConstantSpeed { speed: 0.0 },
            outer: TorqueCommand::Constant(0.0).into_outer(),
            step_s: 1e-6,
            duration_s: 0.05,
            start_position: 0.0,
            measurement: Measurement::default(),
            computation_delay: false,
            integration: Integration::Segments,
            adaptation: None,
            invalid: None,
            max_steps: MAX_STEPS,
        }
    }
    /// The most integration steps a run may take ([`MAX_STEPS`] unless raised).
    pub fn max_steps(mut self, n: u64) -> Self {
        self.max_steps = n;
        self
    }
    /// Online re-identification of the controller's model (none by default).
    pub fn adaptation(mut self, a: Option<Adaptation<M>>) -> Self {
        self.adaptation = a;
        self
    }
    /// Sensor noise and quantization.
    pub fn measurement(mut self, m: Measurement) -> Self {
        self.measurement = m;
        self
    }
    /// One control period of computation delay.
    pub fn computation_delay(mut self, on: bool) -> Self {
        self.computation_delay = on;
        self
    }
    /// The plant's integrator.
    pub fn integration(mut self, i: Integration) -> Self {
        self.integration = i;
        self
    }
    /// The controller's model of the motor (for mismatch studies).
    pub fn estimate(mut self, m: Motor<M>) -> Self {
        self.estimate = Some(m);
        self
    }
    /// The feedforward compensator.
    pub fn feedforward(mut self, f: Box<dyn FeedforwardStrategy>) -> Self {
        self.feedforward = Some(f);
        self
    }
    /// The inner loop.
    pub fn inner_loop(mut self, l: Box<dyn InnerLoop>) -> Self {
        self.inner = Some(l);
        self
    }
    /// The inverter.
    pub fn inverter(mut self, i: Inverter) -> Self {
        self.inverter = i;
        self
    }
    /// The load.
    pub fn load(mut self, l: Load) -> Self {
        self.load = l;
        self
    }
    /// The torque command (open, or velocity or position loop).
    pub fn torque_command(mut self, c: TorqueCommand) -> Self {
        if let Err(e) = validate::torque_command(&c, validate::torque_bound(&self.plant)) {
            self.invalid.get_or_insert(e);
        }
        self.outer = c.into_outer();
        self
    }
    /// An outer loop of your own.
    pub fn outer_loop(mut self, o: Box<dyn OuterLoop>) -> Self {
        self.outer = o;
        self
    }
    /// RK4 step (s).
    pub fn step_s(mut self, h: f64) -> Self {
        self.step_s = h;
        self
    }
    /// Run length (s).
    pub fn duration_s(mut self, d: f64) -> Self {
        self.duration_s = d;
        self
    }
    /// Starting position.
    pub fn start_position(mut self, x: f64) -> Self {
        self.start_position = x;
        self
    }
    /// The controller's estimate so far (the plant unless set).
    pub fn estimate_ref(&self) -> &Motor<M> {
        self.estimate.as_ref().unwrap_or(&self.plant)
    }
    /// Check and assemble.
    pub fn build(self) -> Result<Drive<M>> {
        if let Some(e) = self.invalid {
            return Err(e);
        }
        let feedforward = self
            .feedforward
            .ok_or_else(|| ControlError::out_of_range("feedforward", "none", "a feedforward strategy"))?;
        let inner = self.inner.ok_or_else(|| ControlError::out_of_range("inner_loop", "none", "an inner loop"))?;
        (Drive {
            estimate: self.estimate.unwrap_or_else(|| self.plant.clone()),
            plant: self.plant,
            feedforward,
            inner,
            inverter: self.inverter,
            load: self.load,
            outer: self.outer,
            step_s: self.step_s,
            duration_s: self.duration_s,
            start_position: self.start_position,
            measurement: self.measurement,
            computation_delay: self.computation_delay,
            integration: self.integration,
            adaptation: self.adaptation,
            max_steps: self.max_steps,
            progress: None,
        })
        .validated()
        .and_then(|d| {
            // A table scaled by sqrt(K) on a model where that is wrong: refused with the error it makes.
            crate::profile::check_sqrt_scaling(&*d.feedforward, &d.estimate)?;
            Ok(d)
        })
    }
}

#[cfg(feature = "std")]
impl<M> Drive<M> {
    /// The torque command, as a drive file writes it (`Constant`, `Step`, `Velocity`, `Position`):
    /// the builder's, or the last [`RunningDrive::set_torque_command`]; `None` for an outer loop of
    /// one's own ([`DriveBuilder::outer_loop`]).
    ///
    /// ```
    /// use vr_control::drive::TorqueCommand;
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/configs/rs1410-velocity-step.ron");
    /// let file = vr_control::drive::parse_drive_file(&std::fs::read_to_string(path).unwrap()).unwrap();
    /// let command = file.torque_command;
    /// let drive = file.into_drive(|_| Ok(vr_core::file::parse_motor(vr_rs1410::RS1410_RON)?)).unwrap();
    /// assert_eq!(drive.torque_command(), Some(command));
    /// ```
    pub fn torque_command(&self) -> Option<TorqueCommand> {
        self.outer.command()
    }
}

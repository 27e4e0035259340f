//! The drive file (RON): serde types, validated into a [`Drive`] through the [`DriveBuilder`].
//!
//! ```ron
//! Drive(
//!     motor: Builtin("rs1410"),                 // or File("motor.ron"), Inline(Motor(...)), Custom("my-srm")
//!     estimate: Exact,                          // or Scaled(resistance_factor: 1.1, r1_factor: 1.1)
//!     feedforward: Profile(strategy: "min-voltage", torque: 170.0, speed: 6.283185307179586,
//!                          samples: 360, bus_voltage_v: None, interpolation: Linear),
//!     inner_loop: SlidingModeCurrent(sample_rate_hz: 50000.0),
//!     inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
//!     load: ConstantSpeed(speed: 3.141592653589793),
//!     torque_command: Constant(170.0),
//!     step_s: 1e-6,
//!     duration_s: 0.05,
//! )
//! ```

use serde::{Deserialize, Serialize};
use vr_core::file::MotorFile;
use vr_core::identify::RunningFit;
use vr_core::{Magnetics, Motor, MotorParams, SeparableModel};

use super::angles::{AngleFeedforward, AngleTable, Angles};
use super::loops::{
    Bridge, Chopping, DeadbeatFlux, FluxObserver, HysteresisCurrent, InnerLoop, Inverter, PiCurrent,
    PredictiveSlidingMode, SlidingModeCurrent,
};
use super::sim::{Adaptation, Integration, Load, Measurement, Rebuilt, TorqueCommand};
use super::{Drive, DriveBuilder};
use crate::design::{DesignPoint, Strategy};
use crate::profile::{
    design_feedforward_with, design_scheduled_feedforward, FeedforwardStrategy, Interpolation, ProgressFn, SpeedBlend,
};
use crate::{ControlError, Result};

/// `Drive(...)`: the whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Drive", deny_unknown_fields)]
pub struct DriveFile {
    /// The plant.
    pub motor: MotorSource,
    /// The controller's model of it.
    #[serde(default)]
    pub estimate: EstimateFile,
    /// The feedforward compensator.
    pub feedforward: FeedforwardFile,
    /// The inner loop.
    pub inner_loop: InnerLoopFile,
    /// The inverter.
    pub inverter: InverterFile,
    /// The load.
    pub load: Load,
    /// The torque command (may be left out with fixed `Angles`: then zero, and the angles and the
    /// current set the torque).
    #[serde(default = "no_command")]
    pub torque_command: TorqueCommand,
    /// RK4 step (s), or the largest adaptive step.
    #[serde(default = "default_step")]
    pub step_s: f64,
    /// `Rk4` (default) or `Adaptive(rtol, atol)`.
    #[serde(default)]
    pub integration: Integration,
    /// Sensor noise and quantization (default none).
    #[serde(default)]
    pub measurement: Measurement,
    /// One control period of computation delay (default false).
    #[serde(default)]
    pub computation_delay: bool,
    /// Online re-identification of the controller's model (default none).
    #[serde(default)]
    pub adaptation: Option<AdaptationFile>,
    /// Run length (s).
    pub duration_s: f64,
    /// The file gave a speed as `Rpm(n)` (which a linear motor refuses).
    #[serde(skip)]
    pub uses_rpm: bool,
}

/// Online re-identification: every `window_s` the controller fits the resistance and `R(x)` to what it
/// measured (applied voltages, currents, position), then redesigns its feedforward and rebuilds its
/// inner loop on the fitted model, until the fit stops changing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Adaptation", deny_unknown_fields)]
pub struct AdaptationFile {
    /// Seconds of data per fit (s); a third of a step's travel at the running speed or more.
    pub window_s: f64,
}

fn default_step() -> f64 {
    1e-6
}

fn no_command() -> TorqueCommand {
    TorqueCommand::Constant(0.0)
}

/// Where the plant comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum MotorSource {
    /// A built-in motor by name (`rs1410`, `linear-example`), resolved by the caller.
    Builtin(String),
    /// A motor file, relative to the drive file.
    File(String),
    /// The motor written out in place.
    Inline(MotorFile),
    /// A motor supplied by code under this name (a model of one's own, e.g. a `psi(i, x)` model),
    /// resolved by the caller: `vr_drive::tables::MotorRegistry` and `load_drive_with`.
    Custom(String),
}

/// The controller's estimate of the motor.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum EstimateFile {
    /// Exactly the plant.
    #[default]
    Exact,
    /// A motor of its own (e.g. one identified from measurements), written out in place.
    Motor(MotorFile),
    /// The plant with its resistance and its first reluctance harmonic `R_1` scaled.
    Scaled {
        /// Factor on the resistance.
        resistance_factor: f64,
        /// Factor on `R_1`.
        r1_factor: f64,
    },
}

/// The feedforward compensator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum FeedforwardFile {
    /// A designed profile table.
    Profile {
        /// `min-copper`, `min-voltage`, `speed-scheduled`, `linear`, `cubic`, `sinusoidal`, `exponential`.
        strategy: String,
        /// Design torque.
        torque: f64,
        /// Design speed (a number, or `Rpm(n)` for a rotating motor).
        #[serde(deserialize_with = "super::units::speed")]
        speed: f64,
        /// Samples per step.
        samples: usize,
        /// Bus voltage for the speed-scheduled design (defaults to the inverter's).
        #[serde(default)]
        bus_voltage_v: Option<f64>,
        /// Interpolation.
        #[serde(default)]
        interpolation: Interpolation,
    },
    /// A speed-scheduled family: minimum copper loss under the bus at each speed, blended in `Phi²`
    /// between the two nearest speeds at run time.
    Scheduled {
        /// Design torque.
        torque: f64,
        /// Speeds of the family (increasing, non-negative); those above what the bus allows are
        /// dropped, and the last feasible profile is used above.
        speeds: Vec<f64>,
        /// Samples per step.
        samples: usize,
        /// Bus voltage of the design (defaults to the inverter's).
        #[serde(default)]
        bus_voltage_v: Option<f64>,
        /// Interpolation.
        #[serde(default)]
        interpolation: Interpolation,
        /// Between speeds: `Interpolate` (default) or `NextFaster`.
        #[serde(default)]
        blend: SpeedBlend,
    },
    /// Conventional angle control ([`AngleFeedforward`]): every phase on at `turn_on_deg` and off
    /// at `turn_off_deg` of its own position (degrees, 0 at alignment), chopped at `current_a` in
    /// between, or single pulse with `None`.
    Angles {
        /// Turn-on (degrees).
        turn_on_deg: f64,
        /// Turn-off (degrees).
        turn_off_deg: f64,
        /// Chopping current (A), `None` for single pulse.
        current_a: Option<f64>,
    },
    /// Angle control following the torque command: angles and current from a table over torque and
    /// speed ([`AngleTable`]), bilinear between its nodes.
    AngleTable {
        /// Torques of the nodes, increasing (negative for generating).
        torques: Vec<f64>,
        /// Speeds of the nodes, increasing, non-negative.
        speeds: Vec<f64>,
        /// One `Angles(...)` per node, torque-major.
        angles: Vec<Angles>,
    },
}

/// The inner loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum InnerLoopFile {
    /// The paper's sampled current sliding mode.
    SlidingModeCurrent {
        /// Hz.
        sample_rate_hz: f64,
        /// Choose the level by a one-period prediction with the controller's model (see
        /// `PredictiveSlidingMode`) instead of the sign of the current error alone (the paper's).
        #[serde(default)]
        predictive: bool,
    },
    /// Hysteresis-band current control.
    HysteresisCurrent {
        /// Hz.
        sample_rate_hz: f64,
        /// Half-width of the band (A).
        band_a: f64,
        /// `Hard` (default: +bus / -bus) or `Soft` (+bus / 0, freewheeling).
        #[serde(default)]
        chopping: Chopping,
    },
    /// PI current with centred PWM and anti-windup.
    PiCurrent {
        /// PWM rate (Hz).
        pwm_hz: f64,
        /// V/A.
        kp: f64,
        /// V/(A·s).
        ki: f64,
    },
    /// Model-based deadbeat flux control with centred PWM.
    DeadbeatFlux {
        /// PWM rate (Hz).
        pwm_hz: f64,
        /// Flux observer.
        observer: FluxObserver,
    },
}

/// The inverter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Inverter", deny_unknown_fields)]
pub struct InverterFile {
    /// V.
    pub bus_voltage_v: f64,
    /// Bridge.
    pub bridge: Bridge,
}

/// Parse the text of a drive file (syntax and shape).
pub fn parse_drive_file(text: &str) -> Result<DriveFile> {
    let (parsed, uses_rpm) = super::units::watching_rpm(|| ron::from_str::<DriveFile>(text));
    let mut f = parsed.map_err(|e| ControlError::Parse {
        line: e.span.start.line,
        column: e.span.start.col,
        message: e.code.to_string(),
    })?;
    f.uses_rpm = uses_rpm;
    Ok(f)
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ControlError::out_of_range(field, v, "a positive finite number"))
    }
}

impl DriveFile {
    /// Validate into a drive; `resolve` turns `Builtin`, `File` and `Custom` sources into motors.
    pub fn into_drive(self, resolve: impl Fn(&MotorSource) -> Result<Motor<Magnetics>>) -> Result<Drive<Magnetics>> {
        self.into_drive_observed(resolve, None)
    }

    /// [`DriveFile::into_drive`], telling `progress` of each profile design as the feedforward is
    /// designed (one, or one per torque level: [`crate::profile::FEEDFORWARD_LEVELS`] for a model
    /// whose torque is not `Phi² h(x)`, seconds each for a flux map).
    pub fn into_drive_observed(
        self,
        resolve: impl Fn(&MotorSource) -> Result<Motor<Magnetics>>,
        progress: Option<ProgressFn<'_>>,
    ) -> Result<Drive<Magnetics>> {
        let plant = match &self.motor {
            MotorSource::Inline(f) => f.clone().into_motor()?,
            other => resolve(other)?,
        };
        if self.uses_rpm && vr_core::PhaseGeometry::kind(plant.geometry()) == vr_core::MotionKind::Linear {
            return Err(ControlError::out_of_range(
                "speed",
                "Rpm(..)",
                "a number in m/s: the motor is linear, and Rpm is for rotating motors",
            ));
        }
        positive("inverter.bus_voltage_v", self.inverter.bus_voltage_v)?;
        positive("duration_s", self.duration_s)?;
        positive("step_s", self.step_s)?;
        let estimate = match self.estimate {
            EstimateFile::Exact => plant.clone(),
            EstimateFile::Motor(m) => {
                let e = m.into_motor()?;
                if e.n_phases() != plant.n_phases() || (e.period() - plant.period()).abs() > 1e-12 * plant.period() {
                    return Err(ControlError::out_of_range(
                        "estimate.Motor.geometry",
                        format!("{} phases, period {}", e.n_phases(), e.period()),
                        "the plant's phases and tooth period",
                    ));
                }
                e
            }
            EstimateFile::Scaled { resistance_factor, r1_factor } => {
                positive("estimate.resistance_factor", resistance_factor)?;
                positive("estimate.r1_factor", r1_factor)?;
                let sep = plant
                    .magnetics()
                    .as_separable()
                    .ok_or_else(|| ControlError::out_of_range("estimate", "Scaled", "a separable plant model"))?;
                let mut cos = sep.airgap().cos().to_vec();
                cos[0] *= r1_factor;
                let m = SeparableModel::new(sep.iron().coeffs().to_vec(), sep.airgap().r0(), cos, sep.airgap().k())?;
                Motor::new(MotorParams {
                    name: format!("{} (controller estimate)", plant.name()),
                    geometry: *plant.geometry(),
                    magnetics: Magnetics::Separable(m),
                    resistance_ohm: plant.resistance_ohm() * resistance_factor,
                    flux_limit_wb: plant.flux_limit_wb(),
                    mechanics: plant.mechanics(),
                })?
            }
        };
        // The controller designs its profiles on its own model, and builds its loop on it; with
        // adaptation it does both again on each model it identifies.
        let bus = self.inverter.bus_voltage_v;
        let (ff_file, loop_file) = (self.feedforward.clone(), self.inner_loop.clone());
        let loop_file_for_rebuild = loop_file.clone();
        let ff = build_feedforward(&ff_file, &estimate, bus, &loop_file, progress)?;
        let inner = build_inner_loop(&loop_file)?;
        let adaptation = match self.adaptation {
            None => None,
            Some(AdaptationFile { window_s }) => {
                positive("adaptation.window_s", window_s)?;
                if estimate.magnetics().as_separable().is_none() {
                    return Err(ControlError::out_of_range(
                        "adaptation",
                        "a tabulated estimate",
                        "a separable controller model (the adaptation fits R0..R_L and r)",
                    ));
                }
                let rebuild = move |old: &Motor<Magnetics>, fit: &RunningFit| -> Result<Rebuilt<Magnetics>> {
                    let estimate = Motor::new(MotorParams {
                        name: old.name().to_string(),
                        geometry: *old.geometry(),
                        magnetics: Magnetics::Separable(fit.model.clone()),
                        resistance_ohm: fit.resistance_ohm,
                        flux_limit_wb: old.flux_limit_wb(),
                        mechanics: old.mechanics(),
                    })?;
                    let feedforward = build_feedforward(&ff_file, &estimate, bus, &loop_file_for_rebuild, None)?;
                    Ok(Rebuilt { estimate, feedforward, inner: None })
                };
                Some(Adaptation { window_s, rebuild: Box::new(rebuild) })
            }
        };
        DriveBuilder::new(plant)
            .estimate(estimate)
            .feedforward(ff)
            .inner_loop(inner)
            .inverter(Inverter { bus_voltage_v: self.inverter.bus_voltage_v, bridge: self.inverter.bridge })
            .load(self.load)
            .torque_command(self.torque_command)
            .step_s(self.step_s)
            .duration_s(self.duration_s)
            .integration(self.integration)
            .measurement(self.measurement)
            .computation_delay(self.computation_delay)
            .adaptation(adaptation)
            .build()
    }
}

/// The feedforward a drive file asks for, designed on `estimate` by the public functions code uses
/// too ([`crate::profile::design_feedforward`], [`design_scheduled_feedforward`]): one table for a torque `Phi² h(x)`,
/// a leveled feedforward otherwise.
fn build_feedforward(
    f: &FeedforwardFile,
    estimate: &Motor<Magnetics>,
    bus: f64,
    inner: &InnerLoopFile,
    progress: Option<ProgressFn<'_>>,
) -> Result<Box<dyn FeedforwardStrategy>> {
    match f {
        FeedforwardFile::Angles { .. } | FeedforwardFile::AngleTable { .. } => angle_feedforward(f, estimate, inner),
        FeedforwardFile::Profile { strategy, torque, speed, samples, bus_voltage_v, interpolation } => {
            let point = DesignPoint {
                torque: *torque,
                speed: *speed,
                samples: *samples,
                bus_voltage_v: Some(bus_voltage_v.unwrap_or(bus)),
            };
            // Through the profile cache: a sweep or a map designs each profile once.
            let designer = |s: Strategy, p: &DesignPoint| super::design_cached(estimate, s, p);
            design_feedforward_with(
                estimate,
                Strategy::from_cli_name(strategy)?,
                &point,
                *interpolation,
                progress,
                &designer,
            )
        }
        FeedforwardFile::Scheduled { torque, speeds, samples, bus_voltage_v, interpolation, blend } => {
            let bus = bus_voltage_v.unwrap_or(bus);
            design_scheduled_feedforward(estimate, *torque, speeds, bus, *samples, (*interpolation, *blend), progress)
        }
    }
}

/// Angle control on `estimate`, checked against the inner loop's band; soft chopping with angles
/// after alignment (generating) warns.
fn angle_feedforward(
    f: &FeedforwardFile,
    estimate: &Motor<Magnetics>,
    inner: &InnerLoopFile,
) -> Result<Box<dyn FeedforwardStrategy>> {
    let (band, soft) = match *inner {
        InnerLoopFile::HysteresisCurrent { band_a, chopping, .. } => (band_a.max(0.0), chopping == Chopping::Soft),
        _ => (0.0, false),
    };
    let ff = match f {
        FeedforwardFile::Angles { turn_on_deg, turn_off_deg, current_a } => AngleFeedforward::fixed(
            estimate.clone(),
            Angles { turn_on_deg: *turn_on_deg, turn_off_deg: *turn_off_deg, current_a: *current_a },
            band,
        )
        .map_err(|e| prefix_field(e, "feedforward.Angles"))?,
        FeedforwardFile::AngleTable { torques, speeds, angles } => AngleFeedforward::table(
            estimate.clone(),
            AngleTable { torques: torques.clone(), speeds: speeds.clone(), angles: angles.clone() },
            band,
        )
        .map_err(|e| prefix_field(e, "feedforward.AngleTable"))?,
        _ => return Err(ControlError::out_of_range("feedforward", "a profile", "Angles or AngleTable")),
    };
    let ff = if soft && ff.generating() {
        ff.with_note(
            "soft chopping while generating: with the angles after alignment the back-EMF drives the current up \
             even while the phase freewheels, so soft chopping cannot hold it at its set point (hard chopping can); \
             if the current runs past the flux map the run stops"
                .into(),
        )
    } else {
        ff
    };
    Ok(Box::new(ff))
}

fn prefix_field(e: ControlError, prefix: &str) -> ControlError {
    match e {
        ControlError::OutOfRange { field, value, expected } => {
            ControlError::OutOfRange { field: format!("{prefix}.{field}"), value, expected }
        }
        other => other,
    }
}

/// The inner loop a drive file asks for, on the controller's model `estimate`.
fn build_inner_loop(f: &InnerLoopFile) -> Result<Box<dyn InnerLoop>> {
    Ok(match *f {
        InnerLoopFile::SlidingModeCurrent { sample_rate_hz, predictive } => {
            positive("inner_loop.sample_rate_hz", sample_rate_hz)?;
            if predictive {
                Box::new(PredictiveSlidingMode::new(sample_rate_hz))
            } else {
                Box::new(SlidingModeCurrent::new(sample_rate_hz))
            }
        }
        InnerLoopFile::HysteresisCurrent { sample_rate_hz, band_a, chopping } => {
            positive("inner_loop.sample_rate_hz", sample_rate_hz)?;
            positive("inner_loop.band_a", band_a)?;
            Box::new(HysteresisCurrent::new(sample_rate_hz, band_a).with_chopping(chopping))
        }
        InnerLoopFile::PiCurrent { pwm_hz, kp, ki } => {
            positive("inner_loop.pwm_hz", pwm_hz)?;
            positive("inner_loop.kp", kp)?;
            if !(ki.is_finite() && ki >= 0.0) {
                return Err(ControlError::out_of_range("inner_loop.ki", ki, "a non-negative finite gain"));
            }
            Box::new(PiCurrent::new(pwm_hz, kp, ki))
        }
        InnerLoopFile::DeadbeatFlux { pwm_hz, observer } => {
            positive("inner_loop.pwm_hz", pwm_hz)?;
            Box::new(DeadbeatFlux::new(pwm_hz, observer))
        }
    })
}

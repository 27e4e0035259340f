//! FMI 3.0 co-simulation units of vr-drive (issue 24; `docs/fmu.md`).
//!
//! One library serves both kinds: `resources/vr-fmu.txt` says whether the FMU is a drive (the closed
//! loop of a drive file, stepped by [`vr_drive::control::drive::RunningDrive`], the same stepping
//! `vrd simulate` runs) or a motor (the plant alone, phase voltages in). `vrd fmu` writes the model
//! description of each FMU (its phases, units, start values) around this library.
//!
//! The FMI layer is `fmi-export` 0.3 (its `FmuModel` derive and `export_fmu!`); this crate writes the
//! co-simulation step ([`UserModel::do_step`]) and the loading at the end of initialization
//! ([`UserModel::configurate`]).

mod fmi2;
mod plant;
pub mod vars;

use std::path::Path;

use fmi::fmi3::{Fmi3Error, Fmi3Status};
use fmi_export::fmi3::{CSDoStepResult, Context, DefaultLoggingCategory, UserModel};
use fmi_export::FmuModel;
use vr_drive::control::drive::{Load, LoadTorque, RunningDrive, TorqueCommand};
use vr_drive::core::Magnetics;

use vars::MAX_PHASES;

/// What runs inside.
enum Sim {
    Drive(Box<DriveSim>),
    Plant(Box<plant::Plant>),
}

/// The running drive and the values of the inputs and tunable parameters it has taken (NaN: none
/// yet), so that only a change reaches it.
struct DriveSim {
    run: RunningDrive<Magnetics>,
    constant_speed: bool,
    bus: f64,
    extra_inertia: f64,
    command: f64,
    load: f64,
    speed: f64,
}

/// The FMU's variables (value references in field order, `vars.rs`). Unset parameters and inputs
/// are NaN: the file's value is taken at the end of initialization.
#[derive(FmuModel, Default)]
#[model(model_exchange = false, co_simulation = true, user_model = false)]
pub struct VrFmu {
    #[variable(causality = Parameter, variability = Tunable, start = f64::NAN)]
    bus_voltage: f64,
    #[variable(causality = Parameter, variability = Fixed, start = 0.0)]
    initial_position: f64,
    #[variable(causality = Parameter, variability = Fixed, start = false)]
    speed_input: bool,
    #[variable(causality = Parameter, variability = Tunable, start = 1e-6)]
    max_step: f64,
    #[variable(causality = Input, variability = Continuous, start = f64::NAN)]
    torque_command: f64,
    #[variable(causality = Input, variability = Continuous, start = f64::NAN)]
    load_torque: f64,
    #[variable(causality = Input, variability = Continuous, start = f64::NAN)]
    speed: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    torque: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    position: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    magnetic_energy: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_0: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_1: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_2: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_3: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_4: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_5: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_6: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    flux_7: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_0: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_1: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_2: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_3: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_4: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_5: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_6: f64,
    #[variable(causality = Output, variability = Continuous, start = 0.0)]
    current_7: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_0: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_1: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_2: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_3: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_4: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_5: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_6: f64,
    #[variable(causality = Input, variability = Continuous, start = 0.0)]
    voltage_7: f64,
    #[variable(causality = Parameter, variability = Tunable, start = f64::NAN)]
    extra_inertia: f64,
    #[variable(skip = true)]
    sim: Option<Sim>,
    #[variable(skip = true)]
    start_time: f64,
    /// The initial position the run started from (a fixed parameter: a later change is an error).
    #[variable(skip = true)]
    x0: f64,
    /// The file's start values have been read (`fill_starts`).
    #[variable(skip = true)]
    starts_read: bool,
}

impl VrFmu {
    fn flux_mut(&mut self) -> [&mut f64; MAX_PHASES] {
        [
            &mut self.flux_0,
            &mut self.flux_1,
            &mut self.flux_2,
            &mut self.flux_3,
            &mut self.flux_4,
            &mut self.flux_5,
            &mut self.flux_6,
            &mut self.flux_7,
        ]
    }
    fn current_mut(&mut self) -> [&mut f64; MAX_PHASES] {
        [
            &mut self.current_0,
            &mut self.current_1,
            &mut self.current_2,
            &mut self.current_3,
            &mut self.current_4,
            &mut self.current_5,
            &mut self.current_6,
            &mut self.current_7,
        ]
    }
    fn voltage_mut(&mut self) -> [&mut f64; MAX_PHASES] {
        [
            &mut self.voltage_0,
            &mut self.voltage_1,
            &mut self.voltage_2,
            &mut self.voltage_3,
            &mut self.voltage_4,
            &mut self.voltage_5,
            &mut self.voltage_6,
            &mut self.voltage_7,
        ]
    }
    fn voltages(&self) -> [f64; MAX_PHASES] {
        [
            self.voltage_0,
            self.voltage_1,
            self.voltage_2,
            self.voltage_3,
            self.voltage_4,
            self.voltage_5,
            self.voltage_6,
            self.voltage_7,
        ]
    }

    /// Copy a state to the outputs.
    fn put(&mut self, flux: &[f64], current: &[f64], voltage: Option<&[f64]>) {
        for (o, v) in self.flux_mut().into_iter().zip(flux) {
            *o = *v;
        }
        for (o, v) in self.current_mut().into_iter().zip(current) {
            *o = *v;
        }
        if let Some(vv) = voltage {
            for (o, v) in self.voltage_mut().into_iter().zip(vv) {
                *o = *v;
            }
        }
    }

    /// Before initialization: the start values the model description declares for the variables
    /// whose library start is NaN ("the file's value": bus voltage, torque command, load torque,
    /// speed, extra inertia), read from the `start NAME VALUE` lines `vrd fmu` writes in
    /// `resources/vr-fmu.txt`, so that a host reading them after instantiation gets the declared
    /// values. A value the host has set stays; a missing file is left to `load` to report.
    fn fill_starts(&mut self, resources: &Path) {
        if self.starts_read || self.sim.is_some() {
            return;
        }
        self.starts_read = true;
        let Ok(text) = std::fs::read_to_string(resources.join(vars::ENTRY_FILE)) else { return };
        for line in text.lines() {
            let mut w = line.split_whitespace();
            let (Some("start"), Some(name), Some(value)) = (w.next(), w.next(), w.next()) else { continue };
            let Ok(value) = value.parse::<f64>() else { continue };
            let vr = match name {
                "bus_voltage" => vars::VR_BUS_VOLTAGE,
                "torque_command" => vars::VR_TORQUE_COMMAND,
                "load_torque" => vars::VR_LOAD_TORQUE,
                "speed" => vars::VR_SPEED,
                "extra_inertia" => vars::VR_EXTRA_INERTIA,
                _ => continue,
            };
            if let Some(x) = self.real_mut(vr) {
                if x.is_nan() {
                    *x = value;
                }
            }
        }
    }

    fn load(&mut self, resources: &Path) -> Result<(), String> {
        let entry = resources.join(vars::ENTRY_FILE);
        let text = std::fs::read_to_string(&entry).map_err(|e| format!("{}: {e}", entry.display()))?;
        let mut lines = text.lines();
        let (kind, file) = (lines.next().unwrap_or(""), lines.next().unwrap_or(""));
        // `vrd fmu --speed-input`: the model description declares `speed` an input. (The lines
        // after it are the start values, `fill_starts`.)
        self.speed_input = lines.next() == Some("speed_input");
        let path = resources.join(vars::FILES_DIR).join(file);
        let nonneg = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("{name} = {v}: a finite number is allowed"))
            }
        };
        let x0 = nonneg("initial_position", self.initial_position)?;
        self.x0 = x0;
        match kind {
            "drive" => {
                let file = vr_drive::tables::read_drive_file(&path).map_err(|e| e.to_string())?;
                let file_command = match file.torque_command {
                    TorqueCommand::Constant(c) => Some(c),
                    _ => None,
                };
                let mut drive = vr_drive::tables::build_drive(&path, file).map_err(|e| e.to_string())?;
                if self.bus_voltage.is_nan() {
                    self.bus_voltage = drive.inverter.bus_voltage_v;
                }
                drive.start_position = x0;
                if self.torque_command.is_nan() {
                    self.torque_command = match file_command {
                        Some(c) => c,
                        None => return Err("torque_command: the drive's command is not Constant".into()),
                    };
                }
                let constant_speed = match drive.load {
                    Load::ConstantSpeed { speed } => {
                        if self.speed.is_nan() {
                            self.speed = speed;
                        }
                        true
                    }
                    Load::Inertia { extra_inertia, torque } => {
                        if self.load_torque.is_nan() {
                            self.load_torque = match torque {
                                LoadTorque::Constant(t) => t,
                                _ => return Err("load.torque: only a Constant load torque becomes an FMU input".into()),
                            };
                        }
                        if self.extra_inertia.is_nan() {
                            self.extra_inertia = extra_inertia;
                        }
                        false
                    }
                };
                // The file's bus, checked when the drive starts; the parameter's, by `apply_drive_inputs`.
                let file_bus = drive.inverter.bus_voltage_v;
                drive.validate().map_err(|e| e.to_string())?;
                let run = drive.into_running(None).map_err(|e| e.to_string())?;
                let nan = f64::NAN;
                let mut d = DriveSim {
                    run,
                    constant_speed,
                    bus: file_bus,
                    extra_inertia: nan,
                    command: nan,
                    load: nan,
                    speed: nan,
                };
                self.apply_drive_inputs(&mut d)?;
                let s = d.run.state();
                let (flux, current, voltage) = (s.flux_wb.to_vec(), s.current_a.to_vec(), s.voltage_v.to_vec());
                self.torque = s.torque;
                self.position = s.position;
                self.speed = s.speed;
                self.magnetic_energy = d.run.drive().plant.magnetic_energy(s.position, &flux);
                self.put(&flux, &current, Some(&voltage));
                self.sim = Some(Sim::Drive(Box::new(d)));
            }
            "motor" => {
                let motor = vr_drive::tables::load_motor(&path).map_err(|e| e.to_string())?;
                if motor.n_phases() > MAX_PHASES {
                    return Err(format!("the motor has {} phases: at most {MAX_PHASES} are allowed", motor.n_phases()));
                }
                if !(self.max_step.is_finite() && self.max_step > 0.0) {
                    return Err(format!("max_step = {}: a positive time in s is allowed", self.max_step));
                }
                if self.load_torque.is_nan() {
                    self.load_torque = 0.0;
                }
                if self.speed.is_nan() {
                    self.speed = 0.0;
                }
                let p = plant::Plant::new(motor, x0, self.speed);
                self.torque = p.torque();
                self.position = p.position();
                self.magnetic_energy = p.magnetic_energy();
                let (flux, current) = (p.flux().to_vec(), p.current().to_vec());
                self.put(&flux, &current, None);
                self.sim = Some(Sim::Plant(Box::new(p)));
            }
            other => return Err(format!("{}: kind {other:?}: drive or motor is allowed", entry.display())),
        }
        Ok(())
    }

    /// The inputs and tunable parameters into the running drive, each checked, from the next
    /// controller period on (the drive's setters: `RunningDrive::set_torque_command`, `set_speed`,
    /// `set_load`, `set_bus_voltage`).
    fn apply_drive_inputs(&self, d: &mut DriveSim) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("{name} = {v}: a finite number is allowed"))
            }
        };
        let bus = self.bus_voltage;
        if bus != d.bus {
            d.run.set_bus_voltage(bus).map_err(|e| format!("bus_voltage: {e}"))?;
            d.bus = bus;
        }
        let c = finite("torque_command", self.torque_command)?;
        if c != d.command {
            d.run.set_torque_command(TorqueCommand::Constant(c)).map_err(|e| format!("torque_command: {e}"))?;
            d.command = c;
        }
        if d.constant_speed {
            let w = finite("speed", self.speed)?;
            if w != d.speed {
                d.run.set_speed(w).map_err(|e| format!("speed: {e}"))?;
                d.speed = w;
            }
        } else {
            let t = finite("load_torque", self.load_torque)?;
            let j = self.extra_inertia;
            if t != d.load || j != d.extra_inertia {
                let load = Load::Inertia { extra_inertia: j, torque: LoadTorque::Constant(t) };
                let name = if t != d.load { "load_torque" } else { "extra_inertia" };
                d.run.set_load(load).map_err(|e| format!("{name}: {e}"))?;
                d.load = t;
                d.extra_inertia = j;
            }
        }
        Ok(())
    }

    /// The variable of a Float64 value reference (`vars.rs`), for the FMI 2.0 layer.
    fn real_mut(&mut self, vr: u32) -> Option<&mut f64> {
        let j = vr.wrapping_sub(11) as usize % MAX_PHASES;
        Some(match vr {
            vars::VR_BUS_VOLTAGE => &mut self.bus_voltage,
            vars::VR_INITIAL_POSITION => &mut self.initial_position,
            vars::VR_MAX_STEP => &mut self.max_step,
            vars::VR_TORQUE_COMMAND => &mut self.torque_command,
            vars::VR_LOAD_TORQUE => &mut self.load_torque,
            vars::VR_SPEED => &mut self.speed,
            vars::VR_TORQUE => &mut self.torque,
            vars::VR_POSITION => &mut self.position,
            vars::VR_MAGNETIC_ENERGY => &mut self.magnetic_energy,
            vars::VR_EXTRA_INERTIA => &mut self.extra_inertia,
            v if (vars::vr_flux(0)..vars::vr_current(0)).contains(&v) => self.flux_mut().into_iter().nth(j)?,
            v if (vars::vr_current(0)..vars::vr_voltage(0)).contains(&v) => self.current_mut().into_iter().nth(j)?,
            v if (vars::vr_voltage(0)..vars::vr_voltage(MAX_PHASES)).contains(&v) => {
                self.voltage_mut().into_iter().nth(j)?
            }
            _ => return None,
        })
    }

    fn step(&mut self, elapsed_s: f64, dt_s: f64) -> Result<(), String> {
        if self.sim.is_some() && self.initial_position.to_bits() != self.x0.to_bits() {
            return Err(format!(
                "initial_position = {}: a fixed parameter, set before the end of initialization (the run started at {})",
                self.initial_position, self.x0
            ));
        }
        let mut sim = self.sim.take().ok_or("do_step before the end of initialization")?;
        let r = match &mut sim {
            Sim::Drive(d) => self.step_drive(d, elapsed_s + dt_s),
            Sim::Plant(p) => self.step_plant(p, dt_s),
        };
        self.sim = Some(sim);
        r
    }

    /// Whole controller periods up to `target_s` (to 1e-9 of a period); outputs at the last sample,
    /// voltages averaged over the periods taken.
    fn step_drive(&mut self, d: &mut DriveSim, target_s: f64) -> Result<(), String> {
        self.apply_drive_inputs(d)?;
        let period = d.run.period_s();
        let k_target = (target_s / period + 1e-9).floor().max(0.0) as usize;
        let n = d.run.drive().plant.n_phases();
        let mut vsum = vec![0.0; n];
        let mut taken = 0usize;
        while d.run.state().periods < k_target {
            d.run.step_period().map_err(|e| e.to_string())?;
            for (a, v) in vsum.iter_mut().zip(d.run.state().voltage_v) {
                *a += v;
            }
            taken += 1;
        }
        let s = d.run.state();
        let (flux, current) = (s.flux_wb.to_vec(), s.current_a.to_vec());
        self.torque = s.torque;
        self.position = s.position;
        if !d.constant_speed {
            self.speed = s.speed;
        }
        self.magnetic_energy = d.run.drive().plant.magnetic_energy(s.position, &flux);
        let mean: Vec<f64> = vsum.iter().map(|v| v / taken.max(1) as f64).collect();
        self.put(&flux, &current, (taken > 0).then_some(&mean[..]));
        Ok(())
    }

    fn step_plant(&mut self, p: &mut plant::Plant, dt_s: f64) -> Result<(), String> {
        let n = p.n_phases();
        let v = self.voltages();
        for (j, vj) in v.iter().enumerate().take(n) {
            if !vj.is_finite() {
                return Err(format!("voltage_{j} = {vj}: a finite voltage is allowed"));
            }
        }
        if !self.load_torque.is_finite() {
            return Err(format!("load_torque = {}: a finite number is allowed", self.load_torque));
        }
        if !(self.max_step.is_finite() && self.max_step > 0.0) {
            return Err(format!("max_step = {}: a positive time in s is allowed", self.max_step));
        }
        let speed = if self.speed_input {
            if !self.speed.is_finite() {
                return Err(format!("speed = {}: a finite number is allowed", self.speed));
            }
            Some(self.speed)
        } else {
            None
        };
        p.advance(&v[..n], self.load_torque, speed, dt_s, self.max_step)?;
        self.torque = p.torque();
        self.position = p.position();
        self.speed = p.speed();
        self.magnetic_energy = p.magnetic_energy();
        let (flux, current) = (p.flux().to_vec(), p.current().to_vec());
        self.put(&flux, &current, None);
        Ok(())
    }
}

fn log_error(context: &dyn Context<VrFmu>, message: &str) {
    context.log(Fmi3Status::from(Fmi3Error::Error), DefaultLoggingCategory::default(), format_args!("{message}"));
    eprintln!("vr_fmu: {message}");
}

impl UserModel for VrFmu {
    type LoggingCategory = DefaultLoggingCategory;

    fn calculate_values(&mut self, context: &dyn Context<Self>) -> Result<fmi::fmi3::Fmi3Res, Fmi3Error> {
        let resources = context.resource_path().clone();
        self.fill_starts(&resources);
        Ok(fmi::fmi3::Fmi3Res::OK)
    }

    fn configurate(&mut self, context: &dyn Context<Self>) -> Result<(), Fmi3Error> {
        self.start_time = context.time();
        let resources = context.resource_path().clone();
        self.load(&resources).map_err(|m| {
            log_error(context, &m);
            Fmi3Error::Error
        })
    }

    fn do_step(
        &mut self,
        context: &mut dyn Context<Self>,
        current_communication_point: f64,
        communication_step_size: f64,
        _no_set_fmu_state_prior_to_current_point: bool,
    ) -> Result<CSDoStepResult, Fmi3Error> {
        if !(communication_step_size.is_finite() && communication_step_size >= 0.0) {
            log_error(
                context,
                &format!("communication step {communication_step_size}: a non-negative finite time is allowed"),
            );
            return Err(Fmi3Error::Error);
        }
        let elapsed = current_communication_point - self.start_time;
        if let Err(m) = self.step(elapsed, communication_step_size) {
            log_error(context, &m);
            return Err(Fmi3Error::Error);
        }
        let t = current_communication_point + communication_step_size;
        context.set_time(t);
        Ok(CSDoStepResult::completed(t))
    }
}

fmi_export::export_fmu!(VrFmu);

#[cfg(test)]
mod tests {
    use super::*;
    use fmi_export::fmi3::Model;

    /// The value references `vrd fmu` writes (vars.rs) are those the library answers to: the derive
    /// numbers the fields in order, and `vars.rs` must say the same for every name.
    #[test]
    fn value_references_match() {
        let md = <VrFmu as Model>::build_toplevel_metadata();
        let mut expected: Vec<(String, u32)> = vec![
            ("time".into(), 0),
            ("bus_voltage".into(), vars::VR_BUS_VOLTAGE),
            ("initial_position".into(), vars::VR_INITIAL_POSITION),
            ("speed_input".into(), vars::VR_SPEED_INPUT),
            ("max_step".into(), vars::VR_MAX_STEP),
            ("torque_command".into(), vars::VR_TORQUE_COMMAND),
            ("load_torque".into(), vars::VR_LOAD_TORQUE),
            ("speed".into(), vars::VR_SPEED),
            ("torque".into(), vars::VR_TORQUE),
            ("position".into(), vars::VR_POSITION),
            ("magnetic_energy".into(), vars::VR_MAGNETIC_ENERGY),
            ("extra_inertia".into(), vars::VR_EXTRA_INERTIA),
        ];
        for j in 0..MAX_PHASES {
            expected.push((format!("flux_{j}"), vars::vr_flux(j)));
            expected.push((format!("current_{j}"), vars::vr_current(j)));
            expected.push((format!("voltage_{j}"), vars::vr_voltage(j)));
        }
        let got: Vec<(String, u32)> =
            md.model_variables.iter_abstract().map(|v| (v.name().to_string(), v.value_reference())).collect();
        assert_eq!(got.len(), expected.len(), "{got:?}");
        for e in &expected {
            assert!(got.contains(e), "{e:?} not in the library's variables {got:?}");
        }
    }

    #[test]
    fn instantiation_token_matches() {
        assert_eq!(<VrFmu as Model>::INSTANTIATION_TOKEN, vars::INSTANTIATION_TOKEN);
    }
}

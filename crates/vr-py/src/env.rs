//! The compiled core of the Gymnasium environment `vrdrive/SRM-v0` (python/vrdrive/gym.py wraps it):
//! a drive file on the stepping API, one `step` = one controller period (or `periods_per_step`),
//! the action, observation and reward computed here so that a step costs a few microseconds.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use vr_drive::commands::simulate::Overrides;
use vr_drive::control::drive::{
    Drive as CoreDrive, DriveFile, InnerLoop, Load, LoopInput, PhaseCommand, RunningDrive, TorqueCommand,
};
use vr_drive::core::{MagneticModel, Magnetics, Motor as CoreMotor};

use crate::sim::{build, read_file, state_dict, summary_json};
use crate::{guard, json_to_py, vrd_err};

/// What the inner loop saw and what the agent asked, shared between the environment and the loop.
#[derive(Debug, Default)]
struct Shared {
    /// The agent's voltages as fractions of the bus (voltage action).
    fractions: Vec<f64>,
    /// The flux set points of the last period (Wb).
    flux_ref: Vec<f64>,
}

/// The voltage action's inner loop: each phase's voltage is the agent's fraction of the bus, held
/// for the period (`Level`, an average-value inverter) or as one centred PWM pulse (`Pwm`).
struct AgentVoltage {
    shared: Arc<Mutex<Shared>>,
    rate_hz: f64,
    pwm: bool,
}

impl InnerLoop for AgentVoltage {
    fn name(&self) -> &str {
        if self.pwm {
            "agent voltage (centred PWM)"
        } else {
            "agent voltage (period average)"
        }
    }
    fn sample_rate_hz(&self) -> f64 {
        self.rate_hz
    }
    fn step(&mut self, input: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if let Ok(mut s) = self.shared.lock() {
            s.flux_ref.clear();
            s.flux_ref.extend_from_slice(input.flux_ref);
            for (j, o) in out.iter_mut().enumerate() {
                let v = s.fractions.get(j).copied().unwrap_or(0.0) * input.bus_voltage_v;
                *o = if self.pwm { PhaseCommand::Pwm(v) } else { PhaseCommand::Level(v) };
            }
        }
    }
}

/// The drive file's own inner loop, its flux set points recorded (torque action).
struct Recorded {
    inner: Box<dyn InnerLoop>,
    shared: Arc<Mutex<Shared>>,
}

impl InnerLoop for Recorded {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn prepare(&mut self, n_phases: usize) {
        self.inner.prepare(n_phases)
    }
    fn sample_rate_hz(&self) -> f64 {
        self.inner.sample_rate_hz()
    }
    fn step(&mut self, input: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if let Ok(mut s) = self.shared.lock() {
            s.flux_ref.clear();
            s.flux_ref.extend_from_slice(input.flux_ref);
        }
        self.inner.step(input, out)
    }
    fn expected_flux_ripple_wb(&self, bus_voltage_v: f64, inductance_h: f64) -> f64 {
        self.inner.expected_flux_ripple_wb(bus_voltage_v, inductance_h)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Obs {
    Angle,
    Speed,
    Flux,
    Current,
    Voltage,
    Torque,
    Reference,
    CurrentRef,
    FluxRef,
}

impl Obs {
    fn parse(s: &str) -> PyResult<Obs> {
        Ok(match s {
            "angle" => Obs::Angle,
            "speed" => Obs::Speed,
            "flux" => Obs::Flux,
            "current" => Obs::Current,
            "voltage" => Obs::Voltage,
            "torque" => Obs::Torque,
            "reference" => Obs::Reference,
            "current_ref" => Obs::CurrentRef,
            "flux_ref" => Obs::FluxRef,
            other => {
                return Err(PyValueError::new_err(format!(
                    "observation: {other:?} is not one of angle, speed, flux, current, voltage, torque, reference, \
                     current_ref, flux_ref"
                )))
            }
        })
    }
    fn width(self, p: usize) -> usize {
        match self {
            Obs::Angle => 2,
            Obs::Speed | Obs::Torque | Obs::Reference => 1,
            _ => p,
        }
    }
}

/// The scales of a normalized observation and reward.
#[derive(Debug, Clone, Copy)]
struct Scales {
    flux_wb: f64,
    current_a: f64,
    speed: f64,
    torque: f64,
    power_w: f64,
    bus_v: f64,
}

type Running = RunningDrive<Magnetics, CoreDrive<Magnetics>>;

/// The compiled core of `vrdrive.gym.SRMEnv` (use that class).
#[pyclass(module = "vrdrive._vrdrive")]
pub struct EnvCore {
    path: PathBuf,
    file: DriveFile,
    voltage_action: bool,
    control_hz: f64,
    substeps: Option<usize>,
    pwm: bool,
    periods_per_step: usize,
    obs: Vec<Obs>,
    normalize: bool,
    copper_weight: f64,
    episode_steps: usize,
    flux_stop_wb: f64,
    scales: Scales,
    /// The torque action's full scale (N·m or N), whether or not the observation is normalized.
    action_torque: f64,
    phases: usize,
    period_x: f64,
    resistance_ohm: f64,
    reference: f64,
    steps: usize,
    shared: Arc<Mutex<Shared>>,
    drive: Mutex<Option<CoreDrive<Magnetics>>>,
    running: Mutex<Option<Running>>,
    last_error: Option<String>,
    buf: Vec<f32>,
}

/// The largest current within the flux limit (A): the current at the flux limit, over a period.
fn current_scale(m: &CoreMotor<Magnetics>) -> f64 {
    if let Some(c) = m.current_limit_a() {
        return c;
    }
    let (p, fl) = (m.period(), m.flux_limit_wb());
    (0..64).map(|k| m.magnetics().current(p * k as f64 / 64.0, fl).abs()).fold(0.0, f64::max)
}

impl EnvCore {
    /// The drive of the file, its inner loop replaced or wrapped, its integration step set.
    fn make_drive(&self) -> Result<CoreDrive<Magnetics>, String> {
        let mut d = build(&self.path, self.file.clone(), Overrides::default())?;
        self.configure(&mut d)?;
        Ok(d)
    }

    fn configure(&self, d: &mut CoreDrive<Magnetics>) -> Result<(), String> {
        let own = std::mem::replace(
            &mut d.inner,
            Box::new(AgentVoltage { shared: self.shared.clone(), rate_hz: self.control_hz, pwm: self.pwm }),
        );
        if !self.voltage_action {
            d.inner = Box::new(Recorded { inner: own, shared: self.shared.clone() });
        }
        let period = 1.0 / d.inner.sample_rate_hz();
        if let Some(n) = self.substeps {
            d.step_s = period / n as f64;
        }
        d.duration_s = self.episode_steps as f64 * self.periods_per_step as f64 * period;
        d.progress = None;
        d.validate().map_err(|e| format!("{}: {e}", self.path.display()))
    }

    fn observe(&mut self) -> Result<(), String> {
        let guard = self.running.get_mut().map_err(|_| "the environment failed earlier".to_string())?;
        let r = guard.as_ref().ok_or("call reset() before step()")?;
        let s = r.state();
        let sc = self.scales;
        let fr = self.shared.lock().map(|s| s.flux_ref.clone()).unwrap_or_default();
        self.buf.clear();
        for o in &self.obs {
            match o {
                Obs::Angle => {
                    let th = 2.0 * std::f64::consts::PI * s.position / self.period_x;
                    self.buf.push(th.cos() as f32);
                    self.buf.push(th.sin() as f32);
                }
                Obs::Speed => self.buf.push((s.speed / sc.speed) as f32),
                Obs::Flux => self.buf.extend(s.flux_wb.iter().map(|v| (v / sc.flux_wb) as f32)),
                Obs::Current => self.buf.extend(s.current_a.iter().map(|v| (v / sc.current_a) as f32)),
                Obs::Voltage => self.buf.extend(s.voltage_v.iter().map(|v| (v / sc.bus_v) as f32)),
                Obs::Torque => self.buf.push((s.torque / sc.torque) as f32),
                Obs::Reference => self.buf.push((self.reference / sc.torque) as f32),
                Obs::CurrentRef => self.buf.extend(s.current_ref_a.iter().map(|v| (v / sc.current_a) as f32)),
                Obs::FluxRef => {
                    self.buf.extend((0..self.phases).map(|j| (fr.get(j).copied().unwrap_or(0.0) / sc.flux_wb) as f32))
                }
            }
        }
        Ok(())
    }

    /// `-((T - T*)/T_s)² - w P_cu / P_s` at the present sample.
    fn reward(&mut self) -> f64 {
        let Ok(Some(r)) = self.running.get_mut().map(|g| g.as_ref()) else { return f64::NAN };
        let s = r.state();
        let sc = self.scales;
        let e = (s.torque - self.reference) / sc.torque;
        let p: f64 = self.resistance_ohm * s.current_a.iter().map(|i| i * i).sum::<f64>();
        -(e * e) - self.copper_weight * p / sc.power_w
    }
}

#[pymethods]
impl EnvCore {
    #[new]
    #[pyo3(signature = (drive, action = "voltage", control_hz = None, substeps = None, pwm = false,
                        periods_per_step = 1, observation = None, normalize = true, copper_weight = 0.1,
                        episode_s = None, flux_stop = 1.5, torque_scale = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        drive: PathBuf,
        action: &str,
        control_hz: Option<f64>,
        substeps: Option<usize>,
        pwm: bool,
        periods_per_step: usize,
        observation: Option<Vec<String>>,
        normalize: bool,
        copper_weight: f64,
        episode_s: Option<f64>,
        flux_stop: f64,
        torque_scale: Option<f64>,
    ) -> PyResult<EnvCore> {
        let voltage_action = match action {
            "voltage" => true,
            "torque" => false,
            other => {
                return Err(PyValueError::new_err(format!(
                    "action: {other:?} is not \"voltage\" (each phase's voltage, a fraction of the bus) or \"torque\" \
                     (the torque command, a fraction of torque_scale, on the drive file's own loop)"
                )))
            }
        };
        let check = |ok: bool, what: &str, v: String, allowed: &str| -> PyResult<()> {
            if ok {
                Ok(())
            } else {
                Err(PyValueError::new_err(format!("{what} = {v}: expected {allowed}")))
            }
        };
        check(periods_per_step >= 1, "periods_per_step", periods_per_step.to_string(), "a whole number, 1 or more")?;
        check(substeps.is_none_or_positive(), "substeps", format!("{substeps:?}"), "a whole number, 1 or more")?;
        check(copper_weight.is_finite(), "copper_weight", copper_weight.to_string(), "a finite number")?;
        check(flux_stop.is_finite() && flux_stop > 0.0, "flux_stop", flux_stop.to_string(), "a positive number")?;
        if let Some(h) = control_hz {
            check(h.is_finite() && h > 0.0, "control_hz", h.to_string(), "a positive rate in Hz")?;
        }
        if let Some(e) = episode_s {
            check(e.is_finite() && e > 0.0, "episode_s", e.to_string(), "a positive time in s")?;
        }
        let names =
            observation.unwrap_or_else(|| vec!["angle".into(), "speed".into(), "flux".into(), "current".into()]);
        if names.is_empty() {
            return Err(PyValueError::new_err("observation: an empty list (name at least one quantity)"));
        }
        let obs = names.iter().map(|n| Obs::parse(n)).collect::<PyResult<Vec<_>>>()?;
        let p0 = drive.clone();
        let (file, base) = py.detach(|| {
            guard("SRM-v0", || {
                let f = read_file(&p0)?;
                let d = build(&p0, f.clone(), Overrides::default())?;
                Ok((f, d))
            })
        })?;
        let m = &base.plant;
        let phases = m.n_phases();
        let own_rate = base.inner.sample_rate_hz();
        let control_hz = if voltage_action { control_hz.unwrap_or(own_rate) } else { own_rate };
        if !voltage_action && control_hz != own_rate {
            return Err(PyValueError::new_err("control_hz: the torque action runs at the drive file's own loop rate"));
        }
        let reference = match file.torque_command {
            TorqueCommand::Constant(t) => t,
            _ => 0.0,
        };
        let speed = match file.load {
            Load::ConstantSpeed { speed } if speed != 0.0 => speed.abs(),
            _ => 1.0,
        };
        let torque_s = torque_scale.unwrap_or_else(|| {
            let t = m.max_ripple_free_torque();
            if t > 0.0 {
                t
            } else {
                m.peak_torque().0.abs().max(1e-9)
            }
        });
        check(torque_s.is_finite() && torque_s > 0.0, "torque_scale", torque_s.to_string(), "a positive torque")?;
        let i_s = current_scale(m).max(1e-9);
        let scales = if normalize {
            Scales {
                flux_wb: m.flux_limit_wb(),
                current_a: i_s,
                speed,
                torque: torque_s,
                power_w: (m.resistance_ohm() * i_s * i_s).max(1e-12),
                bus_v: base.inverter.bus_voltage_v,
            }
        } else {
            Scales { flux_wb: 1.0, current_a: 1.0, speed: 1.0, torque: 1.0, power_w: 1.0, bus_v: 1.0 }
        };
        let period = periods_per_step as f64 / control_hz;
        let episode = episode_s.unwrap_or(base.duration_s);
        let episode_steps = ((episode / period) - 1e-9).ceil().max(1.0) as usize;
        let substeps = match (substeps, voltage_action) {
            (Some(n), _) => Some(n),
            // The voltage action's default: four RK4 steps a period (the agent's voltage is constant
            // over it); the torque action keeps the file's step.
            (None, true) => Some(4),
            (None, false) => None,
        };
        let env = EnvCore {
            path: drive,
            file,
            voltage_action,
            control_hz,
            substeps,
            pwm,
            periods_per_step,
            obs,
            normalize,
            copper_weight,
            episode_steps,
            flux_stop_wb: flux_stop * m.flux_limit_wb(),
            scales,
            action_torque: torque_s,
            phases,
            period_x: m.period(),
            resistance_ohm: m.resistance_ohm(),
            reference,
            steps: 0,
            shared: Arc::new(Mutex::new(Shared { fractions: vec![0.0; phases], flux_ref: vec![0.0; phases] })),
            drive: Mutex::new(None),
            running: Mutex::new(None),
            last_error: None,
            buf: Vec::new(),
        };
        let mut d = base;
        env.configure(&mut d).map_err(vrd_err)?;
        *env.drive.lock().map_err(|_| vrd_err("poisoned"))? = Some(d);
        Ok(env)
    }

    /// Start an episode: the rotor at `start_position` (rad or m), the reference torque `reference`
    /// (default: the drive file's constant command), the constant-speed load at `speed` (default:
    /// the file's). Returns the first observation.
    #[pyo3(signature = (start_position = 0.0, reference = None, speed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        start_position: f64,
        reference: Option<f64>,
        speed: Option<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let old = self.running.get_mut().map_err(|_| vrd_err("poisoned"))?.take();
        let kept = self.drive.get_mut().map_err(|_| vrd_err("poisoned"))?.take();
        let reference = reference.unwrap_or(match self.file.torque_command {
            TorqueCommand::Constant(t) => t,
            _ => 0.0,
        });
        if let Ok(mut s) = self.shared.lock() {
            s.fractions.iter_mut().for_each(|f| *f = 0.0);
            s.flux_ref.iter_mut().for_each(|f| *f = 0.0);
        }
        let file = self.file.clone();
        let this = &*self;
        let running = py.detach(|| {
            guard("reset", || {
                // The same drive again (a reset restores what a run changes: load, command, start);
                // built anew when the run may have rebuilt its controller (adaptation).
                let mut d = match old.map(|r| r.into_inner()).or(kept) {
                    Some(d) if d.adaptation.is_none() => d,
                    _ => this.make_drive()?,
                };
                d.load = match (file.load, speed) {
                    (Load::ConstantSpeed { .. }, Some(w)) => Load::ConstantSpeed { speed: w },
                    (_, Some(_)) => {
                        return Err(format!(
                            "speed: a reset speed applies to a constant-speed load, and this drive has {:?}",
                            file.load
                        ))
                    }
                    (l, None) => l,
                };
                d.outer = match file.torque_command {
                    TorqueCommand::Constant(_) => TorqueCommand::Constant(reference).into_outer(),
                    c if this.voltage_action => c.into_outer(),
                    _ => TorqueCommand::Constant(reference).into_outer(),
                };
                d.start_position = start_position;
                d.validate().map_err(|e| e.to_string())?;
                d.into_running(None).map_err(|e| e.to_string())
            })
        })?;
        self.reference = reference;
        self.steps = 0;
        self.last_error = None;
        *self.running.get_mut().map_err(|_| vrd_err("poisoned"))? = Some(running);
        self.observe().map_err(vrd_err)?;
        Ok(PyArray1::from_slice(py, &self.buf))
    }

    /// One step: the action (an array of the action's size in [-1, 1], clipped), then
    /// `periods_per_step` controller periods. Returns (observation, reward, terminated, truncated).
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let a: Vec<f64> = if let Ok(x) = action.extract::<PyReadonlyArray1<f32>>() {
            x.as_slice()?.iter().map(|v| *v as f64).collect()
        } else if let Ok(x) = action.extract::<PyReadonlyArray1<f64>>() {
            x.as_slice()?.to_vec()
        } else if let Ok(x) = action.extract::<Vec<f64>>() {
            x
        } else if let Ok(x) = action.extract::<f64>() {
            vec![x]
        } else {
            return Err(PyTypeError::new_err(format!(
                "action: expected an array of floats, not {}",
                action.get_type().name()?
            )));
        };
        let want = if self.voltage_action { self.phases } else { 1 };
        if a.len() != want {
            return Err(PyValueError::new_err(format!("action: {} values, expected {want}", a.len())));
        }
        if a.iter().any(|v| v.is_nan()) {
            return Err(PyValueError::new_err(format!("action: {a:?} holds NaN")));
        }
        let torque_cmd = self.action_torque * a[0].clamp(-1.0, 1.0);
        if self.voltage_action {
            if let Ok(mut s) = self.shared.lock() {
                for (f, v) in s.fractions.iter_mut().zip(&a) {
                    *f = v.clamp(-1.0, 1.0);
                }
            }
        }
        let (n, voltage_action) = (self.periods_per_step, self.voltage_action);
        let r = self.running.get_mut().map_err(|_| vrd_err("poisoned"))?;
        let r = r.as_mut().ok_or_else(|| vrd_err("call reset() before step()"))?;
        let stepped = guard("step", || {
            if !voltage_action {
                r.set_torque_command(TorqueCommand::Constant(torque_cmd)).map_err(|e| e.to_string())?;
            }
            for _ in 0..n {
                r.step_period().map_err(|e| e.to_string())?;
            }
            Ok(())
        });
        self.steps += 1;
        let mut terminated = false;
        if let Err(e) = stepped {
            self.last_error = Some(e.value(py).to_string());
            terminated = true;
        }
        let flux_out = {
            let st = r.state();
            st.flux_wb.iter().any(|f| !(f.abs() <= self.flux_stop_wb))
        };
        terminated |= flux_out;
        let reward = self.reward();
        self.observe().map_err(vrd_err)?;
        let obs = PyArray1::from_slice(py, &self.buf);
        let truncated = !terminated && self.steps >= self.episode_steps;
        (obs, reward, terminated, truncated).into_pyobject(py)
    }

    /// The observation's size.
    #[getter]
    fn obs_size(&self) -> usize {
        self.obs.iter().map(|o| o.width(self.phases)).sum()
    }
    /// The observation's lower and upper bounds (cos and sin within [-1, 1], the rest unbounded).
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let mut lo = Vec::new();
        let mut hi = Vec::new();
        for o in &self.obs {
            let w = o.width(self.phases);
            let b = if *o == Obs::Angle { 1.0 } else { f32::INFINITY };
            lo.extend(std::iter::repeat_n(-b, w));
            hi.extend(std::iter::repeat_n(b, w));
        }
        (lo, hi)
    }
    /// The action's size.
    #[getter]
    fn action_size(&self) -> usize {
        if self.voltage_action {
            self.phases
        } else {
            1
        }
    }
    /// Steps in an episode (its time limit).
    #[getter]
    fn episode_steps(&self) -> usize {
        self.episode_steps
    }
    /// Steps taken in this episode.
    #[getter]
    fn steps(&self) -> usize {
        self.steps
    }
    /// Phases.
    #[getter]
    fn phases(&self) -> usize {
        self.phases
    }
    /// The motor's tooth period (rad or m).
    #[getter]
    fn motor_period(&self) -> f64 {
        self.period_x
    }
    /// One step's duration (s).
    #[getter]
    fn step_s(&self) -> f64 {
        self.periods_per_step as f64 / self.control_hz
    }
    /// The reference torque of this episode (N·m or N).
    #[getter]
    fn reference(&self) -> f64 {
        self.reference
    }
    /// The error that ended the episode, if a run failed (diverged).
    #[getter]
    fn last_error(&self) -> Option<String> {
        self.last_error.clone()
    }
    /// The scales of the observation and the reward (all 1 when not normalized).
    fn scales<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.scales;
        let d = PyDict::new(py);
        d.set_item("flux_wb", s.flux_wb)?;
        d.set_item("current_a", s.current_a)?;
        d.set_item("speed", s.speed)?;
        d.set_item("torque", s.torque)?;
        d.set_item("power_w", s.power_w)?;
        d.set_item("voltage_v", s.bus_v)?;
        d.set_item("normalized", self.normalize)?;
        Ok(d)
    }
    /// The drive's state (as `Run.state()`, in SI units), or None before reset.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let g = self.running.get_mut().map_err(|_| vrd_err("poisoned"))?;
        match g.as_ref() {
            Some(r) => {
                let d = state_dict(py, r)?;
                let fr = self.shared.lock().map(|s| s.flux_ref.clone()).unwrap_or_default();
                d.set_item("flux_ref_wb", PyArray1::from_vec(py, fr))?;
                d.set_item("reference", self.reference)?;
                Ok(Some(d))
            }
            None => Ok(None),
        }
    }
    /// The figures of the episode so far (the keys of `vrd simulate --json`).
    fn summary<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let path = self.path.clone();
        let g = self.running.get_mut().map_err(|_| vrd_err("poisoned"))?;
        match g.as_ref() {
            Some(r) => {
                let j = summary_json(&r.summary(), &path, Overrides::default(), r.drive());
                Ok(Some(json_to_py(py, &j)?.cast_into::<PyDict>()?))
            }
            None => Ok(None),
        }
    }
}

trait PositiveOpt {
    fn is_none_or_positive(&self) -> bool;
}

impl PositiveOpt for Option<usize> {
    fn is_none_or_positive(&self) -> bool {
        self.is_none_or(|n| n >= 1)
    }
}

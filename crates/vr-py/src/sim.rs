//! Drives: `load_drive`, `Drive.simulate` (`vrd simulate --json`, both from
//! `vr_drive::commands::simulate`: the overrides, their checks, the JSON; and the trace CSV's
//! columns as numpy arrays), `Drive.check()` (`vrd check --json`), and the stepping API
//! `Drive.start()` -> `Run`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use numpy::PyArray1;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use vr_drive::commands::info::drive_check_json;
use vr_drive::commands::simulate::{self, Overrides};
use vr_drive::control::drive::{
    Drive as CoreDrive, DriveFile, Load, LoadTorque, MotorSource, RunningDrive, SimSummary, TorqueCommand, Trace,
};
use vr_drive::core::file::MagneticsFile;
use vr_drive::core::Magnetics;

use crate::{guard, json_to_py, vrd_err};

/// What a call may override in a drive file: `vrd simulate`'s `--speed`, `--torque`, `--duration`.
pub(crate) fn overrides(speed: Option<f64>, torque: Option<f64>, duration: Option<f64>) -> Overrides {
    Overrides { speed, torque, duration_s: duration, max_steps: None }
}

/// Read a drive file as `vrd simulate` reads it (its message on error).
pub(crate) fn read_file(path: &Path) -> Result<DriveFile, String> {
    vr_drive::tables::read_drive_file(path).map_err(|e| e.to_string())
}

/// Build the drive of `file` (read from `path`) with `o` applied as `vrd simulate` applies its
/// options, checked as it checks them: the same messages.
pub(crate) fn build(path: &Path, file: DriveFile, o: Overrides) -> Result<CoreDrive<Magnetics>, String> {
    simulate::build(path, file, &o, None).map_err(|e| e.to_string())
}

/// The JSON object of `vrd simulate --json`: the summary, and the inputs it came from.
pub(crate) fn summary_json(
    s: &SimSummary,
    path: &Path,
    o: Overrides,
    drive: &CoreDrive<Magnetics>,
) -> serde_json::Value {
    simulate::summary_json(s, path, &o, drive)
}

/// The trace as a dict of numpy arrays, one per column of the trace CSV (NaN where the CSV has an
/// empty field): each column copied once out of the rows.
fn trace_dict<'py>(py: Python<'py>, tr: &Trace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (c, name) in tr.header().iter().enumerate() {
        let col: Vec<f64> = tr.rows.iter().map(|r| r.get(c).copied().unwrap_or(f64::NAN)).collect();
        d.set_item(name, PyArray1::from_vec(py, col))?;
    }
    Ok(d)
}

/// Drives built by [`simulate_file`] in this process (a sweep's worker), with the fingerprint of
/// the files they were built from: the drive file, its motor file, and the motor's tables. A sweep
/// over overrides of one file designs its profile once per process, not once per run.
#[allow(clippy::type_complexity)]
static BUILT: Mutex<Vec<(PathBuf, String, DriveFile, CoreDrive<Magnetics>)>> = Mutex::new(Vec::new());

/// What the drive at `path` is built from: the drive file's and its motor file's text, and the
/// size and time of each table the motor reads; `None` when any of it cannot be read (the build
/// then reports it).
fn fingerprint(path: &Path) -> Option<String> {
    use std::fmt::Write;
    let text = vr_drive::tables::read_limited(path, 16 << 20).ok()?;
    let file = vr_drive::control::drive::parse_drive_file(&text).ok()?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut fp = text;
    let (motor, motor_base) = match &file.motor {
        MotorSource::File(f) => {
            let p = base.join(f);
            let t = vr_drive::tables::read_limited(&p, 16 << 20).ok()?;
            let _ = write!(fp, "\n--motor {}\n{t}", p.display());
            (vr_drive::core::file::parse_motor_file(&t).ok()?, p.parent().map(Path::to_path_buf).unwrap_or_default())
        }
        MotorSource::Inline(m) => (m.clone(), base.clone()),
        // A built-in motor is in the text; a custom one is refused by the build (no registry here).
        MotorSource::Builtin(_) | MotorSource::Custom(_) => return Some(fp),
    };
    if let MagneticsFile::Tabulated { file, torque_file, .. } = &motor.magnetics {
        for t in std::iter::once(file).chain(torque_file) {
            let p = motor_base.join(t);
            let m = std::fs::metadata(&p).ok()?;
            let when = m.modified().ok()?.duration_since(std::time::UNIX_EPOCH).ok()?;
            let _ = write!(fp, "\n--table {} {} {}", p.display(), m.len(), when.as_nanos());
        }
    }
    Some(fp)
}

/// One closed-loop run of a drive file, as `vrd simulate FILE [--speed] [--torque] [--duration]
/// --json` (without the trace): the dict it prints. Module-level so that a sweep can send it to a
/// worker by name.
#[pyfunction]
#[pyo3(signature = (path, speed = None, torque = None, duration = None))]
pub fn simulate_file<'py>(
    py: Python<'py>,
    path: PathBuf,
    speed: Option<f64>,
    torque: Option<f64>,
    duration: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let o = overrides(speed, torque, duration);
    let j = py.detach(|| {
        guard("simulate", || {
            let fp = fingerprint(&path);
            let kept = fp.as_ref().and_then(|fp| {
                let mut c = BUILT.lock().ok()?;
                let k = c.iter().position(|(p, f, _, _)| p == &path && f == fp)?;
                Some(c.swap_remove(k))
            });
            let (file, mut d) = match kept {
                Some((_, _, file, d)) if d.adaptation.is_none() => {
                    let d = reuse(d, &path, &file, o).or_else(|_| build(&path, file.clone(), o))?;
                    (file, d)
                }
                _ => {
                    let file = read_file(&path)?;
                    let d = build(&path, file.clone(), o)?;
                    (file, d)
                }
            };
            let (s, _) = d.run(None).map_err(|e| e.to_string())?;
            let j = summary_json(&s, &path, o, &d);
            if let (Some(fp), Ok(mut c)) = (fp, BUILT.lock()) {
                if c.len() >= 8 {
                    c.remove(0);
                }
                c.push((path.clone(), fp, file, d));
            }
            Ok(j)
        })
    })?;
    Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
}

/// A drive file, loaded (parsed, its motor read and the drive built and checked) as `vrd simulate`
/// loads it. Made by `vrdrive.load_drive(path)`; it pickles by its path.
#[pyclass(module = "vrdrive._vrdrive", frozen)]
pub struct Drive {
    path: PathBuf,
    file: DriveFile,
    /// The drive as built from the file, kept between calls: building designs the profile, which
    /// on a flux map takes seconds. A call takes it, sets what a run changes (load, command,
    /// length) from the file and its overrides, and puts it back after the run.
    cache: Mutex<Option<CoreDrive<Magnetics>>>,
}

/// `d`, built from `file`, reset to it with `o` applied: what a run changes (load, command) and
/// what the overrides set, checked with `vrd simulate`'s messages.
fn reuse(
    mut d: CoreDrive<Magnetics>,
    path: &Path,
    file: &DriveFile,
    o: Overrides,
) -> Result<CoreDrive<Magnetics>, String> {
    o.reapply(&mut d, file, path).map_err(|e| e.to_string())?;
    Ok(d)
}

impl Drive {
    /// The drive with `o` applied: the kept one when there is one (and it does not adapt, which
    /// rebuilds its controller as it runs), else built anew.
    fn take(&self, o: Overrides) -> Result<CoreDrive<Magnetics>, String> {
        let kept = self.cache.lock().ok().and_then(|mut c| c.take());
        match kept {
            // An error is reported as a fresh build reports it (`vrd`'s message, word for word).
            Some(d) if d.adaptation.is_none() => {
                reuse(d, &self.path, &self.file, o).or_else(|_| build(&self.path, self.file.clone(), o))
            }
            _ => build(&self.path, self.file.clone(), o),
        }
    }
    fn keep(&self, d: CoreDrive<Magnetics>) {
        if let Ok(mut c) = self.cache.lock() {
            *c = Some(d);
        }
    }
}

/// Load a drive file (RON) as `vrd simulate` does; raises `VrdError` with `vrd`'s message.
#[pyfunction]
pub fn load_drive(py: Python<'_>, path: PathBuf) -> PyResult<Drive> {
    let p = path.clone();
    let file = py.detach(|| {
        guard("load_drive", || {
            let f = read_file(&p)?;
            // Built here, so that a bad motor or loop is reported at load time.
            let d = build(&p, f.clone(), Overrides::default())?;
            Ok((f, d))
        })
    })?;
    let (file, d) = file;
    Ok(Drive { path, file, cache: Mutex::new(Some(d)) })
}

#[pymethods]
impl Drive {
    /// Run the drive for its `duration_s` (or `duration`), with `vrd simulate`'s overrides: the
    /// constant-speed load's `speed`, the constant torque command `torque`. Returns the dict of
    /// `vrd simulate --json`, with `trace` (when `trace=True`): the trace CSV's columns as numpy
    /// arrays, every `decimate`-th integration step. The interpreter is released while it runs.
    #[pyo3(signature = (duration = None, speed = None, torque = None, trace = true, decimate = 1))]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        duration: Option<f64>,
        speed: Option<f64>,
        torque: Option<f64>,
        trace: bool,
        decimate: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        if decimate == 0 {
            return Err(vrd_err("decimate = 0: expected a whole number of integration steps, 1 or more"));
        }
        let o = overrides(speed, torque, duration);
        let (j, tr) = py.detach(|| {
            guard("simulate", || {
                let mut d = self.take(o)?;
                let (s, tr) = d.run(trace.then_some(decimate)).map_err(|e| e.to_string())?;
                let j = summary_json(&s, &self.path, o, &d);
                self.keep(d);
                Ok((j, tr))
            })
        })?;
        let d = json_to_py(py, &j)?.cast_into::<PyDict>()?;
        if let Some(tr) = tr {
            d.set_item("trace", trace_dict(py, &tr)?)?;
        }
        Ok(d)
    }

    /// Start the drive for stepping (the stepping API): a `Run` at time 0, with the same overrides
    /// as `simulate`; `decimate` records a trace every that many integration steps.
    #[pyo3(signature = (duration = None, speed = None, torque = None, decimate = None))]
    fn start(
        &self,
        py: Python<'_>,
        duration: Option<f64>,
        speed: Option<f64>,
        torque: Option<f64>,
        decimate: Option<usize>,
    ) -> PyResult<Run> {
        let o = overrides(speed, torque, duration);
        if decimate == Some(0) {
            return Err(vrd_err("decimate = 0: expected a whole number of integration steps, 1 or more"));
        }
        let running =
            py.detach(|| guard("start", || self.take(o)?.into_running(decimate).map_err(|e| e.to_string())))?;
        Ok(Run { path: self.path.clone(), overrides: o, decimate, ops: Vec::new(), run: Mutex::new(running) })
    }

    /// What `vrd check FILE --json` says of the drive: its parts, bus, step and length.
    fn check<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let j = py.detach(|| {
            guard("check", || {
                let d = self.take(Overrides::default())?;
                let j = drive_check_json(&d, &self.path);
                self.keep(d);
                Ok(j)
            })
        })?;
        Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
    }

    /// The drive file's path.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }

    fn __repr__(&self) -> String {
        format!("vrdrive.Drive({:?})", self.path.display().to_string())
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let f = py.import("vrdrive._pickle")?.getattr("_drive")?;
        Ok((f, PyTuple::new(py, [self.path.display().to_string()])?))
    }
}

/// What was done to a run, to replay it where it is unpickled (the run is deterministic: the same
/// calls from the same file give the same state, bit for bit).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Periods(usize),
    Torque(f64),
    Speed(f64),
    Load(f64, Option<f64>),
}

type Running = RunningDrive<Magnetics, CoreDrive<Magnetics>>;

/// A drive in the middle of a run (the stepping API, `vr_control::drive::RunningDrive`): advanced
/// one controller period at a time, its command, speed and load changed between periods. Made by
/// `Drive.start()`. It pickles: the file, the overrides and the calls made, replayed where it lands.
#[pyclass(module = "vrdrive._vrdrive")]
pub struct Run {
    path: PathBuf,
    overrides: Overrides,
    decimate: Option<usize>,
    ops: Vec<Op>,
    run: Mutex<Running>,
}

impl Run {
    fn with<T>(&mut self, what: &str, f: impl FnOnce(&mut Running) -> Result<T, String>) -> PyResult<T> {
        let r = self.run.get_mut().map_err(|_| vrd_err(format!("{what}: the run failed earlier")))?;
        guard(what, || f(r))
    }

    fn log(&mut self, op: Op) {
        match (self.ops.last_mut(), op) {
            (Some(Op::Periods(n)), Op::Periods(m)) => *n += m,
            _ => self.ops.push(op),
        }
    }

    fn apply(r: &mut Running, op: Op) -> Result<(), String> {
        match op {
            Op::Periods(n) => {
                for _ in 0..n {
                    r.step_period().map_err(|e| e.to_string())?;
                }
                Ok(())
            }
            Op::Torque(t) => r.set_torque_command(TorqueCommand::Constant(t)).map_err(|e| e.to_string()),
            Op::Speed(w) => r.set_speed(w).map_err(|e| e.to_string()),
            Op::Load(t, extra) => {
                let extra_inertia = extra.unwrap_or(match r.drive().load {
                    Load::Inertia { extra_inertia, .. } => extra_inertia,
                    Load::ConstantSpeed { .. } => 0.0,
                });
                r.set_load(Load::Inertia { extra_inertia, torque: LoadTorque::Constant(t) }).map_err(|e| e.to_string())
            }
        }
    }

    fn op(&mut self, py: Python<'_>, what: &str, op: Op) -> PyResult<()> {
        let r = self.run.get_mut().map_err(|_| vrd_err(format!("{what}: the run failed earlier")))?;
        py.detach(|| guard(what, || Run::apply(r, op)))?;
        self.log(op);
        Ok(())
    }
}

/// The state of a running drive as a dict (numpy arrays per phase).
pub(crate) fn state_dict<'py>(py: Python<'py>, r: &Running) -> PyResult<Bound<'py, PyDict>> {
    let s = r.state();
    let d = PyDict::new(py);
    d.set_item("time_s", s.time_s)?;
    d.set_item("position", s.position)?;
    d.set_item("speed", s.speed)?;
    // `flux` and `current` (CONTRACT.md's names) are the same arrays as `flux_wb` and `current_a`.
    let flux = PyArray1::from_slice(py, s.flux_wb);
    let current = PyArray1::from_slice(py, s.current_a);
    d.set_item("flux", &flux)?;
    d.set_item("current", &current)?;
    d.set_item("flux_wb", flux)?;
    d.set_item("current_a", current)?;
    d.set_item("voltage_v", PyArray1::from_slice(py, s.voltage_v))?;
    d.set_item("torque", s.torque)?;
    d.set_item("torque_command", s.torque_command)?;
    d.set_item("current_ref_a", PyArray1::from_slice(py, s.current_ref_a))?;
    d.set_item("periods", s.periods)?;
    Ok(d)
}

#[pymethods]
impl Run {
    /// Advance `n` controller periods (one by default).
    #[pyo3(signature = (n = 1))]
    fn step_period(&mut self, py: Python<'_>, n: usize) -> PyResult<()> {
        self.op(py, "step_period", Op::Periods(n))
    }

    /// Advance by whole controller periods, the fewest that cover `dt_s` seconds; returns how many
    /// were taken. The interpreter is released while it runs.
    fn advance(&mut self, py: Python<'_>, dt_s: f64) -> PyResult<usize> {
        let r = self.run.get_mut().map_err(|_| vrd_err("advance: the run failed earlier"))?;
        let n = py.detach(|| guard("advance", || r.advance(dt_s).map_err(|e| e.to_string())))?;
        self.log(Op::Periods(n));
        Ok(n)
    }

    /// A constant torque command (N·m or N) from the next period on.
    fn set_torque_command(&mut self, py: Python<'_>, torque: f64) -> PyResult<()> {
        self.op(py, "set_torque_command", Op::Torque(torque))
    }

    /// The speed from now on (rad/s or m/s): the one a constant-speed load holds, or on a free load
    /// the rotor's present speed.
    fn set_speed(&mut self, py: Python<'_>, speed: f64) -> PyResult<()> {
        self.op(py, "set_speed", Op::Speed(speed))
    }

    /// A free (inertia) load from now on with the constant load torque `torque` (N·m or N, as a
    /// drive file's `Inertia(torque: Constant(..))`) and `extra_inertia` (kg·m² or kg; default:
    /// the present load's, 0 from a constant-speed load). From a held speed the rotor goes on at it.
    #[pyo3(signature = (torque, extra_inertia = None))]
    fn set_load(&mut self, py: Python<'_>, torque: f64, extra_inertia: Option<f64>) -> PyResult<()> {
        self.op(py, "set_load", Op::Load(torque, extra_inertia))
    }

    /// The state at the present sample: `time_s`, `position`, `speed`, `flux_wb` (also `flux`),
    /// `current_a` (also `current`),
    /// `voltage_v` (the mean over the last period), `torque`, `torque_command`, `current_ref_a`,
    /// `periods`.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.run.get_mut().map_err(|_| vrd_err("state: the run failed earlier"))?;
        state_dict(py, r)
    }

    /// The figures so far (the keys of `vrd simulate --json`, over the periods done).
    fn summary<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (path, o) = (self.path.clone(), self.overrides);
        let j = self.with("summary", |r| Ok(summary_json(&r.summary(), &path, o, r.drive())))?;
        Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
    }

    /// The trace so far as a dict of numpy arrays (when started with `decimate`), else None.
    fn trace<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let r = self.run.get_mut().map_err(|_| vrd_err("trace: the run failed earlier"))?;
        r.trace().map(|t| trace_dict(py, t)).transpose()
    }

    /// The controller period (s).
    #[getter]
    fn period_s(&mut self) -> PyResult<f64> {
        self.with("period_s", |r| Ok(r.period_s()))
    }

    /// The periods in the drive's `duration_s`.
    #[getter]
    fn planned_periods(&mut self) -> PyResult<usize> {
        self.with("planned_periods", |r| Ok(r.planned_periods()))
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let f = py.import("vrdrive._pickle")?.getattr("_run")?;
        let ops = PyList::empty(py);
        for op in &self.ops {
            let t = match *op {
                Op::Periods(n) => ("periods", n as f64, None::<f64>).into_pyobject(py)?,
                Op::Torque(v) => ("torque", v, None::<f64>).into_pyobject(py)?,
                Op::Speed(v) => ("speed", v, None::<f64>).into_pyobject(py)?,
                Op::Load(v, e) => ("load", v, e).into_pyobject(py)?,
            };
            ops.append(t)?;
        }
        let o = self.overrides;
        let args = (self.path.display().to_string(), o.duration_s, o.speed, o.torque, self.decimate, ops);
        Ok((f, args.into_pyobject(py)?))
    }

    /// Replay `ops` (as `__reduce__` gives them) on this fresh run.
    fn _replay(&mut self, py: Python<'_>, ops: Vec<(String, f64, Option<f64>)>) -> PyResult<()> {
        for (kind, v, e) in ops {
            let op = match kind.as_str() {
                "periods" => Op::Periods(v as usize),
                "torque" => Op::Torque(v),
                "speed" => Op::Speed(v),
                "load" => Op::Load(v, e),
                other => return Err(PyTypeError::new_err(format!("_replay: unknown operation {other:?}"))),
            };
            self.op(py, "unpickle", op)?;
        }
        Ok(())
    }

    fn __repr__(&mut self) -> String {
        let t = self.run.get_mut().map(|r| r.state().time_s).unwrap_or(f64::NAN);
        format!("vrdrive.Run({:?} at {t} s)", self.path.display().to_string())
    }
}

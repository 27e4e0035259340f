//! Motors: `load_motor`, `Motor.info()` (`vrd info --json`, both from `vr_drive::commands::info`),
//! and `profile` (the keys of `vrd profile --json`, with the profile CSV's columns as numpy arrays).

use std::path::{Path, PathBuf};

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use vr_drive::commands::design_speed;
use vr_drive::commands::info::{info_json, motor_info};
use vr_drive::control::design::{DesignPoint, Strategy};
use vr_drive::core::{MagneticModel, Magnetics, Motor as CoreMotor};
use vr_drive::figures::design_signed_with_figures;

use crate::{guard, json_to_py, to_dict};

/// Load a motor file as `vrd` loads it, with `vrd`'s message on error (the file name, and line and
/// column for a syntax error).
pub(crate) fn load_core_motor(path: &Path) -> Result<CoreMotor<Magnetics>, String> {
    vr_drive::commands::load_motor(path).map_err(|e| e.to_string())
}

/// A motor (any file `vrd` reads: separable, flux map, psi model, linear). Made by
/// `vrdrive.load_motor(path)`; it pickles (by its path, loaded again where it lands).
#[pyclass(module = "vrdrive._vrdrive", frozen)]
pub struct Motor {
    pub(crate) path: PathBuf,
    pub(crate) motor: CoreMotor<Magnetics>,
}

/// Load and validate a motor file (RON), as `vrd` does; raises `VrdError` with `vrd`'s message.
#[pyfunction]
pub fn load_motor(py: Python<'_>, path: PathBuf) -> PyResult<Motor> {
    let p = path.clone();
    let motor = py.detach(|| guard("load_motor", || load_core_motor(&p)))?;
    Ok(Motor { path, motor })
}

#[pymethods]
impl Motor {
    /// The derived figures of `vrd info --json` as a dict (the same keys and values).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let j = py.detach(|| guard("info", || Ok(info_json(&motor_info(&self.motor), &self.path))))?;
        Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
    }
    /// The motor's name.
    #[getter]
    fn name(&self) -> String {
        self.motor.name().to_string()
    }
    /// The file it was loaded from.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }
    /// Phases.
    #[getter]
    fn phases(&self) -> usize {
        self.motor.n_phases()
    }
    /// The warnings loading it gave (what `vrd` prints as `warning: ...`).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.motor.warnings().to_vec()
    }
    /// The phase current `i(x, Phi)` (A) of phase-local position `x` (rad or m) and flux (Wb).
    fn current(&self, x: f64, flux_wb: f64) -> f64 {
        self.motor.magnetics().current(x, flux_wb)
    }
    /// The phase torque `T(x, Phi)` (N·m or N).
    fn torque(&self, x: f64, flux_wb: f64) -> f64 {
        self.motor.magnetics().torque(x, flux_wb)
    }
    /// Phase `j`'s own position at the motor position `x` (rad or m).
    fn phase_position(&self, x: f64, j: usize) -> f64 {
        self.motor.phase_position(x, j)
    }
    fn __repr__(&self) -> String {
        format!("vrdrive.Motor({:?}: {})", self.path.display().to_string(), self.motor.name())
    }
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let f = py.import("vrdrive._pickle")?.getattr("_motor")?;
        Ok((f, PyTuple::new(py, [self.path.display().to_string()])?))
    }
}

/// A torque-sharing flux profile, as `vrd profile MOTOR --strategy S --torque T [--speed W]
/// --samples N [--bus-voltage V] --json`: that dict (its keys and `inputs`), and the profile CSV's
/// columns `position`, `flux_wb`, `current_a` (phase 0) as numpy arrays.
#[pyfunction]
#[pyo3(signature = (motor, strategy = "min-voltage", torque = None, speed = None, samples = 360, bus_voltage = None))]
pub fn profile<'py>(
    py: Python<'py>,
    motor: &Bound<'py, PyAny>,
    strategy: &str,
    torque: Option<f64>,
    speed: Option<f64>,
    samples: usize,
    bus_voltage: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let torque = torque.ok_or_else(|| {
        pyo3::exceptions::PyTypeError::new_err("profile(): missing the design torque: torque=T (N·m, or N)")
    })?;
    // A motor object, or a path to a motor file.
    let owned;
    let m: &Motor = if let Ok(m) = motor.cast::<Motor>() {
        owned = m.clone().unbind();
        owned.get()
    } else if let Ok(p) = motor.extract::<PathBuf>() {
        owned = Py::new(py, load_motor(py, p)?)?;
        owned.get()
    } else {
        return Err(pyo3::exceptions::PyTypeError::new_err(format!(
            "profile(): motor must be a vrdrive.Motor or a path to a motor file, not {}",
            motor.get_type().name()?
        )));
    };
    let strategy_name = strategy.to_string();
    let (p, figures, currents) = py.detach(|| {
        guard("profile", || {
            let s = Strategy::from_cli_name(&strategy_name).map_err(|e| e.to_string())?;
            // As `vrd profile`: a strategy whose design depends on the speed needs it.
            let design_speed = design_speed(&strategy_name, speed, "profile").map_err(|e| e.to_string())?;
            let point = DesignPoint { torque, speed: design_speed, samples, bus_voltage_v: bus_voltage };
            // A negative torque as `vrd profile`: the mirrored profile of its magnitude.
            let (p, f) = design_signed_with_figures(&m.motor, s, &point, speed).map_err(|e| e.to_string())?;
            let i = p.current_a(&m.motor);
            Ok((p, f, i))
        })
    })?;
    let d = to_dict(py, &figures)?;
    let inputs = serde_json::json!({
        "motor": m.path.display().to_string(), "strategy": strategy, "torque": torque,
        "speed": speed, "samples": samples, "bus_voltage_v": bus_voltage,
    });
    d.set_item("inputs", json_to_py(py, &inputs)?)?;
    let position: Vec<f64> = (0..p.samples()).map(|n| p.position(n)).collect();
    d.set_item("position", PyArray1::from_vec(py, position))?;
    d.set_item("flux_wb", PyArray1::from_vec(py, p.flux_wb.clone()))?;
    d.set_item("current_a", PyArray1::from_vec(py, currents))?;
    Ok(d)
}

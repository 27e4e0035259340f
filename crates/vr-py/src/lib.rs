//! `vrdrive`: the Python package of vr-drive (docs/python.md, CONTRACT.md "Python package").
//!
//! A thin layer over the facade crate `vr_drive`: files load through `vr_drive::tables` as `vrd`
//! loads them, and `vr_drive::commands` checks the options of `info`, `identify` and `simulate`
//! and makes their JSON for both (so the dicts are those of `vrd ... --json`, figures of the same
//! structs through the same serializer), and every error is the message `vrd` prints, raised as
//! `vrdrive.VrdError` (a `ValueError`). Long runs release the interpreter (`Python::detach`). A panic inside Rust is
//! caught and becomes a `VrdError` too: Python never crashes on user input.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

mod env;
mod ident;
mod info;
mod sim;

pyo3::create_exception!(
    vrdrive._vrdrive,
    VrdError,
    PyValueError,
    "An error of vr-drive: the message `vrd` prints for the same input (a ValueError)."
);

/// A `VrdError` with `msg`.
pub(crate) fn vrd_err(msg: impl std::fmt::Display) -> PyErr {
    VrdError::new_err(msg.to_string())
}

/// Run `f`, a panic inside it becoming a `VrdError` that says so (no panic is expected anywhere).
pub(crate) fn guard<T>(what: &str, f: impl FnOnce() -> Result<T, String>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(m)) => Err(vrd_err(m)),
        Err(p) => {
            let m = p
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| p.downcast_ref::<&str>().copied())
                .unwrap_or("(no message)");
            Err(vrd_err(format!("{what}: internal error (a panic inside vr-drive, please report it): {m}")))
        }
    }
}

/// A JSON value as the Python object `json.loads` would give (a dict, list, float, int, str, None).
pub(crate) fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json_to_py(py, x)?)?;
            }
            l.into_any()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A serializable figure struct as a Python dict, through the same serializer `vrd --json` uses.
pub(crate) fn to_dict<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyDict>> {
    let j = serde_json::to_value(v).map_err(vrd_err)?;
    Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
}

/// A panic inside a guarded call, for the test that checks it becomes a `VrdError` (no call of the
/// package is expected to panic, so nothing else can show it).
#[pyfunction]
fn _panic_inside_rust() -> PyResult<()> {
    guard("_panic_inside_rust", || -> Result<(), String> { panic!("a deliberate panic") })
}

/// The compiled core of the `vrdrive` package (the package re-exports it; use `vrdrive`).
#[pymodule]
fn _vrdrive(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("VrdError", m.py().get_type::<VrdError>())?;
    m.add_class::<info::Motor>()?;
    m.add_class::<sim::Drive>()?;
    m.add_class::<sim::Run>()?;
    m.add_class::<env::EnvCore>()?;
    m.add_function(wrap_pyfunction!(info::load_motor, m)?)?;
    m.add_function(wrap_pyfunction!(info::profile, m)?)?;
    m.add_function(wrap_pyfunction!(sim::load_drive, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_file, m)?)?;
    m.add_function(wrap_pyfunction!(ident::identify, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_inside_rust, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

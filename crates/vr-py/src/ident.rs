//! `identify`: fit a motor from locked-rotor measurements, as `vrd identify ... --json`: both call
//! `vr_drive::commands::identify` (the same option and CSV checks, the same fit, the same JSON; the
//! motor file `--out` and the plots stay with `vrd`).

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use vr_drive::commands::identify::{identify as fit, IdentifyRequest};

use crate::{guard, json_to_py};

/// Fit a motor from locked-rotor measurements, as `vrd identify --json` with the same options
/// (`flux` and `torque` are the CSV files of the flux and torque experiments; `method` "a" or "b";
/// `model` "separable" or "flux-map"; exactly one of `teeth` and `pitch`). Returns that dict.
#[pyfunction]
#[pyo3(signature = (flux, torque = None, method = None, teeth = None, pitch = None, phases = 3, resistance = None,
                    harmonics = None, poly = None, model = "separable", levels = 20, flux_limit = None, strict = false))]
#[allow(clippy::too_many_arguments)]
pub fn identify<'py>(
    py: Python<'py>,
    flux: PathBuf,
    torque: Option<PathBuf>,
    method: Option<String>,
    teeth: Option<u32>,
    pitch: Option<f64>,
    phases: u32,
    resistance: Option<f64>,
    harmonics: Option<usize>,
    poly: Option<usize>,
    model: &str,
    levels: usize,
    flux_limit: Option<f64>,
    strict: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let resistance = resistance.ok_or_else(|| {
        pyo3::exceptions::PyTypeError::new_err("identify(): missing the winding resistance: resistance=R (Ω)")
    })?;
    let r = IdentifyRequest {
        flux,
        torque,
        model: model.to_string(),
        method,
        levels,
        teeth,
        pitch_m: pitch,
        phases,
        resistance_ohm: resistance,
        harmonics,
        poly,
        flux_limit_wb: flux_limit,
        strict,
    };
    let j = py.detach(|| guard("identify", || fit(&r).map(|id| id.json(&r, None)).map_err(|e| e.to_string())))?;
    Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
}

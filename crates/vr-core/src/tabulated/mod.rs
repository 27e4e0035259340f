//! A tabulated magnetic model, the way FEA or measurement data arrive: flux linkage `Phi(x, i)` over
//! a rectangular grid of position and current.
//!
//! ## The representation
//! The table is kept as it is measured, in current: `Phi(x, i)` is a bicubic Hermite patch over every
//! cell of the `(x, i)` grid, so the model passes through every tabulated flux exactly.
//! - In current, the slopes `∂Phi/∂i` are three-point (non-uniform) derivatives limited after
//!   Fritsch and Carlson, so every position's curve is strictly increasing.
//! - In position, the slopes `∂Phi/∂x` and `∂²Phi/∂x∂i` are those of the periodic cubic spline
//!   through the tabulated positions (C², fourth-order accurate): the torque, a position
//!   derivative, is then accurate to third order.
//! - Above the largest tabulated current, the flux goes on linearly with its last slope (C¹); such a
//!   state is outside the data, which [`crate::MagneticModel::current_limit_a`] tells a design or a drive.
//! - Every cell is proved strictly increasing in current (`proof.rs`). Where the spline between
//!   positions is not (a curve that barely rises next to ones that rise well: noise near the top
//!   current of an FEA table), the position slopes of the offending nodes are scaled down until it
//!   is, with a margin, which always ends proved (`slope_repair.rs`; docs/MODEL.md, "Flux maps"),
//!   and a warning says where and by how much.
//!
//! The model is energy-consistent by construction: the co-energy `W'(x, i) = ∫_0^i Phi dι` is
//! integrated exactly from the patches (a quartic in `i` per cell, cumulative sums kept per cell as
//! cubics in position), the torque is its position derivative at constant current,
//! `T = ∂W'/∂x|_i = -∂W/∂x|_Phi` (eq. 6), and the energy is `W = Phi i - W'`. The flux-state API
//! (`current(x, Phi)`) inverts the patch in current by a safeguarded Newton iteration on one cubic.
//!
//! ## Building one
//! [`TabulatedModel::from_table`] takes the rows of a file in SI units (the reader of the file format,
//! with its column names and units, lives with the command line), folds an odd negative-current half,
//! adds an implied 0 A row, drops a repeated end point, mirrors a half-period table, moves the
//! positions so that `x = 0` is full alignment, and refuses anything else naming the file, the line
//! and the reason.

use alloc::string::{String, ToString};
use alloc::vec;
use alloc::vec::Vec;

use crate::{CoreError, Result};

mod eval;
mod model;
mod patches;
mod proof;
#[cfg(test)]
mod reference;
mod repair;
mod slope_repair;
mod stepper;
mod table;
pub use eval::CellHint;
pub use stepper::ConstantSpeedTabulated;

/// One row of a table: position, current and a value (flux linkage in Wb, or torque in N·m / N), in
/// SI units, with the line of the file it came from (for messages).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableRow {
    /// Position (rad or m), in the table's own origin.
    pub position: f64,
    /// Current (A).
    pub current_a: f64,
    /// Flux linkage (Wb) or torque (N·m or N).
    pub value: f64,
    /// 1-based line in the source file (0 if none).
    pub line: usize,
}

/// A table read from a file: its rows in SI units, and how to convert the file's own position unit.
#[derive(Debug, Clone, PartialEq)]
pub struct TableData {
    /// Where it came from (a file name), for messages.
    pub source: String,
    /// The rows.
    pub rows: Vec<TableRow>,
    /// SI positions per unit of the file's position column (`π/180` for degrees, `1e-3` for mm).
    pub position_scale: f64,
    /// Notes from reading the file (a column picked among several, say).
    pub notes: Vec<String>,
}

/// Where full alignment is, in the table's own position origin (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Alignment {
    /// At this position.
    At(f64),
    /// Half a period from the smallest small-current inductance.
    Auto,
}

/// How the model's torque compares with a torque table of the FEA tool (`torque_file`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TorqueCheck {
    /// Points compared (rows within the table's current range).
    pub points: usize,
    /// RMS difference, percent of the largest tabulated torque.
    pub rms_percent: f64,
    /// Largest difference, percent of the largest tabulated torque.
    pub max_percent: f64,
    /// True when the tool's torque had the opposite sign convention (compared negated).
    pub sign_flipped: bool,
}

/// Positions merged as one when closer than this fraction of the span.
const MERGE: f64 = 1e-9;

/// The tabulated model. Build it with [`TabulatedModel::from_table`].
#[derive(Debug, Clone, PartialEq)]
pub struct TabulatedModel {
    k: f64,
    nx: usize,
    ni: usize,
    /// θ = k x of node 0, and 1 / (θ spacing).
    theta0: f64,
    inv_htheta: f64,
    /// 1 / nx.
    inv_nx: f64,
    /// k / hθ: d/dx from d/ds.
    dsdx: f64,
    currents: Vec<f64>,
    /// `1 / ΔI` when the currents are equally spaced (`I_b = b ΔI` to 1e-12 of the top), else 0: the
    /// cell holding a current is then found by one product instead of a search.
    inv_di: f64,
    /// Per cell `(a, b)` (index `a * (ni - 1) + b`): 16 coefficients `C[m][n]` of `Phi = Σ C s^m t^n`
    /// (row-major), 4 of the cumulative co-energy below the cell, `Σ c_m s^m`, the torque's own 15,
    /// and the cell's first current and span ([`patches::Cell`]).
    cells: Vec<patches::Cell>,
    /// Tabulated flux per node `(a, b)`, `a * ni + b`.
    nodes: Vec<f64>,
    /// Per node `a`, `NBINS` flux bins: the highest current index whose node flux is at most the
    /// bin's lower edge.
    bins: Vec<u16>,
    nbins: usize,
    inv_bin: f64,
    min_top_flux: f64,
    max_top_flux: f64,
    warnings: Vec<String>,
    torque_check: Option<TorqueCheck>,
}

fn table_err(source: &str, line: usize, reason: impl Into<String>) -> CoreError {
    CoreError::Table { file: source.to_string(), line, reason: reason.into() }
}

impl TabulatedModel {
    /// Build the model from a flux-linkage table over one tooth period `period` (rad or m), full
    /// alignment at `alignment` (in the table's origin, SI units); `torque` is an optional torque
    /// table of the same tool, compared with the model's own torque ([`TabulatedModel::torque_check`]).
    pub fn from_table(flux: &TableData, period: f64, alignment: Alignment, torque: Option<&TableData>) -> Result<Self> {
        let source = flux.source.as_str();
        let table::Prepared { positions, currents, values, lines, aligned, warnings } =
            table::prepare(flux, period, alignment)?;
        let (nx, ni) = (positions.len(), currents.len());
        let k = 2.0 * core::f64::consts::PI / period;
        let htheta = 2.0 * core::f64::consts::PI / nx as f64;
        let theta0 = k * (positions[0] - aligned);
        let spline = patches::spline_slopes(&values, &currents, htheta);
        let cells = patches::cells(&values, &currents, htheta, k / htheta, &spline);
        let nodes: Vec<f64> = values.iter().flatten().copied().collect();
        let min_top_flux = values.iter().map(|c| c[ni - 1]).fold(f64::INFINITY, f64::min);
        let max_top_flux = values.iter().map(|c| c[ni - 1]).fold(0.0, f64::max);
        let nbins = (4 * ni).clamp(16, 2048);
        let inv_bin = nbins as f64 / max_top_flux;
        let mut bins = vec![0u16; nx * nbins];
        for a in 0..nx {
            let col = &values[a];
            for q in 0..nbins {
                let lo = q as f64 / inv_bin;
                let b = col.partition_point(|v| *v <= lo).saturating_sub(1).min(ni - 2);
                bins[a * nbins + q] = b as u16;
            }
        }
        let di = currents[ni - 1] / (ni - 1) as f64;
        let uniform = currents.iter().enumerate().all(|(b, c)| (c - b as f64 * di).abs() <= 1e-12 * currents[ni - 1]);
        let mut model = TabulatedModel {
            k,
            nx,
            ni,
            theta0,
            inv_htheta: 1.0 / htheta,
            inv_nx: 1.0 / nx as f64,
            dsdx: k / htheta,
            currents,
            inv_di: if uniform { 1.0 / di } else { 0.0 },
            cells,
            nodes,
            bins,
            nbins,
            inv_bin,
            min_top_flux,
            max_top_flux,
            warnings,
            torque_check: None,
        };
        // Where the spline is not proved increasing in current between positions (with a margin),
        // the position slopes of the offending nodes are scaled down until it is (slope_repair.rs,
        // which always ends proved); then the proof of every cell, which refuses what is not.
        let describe =
            slope_repair::Describe { positions: &positions, position_scale: flux.position_scale, lines: &lines };
        // (A cell that not even the last resort proves with the margin, a curve step rising by no
        // more than rounding shows, keeps the spline, and the proof below decides.)
        let repair = slope_repair::prove_increasing(
            &values,
            &model.currents,
            htheta,
            k / htheta,
            &spline,
            &model.cells,
            &describe,
        );
        if let Ok(Some(repaired)) = repair {
            model.cells = patches::cells(&values, &model.currents, htheta, k / htheta, &repaired.slopes);
            model.warnings.push(repaired.note);
        }
        model.check_increasing(source, &positions, aligned, &lines)?;
        if let Some(t) = torque {
            model.torque_check = Some(model.compare_torque(t, aligned, period)?);
        }
        Ok(model)
    }
}

#[cfg(test)]
pub(crate) mod testdata {
    //! Synthetic tables shared by the tests of this module.
    use super::*;

    pub fn data(rows: Vec<TableRow>) -> TableData {
        TableData { source: "test.csv".into(), rows, position_scale: 1.0, notes: Vec::new() }
    }

    /// A saturating 8/6-like flux map: `Phi = L_u i + w(x) a (1 - exp(-b i))`.
    pub fn rows(nx: usize, ni: usize, end_point: bool) -> Vec<TableRow> {
        let period = 2.0 * core::f64::consts::PI / 6.0;
        let mut out = Vec::new();
        let last = if end_point { nx + 1 } else { nx };
        for a in 0..last {
            let x = period * a as f64 / nx as f64;
            let w = 0.5 * (1.0 + (6.0 * x).cos());
            for b in 0..ni {
                let i = 20.0 * b as f64 / (ni - 1) as f64;
                out.push(TableRow {
                    position: x,
                    current_a: i,
                    value: 0.008 * i + w * 0.35 * (1.0 - (-i * 0.3).exp()),
                    line: out.len() + 2,
                });
            }
        }
        out
    }

    pub const P6: f64 = 2.0 * core::f64::consts::PI / 6.0;
}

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
//!   state is outside the data, which [`MagneticModel::current_limit_a`] tells a design or a drive.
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

use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec;
use alloc::vec::Vec;

use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::separable::TorqueCoefficient;
use crate::{CoreError, Result};

mod stepper;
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
    /// Per cell `(a, b)` (index `a * (ni - 1) + b`): 16 coefficients `C[m][n]` of `Phi = Σ C s^m t^n`
    /// (row-major) and 4 of the cumulative co-energy below the cell, `Σ c_m s^m`.
    cells: Vec<[f64; 20]>,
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

/// Slopes of the periodic cubic spline through `y` at uniform spacing `h`:
/// `m_{a-1} + 4 m_a + m_{a+1} = 3 (y_{a+1} - y_{a-1}) / h`, solved with the closed-form inverse of
/// the circulant matrix (entries `(λ^j + λ^{n-j}) / ((1 - λ^n) 2√3)`, `λ = √3 - 2`).
pub(crate) fn periodic_spline_slopes(y: &[f64], h: f64) -> Vec<f64> {
    let n = y.len();
    let r: Vec<f64> = (0..n).map(|a| 3.0 * (y[(a + 1) % n] - y[(a + n - 1) % n]) / h).collect();
    let lambda = 3f64.sqrt() - 2.0;
    let big = lambda.powi(n as i32);
    let norm = 1.0 / ((1.0 - big) * 2.0 * 3f64.sqrt());
    let terms: Vec<(usize, f64)> = (0..n)
        .map(|j| (j, norm * (lambda.powi(j as i32) + lambda.powi((n - j) as i32))))
        .filter(|(_, c)| c.abs() > 1e-19)
        .collect();
    (0..n).map(|a| terms.iter().map(|(j, c)| c * r[(a + j) % n]).sum()).collect()
}

/// Slopes of a strictly increasing sequence (non-uniform `x`): the three-point derivative, limited
/// after Fritsch and Carlson so that every Hermite piece is strictly increasing.
fn monotone_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let hs: Vec<f64> = (0..n - 1).map(|i| x[i + 1] - x[i]).collect();
    let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / hs[i]).collect();
    let mut m = vec![0.0; n];
    if n == 2 {
        return vec![d[0]; 2];
    }
    for i in 1..n - 1 {
        m[i] = (hs[i] * d[i - 1] + hs[i - 1] * d[i]) / (hs[i - 1] + hs[i]);
    }
    m[0] = ((2.0 * hs[0] + hs[1]) * d[0] - hs[0] * d[1]) / (hs[0] + hs[1]);
    let (a, b) = (hs[n - 2], hs[n - 3]);
    m[n - 1] = ((2.0 * a + b) * d[n - 2] - a * d[n - 3]) / (a + b);
    // Keep every slope positive and within Fritsch-Carlson's region (α² + β² <= 9).
    for i in 0..n {
        let lo = if i == 0 {
            d[0]
        } else if i == n - 1 {
            d[n - 2]
        } else {
            d[i - 1].min(d[i])
        };
        m[i] = m[i].max(1e-3 * lo);
    }
    for i in 0..n - 1 {
        let (a, b) = (m[i] / d[i], m[i + 1] / d[i]);
        let s = a * a + b * b;
        if s > 9.0 {
            let t = 3.0 / s.sqrt();
            m[i] = t * a * d[i];
            m[i + 1] = t * b * d[i];
        }
    }
    m
}

/// Monomial coefficients of the cubic Hermite on `[0, 1]` from `[p0, m0, p1, m1]` (slopes scaled).
const HERMITE: [[f64; 4]; 4] =
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-3.0, -2.0, 3.0, -1.0], [2.0, 1.0, -2.0, 1.0]];

/// Distinct sorted values, merged within `tol`.
fn distinct(mut v: Vec<f64>, tol: f64) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    let mut out: Vec<f64> = Vec::with_capacity(v.len());
    for x in v {
        match out.last() {
            Some(l) if (x - l).abs() <= tol => {}
            _ => out.push(x),
        }
    }
    out
}

fn index_of(sorted: &[f64], x: f64, tol: f64) -> Option<usize> {
    let k = sorted.partition_point(|v| *v < x - tol);
    (k < sorted.len() && (sorted[k] - x).abs() <= tol).then_some(k)
}

/// The rectangular grid of a table: positions, currents and values (`grid[a][b]`), and the line of
/// each node.
struct Grid {
    positions: Vec<f64>,
    currents: Vec<f64>,
    values: Vec<Vec<f64>>,
    lines: Vec<Vec<usize>>,
}

fn rectangular(source: &str, rows: &[TableRow], what: &str) -> Result<Grid> {
    if rows.is_empty() {
        return Err(table_err(source, 0, format!("no {what} rows")));
    }
    for r in rows {
        if !(r.position.is_finite() && r.current_a.is_finite() && r.value.is_finite()) {
            return Err(table_err(source, r.line, "a number is not finite"));
        }
    }
    let pspan = rows.iter().map(|r| r.position.abs()).fold(0.0, f64::max).max(1e-300);
    let ispan = rows.iter().map(|r| r.current_a.abs()).fold(0.0, f64::max).max(1e-300);
    let (ptol, itol) = (MERGE * pspan.max(1.0), MERGE * ispan);
    let positions = distinct(rows.iter().map(|r| r.position).collect(), ptol);
    let currents = distinct(rows.iter().map(|r| r.current_a).collect(), itol);
    let (nx, ni) = (positions.len(), currents.len());
    let mut values = vec![vec![f64::NAN; ni]; nx];
    let mut lines = vec![vec![0usize; ni]; nx];
    for r in rows {
        let a = index_of(&positions, r.position, ptol).unwrap_or(0);
        let b = index_of(&currents, r.current_a, itol).unwrap_or(0);
        if !values[a][b].is_nan() {
            return Err(table_err(
                source,
                r.line,
                format!(
                    "a second row for position {} and current {} A (first at line {})",
                    r.position, r.current_a, lines[a][b]
                ),
            ));
        }
        values[a][b] = r.value;
        lines[a][b] = r.line;
    }
    for a in 0..nx {
        for b in 0..ni {
            if values[a][b].is_nan() {
                let line = lines[a].iter().copied().find(|l| *l > 0).unwrap_or(0);
                return Err(table_err(
                    source,
                    line,
                    format!(
                        "the grid is not rectangular: position {} has no row for current {} A (every position \
                         needs the same currents; the table has {nx} positions and {ni} currents)",
                        positions[a], currents[b]
                    ),
                ));
            }
        }
    }
    Ok(Grid { positions, currents, values, lines })
}

impl Grid {
    /// Fold an odd negative-current half onto the positive one (refused when it is not odd).
    fn fold_negative_half(&mut self, source: &str) -> Result<()> {
        let g = self;
        let scale = g.values.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        let itol = MERGE * g.currents.iter().map(|c| c.abs()).fold(0.0, f64::max);
        for (bn, c) in g.currents.iter().enumerate().filter(|(_, c)| **c < 0.0) {
            let Some(bp) = index_of(&g.currents, -c, itol) else {
                return Err(table_err(
                    source,
                    g.lines[0][bn],
                    format!(
                        "current {c} A has no positive counterpart {} A: a negative half must mirror the positive one",
                        -c
                    ),
                ));
            };
            for a in 0..g.positions.len() {
                let (vn, vp) = (g.values[a][bn], g.values[a][bp]);
                if (vn + vp).abs() > 1e-3 * scale {
                    return Err(table_err(
                        source,
                        g.lines[a][bn],
                        format!(
                            "the negative-current half is not the odd mirror of the positive one: flux {vn} Wb \
                                 at {c} A against {vp} Wb at {} A (position {})",
                            -c, g.positions[a]
                        ),
                    ));
                }
            }
        }
        let first = g.currents.partition_point(|c| *c < -itol);
        g.currents.drain(..first);
        for a in 0..g.positions.len() {
            g.values[a].drain(..first);
            g.lines[a].drain(..first);
        }
        Ok(())
    }

    /// Make the first current 0 A with zero flux: an existing 0 A row must carry no flux (no
    /// hysteresis); a missing one is added. True when it was added.
    fn add_zero_row(&mut self, source: &str) -> Result<bool> {
        let g = self;
        let (nx, ni0) = (g.positions.len(), g.currents.len());
        let top_scale = g.values.iter().map(|c| c[ni0 - 1].abs()).fold(0.0, f64::max);
        if g.currents[0] == 0.0 || g.currents[0].abs() <= MERGE * g.currents[ni0 - 1] {
            for a in 0..nx {
                if g.values[a][0].abs() > 1e-6 * top_scale {
                    return Err(table_err(
                        source,
                        g.lines[a][0],
                        format!(
                            "the flux at 0 A is {} Wb at position {}: the model is hysteresis-free, so it must be 0",
                            g.values[a][0], g.positions[a]
                        ),
                    ));
                }
                g.values[a][0] = 0.0;
            }
            g.currents[0] = 0.0;
        } else {
            g.currents.insert(0, 0.0);
            for a in 0..nx {
                g.values[a].insert(0, 0.0);
                g.lines[a].insert(0, 0);
            }
            return Ok(true);
        }
        Ok(false)
    }
}

impl TabulatedModel {
    /// Build the model from a flux-linkage table over one tooth period `period` (rad or m), full
    /// alignment at `alignment` (in the table's origin, SI units); `torque` is an optional torque
    /// table of the same tool, compared with the model's own torque ([`TabulatedModel::torque_check`]).
    pub fn from_table(flux: &TableData, period: f64, alignment: Alignment, torque: Option<&TableData>) -> Result<Self> {
        let source = flux.source.as_str();
        if !(period.is_finite() && period > 0.0) {
            return Err(CoreError::out_of_range("period", period, "a positive tooth period"));
        }
        let mut warnings: Vec<String> = flux.notes.clone();
        let mut g = rectangular(source, &flux.rows, "flux")?;
        // An odd negative-current half is folded.
        if g.currents[0] < 0.0 {
            g.fold_negative_half(source)?;
            warnings.push("folded the negative-current half (the odd mirror of the positive one)".into());
        }
        let (nx, ni0) = (g.positions.len(), g.currents.len());
        if nx < 3 || ni0 < 2 {
            return Err(table_err(
                source,
                0,
                format!("{nx} positions x {ni0} currents: need at least 3 positions and 2 non-zero currents"),
            ));
        }
        // The 0 A row: optional, zero flux.
        if g.add_zero_row(source)? {
            warnings.push("no 0 A row: zero flux at 0 A implied".into());
        }
        let ni = g.currents.len();
        if ni < 3 {
            return Err(table_err(source, 0, "need at least 2 non-zero currents"));
        }
        for a in 0..nx {
            for b in 1..ni {
                if !(g.values[a][b] > g.values[a][b - 1]) {
                    return Err(table_err(
                        source,
                        g.lines[a][b],
                        format!(
                            "flux not increasing in current at position {}: {} Wb at {} A after {} Wb at {} A",
                            g.positions[a],
                            g.values[a][b],
                            g.currents[b],
                            g.values[a][b - 1],
                            g.currents[b - 1]
                        ),
                    ));
                }
            }
        }
        // Equal spacing.
        let spacing = (g.positions[nx - 1] - g.positions[0]) / (nx - 1) as f64;
        let (mut worst, mut worst_a) = (0.0, 0);
        for (a, p) in g.positions.iter().enumerate() {
            let dev = (p - (g.positions[0] + a as f64 * spacing)).abs();
            if dev > worst {
                worst = dev;
                worst_a = a;
            }
        }
        if worst > 2e-3 * spacing {
            return Err(table_err(
                source,
                g.lines[worst_a][1],
                format!(
                    "positions are not equally spaced: {} is {worst:.3e} off the grid of {nx} positions at spacing \
                     {spacing} (from {} to {})",
                    g.positions[worst_a],
                    g.positions[0],
                    g.positions[nx - 1]
                ),
            ));
        }
        let covers = |span: f64, target: f64| (span - target).abs() <= 1e-3 * spacing.max(1e-300) + 1e-9 * target;
        let span = g.positions[nx - 1] - g.positions[0];
        enum Cover {
            Full,
            FullWithEnd,
            Half,
        }
        let cover = if covers(span + spacing, period) {
            Cover::Full
        } else if covers(span, period) {
            Cover::FullWithEnd
        } else if covers(span, 0.5 * period) {
            Cover::Half
        } else {
            return Err(table_err(
                source,
                g.lines[nx - 1][1],
                format!(
                    "the {nx} positions from {} to {} (spacing {spacing}) cover neither one tooth period ({period}, \
                     with or without the end point) nor half of one starting at alignment; positions are in the \
                     unit of the column name (deg, rad, mm or m)",
                    g.positions[0],
                    g.positions[nx - 1]
                ),
            ));
        };
        let small_l = |col: &[f64]| col[1] / g.currents[1];
        let mut values = g.values;
        let mut lines = g.lines;
        let mut positions = g.positions;
        let aligned = match cover {
            Cover::FullWithEnd => {
                let (first, last) = (&values[0], &values[nx - 1]);
                let (mut dmax, mut b_worst) = (0.0, 0);
                for b in 0..ni {
                    let d = (first[b] - last[b]).abs();
                    if d > dmax {
                        dmax = d;
                        b_worst = b;
                    }
                }
                let scale = first[ni - 1].abs();
                if dmax > 0.05 * scale {
                    return Err(table_err(
                        source,
                        lines[nx - 1][b_worst],
                        format!(
                            "the last position {} is one period after the first, but its flux differs by {dmax} Wb \
                             ({:.1} % of the first position's largest flux; at most 5 % is taken as a repeated end \
                             point): check the positions and the period",
                            positions[nx - 1],
                            100.0 * dmax / scale
                        ),
                    ));
                }
                // The same flux to the table's own precision is a plain repeat: dropped silently.
                if dmax > 1e-9 * scale {
                    warnings.push(format!(
                        "dropped the repeated end point at position {} (table units; largest flux difference from \
                         the first position {dmax:.3e} Wb, {:.3} %)",
                        positions[nx - 1] / flux.position_scale,
                        100.0 * dmax / scale
                    ));
                }
                values.pop();
                lines.pop();
                positions.pop();
                resolve_alignment(alignment, &positions, spacing, |a| small_l(&values[a]))
            }
            Cover::Full => resolve_alignment(alignment, &positions, spacing, |a| small_l(&values[a])),
            Cover::Half => {
                let at_first = match alignment {
                    Alignment::Auto => small_l(&values[0]) >= small_l(&values[nx - 1]),
                    Alignment::At(p) => {
                        let near = |q: f64| {
                            let d = (q - p).rem_euclid(period);
                            d.min(period - d) <= 1e-3 * spacing
                        };
                        if near(positions[0]) {
                            true
                        } else if near(positions[nx - 1]) {
                            false
                        } else {
                            return Err(table_err(
                                source,
                                lines[0][1],
                                format!(
                                    "a half-period table (positions {} to {}) must start or end at full alignment; \
                                     aligned_at is {p}: set aligned_at to the aligned end, or Auto",
                                    positions[0],
                                    positions[nx - 1]
                                ),
                            ));
                        }
                    }
                };
                // Mirror about either end (both ends are symmetry positions): full[a] = half[2m - a].
                let m = nx - 1;
                for a in m + 1..2 * m {
                    values.push(values[2 * m - a].clone());
                    lines.push(lines[2 * m - a].clone());
                    positions.push(positions[0] + a as f64 * spacing);
                }
                warnings.push(format!("half-period table mirrored about alignment ({nx} positions to {})", 2 * m));
                if at_first {
                    positions[0]
                } else {
                    positions[m]
                }
            }
        };
        let nx = positions.len();
        if nx < 4 {
            return Err(table_err(source, 0, format!("{nx} positions over a period: need at least 4")));
        }
        if nx > u16::MAX as usize || ni > u16::MAX as usize {
            return Err(table_err(source, 0, format!("{nx} x {ni} nodes: at most 65535 on each axis")));
        }
        let k = 2.0 * core::f64::consts::PI / period;
        let htheta = 2.0 * core::f64::consts::PI / nx as f64;
        let theta0 = k * (positions[0] - aligned);
        let currents = g.currents;
        // Slopes: in current (monotone), in θ (periodic spline), and the cross slope.
        let fi: Vec<Vec<f64>> = values.iter().map(|col| monotone_slopes(&currents, col)).collect();
        let mut fx = vec![vec![0.0; ni]; nx];
        let mut fxi = vec![vec![0.0; ni]; nx];
        for b in 0..ni {
            let col: Vec<f64> = (0..nx).map(|a| values[a][b]).collect();
            let sl: Vec<f64> = (0..nx).map(|a| fi[a][b]).collect();
            for (a, (v, w)) in
                periodic_spline_slopes(&col, htheta).into_iter().zip(periodic_spline_slopes(&sl, htheta)).enumerate()
            {
                fx[a][b] = v;
                fxi[a][b] = w;
            }
        }
        let mut cells = Vec::with_capacity(nx * (ni - 1));
        for a in 0..nx {
            let a1 = (a + 1) % nx;
            let mut cum = [0.0f64; 4];
            for b in 0..ni - 1 {
                let hi = currents[b + 1] - currents[b];
                let node = |aa: usize, d: usize| -> [f64; 4] {
                    // [value, s-slope] x [value at b, t-slope at b, value at b+1, t-slope at b+1]
                    if d == 0 {
                        [values[aa][b], hi * fi[aa][b], values[aa][b + 1], hi * fi[aa][b + 1]]
                    } else {
                        [
                            htheta * fx[aa][b],
                            htheta * hi * fxi[aa][b],
                            htheta * fx[aa][b + 1],
                            htheta * hi * fxi[aa][b + 1],
                        ]
                    }
                };
                let gm = [node(a, 0), node(a, 1), node(a1, 0), node(a1, 1)];
                // C = H G Hᵀ.
                let mut hg = [[0.0; 4]; 4];
                for (r, row) in hg.iter_mut().enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        *v = (0..4).map(|q| HERMITE[r][q] * gm[q][c]).sum();
                    }
                }
                let mut cell = [0.0; 20];
                for m in 0..4 {
                    for n in 0..4 {
                        cell[4 * m + n] = (0..4).map(|q| hg[m][q] * HERMITE[n][q]).sum();
                    }
                }
                cell[16..20].copy_from_slice(&cum);
                for (m, c) in cum.iter_mut().enumerate() {
                    *c += hi * (0..4).map(|n| cell[4 * m + n] / (n + 1) as f64).sum::<f64>();
                }
                cells.push(cell);
            }
        }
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
        let mut model = TabulatedModel {
            k,
            nx,
            ni,
            theta0,
            inv_htheta: 1.0 / htheta,
            inv_nx: 1.0 / nx as f64,
            dsdx: k / htheta,
            currents,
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
        model.check_increasing(source, &positions, aligned, &lines)?;
        if let Some(t) = torque {
            model.torque_check = Some(model.compare_torque(t, aligned, period)?);
        }
        Ok(model)
    }

    /// Refuse a table whose interpolant is not strictly increasing in current between the nodes.
    /// Every cell's flux strictly increasing in current, proved: `∂Phi/∂t` of a cell is a polynomial
    /// of degree 3 in `s` and 2 in `t`, positive on the cell when all its Bernstein coefficients are
    /// (their convex hull holds it); where they are not, the cell is split in four, down to 1/256 of
    /// it; a non-positive value at a corner of a piece, or a piece of 1/256 still not proved, is a
    /// refusal.
    fn check_increasing(&self, source: &str, positions: &[f64], aligned: f64, lines: &[Vec<usize>]) -> Result<()> {
        for a in 0..self.nx {
            for b in 0..self.ni - 1 {
                let c = &self.cells[a * (self.ni - 1) + b];
                let mut d = [[0.0; 3]; 4];
                for (m, row) in d.iter_mut().enumerate() {
                    for (n, v) in row.iter_mut().enumerate() {
                        *v = (n + 1) as f64 * c[4 * m + n + 1];
                    }
                }
                if let Some((s, t)) = not_positive(&d, 8, 0.0, 0.0, 1.0) {
                    return Err(table_err(
                        source,
                        lines[a][b + 1],
                        format!(
                            "the interpolated flux is not increasing in current near position {} (x = {} from \
                             alignment, {:.0} % of the way to the next) at {} A: the table is too coarse or not \
                             smooth there",
                            positions[a],
                            positions[a] - aligned,
                            100.0 * s,
                            self.currents[b] + t * (self.currents[b + 1] - self.currents[b])
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn compare_torque(&self, t: &TableData, aligned: f64, period: f64) -> Result<TorqueCheck> {
        let i_max = self.currents[self.ni - 1];
        let mut pairs = Vec::new();
        for r in &t.rows {
            if !(r.position.is_finite() && r.current_a.is_finite() && r.value.is_finite()) {
                return Err(table_err(&t.source, r.line, "a number is not finite"));
            }
            if r.current_a.abs() <= i_max * (1.0 + 1e-9) {
                let x = (r.position - aligned).rem_euclid(period);
                pairs.push((self.torque_at_current(x, r.current_a.abs()), r.value));
            }
        }
        if pairs.is_empty() {
            return Err(table_err(
                &t.source,
                0,
                format!("no torque rows within the flux map's currents (up to {i_max} A)"),
            ));
        }
        let scale = pairs.iter().map(|p| p.1.abs()).fold(0.0, f64::max).max(1e-300);
        let stats = |sign: f64| {
            let (mut s2, mut mx) = (0.0, 0.0f64);
            for (m, v) in &pairs {
                let d = m - sign * v;
                s2 += d * d;
                mx = mx.max(d.abs());
            }
            ((s2 / pairs.len() as f64).sqrt(), mx)
        };
        let (plus, minus) = (stats(1.0), stats(-1.0));
        let (sign_flipped, (rms, mx)) = if minus.0 < plus.0 { (true, minus) } else { (false, plus) };
        Ok(TorqueCheck {
            points: pairs.len(),
            rms_percent: 100.0 * rms / scale,
            max_percent: 100.0 * mx / scale,
            sign_flipped,
        })
    }

    /// What building the model noted (end point dropped, table mirrored, half folded, ...).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// The comparison with the tool's own torque table, if one was given.
    pub fn torque_check(&self) -> Option<&TorqueCheck> {
        self.torque_check.as_ref()
    }
    /// Positions and currents of the grid (after folding, mirroring and the implied 0 A row).
    pub fn grid_size(&self) -> (usize, usize) {
        (self.nx, self.ni)
    }
    /// The tabulated currents (A), from 0.
    pub fn table_currents(&self) -> &[f64] {
        &self.currents
    }
    /// Model position (from alignment) of grid node `a`.
    pub fn node_position(&self, a: usize) -> f64 {
        (self.theta0 + a as f64 / self.inv_htheta) / self.k
    }
    /// The tabulated flux (Wb) at node `a` (position) and `b` (current).
    pub fn node_flux(&self, a: usize, b: usize) -> f64 {
        self.nodes[a * self.ni + b]
    }
    /// The smallest flux the top current reaches over positions (Wb): up to it, every position is
    /// inside the data.
    pub fn max_table_flux(&self) -> f64 {
        self.min_top_flux
    }
    /// The largest flux of the table (Wb), at alignment and the top current.
    pub fn peak_table_flux(&self) -> f64 {
        self.max_top_flux
    }

    /// Cell along position: index `a` and fraction `s`.
    #[inline]
    fn locate_x(&self, x: f64) -> (usize, f64) {
        let u = (self.k * x - self.theta0) * self.inv_htheta;
        let n = self.nx as f64;
        // u / n as a product: the nodes cover 2π exactly, so 1 / n is hθ / 2π.
        let w = u - crate::math::floor_fast(u * self.inv_nx) * n;
        let a = (w as usize).min(self.nx - 1);
        (a, (w - a as f64).clamp(0.0, 1.0))
    }

    /// The cell along current holding `i >= 0` at position `x` (the top cell above the table), the
    /// fraction `t` of the way through it, and the current beyond the table's top (`<= 0` inside).
    #[inline]
    fn patch_at_current(&self, x: f64, i: f64) -> (Patch, f64, f64) {
        let (a, s) = self.locate_x(x);
        let top = self.ni - 1;
        let b = (self.currents.partition_point(|c| *c <= i).max(1) - 1).min(top - 1);
        let hi = self.currents[b + 1] - self.currents[b];
        (Patch::new(&self.cells[a * top + b], s, hi), (i - self.currents[b]) / hi, i - self.currents[top])
    }

    /// Torque (co-energy derivative) at position `x` and current `i`, without inversion.
    pub fn torque_at_current(&self, x: f64, i: f64) -> f64 {
        let (patch, t, beyond) = self.patch_at_current(x, i.abs());
        let wco_s = if beyond <= 0.0 { patch.coenergy(t).1 } else { patch.beyond(beyond).3 };
        wco_s * self.dsdx
    }

    /// `(i, ∂i/∂Phi, W, T)` at `(x, Phi)`.
    #[inline]
    pub fn evaluate(&self, x: f64, phi: f64) -> (f64, f64, f64, f64) {
        let (a, s) = self.locate_x(x);
        let f = phi.abs();
        let top = self.ni - 1;
        let q = ((f * self.inv_bin) as usize).min(self.nbins - 1);
        let a_near = if s < 0.5 { a } else { (a + 1) % self.nx };
        let mut b = self.bins[a_near * self.nbins + q] as usize;
        let row = a * top;
        // Node flux at current b along this position: Σ_m C[m][0] s^m.
        let base = |b: usize| {
            let c = &self.cells[row + b];
            c[0] + s * (c[4] + s * (c[8] + s * c[12]))
        };
        while b > 0 && base(b) > f {
            b -= 1;
        }
        while b + 1 < top && base(b + 1) <= f {
            b += 1;
        }
        let hi = self.currents[b + 1] - self.currents[b];
        let patch = Patch::new(&self.cells[row + b], s, hi);
        let (i, didphi, wco, wco_s);
        if b + 1 == top && f > patch.top_flux() {
            // Beyond the largest current: linear with the last slope.
            let e = (f - patch.top_flux()) / patch.top_slope();
            let (_, l, w, w_s) = patch.beyond(e);
            i = self.currents[top] + e;
            didphi = 1.0 / l;
            (wco, wco_s) = (w, w_s);
        } else {
            let cn = &patch.cn;
            let t = solve_cubic(cn, f);
            let d = cn[1] + t * (2.0 * cn[2] + 3.0 * t * cn[3]);
            i = self.currents[b] + hi * t;
            didphi = hi / d;
            (wco, wco_s) = patch.coenergy(t);
        }
        let w = f * i - wco;
        (i.copysign(phi), didphi, w, wco_s * self.dsdx)
    }
}

/// One cell at a fixed position `s`: its cubic in `t` (`Phi = Σ cn_n t^n`), the `s`-derivatives of
/// those coefficients, the cumulative co-energy below the cell and its `s`-derivative, and the
/// cell's current span `hi`.
struct Patch {
    cn: [f64; 4],
    ds: [f64; 4],
    cum: f64,
    cumd: f64,
    hi: f64,
}

impl Patch {
    #[inline(always)]
    fn new(c: &[f64; 20], s: f64, hi: f64) -> Self {
        Patch {
            cn: column(c, s),
            ds: dcolumn(c, s),
            cum: c[16] + s * (c[17] + s * (c[18] + s * c[19])),
            cumd: c[17] + s * (2.0 * c[18] + 3.0 * s * c[19]),
            hi,
        }
    }
    /// Co-energy `W'` and `∂W'/∂s` at the fraction `t` of the cell.
    #[inline(always)]
    fn coenergy(&self, t: f64) -> (f64, f64) {
        let (cn, ds, hi) = (&self.cn, &self.ds, self.hi);
        (
            self.cum + hi * t * (cn[0] + t * (cn[1] / 2.0 + t * (cn[2] / 3.0 + t * cn[3] / 4.0))),
            self.cumd + hi * t * (ds[0] + t * (ds[1] / 2.0 + t * (ds[2] / 3.0 + t * ds[3] / 4.0))),
        )
    }
    /// Flux at the top of the cell (`t = 1`).
    #[inline(always)]
    fn top_flux(&self) -> f64 {
        self.cn[0] + self.cn[1] + self.cn[2] + self.cn[3]
    }
    /// `∂Phi/∂i` at the top of the cell.
    #[inline(always)]
    fn top_slope(&self) -> f64 {
        (self.cn[1] + 2.0 * self.cn[2] + 3.0 * self.cn[3]) / self.hi
    }
    /// The linear extension `e` amperes above the top of the cell: `(Phi, ∂Phi/∂i, W', ∂W'/∂s)`.
    #[inline(always)]
    fn beyond(&self, e: f64) -> (f64, f64, f64, f64) {
        let ds = &self.ds;
        let (p1, l) = (self.top_flux(), self.top_slope());
        let (cn, hi) = (&self.cn, self.hi);
        let wtop = self.cum + hi * (cn[0] + cn[1] / 2.0 + cn[2] / 3.0 + cn[3] / 4.0);
        let wtop_s = self.cumd + hi * (ds[0] + ds[1] / 2.0 + ds[2] / 3.0 + ds[3] / 4.0);
        let p1_s = ds[0] + ds[1] + ds[2] + ds[3];
        let l_s = (ds[1] + 2.0 * ds[2] + 3.0 * ds[3]) / self.hi;
        (p1 + l * e, l, wtop + p1 * e + 0.5 * l * e * e, wtop_s + p1_s * e + 0.5 * l_s * e * e)
    }
}

/// Where `D(s, t) = Σ d[m][n] s^m t^n` (power basis on the piece `[s0, s0 + w] x [t0, t0 + w]` of
/// a cell, in the piece's own coordinates) is not positive, `None` when it is positive throughout
/// (Bernstein coefficients all positive, splitting `depth` more times where they are not).
fn not_positive(d: &[[f64; 3]; 4], depth: u32, s0: f64, t0: f64, w: f64) -> Option<(f64, f64)> {
    // Bernstein coefficients: b_i = Σ_{k<=i} C(i,k)/C(n,k) a_k in each variable.
    const S: [[f64; 4]; 4] =
        [[1.0, 0.0, 0.0, 0.0], [1.0, 1.0 / 3.0, 0.0, 0.0], [1.0, 2.0 / 3.0, 1.0 / 3.0, 0.0], [1.0, 1.0, 1.0, 1.0]];
    const T: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [1.0, 0.5, 0.0], [1.0, 1.0, 1.0]];
    let mut bern = [[0.0; 3]; 4];
    let mut low = f64::INFINITY;
    for i in 0..4 {
        for j in 0..3 {
            let mut v = 0.0;
            for (k, sk) in S[i].iter().enumerate() {
                for (l, tl) in T[j].iter().enumerate() {
                    v += sk * tl * d[k][l];
                }
            }
            bern[i][j] = v;
            low = low.min(v);
        }
    }
    if low > 0.0 {
        return None;
    }
    // The corners are values of D itself.
    for (i, j) in [(0, 0), (3, 0), (0, 2), (3, 2)] {
        if !(bern[i][j] > 0.0) {
            return Some((s0 + w * (i / 3) as f64, t0 + w * (j / 2) as f64));
        }
    }
    if depth == 0 {
        // Not proved positive on a piece 1/256 of the cell wide: the slope comes within about
        // 1e-5 of its own curvature of zero there, which a table fit for use does not do.
        return Some((s0 + 0.5 * w, t0 + 0.5 * w));
    }
    for (hs, ht) in [(0.0f64, 0.0f64), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5)] {
        // D(hs + u/2, ht + r/2) in powers of u and r.
        let mut q = [[0.0; 3]; 4];
        for (m, row) in d.iter().enumerate() {
            for (n, &a) in row.iter().enumerate() {
                for (mm, qrow) in q.iter_mut().enumerate().take(m + 1) {
                    for (nn, qv) in qrow.iter_mut().enumerate().take(n + 1) {
                        let c = binom(m, mm)
                            * binom(n, nn)
                            * crate::math::powi(hs, (m - mm) as i32)
                            * crate::math::powi(ht, (n - nn) as i32);
                        *qv += a * c * crate::math::powi(0.5, (mm + nn) as i32);
                    }
                }
            }
        }
        if let Some(p) = not_positive(&q, depth - 1, s0 + w * hs, t0 + w * ht, 0.5 * w) {
            return Some(p);
        }
    }
    None
}

fn binom(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// `Σ_m C[m][n] s^m` for n = 0..4.
#[inline(always)]
fn column(c: &[f64; 20], s: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (n, o) in out.iter_mut().enumerate() {
        *o = c[n] + s * (c[4 + n] + s * (c[8 + n] + s * c[12 + n]));
    }
    out
}

/// `Σ_m m C[m][n] s^(m-1)` for n = 0..4.
#[inline(always)]
fn dcolumn(c: &[f64; 20], s: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (n, o) in out.iter_mut().enumerate() {
        *o = c[4 + n] + s * (2.0 * c[8 + n] + 3.0 * s * c[12 + n]);
    }
    out
}

/// `t` in `[0, 1]` with `Σ c_n t^n = f`, for a cubic increasing on `[0, 1]` with `c_0 <= f <= P(1)`:
/// Newton from the secant guess, kept in a shrinking bracket.
#[inline]
fn solve_cubic(c: &[f64; 4], f: f64) -> f64 {
    let p1 = c[0] + c[1] + c[2] + c[3];
    let span = p1 - c[0];
    // The start: the inverse function t(Phi) as the cubic Hermite through the cell's ends with the
    // inverse slopes there (fourth-order close on smooth data, so two or three Newton steps follow).
    let (d0, d1) = (c[1], c[1] + 2.0 * c[2] + 3.0 * c[3]);
    let t = if span > 0.0 && d0 > 0.0 && d1 > 0.0 {
        let u = ((f - c[0]) / span).clamp(0.0, 1.0);
        let (m0, m1) = (span / d0, span / d1);
        let g = u * u * (3.0 - 2.0 * u) + (m0 * (u - 1.0) * (u - 1.0) + m1 * u * (u - 1.0)) * u;
        g.clamp(0.0, 1.0)
    } else if span > 0.0 {
        ((f - c[0]) / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    // Newton converges quadratically: after a Newton step below 1e-9 the error is below 1e-17.
    newton_cubic(c, f, t, 1e-9)
}

/// `t` in `[0, 1]` with `Σ c_n t^n = f` by Newton from `t0`, kept in a shrinking bracket (a step
/// leaving it bisects instead), returning after a Newton step smaller than `tol` (quadratic
/// convergence: the error after it is of order `tol²`).
#[inline]
pub(super) fn newton_cubic(c: &[f64; 4], f: f64, t0: f64, tol: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut t = t0.clamp(0.0, 1.0);
    for _ in 0..40 {
        let v = c[0] + t * (c[1] + t * (c[2] + t * c[3])) - f;
        if v > 0.0 {
            hi = t;
        } else {
            lo = t;
        }
        let d = c[1] + t * (2.0 * c[2] + 3.0 * t * c[3]);
        let mut next = t - v / d;
        let newton = next >= lo && next <= hi;
        if !newton {
            next = 0.5 * (lo + hi);
        }
        if (newton && (next - t).abs() <= tol) || hi - lo <= 1e-16 {
            return next;
        }
        t = next;
    }
    t
}

fn resolve_alignment(alignment: Alignment, positions: &[f64], spacing: f64, l: impl Fn(usize) -> f64) -> f64 {
    match alignment {
        Alignment::At(p) => p,
        Alignment::Auto => {
            // Half a period from the smallest small-current inductance: where its first harmonic
            // peaks (exact for a motor symmetric about alignment, and well defined where the
            // inductance is flat at the bottom, as it is in most machines).
            let n = positions.len();
            let (mut sc, mut ss) = (0.0, 0.0);
            for a in 0..n {
                let th = 2.0 * core::f64::consts::PI * (positions[a] - positions[0]) / (n as f64 * spacing);
                sc += l(a) * th.cos();
                ss += l(a) * th.sin();
            }
            positions[0] + ss.atan2(sc) / (2.0 * core::f64::consts::PI) * n as f64 * spacing
        }
    }
}

impl MagneticModel for TabulatedModel {
    fn current(&self, x: f64, phi: f64) -> f64 {
        self.evaluate(x, phi).0
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        self.evaluate(x, phi).1
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        self.evaluate(x, phi).3
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        self.evaluate(x, phi).2
    }
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        if !i.is_finite() {
            return f64::NAN;
        }
        let (patch, t, beyond) = self.patch_at_current(x, i.abs());
        let cn = &patch.cn;
        let phi = if beyond <= 0.0 { cn[0] + t * (cn[1] + t * (cn[2] + t * cn[3])) } else { patch.beyond(beyond).0 };
        phi.copysign(i)
    }
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            let e = self.evaluate(x + j as f64 * layout.shift, *phi);
            *i = e.0;
            torque += e.3;
        }
        torque
    }
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            *i = self.evaluate(x + j as f64 * layout.shift, *phi).0;
        }
    }
    fn current_limit_a(&self) -> Option<f64> {
        Some(self.currents[self.ni - 1])
    }
    fn as_tabulated(&self) -> Option<&TabulatedModel> {
        Some(self)
    }
}

impl TorqueCoefficient for TabulatedModel {
    /// The small-flux limit `lim T / Phi² = -1/2 d(∂i/∂Phi at 0)/dx`: exact for the unsaturated motor,
    /// an approximation once the iron saturates (the torque of a tabulated model is not `Phi² h(x)`).
    fn torque_coefficient(&self, x: f64) -> f64 {
        let (a, s) = self.locate_x(x);
        let c = &self.cells[a * (self.ni - 1)];
        let hi = self.currents[1];
        let l = column(c, s)[1] / hi;
        let l_x = dcolumn(c, s)[1] / hi * self.dsdx;
        0.5 * l_x / (l * l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conformance;

    fn data(rows: Vec<TableRow>) -> TableData {
        TableData { source: "test.csv".into(), rows, position_scale: 1.0, notes: Vec::new() }
    }

    /// A saturating 8/6-like flux map: `Phi = L_u i + w(x) a (1 - exp(-b i))`.
    fn rows(nx: usize, ni: usize, end_point: bool) -> Vec<TableRow> {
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

    const P6: f64 = 2.0 * core::f64::consts::PI / 6.0;

    #[test]
    fn spline_slopes_solve_the_periodic_system() {
        for n in [4usize, 5, 24, 100] {
            let y: Vec<f64> = (0..n).map(|a| (a as f64 * 0.7).sin() + 0.1 * (a as f64).powi(2) % 3.0).collect();
            let h = 0.3;
            let m = periodic_spline_slopes(&y, h);
            for a in 0..n {
                let lhs = m[(a + n - 1) % n] + 4.0 * m[a] + m[(a + 1) % n];
                let rhs = 3.0 * (y[(a + 1) % n] - y[(a + n - 1) % n]) / h;
                assert!((lhs - rhs).abs() < 1e-10 * (1.0 + rhs.abs()), "n {n} a {a}: {lhs} vs {rhs}");
            }
        }
    }

    #[test]
    fn passes_the_conformance_kit_and_reproduces_the_table() {
        let m = TabulatedModel::from_table(&data(rows(24, 21, false)), P6, Alignment::At(0.0), None).unwrap();
        conformance::check(
            &m,
            P6,
            m.peak_table_flux() * 1.1,
            &conformance::ConformanceOptions { derivative_tolerance: 2e-5, ..Default::default() },
        )
        .unwrap();
        for r in rows(24, 21, false) {
            let phi = m.flux_at_current(r.position, r.current_a);
            assert!((phi - r.value).abs() < 1e-12, "{r:?}: {phi}");
            let i = m.current(r.position, r.value);
            assert!((i - r.current_a).abs() < 1e-9, "{r:?}: {i}");
        }
    }

    #[test]
    fn positivity_is_proved_or_a_pocket_found() {
        // D = 100 (s - 0.13)² + (t - 0.61)² - 5e-4: negative only within 0.0022 of (0.13, 0.61), between
        // any 5 x 5 samples; and the same lifted by 1e-3, positive everywhere.
        let poly = |lift: f64| {
            let (a, b) = (0.13, 0.61);
            let mut d = [[0.0; 3]; 4];
            d[0][0] = 100.0 * a * a + b * b - 5e-4 + lift;
            d[1][0] = -200.0 * a;
            d[2][0] = 100.0;
            d[0][1] = -2.0 * b;
            d[0][2] = 1.0;
            d
        };
        let (s, t) = not_positive(&poly(0.0), 8, 0.0, 0.0, 1.0).expect("the pocket");
        // Found at the pocket, or at a piece next to it the hull cannot yet decide.
        assert!((s - 0.13).abs() < 0.03 && (t - 0.61).abs() < 0.03, "{s} {t}");
        assert_eq!(not_positive(&poly(1e-3), 8, 0.0, 0.0, 1.0), None);
    }

    #[test]
    fn end_point_is_dropped_and_a_half_table_mirrored() {
        let full = TabulatedModel::from_table(&data(rows(24, 21, false)), P6, Alignment::At(0.0), None).unwrap();
        let end = TabulatedModel::from_table(&data(rows(24, 21, true)), P6, Alignment::At(0.0), None).unwrap();
        // An exact repeat is dropped silently; one that differs a little, with a warning.
        assert!(end.warnings().is_empty(), "{:?}", end.warnings());
        let mut off = rows(24, 21, true);
        let last = off.iter().map(|r| r.position).fold(f64::MIN, f64::max);
        for r in off.iter_mut().filter(|r| r.position == last) {
            r.value *= 1.001;
        }
        let near = TabulatedModel::from_table(&data(off), P6, Alignment::At(0.0), None).unwrap();
        assert!(near.warnings().iter().any(|w| w.contains("repeated end point")), "{:?}", near.warnings());
        let half_rows: Vec<TableRow> =
            rows(24, 21, false).into_iter().filter(|r| r.position <= 0.5 * P6 + 1e-12).collect();
        let half = TabulatedModel::from_table(&data(half_rows), P6, Alignment::Auto, None).unwrap();
        assert_eq!(half.grid_size(), (24, 21));
        for x in [0.1, 0.4, 0.77, -0.3] {
            for phi in [0.05, 0.2, 0.3] {
                let (a, b, c) = (full.evaluate(x, phi), end.evaluate(x, phi), half.evaluate(x, phi));
                assert!((a.0 - b.0).abs() < 1e-12 && (a.3 - b.3).abs() < 1e-12);
                assert!((a.0 - c.0).abs() < 1e-9 && (a.3 - c.3).abs() < 1e-9, "{a:?} {c:?}");
            }
        }
    }

    #[test]
    fn auto_alignment_finds_a_shifted_table() {
        // The same motor, tabulated from 10° on (alignment at 0 in the motor's frame).
        let shift = 10f64.to_radians();
        let shifted: Vec<TableRow> = rows(24, 21, false)
            .into_iter()
            .map(|r| {
                let x = r.position + shift;
                let w = 0.5 * (1.0 + (6.0 * (x - shift)).cos());
                TableRow {
                    position: x,
                    value: 0.008 * r.current_a + w * 0.35 * (1.0 - (-r.current_a * 0.3).exp()),
                    ..r
                }
            })
            .collect();
        let m = TabulatedModel::from_table(&data(shifted.clone()), P6, Alignment::At(shift), None).unwrap();
        let auto = TabulatedModel::from_table(&data(shifted), P6, Alignment::Auto, None).unwrap();
        for x in [0.0, 0.3, -0.2] {
            assert!((m.torque(x, 0.2) - auto.torque(x, 0.2)).abs() < 1e-9 * (1.0 + m.torque(x, 0.2).abs()));
        }
        assert!(m.torque(0.0, 0.2).abs() < 1e-9);
    }

    #[test]
    fn bad_tables_are_refused_naming_the_line() {
        let mut r = rows(8, 6, false);
        r[9].value = r[8].value;
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("test.csv:11") && e.contains("not increasing"), "{e}");
        let mut r = rows(8, 6, false);
        r.remove(13);
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("not rectangular"), "{e}");
        let e = TabulatedModel::from_table(&data(rows(8, 6, false)), 3.0 * P6, Alignment::At(0.0), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cover neither"), "{e}");
        let mut r = rows(8, 6, false);
        r[20].position += 0.01;
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("not equally spaced") || e.contains("not rectangular"), "{e}");
        // An end point that disagrees.
        let mut r = rows(8, 6, true);
        let n = r.len();
        r[n - 1].value *= 1.5;
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("repeated end point") && e.contains(&format!("test.csv:{}", n + 1)), "{e}");
        // A negative half that is not odd.
        let mut r = rows(8, 6, false);
        let neg: Vec<TableRow> = r
            .iter()
            .filter(|x| x.current_a > 0.0)
            .map(|x| TableRow { current_a: -x.current_a, value: -0.9 * x.value, ..*x })
            .collect();
        r.extend(neg);
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("odd mirror"), "{e}");
    }

    #[test]
    fn an_odd_negative_half_is_folded_and_a_missing_zero_row_implied() {
        let mut r: Vec<TableRow> = rows(8, 6, false).into_iter().filter(|x| x.current_a > 0.0).collect();
        let neg: Vec<TableRow> =
            r.iter().map(|x| TableRow { current_a: -x.current_a, value: -x.value, ..*x }).collect();
        r.extend(neg);
        let m = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap();
        let base = TabulatedModel::from_table(&data(rows(8, 6, false)), P6, Alignment::At(0.0), None).unwrap();
        assert!(m.warnings().iter().any(|w| w.contains("folded")));
        assert!(m.warnings().iter().any(|w| w.contains("0 A")));
        assert!((m.current(0.3, 0.2) - base.current(0.3, 0.2)).abs() < 1e-12);
    }
}

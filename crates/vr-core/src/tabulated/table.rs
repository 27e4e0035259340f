//! Reading and normalizing a table: the rectangular grid, the odd negative-current half folded, the
//! implied 0 A row, the repeated end point, a half period mirrored, and the alignment.

use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::{table_err, Alignment, TableData, TableRow, MERGE};
use crate::{CoreError, Result};

/// Distinct sorted values, merged within `tol`.
pub(super) fn distinct(mut v: Vec<f64>, tol: f64) -> Vec<f64> {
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

pub(super) fn index_of(sorted: &[f64], x: f64, tol: f64) -> Option<usize> {
    let k = sorted.partition_point(|v| *v < x - tol);
    (k < sorted.len() && (sorted[k] - x).abs() <= tol).then_some(k)
}

/// The rectangular grid of a table: positions, currents and values (`grid[a][b]`), and the line of
/// each node.
pub(super) struct Grid {
    pub positions: Vec<f64>,
    pub currents: Vec<f64>,
    pub values: Vec<Vec<f64>>,
    pub lines: Vec<Vec<usize>>,
}

/// The grid of `rows`, with a note when a noisy current column was grouped into grid currents
/// ([`super::repair::cluster_currents`]).
fn rectangular(source: &str, rows: &[TableRow], what: &str) -> Result<(Grid, Option<String>)> {
    match exact_grid(source, rows, what) {
        Ok(g) => Ok((g, None)),
        Err(e) => {
            let pspan = rows.iter().map(|r| r.position.abs()).fold(0.0, f64::max).max(1e-300);
            let ispan = rows.iter().map(|r| r.current_a.abs()).fold(0.0, f64::max).max(1e-300);
            let (ptol, itol) = (MERGE * pspan.max(1.0), MERGE * ispan);
            let positions = distinct(rows.iter().map(|r| r.position).collect(), ptol);
            match super::repair::cluster_currents(source, rows, &positions, ptol, itol) {
                Some(Ok((g, note))) => Ok((g, Some(note))),
                Some(Err(e)) => Err(e),
                None => Err(e),
            }
        }
    }
}

/// The grid of `rows` whose currents are the same at every position.
fn exact_grid(source: &str, rows: &[TableRow], what: &str) -> Result<Grid> {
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

/// A table ready for the patches: one period of positions (SI, the table's origin, equally spaced),
/// currents from 0 A, the flux `values[a][b]` and the line of each node, the alignment (table's
/// origin) and what was noted on the way.
pub(super) struct Prepared {
    pub positions: Vec<f64>,
    pub currents: Vec<f64>,
    pub values: Vec<Vec<f64>>,
    pub lines: Vec<Vec<usize>>,
    pub aligned: f64,
    pub warnings: Vec<String>,
}

/// Read the rows of `flux` into a [`Prepared`] table over one period `period`.
pub(super) fn prepare(flux: &TableData, period: f64, alignment: Alignment) -> Result<Prepared> {
    let source = flux.source.as_str();
    if !(period.is_finite() && period > 0.0) {
        return Err(CoreError::out_of_range("period", period, "a positive tooth period"));
    }
    let mut warnings: Vec<String> = flux.notes.clone();
    let (mut g, clustered) = rectangular(source, &flux.rows, "flux")?;
    warnings.extend(clustered);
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
    // Increasing in current: a little noise where the flux barely rises is repaired, more is refused.
    warnings.extend(super::repair::make_increasing(source, &mut g, flux.position_scale)?);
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
    // A sweep over several whole periods: the first is kept where the others repeat it.
    let (nx, span) = match several_periods(source, &mut g, period, spacing, flux.position_scale)? {
        Some(note) => {
            warnings.push(note);
            let nx = g.positions.len();
            (nx, g.positions[nx - 1] - g.positions[0])
        }
        None => (nx, span),
    };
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
                 unit of the column name (deg, rad, mm or m){}",
                g.positions[0],
                g.positions[nx - 1],
                electrical_hint(span, spacing, flux.position_scale)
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
            // The same flux to the table's own precision is a plain repeat: dropped silently. Else
            // the one of the two that agrees better with the positions on either side is kept.
            if dmax > 1e-9 * scale {
                let keep_end = end_agrees_better(&values);
                let units = |p: f64| p / flux.position_scale;
                let pct = 100.0 * dmax / scale;
                if keep_end {
                    values[0] = values[nx - 1].clone();
                    lines[0] = lines[nx - 1].clone();
                    warnings.push(format!(
                        "dropped the first position {} in favour of the repeated end point {} one period later \
                         (table units; largest flux difference {dmax:.3e} Wb, {pct:.3} %; the end point agrees \
                         better with the positions on either side)",
                        units(positions[0]),
                        units(positions[nx - 1])
                    ));
                } else {
                    warnings.push(format!(
                        "dropped the repeated end point at position {} (table units; largest flux difference from \
                         the first position {dmax:.3e} Wb, {pct:.3} %; the first position agrees better with the \
                         positions on either side)",
                        units(positions[nx - 1])
                    ));
                }
            }
            values.pop();
            lines.pop();
            positions.pop();
            let found = resolve_alignment(alignment, &positions, spacing, |a| small_l(&values[a]));
            warnings.extend(alignment_note(alignment, &positions, spacing, period, flux.position_scale, |a| {
                small_l(&values[a])
            }));
            found
        }
        Cover::Full => {
            warnings.extend(alignment_note(alignment, &positions, spacing, period, flux.position_scale, |a| {
                small_l(&values[a])
            }));
            resolve_alignment(alignment, &positions, spacing, |a| small_l(&values[a]))
        }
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
    Ok(Prepared { positions, currents: g.currents, values, lines, aligned, warnings })
}

/// Positions in degrees that span 360 or 180 (with or without the end point) over several tooth
/// periods are most likely electrical degrees: the hint that says so, or nothing.
fn electrical_hint(span: f64, spacing: f64, position_scale: f64) -> &'static str {
    let degrees = (position_scale - core::f64::consts::PI / 180.0).abs() <= 1e-12;
    let near = |target: f64| [span, span + spacing].iter().any(|s| (s - target).abs() <= 1e-3 * spacing + 1e-9);
    if degrees && (near(core::f64::consts::PI) || near(2.0 * core::f64::consts::PI)) {
        ". They span 360 or 180 degrees: if they are electrical degrees, write them in mechanical degrees \
         (electrical / rotor teeth)"
    } else {
        ""
    }
}

/// A table whose positions cover `k >= 2` whole tooth periods (with or without the end point), as
/// a sweep over a whole phase cycle or over two teeth gives: the positions after the first period
/// must repeat it (within 5 % of the largest flux, as a repeated end point), and then the first
/// period and the next position (a repeated end point) are kept, with a note; otherwise the table
/// is refused, naming the worst node. `None` (nothing done) when the span is not such a multiple.
fn several_periods(
    source: &str,
    g: &mut Grid,
    period: f64,
    spacing: f64,
    position_scale: f64,
) -> Result<Option<String>> {
    let nx = g.positions.len();
    if !(spacing > 0.0) {
        return Ok(None);
    }
    let per = period / spacing;
    let nper = per.round();
    if !(nper >= 2.0 && (per - nper).abs() <= 1e-3) {
        return Ok(None);
    }
    let nper = nper as usize;
    let k = if (nx - 1) % nper == 0 {
        (nx - 1) / nper
    } else if nx % nper == 0 {
        nx / nper
    } else {
        return Ok(None);
    };
    if k < 2 {
        return Ok(None);
    }
    let top = g.values.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max).max(1e-300);
    let (mut worst, mut wa, mut wb) = (0.0, nper, 0);
    for a in nper..nx {
        for b in 0..g.currents.len() {
            let d = (g.values[a][b] - g.values[a % nper][b]).abs();
            if d > worst {
                worst = d;
                wa = a;
                wb = b;
            }
        }
    }
    // In table units, rounded to 1e-9 so that a period of 60° prints as 60.
    let units = |p: f64| (p / position_scale * 1e9).round() / 1e9;
    let (first, last) = (units(g.positions[0]), units(g.positions[nx - 1]));
    let pct = 100.0 * worst / top;
    if worst > 0.05 * top {
        let span = g.positions[nx - 1] - g.positions[0];
        return Err(table_err(
            source,
            g.lines[wa][wb],
            format!(
                "the positions from {first} to {last} (table units) cover {k} tooth periods of {}, but the flux \
                 does not repeat every period: {} Wb at position {} and {} A against {} Wb at {} ({pct:.1} % of \
                 the largest flux); give one period, or check the rotor teeth and the position unit{}",
                units(period),
                g.values[wa][wb],
                units(g.positions[wa]),
                g.currents[wb],
                g.values[wa % nper][wb],
                units(g.positions[wa % nper]),
                electrical_hint(span, spacing, position_scale)
            ),
        ));
    }
    g.positions.truncate(nper + 1);
    g.values.truncate(nper + 1);
    g.lines.truncate(nper + 1);
    Ok(Some(format!(
        "the positions from {first} to {last} (table units) cover {k} tooth periods: kept the first, which the \
         others repeat within {pct:.3} % of the largest flux"
    )))
}

/// True when the last of `values` (a repeated end point) is closer than the first to the cubic
/// through the two positions on either side of the period's end (RMS over the currents, by at least
/// a factor 2: ties keep the first).
fn end_agrees_better(values: &[Vec<f64>]) -> bool {
    let n = values.len();
    if n < 5 {
        return false;
    }
    let (mut e_first, mut e_end) = (0.0, 0.0);
    #[allow(clippy::needless_range_loop)]
    for b in 0..values[0].len() {
        let v = |a: usize| values[a][b];
        let predicted = (-v(n - 3) + 4.0 * v(n - 2) + 4.0 * v(1) - v(2)) / 6.0;
        e_first += (v(0) - predicted).powi(2);
        e_end += (v(n - 1) - predicted).powi(2);
    }
    4.0 * e_end < e_first
}

/// The fraction of the period by which a stated alignment may differ from the one the table shows
/// before it is noted.
const ALIGNMENT_NOTE: f64 = 0.005;

/// A note when the stated alignment differs from the table's own (half a period from the smallest
/// small-current inductance) by more than [`ALIGNMENT_NOTE`] of the period.
fn alignment_note(
    alignment: Alignment,
    positions: &[f64],
    spacing: f64,
    period: f64,
    position_scale: f64,
    l: impl Fn(usize) -> f64,
) -> Option<String> {
    let Alignment::At(stated) = alignment else { return None };
    let found = resolve_alignment(Alignment::Auto, positions, spacing, l);
    let d = (found - stated + 0.5 * period).rem_euclid(period) - 0.5 * period;
    (d.abs() > ALIGNMENT_NOTE * period).then(|| {
        format!(
            "aligned_at is {} but the table's alignment (half a period from its smallest small-current \
             inductance) is at {} (table units, {:.2} % of the period away): positions are counted from the \
             stated one, and the torque is the co-energy's of the table as it is; check aligned_at (or use Auto)",
            stated / position_scale,
            (stated + d) / position_scale,
            100.0 * d.abs() / period
        )
    })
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

#[cfg(test)]
mod tests {
    use super::super::testdata::*;
    use super::super::*;
    use crate::MagneticModel;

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
        // Flux that falls back to that of a current two steps below: far beyond what noise does.
        let mut r = rows(8, 6, false);
        r[9].value = r[7].value;
        let e = TabulatedModel::from_table(&data(r), P6, Alignment::At(0.0), None).unwrap_err().to_string();
        assert!(e.contains("test.csv:11") && e.contains("not increasing") && e.contains("more than the 1 %"), "{e}");
        // A plateau of a whole step on a coarse grid: more than the repair may change.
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

//! Repairs for the quirks of real FEA exports (issue 19, "through real tables' quirks"):
//! - a noisy current column (the solved current written instead of the set one, slightly different
//!   at every position): the currents are grouped into grid currents and every position's flux is
//!   re-interpolated onto them along its own curve;
//! - flux slightly non-monotone in current (noise on a curve that barely rises in deep
//!   saturation): each position's curve is made increasing with the least change in the
//!   least-squares sense (isotonic regression by pool-adjacent-violators, Barlow et al. 1972), then
//!   strictly increasing by a small fraction of the local slope across each pooled run; refused when
//!   that changes a flux by more than [`MAX_MONOTONE_CORRECTION`] of its value.

use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::table::{index_of, Grid};
use super::{table_err, TableRow};
use crate::Result;

/// The largest change of a tabulated flux, as a fraction of the flux there, that making a curve
/// increasing in current may make: beyond it the table is refused.
pub(super) const MAX_MONOTONE_CORRECTION: f64 = 0.01;

/// The least rise of a step of a repaired curve, as a fraction of the curve's trend around it (a
/// step that rises much less than its neighbours makes the interpolant between positions dip).
const FLOOR_SLOPE: f64 = 0.5;

/// Grid currents of a table whose current column is noisy: `None` when the table is not such a
/// table (positions with different numbers of rows, or currents that are already the same at every
/// position, whose faults the exact grid reports); else the grid (each grid current the mean of its
/// group, each position's flux re-interpolated onto it) and a note, or a refusal naming the rows
/// when the currents cannot be grouped unambiguously (groups no further apart than twice the
/// largest spread within one).
pub(super) fn cluster_currents(
    source: &str,
    rows: &[TableRow],
    positions: &[f64],
    ptol: f64,
    itol: f64,
) -> Option<Result<(Grid, String)>> {
    let nx = positions.len();
    let mut per_position: Vec<Vec<&TableRow>> = vec![Vec::new(); nx];
    for r in rows {
        per_position[index_of(positions, r.position, ptol)?].push(r);
    }
    let n = per_position[0].len();
    if n < 2 || per_position.iter().any(|p| p.len() != n) {
        return None;
    }
    let mut sorted: Vec<&TableRow> = rows.iter().collect();
    sorted.sort_by(|a, b| a.current_a.total_cmp(&b.current_a));
    let exact = super::table::distinct(rows.iter().map(|r| r.current_a).collect(), itol).len();
    if exact <= n {
        return None;
    }
    // Split at the n - 1 widest gaps.
    let mut gaps: Vec<(f64, usize)> =
        sorted.windows(2).enumerate().map(|(k, w)| (w[1].current_a - w[0].current_a, k)).collect();
    gaps.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut splits: Vec<usize> = gaps[..n - 1].iter().map(|g| g.1 + 1).collect();
    splits.sort_unstable();
    let bounds: Vec<(usize, usize)> = core::iter::once(0)
        .chain(splits.iter().copied())
        .zip(splits.iter().copied().chain(core::iter::once(sorted.len())))
        .collect();
    // The widest group and the narrowest gap between groups.
    let (mut spread, mut wide) = (0.0, 0);
    for (g, &(lo, hi)) in bounds.iter().enumerate() {
        let s = sorted[hi - 1].current_a - sorted[lo].current_a;
        if s > spread {
            spread = s;
            wide = g;
        }
    }
    let (gap, at) = splits
        .iter()
        .map(|&k| (sorted[k].current_a - sorted[k - 1].current_a, k))
        .fold((f64::INFINITY, 0), |m, g| if g.0 < m.0 { g } else { m });
    let ambiguous = |why: String| {
        let (a, b) = (sorted[at - 1], sorted[at]);
        let (lo, hi) = bounds[wide];
        let (c, d) = (sorted[lo], sorted[hi - 1]);
        Some(Err(table_err(
            source,
            b.line,
            format!(
                "the currents are not the same at every position and cannot be grouped unambiguously into the \
                 {n} grid currents of each position: {why}; the closest groups are {gap:.6} A apart (line {} at \
                 {} A, line {} at {} A), the widest spans {spread:.6} A (line {} at {} A to line {} at {} A); \
                 groups must be more than twice their spread apart",
                a.line, a.current_a, b.line, b.current_a, c.line, c.current_a, d.line, d.current_a
            ),
        )))
    };
    if 2.0 * spread >= gap {
        return ambiguous("the groups overlap or nearly touch".into());
    }
    let mut currents = Vec::with_capacity(n);
    let mut actual = vec![vec![f64::NAN; n]; nx];
    let mut flux = vec![vec![f64::NAN; n]; nx];
    let mut lines = vec![vec![0usize; n]; nx];
    for (b, &(lo, hi)) in bounds.iter().enumerate() {
        if hi - lo != nx {
            return ambiguous(format!("group {} holds {} rows, not one per position ({nx})", b + 1, hi - lo));
        }
        let mut sum = 0.0;
        for r in &sorted[lo..hi] {
            let a = index_of(positions, r.position, ptol)?;
            if !actual[a][b].is_nan() {
                return Some(Err(table_err(
                    source,
                    r.line,
                    format!(
                        "position {} has two rows in the group of current {} A (lines {} and {}): the currents \
                         cannot be grouped into one per position",
                        r.position, r.current_a, lines[a][b], r.line
                    ),
                )));
            }
            actual[a][b] = r.current_a;
            flux[a][b] = r.value;
            lines[a][b] = r.line;
            sum += r.current_a;
        }
        currents.push(sum / nx as f64);
    }
    if currents.first().is_some_and(|c| c.abs() <= itol) {
        currents[0] = 0.0;
    }
    // Each position's flux at the grid currents, by the quadratic through its three nearest rows.
    let values: Vec<Vec<f64>> =
        (0..nx).map(|a| (0..n).map(|b| along_curve(&actual[a], &flux[a], b, currents[b])).collect()).collect();
    let (lo, hi) = bounds[wide];
    let note = format!(
        "the currents differ between positions by up to {spread:.3e} A (the group of {:.6} A, lines {} to {}): \
         grouped into {n} grid currents (each the mean of its group, the groups at least {gap:.3e} A apart) and \
         each position's flux re-interpolated onto them along its own curve",
        currents[wide],
        sorted[lo].line.min(sorted[hi - 1].line),
        sorted[lo].line.max(sorted[hi - 1].line)
    );
    Some(Ok((Grid { positions: positions.to_vec(), currents, values, lines }, note)))
}

/// The flux at current `i` of the curve through `(x[k], y[k])` (increasing `x`), by the quadratic
/// through the three rows nearest `b`.
fn along_curve(x: &[f64], y: &[f64], b: usize, i: f64) -> f64 {
    let n = x.len();
    if n < 3 {
        let (p, q) = if b + 1 < n { (b, b + 1) } else { (b - 1, b) };
        return y[p] + (y[q] - y[p]) * (i - x[p]) / (x[q] - x[p]);
    }
    let k = b.clamp(1, n - 2);
    let (x0, x1, x2) = (x[k - 1], x[k], x[k + 1]);
    let l0 = (i - x1) * (i - x2) / ((x0 - x1) * (x0 - x2));
    let l1 = (i - x0) * (i - x2) / ((x1 - x0) * (x1 - x2));
    let l2 = (i - x0) * (i - x1) / ((x2 - x0) * (x2 - x1));
    l0 * y[k - 1] + l1 * y[k] + l2 * y[k + 1]
}

/// Make every position's flux strictly increasing in current (`g.values[a]`, from 0 A) with the
/// least change: a note with the largest correction when one was needed, a refusal naming the row
/// when a correction exceeds [`MAX_MONOTONE_CORRECTION`] of the flux there.
pub(super) fn make_increasing(source: &str, g: &mut Grid, position_scale: f64) -> Result<Option<String>> {
    let ni = g.currents.len();
    // (correction Wb, fraction, position index, current index)
    let mut worst: Option<(f64, f64, usize, usize)> = None;
    let mut repaired = 0;
    for a in 0..g.positions.len() {
        let col = &g.values[a];
        let Some(fixed) = increasing(&g.currents, col) else { continue };
        // The first violation in the run of the largest correction is the row to name.
        let (mut big, mut b_big) = (0.0, 1);
        for b in 1..ni {
            let frac = (fixed[b] - col[b]).abs() / col[b].abs().max(fixed[b].abs()).max(1e-300);
            if frac > big {
                big = frac;
                b_big = b;
            }
        }
        if big > MAX_MONOTONE_CORRECTION || col[1] <= 0.0 {
            let mut b = b_big;
            while b + 1 < ni && col[b] > col[b - 1] && fixed[b] == fixed[b + 1] {
                b += 1;
            }
            while b > 1 && col[b] > col[b - 1] {
                b -= 1;
            }
            let b = (1..ni).find(|&k| k >= b && !(col[k] > col[k - 1])).unwrap_or(b);
            return Err(table_err(
                source,
                g.lines[a][b],
                format!(
                    "flux not increasing in current at position {}: {} Wb at {} A after {} Wb at {} A; making the \
                     curve increasing would change a flux by {:.2} % (at {} A), more than the {:.0} % a noisy table \
                     is corrected by",
                    g.positions[a],
                    col[b],
                    g.currents[b],
                    col[b - 1],
                    g.currents[b - 1],
                    100.0 * big,
                    g.currents[b_big],
                    100.0 * MAX_MONOTONE_CORRECTION
                ),
            ));
        }
        repaired += 1;
        for b in 1..ni {
            let d = (fixed[b] - col[b]).abs();
            if worst.map_or(true, |w| d > w.0) {
                worst = Some((d, d / col[b].abs().max(1e-300), a, b));
            }
        }
        g.values[a] = fixed;
    }
    Ok(worst.map(|(d, frac, a, b)| {
        format!(
            "made the flux increasing in current at {repaired} of {} positions (noise where the flux barely rises): \
             the largest correction is {d:.3e} Wb ({:.3} % of the flux there) at position {} (table units), {} A \
             (line {}); at most {:.0} % is corrected",
            g.positions.len(),
            100.0 * frac,
            g.positions[a] / position_scale,
            g.currents[b],
            g.lines[a][b],
            100.0 * MAX_MONOTONE_CORRECTION
        )
    }))
}

/// Isotonic regression of `y` (least squares, non-decreasing) by pool-adjacent-violators, `y[0]`
/// (the 0 A flux) held fixed.
fn pava(y: &[f64]) -> Vec<f64> {
    // Blocks: (count, mean, weight).
    let mut blocks: Vec<(usize, f64, f64)> = Vec::with_capacity(y.len());
    for (k, &v) in y.iter().enumerate() {
        blocks.push((1, v, if k == 0 { 1e12 } else { 1.0 }));
        while blocks.len() > 1 && blocks[blocks.len() - 2].1 >= blocks[blocks.len() - 1].1 {
            let (c2, m2, w2) = blocks.pop().unwrap_or((0, 0.0, 0.0));
            if let Some(last) = blocks.last_mut() {
                let w = last.2 + w2;
                last.1 = (last.1 * last.2 + m2 * w2) / w;
                last.0 += c2;
                last.2 = w;
            }
        }
    }
    let mut out = Vec::with_capacity(y.len());
    for &(c, m, _) in &blocks {
        out.extend(core::iter::repeat(m).take(c));
    }
    out[0] = y[0];
    out
}

/// The curve nearest `y` (over currents `x`, `y[0]` the 0 A flux, kept) in the least-squares sense
/// whose every step rises by at least [`FLOOR_SLOPE`] times the trend of the curve around it (its
/// slope over five steps, after isotonic regression): isotonic regression of `y` less the
/// cumulative floor, the floor added back. `None` when `y` is already strictly increasing (left as
/// it is, as it always was).
fn increasing(x: &[f64], y: &[f64]) -> Option<Vec<f64>> {
    let n = y.len();
    if y.windows(2).all(|w| w[1] > w[0]) {
        return None;
    }
    let iso = pava(y);
    let overall = (iso[n - 1] - iso[0]) / (x[n - 1] - x[0]);
    let floor: Vec<f64> = (0..n)
        .map(|b| {
            if b == 0 {
                return 0.0;
            }
            let (lo, hi) = (b.saturating_sub(3), (b + 2).min(n - 1));
            let trend = (iso[hi] - iso[lo]) / (x[hi] - x[lo]);
            FLOOR_SLOPE * trend.max(1e-6 * overall.abs()) * (x[b] - x[b - 1])
        })
        .collect();
    let cumulative: Vec<f64> = floor
        .iter()
        .scan(0.0, |s, f| {
            *s += f;
            Some(*s)
        })
        .collect();
    let z: Vec<f64> = (0..n).map(|b| y[b] - cumulative[b]).collect();
    let fitted = pava(&z);
    Some((0..n).map(|b| fitted[b] + cumulative[b]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn increasing_is_the_least_squares_fit_and_strict() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [0.0, 0.1, 0.2, 0.31, 0.30, 0.32];
        let f = increasing(&x, &y).expect("a repair");
        assert!(f.windows(2).all(|w| w[1] > w[0]), "{f:?}");
        // The 0 A flux and the rows before the violation unchanged, the pooled ones about their mean.
        assert_eq!((f[0], f[1], f[2]), (0.0, 0.1, 0.2));
        let moved: f64 = (3..6).map(|b| f[b] - y[b]).sum();
        assert!(moved.abs() < 1e-12 && f[3] < y[3] && f[4] > y[4], "{f:?}");
        // Already rising: unchanged.
        assert_eq!(increasing(&x[..4], &[0.0, 0.1, 0.2, 0.3]), None);
        assert_eq!(pava(&y), vec![0.0, 0.1, 0.2, 0.305, 0.305, 0.32]);
    }

    #[test]
    fn along_curve_is_exact_for_a_quadratic() {
        let x = [0.0, 1.01, 1.98, 3.02];
        let y: Vec<f64> = x.iter().map(|v| 0.3 * v - 0.02 * v * v).collect();
        for b in 0..4 {
            let i = b as f64;
            assert!((along_curve(&x, &y, b, i) - (0.3 * i - 0.02 * i * i)).abs() < 1e-14);
        }
    }
}

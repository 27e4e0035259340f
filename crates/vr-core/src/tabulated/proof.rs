//! The monotonicity proof: every cell's flux strictly increasing in current, by Bernstein
//! coefficients on pieces of the cell.

use alloc::format;
use alloc::vec::Vec;

use super::{table_err, TabulatedModel};
use crate::Result;

impl TabulatedModel {
    /// Refuse a table whose interpolant is not strictly increasing in current between the nodes.
    /// Every cell's flux strictly increasing in current, proved: `∂Phi/∂t` of a cell is a polynomial
    /// of degree 3 in `s` and 2 in `t`, positive on the cell when all its Bernstein coefficients are
    /// (their convex hull holds it); where they are not, the cell is split in four, down to 1/256 of
    /// it; a non-positive value at a corner of a piece, or a piece of 1/256 still not proved, is a
    /// refusal.
    pub(super) fn check_increasing(
        &self,
        source: &str,
        positions: &[f64],
        aligned: f64,
        lines: &[Vec<usize>],
    ) -> Result<()> {
        for a in 0..self.nx {
            for b in 0..self.ni - 1 {
                let c = &self.cells[a * (self.ni - 1) + b];
                if let Some((s, t)) = cell_not_increasing(c) {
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
}

/// Where the flux of a cell, `Phi = Σ C[m][n] s^m t^n` (`c[4 m + n]`, the first 16 numbers of a
/// cell), is not proved strictly increasing in `t` (`(s, t)` in the cell), `None` when it is:
/// `∂Phi/∂t` (degree 3 in `s`, 2 in `t`) positive by its Bernstein coefficients, the cell split in
/// four where they do not decide, down to 1/256 of it.
pub(super) fn cell_not_increasing(c: &[f64]) -> Option<(f64, f64)> {
    let mut d = [[0.0; 3]; 4];
    for (m, row) in d.iter_mut().enumerate() {
        for (n, v) in row.iter_mut().enumerate() {
            *v = (n + 1) as f64 * c[4 * m + n + 1];
        }
    }
    not_positive(&d, 8, 0.0, 0.0, 1.0)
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

#[cfg(test)]
mod tests {
    use super::*;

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
}

//! The interpolation patches: bicubic Hermite cells over the `(x, i)` grid (monotone slopes in
//! current, periodic spline slopes in position), their co-energy, and the inversion in current.

use alloc::vec;
use alloc::vec::Vec;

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
/// after Fritsch and Carlson so that every Hermite piece is strictly increasing. Inside, the
/// three-point derivative is a mean of the two secants beside it; at the two ends, the one-sided
/// three-point derivative (which noise on a curve that barely rises can turn negative) is kept at
/// least half the end secant: the slope the model goes on with above the table.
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
        let floor = if i == 0 || i == n - 1 { 0.5 } else { 1e-3 };
        m[i] = m[i].max(floor * lo);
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

/// The slopes at every node `[a][b]` of the grid that the patches interpolate with: `∂Phi/∂i`
/// (`fi`, monotone in each position's curve), `∂Phi/∂θ` (`fx`) and `∂²Phi/∂θ∂i` (`fxi`).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Slopes {
    pub fi: Vec<Vec<f64>>,
    pub fx: Vec<Vec<f64>>,
    pub fxi: Vec<Vec<f64>>,
}

/// The slopes of the spline patches over the flux `values[a][b]`, the positions at spacing `htheta`
/// in θ, the currents `currents` from 0 A: in current, three-point and limited after Fritsch and
/// Carlson; in θ, the periodic cubic spline
/// through each current's flux; the cross slope, the periodic spline through the slopes in current.
pub(super) fn spline_slopes(values: &[Vec<f64>], currents: &[f64], htheta: f64) -> Slopes {
    let (nx, ni) = (values.len(), currents.len());
    let fi: Vec<Vec<f64>> = values.iter().map(|col| monotone_slopes(currents, col)).collect();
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
    Slopes { fi, fx, fxi }
}

/// The Hermite data of cell `(a, b)`: rows value at `a`, θ-slope at `a` (times `htheta`), value
/// at `a + 1`, θ-slope at `a + 1`; columns value at `b`, slope in current at `b` (times the
/// current span), value at `b + 1`, slope in current at `b + 1`.
pub(super) fn hermite_data(
    values: &[Vec<f64>],
    currents: &[f64],
    sl: &Slopes,
    htheta: f64,
    a: usize,
    b: usize,
) -> [[f64; 4]; 4] {
    let a1 = (a + 1) % values.len();
    let hi = currents[b + 1] - currents[b];
    let (fi, fx, fxi) = (&sl.fi, &sl.fx, &sl.fxi);
    let node = |aa: usize, d: usize| -> [f64; 4] {
        if d == 0 {
            [values[aa][b], hi * fi[aa][b], values[aa][b + 1], hi * fi[aa][b + 1]]
        } else {
            [htheta * fx[aa][b], htheta * hi * fxi[aa][b], htheta * fx[aa][b + 1], htheta * hi * fxi[aa][b + 1]]
        }
    };
    [node(a, 0), node(a, 1), node(a1, 0), node(a1, 1)]
}

/// The flux coefficients of cell `(a, b)` with the node slopes `sl` (the first 16 numbers of its
/// [`Cell`]).
fn flux_coefficients(values: &[Vec<f64>], currents: &[f64], sl: &Slopes, htheta: f64, a: usize, b: usize) -> [f64; 16] {
    hermite_coefficients(&hermite_data(values, currents, sl, htheta, a, b))
}

/// The 16 coefficients `C[m][n]` of `Phi = Σ C s^m t^n` (row-major) from the Hermite data `gm`
/// ([`hermite_data`]): `C = H G Hᵀ`.
pub(super) fn hermite_coefficients(gm: &[[f64; 4]; 4]) -> [f64; 16] {
    let mut hg = [[0.0; 4]; 4];
    for (r, row) in hg.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|q| HERMITE[r][q] * gm[q][c]).sum();
        }
    }
    let mut out = [0.0; 16];
    for m in 0..4 {
        for n in 0..4 {
            out[4 * m + n] = (0..4).map(|q| hg[m][q] * HERMITE[n][q]).sum();
        }
    }
    out
}

/// One cell's numbers: 16 coefficients `C[m][n]` of `Phi = Σ C s^m t^n` (row-major), 4 of the
/// cumulative co-energy below the cell (`Σ c_m s^m`), 15 of the torque from [`TORQUE`] on, and the
/// cell's first current and current span from [`SPAN`] on.
pub(super) type Cell = [f64; CELL];
/// Numbers per cell (the last three unused: five cache lines).
pub(super) const CELL: usize = 40;
/// Where a cell's torque coefficients start: `∂W'/∂x = Σ_m s^m Σ_n c[TORQUE + 5 m + n] t^n`.
pub(super) const TORQUE: usize = 20;
/// Where a cell's first current (A) and its current span (A) are.
pub(super) const SPAN: usize = 35;

/// Monomial coefficients of the cubic Hermite on `[0, 1]` from `[p0, m0, p1, m1]` (slopes scaled).
const HERMITE: [[f64; 4]; 4] =
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-3.0, -2.0, 3.0, -1.0], [2.0, 1.0, -2.0, 1.0]];

/// The cells of the model (`TabulatedModel::cells`) over the flux `values[a][b]`, the positions at
/// spacing `htheta` in θ, the currents `currents` from 0 A, with the node slopes `sl`
/// ([`spline_slopes`], or those the monotonicity repair made).
pub(super) fn cells(values: &[Vec<f64>], currents: &[f64], htheta: f64, dsdx: f64, sl: &Slopes) -> Vec<Cell> {
    let (nx, ni) = (values.len(), currents.len());
    let mut cells = Vec::with_capacity(nx * (ni - 1));
    for a in 0..nx {
        let mut cum = [0.0f64; 4];
        for b in 0..ni - 1 {
            let hi = currents[b + 1] - currents[b];
            let mut cell = [0.0; CELL];
            cell[..16].copy_from_slice(&flux_coefficients(values, currents, sl, htheta, a, b));
            cell[16..20].copy_from_slice(&cum);
            for (m, c) in cum.iter_mut().enumerate() {
                *c += hi * (0..4).map(|n| cell[4 * m + n] / (n + 1) as f64).sum::<f64>();
            }
            // The torque's own coefficients: `∂W'/∂x = Σ_m s^m Σ_n E[m][n] t^n` (m < 3, n < 5), the
            // s-derivative of the cumulative co-energy below and of the cell's quartic in `t`.
            for m in 0..3 {
                let k = (m + 1) as f64 * dsdx;
                cell[TORQUE + 5 * m] = k * cell[17 + m];
                for n in 0..4 {
                    cell[TORQUE + 5 * m + n + 1] = k * hi * cell[4 * (m + 1) + n] / (n + 1) as f64;
                }
            }
            (cell[SPAN], cell[SPAN + 1]) = (currents[b], hi);
            cells.push(cell);
        }
    }
    cells
}

/// One cell at a fixed position `s`: its cubic in `t` (`Phi = Σ cn_n t^n`), the `s`-derivatives of
/// those coefficients, the cumulative co-energy below the cell and its `s`-derivative, and the
/// cell's current span `hi`.
pub(super) struct Patch {
    pub cn: [f64; 4],
    pub ds: [f64; 4],
    pub cum: f64,
    pub cumd: f64,
    pub hi: f64,
}

impl Patch {
    #[inline(always)]
    pub(super) fn new(c: &Cell, s: f64, hi: f64) -> Self {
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
    pub(super) fn coenergy(&self, t: f64) -> (f64, f64) {
        let (cn, ds, hi) = (&self.cn, &self.ds, self.hi);
        (
            self.cum + hi * t * (cn[0] + t * (cn[1] / 2.0 + t * (cn[2] / 3.0 + t * cn[3] / 4.0))),
            self.cumd + hi * t * (ds[0] + t * (ds[1] / 2.0 + t * (ds[2] / 3.0 + t * ds[3] / 4.0))),
        )
    }
    /// Flux at the top of the cell (`t = 1`).
    #[inline(always)]
    pub(super) fn top_flux(&self) -> f64 {
        self.cn[0] + self.cn[1] + self.cn[2] + self.cn[3]
    }
    /// `∂Phi/∂i` at the top of the cell.
    #[inline(always)]
    pub(super) fn top_slope(&self) -> f64 {
        (self.cn[1] + 2.0 * self.cn[2] + 3.0 * self.cn[3]) / self.hi
    }
    /// The linear extension `e` amperes above the top of the cell: `(Phi, ∂Phi/∂i, W', ∂W'/∂s)`.
    #[inline(always)]
    pub(super) fn beyond(&self, e: f64) -> (f64, f64, f64, f64) {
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

/// `Σ_m C[m][n] s^m` for n = 0..4.
#[inline(always)]
pub(super) fn column(c: &Cell, s: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (n, o) in out.iter_mut().enumerate() {
        *o = c[n] + s * (c[4 + n] + s * (c[8 + n] + s * c[12 + n]));
    }
    out
}

/// `Σ_m m C[m][n] s^(m-1)` for n = 0..4.
#[inline(always)]
pub(super) fn dcolumn(c: &Cell, s: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (n, o) in out.iter_mut().enumerate() {
        *o = c[4 + n] + s * (2.0 * c[8 + n] + 3.0 * s * c[12 + n]);
    }
    out
}

/// A cell's cubic in current at one position, `Phi = Σ c_n t^n`, laid out for the inversion: the
/// value and the slope `∂Phi/∂t` side by side at each Horner step, `[c3, 0, c2, 3 c3, c1, 2 c2, c0,
/// c1]`, so that both come from three multiply-adds of pairs (no shuffles, no products by 2 and 3 in
/// the Newton loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Cubic(pub [f64; 8]);

impl Cubic {
    /// From the monomial coefficients `c_0..c_3`.
    #[inline(always)]
    pub(super) fn new(c: [f64; 4]) -> Self {
        Cubic([c[3], 0.0, c[2], 3.0 * c[3], c[1], 2.0 * c[2], c[0], c[1]])
    }
    /// The monomial coefficient `c_n`.
    #[inline(always)]
    pub(super) fn c(&self, n: usize) -> f64 {
        self.0[6 - 2 * n]
    }
    /// `(Phi, ∂Phi/∂t)` at `t`.
    #[inline(always)]
    pub(super) fn value_slope(&self, t: f64) -> (f64, f64) {
        let q = &self.0;
        let (mut v, mut d) = (q[0], q[1]);
        v = v * t + q[2];
        d = d * t + q[3];
        v = v * t + q[4];
        d = d * t + q[5];
        v = v * t + q[6];
        d = d * t + q[7];
        (v, d)
    }
    /// `∂Phi/∂t` at `t`.
    #[inline(always)]
    pub(super) fn slope(&self, t: f64) -> f64 {
        let q = &self.0;
        (q[3] * t + q[5]) * t + q[7]
    }
}

/// `t` in `[0, 1]` with `Σ c_n t^n = f`, for a cubic increasing on `[0, 1]` with `c_0 <= f <= P(1)`
/// (`p1`): Newton from the secant guess, kept in a shrinking bracket.
#[inline]
pub(super) fn solve_cubic(c: &Cubic, p1: f64, f: f64) -> f64 {
    let c0 = c.c(0);
    let span = p1 - c0;
    // The start: the inverse function t(Phi) as the cubic Hermite through the cell's ends with the
    // inverse slopes there (fourth-order close on smooth data, so two or three Newton steps follow).
    let (d0, d1) = (c.slope(0.0), c.slope(1.0));
    let t = if span > 0.0 && d0 > 0.0 && d1 > 0.0 {
        let u = ((f - c0) / span).clamp(0.0, 1.0);
        let (m0, m1) = (span / d0, span / d1);
        let g = u * u * (3.0 - 2.0 * u) + (m0 * (u - 1.0) * (u - 1.0) + m1 * u * (u - 1.0)) * u;
        g.clamp(0.0, 1.0)
    } else if span > 0.0 {
        ((f - c0) / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    // Newton converges quadratically: after a Newton step below 1e-9 the error is below 1e-17.
    newton_near(c, f, t, 1e-9)
}

/// `t` in `[0, 1]` with `Σ c_n t^n = f` by plain Newton from `t0` near the root (the fraction of
/// the evaluation before, at a nearby position and flux): up to four steps while they stay in the
/// cell, returning after a step smaller than `tol` as [`newton_cubic`] does; anything else (a step
/// leaving the cell, a slow start) falls back to the bracketed [`newton_cubic`] from `t0`.
#[inline(always)]
pub(super) fn newton_near(c: &Cubic, f: f64, t0: f64, tol: f64) -> f64 {
    let mut t = t0;
    for _ in 0..4 {
        let (v, d) = c.value_slope(t);
        let step = (v - f) / d;
        t -= step;
        // Also false for a NaN (a zero slope cannot occur: the cell's cubic is proved increasing).
        if !(0.0..=1.0).contains(&t) {
            break;
        }
        if step.abs() <= tol {
            return t;
        }
    }
    newton_cubic(c, f, t0, tol)
}

/// `t` in `[0, 1]` with `Σ c_n t^n = f` by Newton from `t0`, kept in a shrinking bracket (a step
/// leaving it bisects instead), returning after a Newton step smaller than `tol` (quadratic
/// convergence: the error after it is of order `tol²`).
#[inline(never)]
pub(super) fn newton_cubic(c: &Cubic, f: f64, t0: f64, tol: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut t = t0.clamp(0.0, 1.0);
    for _ in 0..40 {
        let (p, d) = c.value_slope(t);
        let v = p - f;
        if v > 0.0 {
            hi = t;
        } else {
            lo = t;
        }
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

#[cfg(test)]
mod tests {
    use super::*;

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
}

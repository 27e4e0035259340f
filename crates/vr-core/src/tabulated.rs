//! A tabulated magnetic model, the way FEA or measurement data arrive: flux linkage over a grid of
//! current and position, turned into `i(x, Phi)`.
//!
//! Construction: at each tabulated position the curve `Phi(i)` is inverted to `i(Phi)` by monotone
//! cubic Hermite interpolation (Fritsch-Carlson) onto uniform flux nodes `Phi_m` (values `v_m` and
//! slopes `d_m`, odd extension to negative flux, linear extension past the last node). Across
//! positions every node's value and slope is a trigonometric interpolant over one tooth period (exact
//! at the tabulated positions, periodic, smooth). The energy `W = ∫ i dPhi` is integrated exactly
//! from the Hermite pieces, with the cumulative node integrals kept as trigonometric series too, and
//! the torque is `T = -∂W/∂x` from the analytic derivatives of those series: torque, current and
//! energy are consistent by construction, so the energy balance holds for a tabulated motor as for
//! the separable one.

use crate::magnetics::MagneticModel;
use crate::separable::TorqueCoefficient;
use crate::{CoreError, Result};

/// One row of a flux map: position, current, flux linkage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxMapRow {
    /// Position (rad or m).
    pub position: f64,
    /// Current (A), non-negative.
    pub current_a: f64,
    /// Flux linkage (Wb).
    pub flux_wb: f64,
}

/// A trigonometric series over one period: `a0 + Σ a_h cos(h θ) + b_h sin(h θ)`, `θ = k x`.
#[derive(Debug, Clone, PartialEq)]
struct Trig {
    a: Vec<f64>,
    b: Vec<f64>,
}

impl Trig {
    /// The interpolant of `y_j` at `θ_j = θ0 + 2π j / N`.
    fn interpolate(theta0: f64, y: &[f64]) -> Trig {
        let n = y.len();
        let hmax = n / 2;
        let mut a = vec![0.0; hmax + 1];
        let mut b = vec![0.0; hmax + 1];
        for h in 0..=hmax {
            let (mut sa, mut sb) = (0.0, 0.0);
            for (j, yj) in y.iter().enumerate() {
                let th = h as f64 * (theta0 + 2.0 * std::f64::consts::PI * j as f64 / n as f64);
                sa += yj * th.cos();
                sb += yj * th.sin();
            }
            let w = if h == 0 || (n % 2 == 0 && h == hmax) { 1.0 / n as f64 } else { 2.0 / n as f64 };
            a[h] = w * sa;
            b[h] = if n % 2 == 0 && h == hmax { 0.0 } else { w * sb };
        }
        Trig { a, b }
    }
    fn scaled_sum(terms: &[(&Trig, f64)]) -> Trig {
        let len = terms[0].0.a.len();
        let mut a = vec![0.0; len];
        let mut b = vec![0.0; len];
        for (t, w) in terms {
            for h in 0..len {
                a[h] += w * t.a[h];
                b[h] += w * t.b[h];
            }
        }
        Trig { a, b }
    }
    /// Value and θ-derivative, given `cos(hθ)`, `sin(hθ)` for h = 0..len.
    #[inline]
    fn eval(&self, c: &[f64], s: &[f64]) -> (f64, f64) {
        let (mut v, mut d) = (0.0, 0.0);
        for h in 0..self.a.len() {
            v += self.a[h] * c[h] + self.b[h] * s[h];
            d += h as f64 * (self.b[h] * c[h] - self.a[h] * s[h]);
        }
        (v, d)
    }
}

/// The tabulated model. Build it with [`TabulatedModel::from_rows`].
#[derive(Debug, Clone, PartialEq)]
pub struct TabulatedModel {
    k: f64,
    dphi: f64,
    /// Per flux node: value `v_m(θ)`, slope `d_m(θ)`, cumulative integral `C_m(θ) = ∫_0^{Phi_m} i`.
    value: Vec<Trig>,
    slope: Vec<Trig>,
    cumulative: Vec<Trig>,
    harmonics: usize,
    max_table_flux: f64,
}

fn err(row: usize, reason: String) -> CoreError {
    CoreError::Inconsistent { field: format!("flux map row {row}"), reason }
}

/// Fritsch-Carlson slopes of a monotone sequence.
fn monotone_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let delta: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / (x[i + 1] - x[i])).collect();
    let mut m = vec![0.0; n];
    m[0] = delta[0];
    m[n - 1] = delta[n - 2];
    for i in 1..n - 1 {
        m[i] = if delta[i - 1] * delta[i] <= 0.0 { 0.0 } else { 0.5 * (delta[i - 1] + delta[i]) };
    }
    for i in 0..n - 1 {
        if delta[i] == 0.0 {
            m[i] = 0.0;
            m[i + 1] = 0.0;
            continue;
        }
        let (a, b) = (m[i] / delta[i], m[i + 1] / delta[i]);
        let s = a * a + b * b;
        if s > 9.0 {
            let t = 3.0 / s.sqrt();
            m[i] = t * a * delta[i];
            m[i + 1] = t * b * delta[i];
        }
    }
    m
}

/// Cubic Hermite on `[x0, x1]` at `x`: value.
fn hermite(x0: f64, x1: f64, y0: f64, y1: f64, m0: f64, m1: f64, x: f64) -> (f64, f64) {
    let h = x1 - x0;
    let t = (x - x0) / h;
    let (t2, t3) = (t * t, t * t * t);
    let v = (2.0 * t3 - 3.0 * t2 + 1.0) * y0
        + (t3 - 2.0 * t2 + t) * h * m0
        + (-2.0 * t3 + 3.0 * t2) * y1
        + (t3 - t2) * h * m1;
    let d = ((6.0 * t2 - 6.0 * t) * y0
        + (3.0 * t2 - 4.0 * t + 1.0) * h * m0
        + (-6.0 * t2 + 6.0 * t) * y1
        + (3.0 * t2 - 2.0 * t) * h * m1)
        / h;
    (v, d)
}

const FLUX_NODES: usize = 48;

impl TabulatedModel {
    /// From a flux map over one tooth period `period` (spatial frequency `k = 2π / period`): a
    /// rectangular grid of at least 4 equally spaced positions covering exactly one step and at least
    /// 4 currents from 0, flux strictly increasing in current at every position.
    pub fn from_rows(rows: &[FluxMapRow], period: f64) -> Result<Self> {
        if !(period.is_finite() && period > 0.0) {
            return Err(CoreError::out_of_range("period", period, "a positive tooth period"));
        }
        for (n, r) in rows.iter().enumerate() {
            if !(r.position.is_finite() && r.current_a.is_finite() && r.flux_wb.is_finite()) {
                return Err(err(n, "a number is not finite".into()));
            }
        }
        let mut positions: Vec<f64> = rows.iter().map(|r| r.position).collect();
        positions.sort_by(f64::total_cmp);
        positions.dedup();
        let mut currents: Vec<f64> = rows.iter().map(|r| r.current_a).collect();
        currents.sort_by(f64::total_cmp);
        currents.dedup();
        let (nx, ni) = (positions.len(), currents.len());
        if nx < 4 || ni < 4 {
            return Err(CoreError::out_of_range(
                "flux map",
                format!("{nx} positions x {ni} currents"),
                "at least 4 points on each axis",
            ));
        }
        if rows.len() != nx * ni {
            // Find a missing combination to name.
            for (a, x) in positions.iter().enumerate() {
                let here = rows.iter().filter(|r| r.position == *x).count();
                if here != ni {
                    let first = rows.iter().position(|r| r.position == *x).unwrap_or(0);
                    return Err(err(
                        first,
                        format!("ragged grid: position {x} has {here} currents, the grid has {ni} (position {a})"),
                    ));
                }
            }
            return Err(err(0, "ragged grid: duplicated rows".into()));
        }
        // Positions equally spaced over exactly one step.
        let spacing = period / nx as f64;
        for (a, x) in positions.iter().enumerate() {
            let expected = positions[0] + a as f64 * spacing;
            if (x - expected).abs() > 1e-6 * period {
                let row = rows.iter().position(|r| r.position == *x).unwrap_or(0);
                return Err(err(
                    row,
                    format!("positions must be {nx} equally spaced points over one step of {period} (spacing {spacing}); {x} should be {expected}"),
                ));
            }
        }
        if currents[0] != 0.0 {
            return Err(err(0, format!("the currents must start at 0 A, not {}", currents[0])));
        }
        // Columns: flux against current at each position.
        let mut columns = vec![vec![0.0; ni]; nx];
        for (n, r) in rows.iter().enumerate() {
            let a = positions.partition_point(|p| *p < r.position);
            let b = currents.partition_point(|c| *c < r.current_a);
            columns[a][b] = r.flux_wb;
            let _ = n;
        }
        for (a, col) in columns.iter().enumerate() {
            for b in 1..ni {
                if !(col[b] > col[b - 1]) {
                    let row =
                        rows.iter().position(|r| r.position == positions[a] && r.current_a == currents[b]).unwrap_or(0);
                    return Err(err(
                        row,
                        format!(
                            "flux not increasing in current at position {} between {} A and {} A",
                            positions[a],
                            currents[b - 1],
                            currents[b]
                        ),
                    ));
                }
            }
            if col[0].abs() > 1e-9 * col[ni - 1].abs() {
                return Err(err(a, format!("the flux at 0 A must be 0 (hysteresis-free), found {}", col[0])));
            }
        }
        let phi_max = columns.iter().map(|c| c[ni - 1]).fold(f64::INFINITY, f64::min);
        let dphi = phi_max / (FLUX_NODES - 1) as f64;
        // i(Phi) per position on the flux nodes.
        let mut vals = vec![vec![0.0; nx]; FLUX_NODES];
        let mut slps = vec![vec![0.0; nx]; FLUX_NODES];
        for (a, col) in columns.iter().enumerate() {
            let m = monotone_slopes(col, &currents);
            for q in 0..FLUX_NODES {
                let phi = q as f64 * dphi;
                let seg = (col.partition_point(|f| *f <= phi)).clamp(1, ni - 1) - 1;
                let (v, d) = hermite(col[seg], col[seg + 1], currents[seg], currents[seg + 1], m[seg], m[seg + 1], phi);
                vals[q][a] = v;
                slps[q][a] = d.max(1e-12);
            }
            vals[0][a] = 0.0;
        }
        let k = 2.0 * std::f64::consts::PI / period;
        let theta0 = k * positions[0];
        let value: Vec<Trig> = vals.iter().map(|y| Trig::interpolate(theta0, y)).collect();
        let slope: Vec<Trig> = slps.iter().map(|y| Trig::interpolate(theta0, y)).collect();
        // C_0 = 0, C_{m+1} = C_m + Δ (v_m + v_{m+1}) / 2 + Δ² (d_m - d_{m+1}) / 12.
        let zero = Trig { a: vec![0.0; value[0].a.len()], b: vec![0.0; value[0].a.len()] };
        let mut cumulative = vec![zero];
        for q in 0..FLUX_NODES - 1 {
            let next = Trig::scaled_sum(&[
                (&cumulative[q], 1.0),
                (&value[q], 0.5 * dphi),
                (&value[q + 1], 0.5 * dphi),
                (&slope[q], dphi * dphi / 12.0),
                (&slope[q + 1], -dphi * dphi / 12.0),
            ]);
            cumulative.push(next);
        }
        let harmonics = value[0].a.len();
        Ok(TabulatedModel { k, dphi, value, slope, cumulative, harmonics, max_table_flux: phi_max })
    }

    /// The largest flux the table covers at every position (Wb); the model extends linearly beyond.
    pub fn max_table_flux(&self) -> f64 {
        self.max_table_flux
    }

    #[inline]
    fn trig_basis(&self, x: f64, c: &mut [f64; 64], s: &mut [f64; 64]) {
        let (s1, c1) = (self.k * x).sin_cos();
        c[0] = 1.0;
        s[0] = 0.0;
        for h in 1..self.harmonics {
            c[h] = c[h - 1] * c1 - s[h - 1] * s1;
            s[h] = s[h - 1] * c1 + c[h - 1] * s1;
        }
    }

    /// `(i, di/dPhi, W, dW/dx)` at `(x, Phi)`.
    fn eval_all(&self, x: f64, phi: f64) -> (f64, f64, f64, f64) {
        let (mut c, mut s) = ([0.0; 64], [0.0; 64]);
        self.trig_basis(x, &mut c, &mut s);
        let (c, s) = (&c[..self.harmonics], &s[..self.harmonics]);
        let a = phi.abs();
        let last = FLUX_NODES - 1;
        let q = ((a / self.dphi) as usize).min(last - 1);
        let (v0, v0x) = self.value[q].eval(c, s);
        let (v1, v1x) = self.value[q + 1].eval(c, s);
        let (d0, d0x) = self.slope[q].eval(c, s);
        let (d1, d1x) = self.slope[q + 1].eval(c, s);
        let (cq, cqx) = self.cumulative[q].eval(c, s);
        let h = self.dphi;
        let (i, di, w, wx);
        if a <= (last as f64) * h {
            let t = (a - q as f64 * h) / h;
            let (t2, t3, t4) = (t * t, t * t * t, t * t * t * t);
            let (b00, b10, b01, b11) = (2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + t, -2.0 * t3 + 3.0 * t2, t3 - t2);
            i = b00 * v0 + b10 * h * d0 + b01 * v1 + b11 * h * d1;
            di = ((6.0 * t2 - 6.0 * t) * v0
                + (3.0 * t2 - 4.0 * t + 1.0) * h * d0
                + (-6.0 * t2 + 6.0 * t) * v1
                + (3.0 * t2 - 2.0 * t) * h * d1)
                / h;
            // ∫_0^t of the basis functions, times h.
            let (g00, g10, g01, g11) =
                (0.5 * t4 - t3 + t, 0.25 * t4 - 2.0 / 3.0 * t3 + 0.5 * t2, -0.5 * t4 + t3, 0.25 * t4 - t3 / 3.0);
            w = cq + h * (g00 * v0 + g10 * h * d0 + g01 * v1 + g11 * h * d1);
            wx = cqx + h * (g00 * v0x + g10 * h * d0x + g01 * v1x + g11 * h * d1x);
        } else {
            // Linear past the last node, with its slope.
            let e = a - last as f64 * h;
            let (cl, clx) = self.cumulative[last].eval(c, s);
            i = v1 + d1 * e;
            di = d1;
            w = cl + v1 * e + 0.5 * d1 * e * e;
            wx = clx + v1x * e + 0.5 * d1x * e * e;
        }
        // θ-derivatives to x-derivatives.
        (i.copysign(phi), di, w, wx * self.k)
    }
}

impl MagneticModel for TabulatedModel {
    fn current(&self, x: f64, phi: f64) -> f64 {
        self.eval_all(x, phi).0
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        self.eval_all(x, phi).1
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        -self.eval_all(x, phi).3
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        self.eval_all(x, phi).2
    }
}

impl TorqueCoefficient for TabulatedModel {
    /// The small-flux limit `lim T / Phi² = -1/2 d(∂i/∂Phi at 0)/dx`: exact for the unsaturated motor,
    /// an approximation once the iron saturates (the torque of a tabulated model is not `Phi² h(x)`).
    fn torque_coefficient(&self, x: f64) -> f64 {
        let (mut c, mut s) = ([0.0; 64], [0.0; 64]);
        self.trig_basis(x, &mut c, &mut s);
        let (_, dx) = self.slope[0].eval(&c[..self.harmonics], &s[..self.harmonics]);
        -0.5 * dx * self.k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conformance;

    /// An 8/6 SRM-like flux map: `Phi = L_u i + w(x) Psi_s (1 - exp(-i (L_a - L_u) / Psi_s))`.
    fn rows(nx: usize, ni: usize) -> Vec<FluxMapRow> {
        let period = 2.0 * std::f64::consts::PI / 6.0;
        let mut out = Vec::new();
        for a in 0..nx {
            let x = period * a as f64 / nx as f64;
            let w = 0.5 * (1.0 + (6.0 * x).cos());
            for b in 0..ni {
                let i = 20.0 * b as f64 / (ni - 1) as f64;
                out.push(FluxMapRow {
                    position: x,
                    current_a: i,
                    flux_wb: 0.008 * i + w * 0.35 * (1.0 - (-i * 0.052 / 0.35).exp()),
                });
            }
        }
        out
    }

    #[test]
    fn passes_the_conformance_kit_and_reproduces_the_table() {
        let period = 2.0 * std::f64::consts::PI / 6.0;
        let r = rows(24, 21);
        let m = TabulatedModel::from_rows(&r, period).unwrap();
        let lim = m.max_table_flux();
        conformance::check(
            &m,
            period,
            lim,
            &conformance::ConformanceOptions { derivative_tolerance: 2e-5, ..Default::default() },
        )
        .unwrap();
        // At the tabulated points the model gives back the current (within the Hermite inversion).
        for row in r.iter().filter(|row| row.flux_wb < lim) {
            let i = m.current(row.position, row.flux_wb);
            assert!((i - row.current_a).abs() < 0.02 + 1e-3 * row.current_a, "{row:?}: {i}");
        }
    }

    #[test]
    fn bad_tables_are_refused_naming_the_row() {
        let period = 2.0 * std::f64::consts::PI / 6.0;
        let mut r = rows(8, 6);
        r[9].flux_wb = r[8].flux_wb; // column 1, not increasing
        let e = TabulatedModel::from_rows(&r, period).unwrap_err().to_string();
        assert!(e.contains("row 9") && e.contains("not increasing"), "{e}");
        let mut r = rows(8, 6);
        r.remove(13);
        assert!(TabulatedModel::from_rows(&r, period).unwrap_err().to_string().contains("ragged"));
        assert!(TabulatedModel::from_rows(&rows(3, 6), period).unwrap_err().to_string().contains("at least 4"));
        assert!(TabulatedModel::from_rows(&rows(8, 3), period).unwrap_err().to_string().contains("at least 4"));
        // Positions covering half a step.
        let e = TabulatedModel::from_rows(&rows(8, 6), 2.0 * period).unwrap_err().to_string();
        assert!(e.contains("one step"), "{e}");
    }
}

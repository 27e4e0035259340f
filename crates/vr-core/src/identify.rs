//! Identification of the separable model from locked-rotor measurements (paper, Sections III and VI).
//!
//! Library API over slices, no file I/O. The flux experiment gives, at each blocked position, the
//! voltage and current under a periodic voltage; the flux follows from eq. (37),
//! `Phi = K + ∫ (v - r i) dt`, with the drift over whole periods removed and `K` chosen so that the
//! curve is symmetric about zero. The torque experiment gives static torque at DC currents.
//!
//! - Method A (III-A): `R°(x_n)` from the slope of each flux curve near the origin (15), `R0` and
//!   `R_m` by least squares on (16), then `F*` (orders 2..H) from (17) by least squares.
//! - Method B (III-B): `dR/dx = -2T/Phi²` at each torque sample (18), `Phi` read from the flux curves at
//!   the measured current (trigonometric interpolation between the measured positions), `R_m` by least
//!   squares on (19) with `R0 = 0`, then `F` (orders 1..H) by least squares on all flux samples.
//!
//! The number of harmonics `L` and the polynomial order `H` are chosen from the data unless given (the
//! smallest `L` whose leave-one-position-out squared error is within 50 % of the best, the smallest `H` whose
//! RMS residual is within 1 % of the best); a polynomial whose current is not strictly increasing in flux over the
//! measured range at every position is rejected.

use nalgebra::{DMatrix, DVector};

use crate::magnetics::MagneticModel;
use crate::separable::{FourierReluctance, IronPolynomial, SeparableModel};
use crate::{CoreError, Result};

/// Which of the paper's two methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Current and flux only (III-A).
    A,
    /// Current, flux and torque (III-B).
    B,
}

/// One row of the flux experiment (CSV `position,time_s,voltage_v,current_a`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxRow {
    /// Blocked position (rad or m).
    pub position: f64,
    /// Time (s).
    pub time_s: f64,
    /// Phase voltage (V).
    pub voltage_v: f64,
    /// Phase current (A).
    pub current_a: f64,
}

/// One row of the torque experiment (CSV `position,current_a,torque`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueRow {
    /// Blocked position.
    pub position: f64,
    /// DC current (A).
    pub current_a: f64,
    /// Static torque (N·m or N).
    pub torque: f64,
}

/// What the identification needs besides the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyOptions {
    /// Method A or B.
    pub method: Method,
    /// Spatial frequency of the teeth `k`.
    pub k: f64,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// Harmonics `L`; `None` chooses from the data.
    pub harmonics: Option<usize>,
    /// Polynomial order `H`; `None` chooses from the data.
    pub poly: Option<usize>,
}

/// One position's flux curve.
#[derive(Debug, Clone, PartialEq)]
pub struct FluxCurve {
    /// Position.
    pub position: f64,
    /// Index of its first row in the input.
    pub first_row: usize,
    /// Time (s).
    pub time_s: Vec<f64>,
    /// Measured voltage (V).
    pub voltage_v: Vec<f64>,
    /// Measured current (A).
    pub current_a: Vec<f64>,
    /// Current less the sensor offset (A).
    pub current_corrected_a: Vec<f64>,
    /// Flux from (37) (Wb).
    pub flux_wb: Vec<f64>,
    /// Estimated current-sensor offset (A).
    pub current_offset_a: f64,
    /// Period of the applied voltage (s).
    pub period_s: f64,
}

/// The result of an identification.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// The identified model.
    pub model: SeparableModel,
    /// The flux curves, one per position.
    pub curves: Vec<FluxCurve>,
    /// Method A: `(x_n, R°(x_n))` samples; method B: `(x_s, dR/dx)` samples from (18).
    pub reluctance_samples: Vec<(f64, f64)>,
    /// `100 RMS(T_est - T_meas) / max|T_meas|` over the torque experiment.
    pub torque_error_percent: f64,
    /// The same for each current level `(current, error %)`.
    pub torque_error_by_current: Vec<(f64, f64)>,
    /// `100 RMS(i_model - i_meas) / max|i_meas|` over every flux sample.
    pub current_error_percent: f64,
    /// Largest |flux| measured (Wb).
    pub max_flux_wb: f64,
    /// Harmonics used.
    pub harmonics: usize,
    /// Polynomial order used.
    pub poly: usize,
}

fn bad(field: &str, value: impl ToString, expected: &str) -> CoreError {
    CoreError::out_of_range(field, value, expected)
}

/// Group the flux rows by position (consecutive rows with the same position) and compute each
/// position's flux by (37).
pub fn flux_curves(rows: &[FluxRow], resistance_ohm: f64) -> Result<Vec<FluxCurve>> {
    if !(resistance_ohm.is_finite() && resistance_ohm > 0.0) {
        return Err(bad("resistance", resistance_ohm, "a positive resistance in Ω"));
    }
    let mut curves = Vec::new();
    let mut start = 0;
    while start < rows.len() {
        let pos = rows[start].position;
        let mut end = start;
        while end < rows.len() && rows[end].position == pos {
            end += 1;
        }
        curves.push(one_curve(&rows[start..end], start, resistance_ohm)?);
        start = end;
    }
    if curves.is_empty() {
        return Err(bad("flux experiment", "no rows", "at least one position"));
    }
    Ok(curves)
}

fn one_curve(rows: &[FluxRow], first_row: usize, r: f64) -> Result<FluxCurve> {
    for (n, w) in rows.iter().enumerate() {
        if !(w.time_s.is_finite() && w.voltage_v.is_finite() && w.current_a.is_finite() && w.position.is_finite()) {
            return Err(bad(&format!("flux row {}", first_row + n), "a non-finite number", "finite numbers"));
        }
        if n > 0 && !(w.time_s > rows[n - 1].time_s) {
            return Err(bad(
                &format!("flux row {} time_s", first_row + n),
                w.time_s,
                "time increasing within a position",
            ));
        }
    }
    let t: Vec<f64> = rows.iter().map(|w| w.time_s).collect();
    let v: Vec<f64> = rows.iter().map(|w| w.voltage_v).collect();
    let i: Vec<f64> = rows.iter().map(|w| w.current_a).collect();
    // Whole periods of the applied voltage: between its first and last upward zero crossing.
    let mut ups = Vec::new();
    for n in 1..v.len() {
        if v[n - 1] < 0.0 && v[n] >= 0.0 {
            let f = -v[n - 1] / (v[n] - v[n - 1]);
            ups.push((n, t[n - 1] + f * (t[n] - t[n - 1])));
        }
    }
    // Noise can give several crossings close together: keep crossings at least a quarter of the median spacing apart.
    let (ta, tb, period) = whole_periods(&ups).ok_or_else(|| {
        bad(
            &format!("flux experiment at position {}", rows[0].position),
            format!("{} upward zero crossings of the voltage", ups.len()),
            "at least one whole period of the applied voltage",
        )
    })?;
    // The current-sensor offset: the true current has zero mean over whole periods (odd F, half-wave
    // symmetric voltage).
    let offset = mean_between(&t, &i, ta, tb);
    let ic: Vec<f64> = i.iter().map(|x| x - offset).collect();
    // Trapezoidal integration of v - r i.
    let mut phi = vec![0.0; t.len()];
    for n in 1..t.len() {
        let d0 = v[n - 1] - r * ic[n - 1];
        let d1 = v[n] - r * ic[n];
        phi[n] = phi[n - 1] + 0.5 * (d0 + d1) * (t[n] - t[n - 1]);
    }
    // Remove the drift: over whole periods the flux returns to itself.
    let drift = (interpolate(&t, &phi, tb) - interpolate(&t, &phi, ta)) / (tb - ta);
    for n in 0..t.len() {
        phi[n] -= drift * (t[n] - ta);
    }
    let a = t.partition_point(|x| *x < ta).min(t.len() - 1);
    let b = t.partition_point(|x| *x <= tb).saturating_sub(1).max(a);
    let (mx, mn) = phi[a..=b].iter().fold((f64::MIN, f64::MAX), |(x, y), p| (x.max(*p), y.min(*p)));
    let k = -0.5 * (mx + mn);
    for p in phi.iter_mut() {
        *p += k;
    }
    Ok(FluxCurve {
        position: rows[0].position,
        first_row,
        time_s: t,
        voltage_v: v,
        current_a: i,
        current_corrected_a: ic,
        flux_wb: phi,
        current_offset_a: offset,
        period_s: period,
    })
}

/// Linear interpolation of `y(t)` at `x` (clamped to the record).
fn interpolate(t: &[f64], y: &[f64], x: f64) -> f64 {
    let k = t.partition_point(|v| *v < x).clamp(1, t.len() - 1);
    let f = ((x - t[k - 1]) / (t[k] - t[k - 1])).clamp(0.0, 1.0);
    y[k - 1] + f * (y[k] - y[k - 1])
}

/// Mean of `y(t)` over `[ta, tb]` by the trapezoidal rule, with the partial end intervals.
fn mean_between(t: &[f64], y: &[f64], ta: f64, tb: f64) -> f64 {
    let mut area = 0.0;
    for n in 1..t.len() {
        let (lo, hi) = (t[n - 1].max(ta), t[n].min(tb));
        if hi > lo {
            area += 0.5 * (interpolate(t, y, lo) + interpolate(t, y, hi)) * (hi - lo);
        }
    }
    area / (tb - ta)
}

/// Times of the first and last upward crossing that span whole periods, and the period.
fn whole_periods(ups: &[(usize, f64)]) -> Option<(f64, f64, f64)> {
    if ups.len() < 2 {
        return None;
    }
    let mut gaps: Vec<f64> = ups.windows(2).map(|w| w[1].1 - w[0].1).collect();
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    let mut kept = vec![ups[0]];
    for &u in &ups[1..] {
        if u.1 - kept[kept.len() - 1].1 > 0.5 * median {
            kept.push(u);
        }
    }
    if kept.len() < 2 {
        return None;
    }
    let (first, last) = (kept[0], kept[kept.len() - 1]);
    let period = (last.1 - first.1) / (kept.len() - 1) as f64;
    Some((first.1, last.1, period))
}

/// Least squares `min |A c - b|` by SVD; refuses a rank-deficient system.
fn least_squares(a: &DMatrix<f64>, b: &DVector<f64>, what: &str) -> Result<DVector<f64>> {
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !(smin > 1e-10 * smax) {
        return Err(CoreError::Inconsistent {
            field: what.into(),
            reason: format!("the least-squares fit is rank-deficient (singular values {smin:.3e} of {smax:.3e})"),
        });
    }
    svd.solve(b, 0.0).map_err(|e| CoreError::Inconsistent { field: what.into(), reason: e.to_string() })
}

/// Fit `y = r0? + Σ c_m basis_m(m k x)` for m = 1..L; returns (r0, coefficients, rss).
fn fit_fourier(
    xs: &[f64],
    ys: &[f64],
    k: f64,
    l: usize,
    with_r0: bool,
    derivative: bool,
) -> Result<(f64, Vec<f64>, f64)> {
    let cols = l + usize::from(with_r0);
    let mut a = DMatrix::zeros(xs.len(), cols);
    for (r, x) in xs.iter().enumerate() {
        let mut c = 0;
        if with_r0 {
            a[(r, 0)] = 1.0;
            c = 1;
        }
        for m in 1..=l {
            let arg = m as f64 * k * x;
            // R = Σ R_m cos(m k x); dR/dx = -Σ R_m m k sin(m k x), eq. (19).
            a[(r, c + m - 1)] = if derivative { -(m as f64) * k * arg.sin() } else { arg.cos() };
        }
    }
    let b = DVector::from_column_slice(ys);
    let sol = least_squares(&a, &b, "reluctance harmonics")?;
    let rss = (&a * &sol - &b).norm_squared();
    let (r0, coefs) = if with_r0 { (sol[0], sol.as_slice()[1..].to_vec()) } else { (0.0, sol.as_slice().to_vec()) };
    Ok((r0, coefs, rss))
}

/// The positions must resolve `L` harmonics: at least `2L + 1` distinct positions.
fn check_resolvable(n_positions: usize, l: usize, what: &str) -> Result<()> {
    if n_positions < 2 * l + 1 {
        return Err(bad(
            "harmonics",
            l,
            &format!(
                "at most {} for {n_positions} distinct {what} positions (fewer positions than 2L+1)",
                (n_positions.max(1) - 1) / 2
            ),
        ));
    }
    Ok(())
}

fn distinct(xs: &[f64]) -> usize {
    let mut v: Vec<f64> = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v.len()
}

/// Choose `L` (or use the given one) and fit.
fn fit_reluctance(
    xs: &[f64],
    ys: &[f64],
    k: f64,
    given: Option<usize>,
    with_r0: bool,
    derivative: bool,
    what: &str,
) -> Result<(f64, Vec<f64>)> {
    let npos = distinct(xs);
    if let Some(l) = given {
        if l == 0 {
            return Err(bad("harmonics", 0, "at least 1"));
        }
        check_resolvable(npos, l, what)?;
        let (r0, c, _) = fit_fourier(xs, ys, k, l, with_r0, derivative)?;
        return Ok((r0, c));
    }
    let lmax = ((npos.max(1) - 1) / 2).min(12);
    if lmax == 0 {
        return Err(bad("positions", npos, "at least 3 distinct positions"));
    }
    // Leave-one-position-out cross-validation: each position's samples predicted from a fit to the
    // others; the smallest L whose squared error is within 50 % of the best one (a parsimony rule in
    // the spirit of one standard error: past the true order, more harmonics fit the flux read-out
    // errors that neighbouring positions share, and cross-validation cannot tell them from signal).
    let mut positions: Vec<f64> = xs.to_vec();
    positions.sort_by(f64::total_cmp);
    positions.dedup();
    let mut scores = Vec::new();
    for l in 1..=lmax {
        let cols = l + usize::from(with_r0);
        if positions.len() < cols + 1 {
            break;
        }
        let mut press = 0.0;
        let mut ok = true;
        for p in &positions {
            let (tx, ty): (Vec<f64>, Vec<f64>) =
                xs.iter().zip(ys).filter(|(x, _)| *x != p).map(|(x, y)| (*x, *y)).unzip();
            if distinct(&tx) < 2 * l + 1 {
                ok = false;
                break;
            }
            let Ok((r0, c, _)) = fit_fourier(&tx, &ty, k, l, with_r0, derivative) else {
                ok = false;
                break;
            };
            for (x, y) in xs.iter().zip(ys).filter(|(x, _)| *x == p) {
                press += (y - fourier_value(r0, &c, k, *x, derivative)).powi(2);
            }
        }
        if ok {
            scores.push((press, l));
        }
    }
    let best = scores.iter().map(|s| s.0).fold(f64::INFINITY, f64::min);
    let l = scores
        .iter()
        .find(|s| s.0 <= 1.5 * best)
        .map(|s| s.1)
        .ok_or_else(|| CoreError::Inconsistent { field: "reluctance harmonics".into(), reason: "no fit".into() })?;
    let (r0, c, _) = fit_fourier(xs, ys, k, l, with_r0, derivative)?;
    Ok((r0, c))
}

/// `R0 + Σ R_m cos(m k x)`, or its derivative in x.
fn fourier_value(r0: f64, c: &[f64], k: f64, x: f64, derivative: bool) -> f64 {
    let mut v = if derivative { 0.0 } else { r0 };
    for (m, cm) in c.iter().enumerate() {
        let mm = (m + 1) as f64;
        v += if derivative { -cm * mm * k * (mm * k * x).sin() } else { cm * (mm * k * x).cos() };
    }
    v
}

/// Fit `target = Σ_{r=lo..=h} F_r sign(Phi)|Phi|^r`, returning `[F_1..F_h]` (zeros below `lo`) and rss.
fn fit_poly(phi: &[f64], target: &[f64], lo: usize, h: usize) -> Result<(Vec<f64>, f64)> {
    let cols = h + 1 - lo;
    let mut a = DMatrix::zeros(phi.len(), cols);
    for (r, p) in phi.iter().enumerate() {
        let ap = p.abs();
        for c in 0..cols {
            a[(r, c)] = ap.powi((lo + c) as i32).copysign(*p);
        }
    }
    let b = DVector::from_column_slice(target);
    let sol = least_squares(&a, &b, "iron polynomial")?;
    let rss = (&a * &sol - &b).norm_squared();
    let mut f = vec![0.0; h];
    for c in 0..cols {
        f[lo + c - 1] = sol[c];
    }
    Ok((f, rss))
}

/// Is `F' + R(x) > 0` on `[0, max_flux]` at every position (dense grid)?
fn monotone(iron: &IronPolynomial, airgap: &FourierReluctance, max_flux: f64) -> bool {
    let period = 2.0 * std::f64::consts::PI / airgap.k();
    let rmin = (0..720).map(|n| airgap.value(period * n as f64 / 720.0)).fold(f64::INFINITY, f64::min);
    (0..=400).all(|n| iron.derivative(max_flux * n as f64 / 400.0) + rmin > 0.0)
}

/// Choose `H`: among the monotone fits of orders `lo..=9`, the smallest whose RMS residual is within 1 %
/// of the best (a plain information criterion keeps adding terms on tens of thousands of samples).
fn fit_iron(
    phi: &[f64],
    target: &[f64],
    lo: usize,
    given: Option<usize>,
    airgap: &FourierReluctance,
    max_flux: f64,
) -> Result<Vec<f64>> {
    let orders: Vec<usize> = match given {
        Some(h) if h >= lo => vec![h],
        Some(h) => return Err(bad("poly", h, &format!("at least {lo}"))),
        None => (lo.max(1)..=9).collect(),
    };
    let mut fits: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut last_err = None;
    for h in orders {
        match fit_poly(phi, target, lo, h) {
            Ok((f, rss)) => {
                let iron = IronPolynomial::new(f.clone())?;
                if !monotone(&iron, airgap, max_flux) {
                    last_err = Some(CoreError::Inconsistent {
                        field: "poly".into(),
                        reason: format!(
                            "order {h} folds back: the current is not increasing in flux within the measured range"
                        ),
                    });
                    continue;
                }
                fits.push((rss.sqrt(), f));
            }
            Err(e) => last_err = Some(e),
        }
    }
    let best = fits.iter().map(|f| f.0).fold(f64::INFINITY, f64::min);
    fits.into_iter().find(|f| f.0 <= 1.01 * best).map(|f| f.1).ok_or_else(|| {
        last_err.unwrap_or_else(|| CoreError::Inconsistent { field: "poly".into(), reason: "no fit".into() })
    })
}

/// A curve's samples `(current, flux)` sorted by current: the rising and falling branches together.
fn sorted_points(curve: &FluxCurve) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> =
        curve.current_corrected_a.iter().copied().zip(curve.flux_wb.iter().copied()).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// Flux at current `i` on a measured curve (sorted points), by a local linear fit around `i`.
fn flux_on_curve(pts: &[(f64, f64)], i: f64) -> Option<f64> {
    let (lo, hi) = (pts[0].0, pts[pts.len() - 1].0);
    if !(i >= lo && i <= hi) {
        return None;
    }
    // Local linear fit over a window of samples around i (smooths the noise).
    let idx = pts.partition_point(|p| p.0 < i);
    let w = 12usize;
    let a = idx.saturating_sub(w);
    let b = (idx + w).min(pts.len());
    let n = (b - a) as f64;
    let (mx, my) = pts[a..b].iter().fold((0.0, 0.0), |s, p| (s.0 + p.0 / n, s.1 + p.1 / n));
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for p in &pts[a..b] {
        sxy += (p.0 - mx) * (p.1 - my);
        sxx += (p.0 - mx) * (p.0 - mx);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Some(my + slope * (i - mx))
}

/// Trigonometric interpolation over one period from samples at fixed positions: the least-squares
/// cos/sin fit up to the resolvable order (exact interpolation for an odd count), its pseudo-inverse
/// computed once.
struct TrigInterpolator {
    k: f64,
    order: usize,
    pinv: DMatrix<f64>,
}

impl TrigInterpolator {
    fn new(xs: &[f64], k: f64) -> Result<Self> {
        let n = xs.len();
        let order = (n.max(1) - 1) / 2;
        let mut a = DMatrix::zeros(n, 2 * order + 1);
        for (r, xr) in xs.iter().enumerate() {
            a[(r, 0)] = 1.0;
            for m in 1..=order {
                let arg = m as f64 * k * xr;
                a[(r, 2 * m - 1)] = arg.cos();
                a[(r, 2 * m)] = arg.sin();
            }
        }
        let pinv = a
            .pseudo_inverse(1e-12)
            .map_err(|e| CoreError::Inconsistent { field: "flux positions".into(), reason: e.to_string() })?;
        Ok(TrigInterpolator { k, order, pinv })
    }
    fn eval(&self, ys: &[f64], x: f64) -> f64 {
        let c = &self.pinv * DVector::from_column_slice(ys);
        let mut v = c[0];
        for m in 1..=self.order {
            let arg = m as f64 * self.k * x;
            v += c[2 * m - 1] * arg.cos() + c[2 * m] * arg.sin();
        }
        v
    }
}

/// What a method fits: the air-gap part, `[F_1..F_H]`, and the reluctance samples it fitted to.
type MethodFit = (FourierReluctance, Vec<f64>, Vec<(f64, f64)>);

/// Method A (III-A): `R°` from the slopes near the origin (15), (16); `F*` from (17).
fn method_a(
    curves: &[FluxCurve],
    all_x: &[f64],
    all_phi: &[f64],
    all_i: &[f64],
    o: &IdentifyOptions,
    max_flux: f64,
) -> Result<MethodFit> {
    // R° from the slope near the origin: i = a Phi + c Phi³ on |Phi| < 0.35 max.
    let mut xs = Vec::new();
    let mut r0s = Vec::new();
    for c in curves {
        let lim = 0.35 * c.flux_wb.iter().fold(0.0f64, |m, p| m.max(p.abs()));
        let pts: Vec<(f64, f64)> = c
            .flux_wb
            .iter()
            .zip(&c.current_corrected_a)
            .filter(|(p, _)| p.abs() < lim)
            .map(|(p, i)| (*p, *i))
            .collect();
        let mut a = DMatrix::zeros(pts.len(), 2);
        let mut b = DVector::zeros(pts.len());
        for (r, (p, i)) in pts.iter().enumerate() {
            a[(r, 0)] = *p;
            a[(r, 1)] = p * p * p;
            b[r] = *i;
        }
        let sol = least_squares(&a, &b, &format!("slope near the origin at position {}", c.position))?;
        xs.push(c.position);
        r0s.push(sol[0]);
    }
    let (r0, cos) = fit_reluctance(&xs, &r0s, o.k, o.harmonics, true, false, "flux")?;
    let airgap = FourierReluctance::new(r0, cos, o.k)?;
    let target: Vec<f64> = all_x.iter().zip(all_phi).zip(all_i).map(|((x, p), i)| i - airgap.value(*x) * p).collect();
    let f = fit_iron(all_phi, &target, 2, o.poly, &airgap, max_flux)?;
    Ok((airgap, f, xs.into_iter().zip(r0s).collect::<Vec<_>>()))
}

/// Identify the separable model from the two experiments.
pub fn identify(flux_rows: &[FluxRow], torque_rows: &[TorqueRow], o: &IdentifyOptions) -> Result<Identification> {
    if !(o.k.is_finite() && o.k > 0.0) {
        return Err(bad("teeth/pitch", o.k, "a positive spatial frequency"));
    }
    let curves = flux_curves(flux_rows, o.resistance_ohm)?;
    let max_flux = curves.iter().flat_map(|c| c.flux_wb.iter()).fold(0.0f64, |m, p| m.max(p.abs()));
    let mut all_x = Vec::new();
    let mut all_phi = Vec::new();
    let mut all_i = Vec::new();
    for c in &curves {
        for (p, i) in c.flux_wb.iter().zip(&c.current_corrected_a) {
            all_x.push(c.position);
            all_phi.push(*p);
            all_i.push(*i);
        }
    }
    let (airgap, iron, samples) = match o.method {
        Method::A => {
            let (airgap, f, samples) = method_a(&curves, &all_x, &all_phi, &all_i, o, max_flux)?;
            (airgap, f, samples)
        }
        Method::B => {
            if torque_rows.is_empty() {
                return Err(bad("torque experiment", "no rows", "torque samples for method B"));
            }
            let px: Vec<f64> = curves.iter().map(|c| c.position).collect();
            let sorted: Vec<Vec<(f64, f64)>> = curves.iter().map(sorted_points).collect();
            let interp = TrigInterpolator::new(&px, o.k)?;
            // Between measured positions the flux comes from a first model (method A) plus the
            // interpolated difference between the measured curves and that model: the model carries
            // the harmonics the positions cannot resolve, the interpolation only a small smooth residue.
            let first = method_a(
                &curves,
                &all_x,
                &all_phi,
                &all_i,
                &IdentifyOptions { harmonics: None, poly: None, ..*o },
                max_flux,
            )
            .ok()
            .map(|(airgap, f, _)| IronPolynomial::new(f).map(|iron| SeparableModel::from_parts(iron, airgap)))
            .and_then(|m| m.ok());
            let mut xs = Vec::new();
            let mut ds = Vec::new();
            for (n, t) in torque_rows.iter().enumerate() {
                if !(t.position.is_finite() && t.current_a.is_finite() && t.torque.is_finite()) {
                    return Err(bad(&format!("torque row {n}"), "a non-finite number", "finite numbers"));
                }
                // Flux at this current on each measured curve, then interpolated to this position.
                let mut fl = Vec::with_capacity(curves.len());
                for (c, pts) in curves.iter().zip(&sorted) {
                    let f = flux_on_curve(pts, t.current_a).ok_or_else(|| {
                        bad(
                            &format!("torque row {n} current_a"),
                            t.current_a,
                            &format!("a current within the flux curve at position {}", c.position),
                        )
                    })?;
                    fl.push(f);
                }
                let phi = if let Some(j) = px.iter().position(|p| (p - t.position).abs() < 1e-12) {
                    fl[j]
                } else if let Some(m) = &first {
                    let residue: Vec<f64> =
                        px.iter().zip(&fl).map(|(x, f)| f - m.flux_at_current(*x, t.current_a)).collect();
                    m.flux_at_current(t.position, t.current_a) + interp.eval(&residue, t.position)
                } else {
                    interp.eval(&fl, t.position)
                };
                if !(phi.abs() > 1e-9) {
                    return Err(bad(&format!("torque row {n} current_a"), t.current_a, "a non-zero current"));
                }
                xs.push(t.position);
                ds.push(-2.0 * t.torque / (phi * phi)); // eq. (18)
            }
            let (_, cos) = fit_reluctance(&xs, &ds, o.k, o.harmonics, false, true, "torque")?;
            let airgap = FourierReluctance::new(0.0, cos, o.k)?;
            let target: Vec<f64> =
                all_x.iter().zip(&all_phi).zip(&all_i).map(|((x, p), i)| i - airgap.value(*x) * p).collect();
            let f = fit_iron(&all_phi, &target, 1, o.poly, &airgap, max_flux)?;
            (airgap, f, xs.into_iter().zip(ds).collect::<Vec<_>>())
        }
    };
    let harmonics = airgap.cos().len();
    let iron = IronPolynomial::new(iron)?;
    let poly = iron.coeffs().len();
    let model = SeparableModel::from_parts(iron, airgap);
    let (torque_error_percent, torque_error_by_current) = torque_errors(&model, torque_rows);
    let current_error_percent = current_error(&model, &curves);
    Ok(Identification {
        model,
        curves,
        reluctance_samples: samples,
        torque_error_percent,
        torque_error_by_current,
        current_error_percent,
        max_flux_wb: max_flux,
        harmonics,
        poly,
    })
}

/// Torque error (contract definition), overall and by current level.
pub fn torque_errors<M: MagneticModel>(model: &M, rows: &[TorqueRow]) -> (f64, Vec<(f64, f64)>) {
    let err = |rs: &[&TorqueRow]| -> f64 {
        if rs.is_empty() {
            return f64::NAN;
        }
        let mx = rs.iter().fold(0.0f64, |m, r| m.max(r.torque.abs()));
        let ss: f64 = rs
            .iter()
            .map(|r| {
                let phi = model.flux_at_current(r.position, r.current_a);
                (model.torque(r.position, phi) - r.torque).powi(2)
            })
            .sum();
        100.0 * (ss / rs.len() as f64).sqrt() / mx.max(1e-300)
    };
    let all: Vec<&TorqueRow> = rows.iter().collect();
    let mut levels: Vec<f64> = rows.iter().map(|r| r.current_a).collect();
    levels.sort_by(f64::total_cmp);
    levels.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let by = levels
        .iter()
        .map(|l| {
            let rs: Vec<&TorqueRow> = rows.iter().filter(|r| (r.current_a - l).abs() < 1e-9).collect();
            (*l, err(&rs))
        })
        .collect();
    (err(&all), by)
}

/// Current error (contract definition) over every flux sample, against the measured current.
pub fn current_error<M: MagneticModel>(model: &M, curves: &[FluxCurve]) -> f64 {
    let (mut ss, mut n, mut mx) = (0.0, 0usize, 0.0f64);
    for c in curves {
        for (p, i) in c.flux_wb.iter().zip(&c.current_a) {
            ss += (model.current(c.position, *p) - i).powi(2);
            n += 1;
            mx = mx.max(i.abs());
        }
    }
    100.0 * (ss / n.max(1) as f64).sqrt() / mx.max(1e-300)
}

/// Fig. 10: the current under the measured voltage at one position, by integrating the model
/// `dPhi/dt = v - r i(Phi)` (RK4 with the voltage interpolated linearly) from the measured flux at the
/// first sample. Returns the simulated current at the sample times.
pub fn simulate_current<M: MagneticModel>(model: &M, curve: &FluxCurve, resistance_ohm: f64) -> Vec<f64> {
    let t = &curve.time_s;
    let v = &curve.voltage_v;
    let mut phi = curve.flux_wb[0];
    let mut out = Vec::with_capacity(t.len());
    out.push(model.current(curve.position, phi));
    let f = |phi: f64, volt: f64| volt - resistance_ohm * model.current(curve.position, phi);
    for n in 1..t.len() {
        let h = t[n] - t[n - 1];
        let sub = 4;
        let hs = h / sub as f64;
        for s in 0..sub {
            let va = v[n - 1] + (v[n] - v[n - 1]) * s as f64 / sub as f64;
            let vm = v[n - 1] + (v[n] - v[n - 1]) * (s as f64 + 0.5) / sub as f64;
            let vb = v[n - 1] + (v[n] - v[n - 1]) * (s as f64 + 1.0) / sub as f64;
            let k1 = f(phi, va);
            let k2 = f(phi + 0.5 * hs * k1, vm);
            let k3 = f(phi + 0.5 * hs * k2, vm);
            let k4 = f(phi + hs * k3, vb);
            phi += hs / 6.0 * (k1 + 2.0 * (k2 + k3) + k4);
        }
        out.push(model.current(curve.position, phi));
    }
    out
}

/// A virtual locked-rotor test bench: the experiments of Section VI made from any model.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignOptions {
    /// Blocked positions of the flux experiment, evenly over one step.
    pub flux_positions: usize,
    /// Blocked positions of the torque experiment, evenly over one step.
    pub torque_positions: usize,
    /// DC currents of the torque experiment (A).
    pub currents_a: Vec<f64>,
    /// Amplitude of the sinusoidal voltage (V).
    pub voltage_amplitude_v: f64,
    /// Its frequency (Hz).
    pub frequency_hz: f64,
    /// Sample rate of the recording (Hz).
    pub sample_rate_hz: f64,
    /// Whole periods recorded.
    pub periods_recorded: usize,
    /// Periods run before recording, to settle.
    pub settle_periods: usize,
    /// Voltage noise, rms (V).
    pub voltage_noise_v: f64,
    /// Current noise, rms (A).
    pub current_noise_a: f64,
    /// Current-sensor offset (A).
    pub current_offset_a: f64,
    /// Torque noise: absolute rms (N·m or N) plus a relative part.
    pub torque_noise: (f64, f64),
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for CampaignOptions {
    /// The shape of the shared RS-1410 campaigns: 24 positions, 20 Hz, 120 V, 10 kHz, 3 periods;
    /// 48 torque positions at 2.5, 5, 7.5, 10 A; noise 0.2 V, 0.01 A, offset 0.004 A, 0.2 N·m + 0.5 %.
    fn default() -> Self {
        CampaignOptions {
            flux_positions: 24,
            torque_positions: 48,
            currents_a: vec![2.5, 5.0, 7.5, 10.0],
            voltage_amplitude_v: 120.0,
            frequency_hz: 20.0,
            sample_rate_hz: 10_000.0,
            periods_recorded: 3,
            settle_periods: 2,
            voltage_noise_v: 0.2,
            current_noise_a: 0.01,
            current_offset_a: 0.004,
            torque_noise: (0.2, 0.005),
            seed: 1,
        }
    }
}

/// Make both experiments from `model` with tooth period `period` and resistance `resistance_ohm`.
pub fn campaign<M: MagneticModel>(
    model: &M,
    period: f64,
    resistance_ohm: f64,
    o: &CampaignOptions,
) -> Result<(Vec<FluxRow>, Vec<TorqueRow>)> {
    for (f, v) in [
        ("resistance_ohm", resistance_ohm),
        ("voltage_amplitude_v", o.voltage_amplitude_v),
        ("frequency_hz", o.frequency_hz),
        ("sample_rate_hz", o.sample_rate_hz),
        ("period", period),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(f, v, "a positive finite number"));
        }
    }
    if o.flux_positions < 3 || o.periods_recorded < 1 {
        return Err(bad("flux_positions", o.flux_positions, "at least 3 positions and 1 recorded period"));
    }
    let mut noise = crate::math::GaussianNoise::new(o.seed);
    let w = 2.0 * std::f64::consts::PI * o.frequency_hz;
    let dt = 1.0 / o.sample_rate_hz;
    let per_period = (o.sample_rate_hz / o.frequency_hz).round() as usize;
    let mut flux = Vec::new();
    for p in 0..o.flux_positions {
        let x = period * p as f64 / o.flux_positions as f64;
        let f = |phi: f64, t: f64| o.voltage_amplitude_v * (w * t).sin() - resistance_ohm * model.current(x, phi);
        let sub = 8;
        let h = dt / sub as f64;
        let rk = |phi: &mut f64, t: &mut f64| {
            let k1 = f(*phi, *t);
            let k2 = f(*phi + 0.5 * h * k1, *t + 0.5 * h);
            let k3 = f(*phi + 0.5 * h * k2, *t + 0.5 * h);
            let k4 = f(*phi + h * k3, *t + h);
            *phi += h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4);
            *t += h;
        };
        let one_period = |phi0: f64| {
            let (mut phi, mut t) = (phi0, 0.0);
            for _ in 0..per_period * sub {
                rk(&mut phi, &mut t);
            }
            phi
        };
        // The periodic steady state by the secant method on phi(T) - phi(0), then settling periods.
        let (mut a, mut b) = (-o.voltage_amplitude_v / w, -0.9 * o.voltage_amplitude_v / w);
        let (mut ga, mut gb) = (one_period(a) - a, one_period(b) - b);
        for _ in 0..30 {
            if (gb - ga).abs() < 1e-300 || gb.abs() < 1e-14 {
                break;
            }
            let c = b - gb * (b - a) / (gb - ga);
            a = b;
            ga = gb;
            b = c;
            gb = one_period(b) - b;
        }
        let mut phi = b;
        let mut t = 0.0;
        let total = (o.settle_periods + o.periods_recorded) * per_period;
        for n in 0..total {
            if n >= o.settle_periods * per_period {
                let tr = (n - o.settle_periods * per_period) as f64 * dt;
                flux.push(FluxRow {
                    position: x,
                    time_s: tr,
                    voltage_v: o.voltage_amplitude_v * (w * t).sin() + o.voltage_noise_v * noise.gauss(),
                    current_a: model.current(x, phi) + o.current_offset_a + o.current_noise_a * noise.gauss(),
                });
            }
            for _ in 0..sub {
                rk(&mut phi, &mut t);
            }
        }
    }
    let mut torque = Vec::new();
    for p in 0..o.torque_positions {
        let x = period * p as f64 / o.torque_positions as f64;
        for &i in &o.currents_a {
            let t = model.torque(x, model.flux_at_current(x, i));
            torque.push(TorqueRow {
                position: x,
                current_a: i,
                torque: t + (o.torque_noise.0 + o.torque_noise.1 * t.abs()) * noise.gauss(),
            });
        }
    }
    Ok((flux, torque))
}

/// What a running drive's controller records at each sample, for [`fit_running`]: the measured
/// position and phase currents at the sample, and the average voltage each phase saw over the
/// control period that follows it. Flat arrays, sample `k` of phase `j` at `k * n_phases + j`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningRecord {
    /// Number of phases.
    pub n_phases: usize,
    /// Control period (s).
    pub period_s: f64,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Phase currents (A).
    pub current_a: Vec<f64>,
    /// Average phase voltages over the following period (V).
    pub voltage_v: Vec<f64>,
}

impl RunningRecord {
    /// An empty record with room for `capacity` samples (no allocation until then).
    pub fn with_capacity(n_phases: usize, period_s: f64, capacity: usize) -> Self {
        RunningRecord {
            n_phases,
            period_s,
            position: Vec::with_capacity(capacity),
            current_a: Vec::with_capacity(capacity * n_phases),
            voltage_v: Vec::with_capacity(capacity * n_phases),
        }
    }
    /// Samples with their following voltage known.
    pub fn len(&self) -> usize {
        self.voltage_v.len() / self.n_phases.max(1)
    }
    /// No complete sample yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Forget everything.
    pub fn clear(&mut self) {
        self.position.clear();
        self.current_a.clear();
        self.voltage_v.clear();
    }
}

/// The result of [`fit_running`].
#[derive(Debug, Clone, PartialEq)]
pub struct RunningFit {
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// The model with the fitted `R0`, `R_1..R_L` and the given `F`.
    pub model: SeparableModel,
    /// RMS current residual of the fit (A).
    pub rms_residual_a: f64,
    /// Gauss-Newton iterations.
    pub iterations: usize,
}

/// Identify the resistance and the air-gap reluctance `R(x)` (16) of a motor while it runs, from
/// what its controller measures: the flux of each phase follows (8) from the recorded voltages,
/// `Phi_j(t_k) = Phi_j(t_0) + Σ T (v - r (i_k + i_{k+1}) / 2)` (eq. (37) on a moving rotor), and
/// must satisfy (11a), `i = F(Phi) + R(x_j) Phi`, at every sample. The unknowns are `r`, the phases'
/// initial fluxes and `R0, R_1..R_L` (as many harmonics as `guess` has; `F` is taken from `guess`):
/// Gauss-Newton from `guess` and `resistance_guess`, the initial fluxes from `guess` at the first
/// sample. The record should cover every position with some phase (a third of a step with three
/// phases) and long enough for a wrong resistance to show as drift.
pub fn fit_running(
    record: &RunningRecord,
    layout_shift: f64,
    guess: &SeparableModel,
    resistance_guess: f64,
) -> Result<RunningFit> {
    let p = record.n_phases;
    let k_n = record.len();
    let harmonics = guess.airgap().cos().len();
    let n_par = 1 + p + 1 + harmonics;
    if p == 0 || k_n < 2 * n_par || record.position.len() < k_n + 1 || record.current_a.len() < (k_n + 1) * p {
        return Err(CoreError::Inconsistent {
            field: "running record".into(),
            reason: format!("{k_n} samples of {p} phases: at least {} needed for {n_par} unknowns", 2 * n_par),
        });
    }
    let t = record.period_s;
    let k = guess.airgap().k();
    let iron = guess.iron().clone();
    // Cumulative voltage and current integrals: S = Σ T v, Q = Σ T (i_k + i_k+1) / 2.
    let mut s_int = vec![0.0; k_n * p];
    let mut q_int = vec![0.0; k_n * p];
    for kk in 1..k_n {
        for j in 0..p {
            let a = (kk - 1) * p + j;
            s_int[kk * p + j] = s_int[a] + t * record.voltage_v[a];
            q_int[kk * p + j] = q_int[a] + 0.5 * t * (record.current_a[a] + record.current_a[a + p]);
        }
    }
    let mut r = resistance_guess;
    let mut coeffs: Vec<f64> =
        core::iter::once(guess.airgap().r0()).chain(guess.airgap().cos().iter().copied()).collect();
    let mut phi0: Vec<f64> = (0..p)
        .map(|j| guess.flux_at_current(record.position[0] + j as f64 * layout_shift, record.current_a[j]))
        .collect();
    let rows = k_n * p;
    let residuals = |r: f64, phi0: &[f64], coeffs: &[f64], jac: Option<&mut DMatrix<f64>>| -> DVector<f64> {
        let mut e = DVector::zeros(rows);
        let mut jac = jac;
        for kk in 0..k_n {
            for (j, phi_start) in phi0.iter().enumerate() {
                let row = kk * p + j;
                let x = record.position[kk] + j as f64 * layout_shift;
                let phi = phi_start + s_int[row] - r * q_int[row];
                let mut rx = coeffs[0];
                for (m, c) in coeffs[1..].iter().enumerate() {
                    rx += c * crate::math::sin_cos((m as f64 + 1.0) * k * x).1;
                }
                e[row] = record.current_a[row] - iron.value(phi) - rx * phi;
                if let Some(jm) = jac.as_deref_mut() {
                    let di = iron.derivative(phi) + rx;
                    jm[(row, 0)] = di * q_int[row];
                    for jj in 0..p {
                        jm[(row, 1 + jj)] = if jj == j { -di } else { 0.0 };
                    }
                    jm[(row, 1 + p)] = -phi;
                    for m in 0..harmonics {
                        jm[(row, 2 + p + m)] = -crate::math::sin_cos((m as f64 + 1.0) * k * x).1 * phi;
                    }
                }
            }
        }
        e
    };
    let mut jac = DMatrix::zeros(rows, n_par);
    let mut e = residuals(r, &phi0, &coeffs, Some(&mut jac));
    let mut cost = e.norm_squared();
    let mut iterations = 0;
    for _ in 0..30 {
        iterations += 1;
        // Gauss-Newton step: J d = -e.
        let step = least_squares(&jac, &(-&e), "running identification")?;
        let mut lambda = 1.0;
        let mut improved = false;
        for _ in 0..20 {
            let r_new = r + lambda * step[0];
            let phi_new: Vec<f64> = (0..p).map(|j| phi0[j] + lambda * step[1 + j]).collect();
            let c_new: Vec<f64> = (0..=harmonics).map(|m| coeffs[m] + lambda * step[1 + p + m]).collect();
            let e_new = residuals(r_new, &phi_new, &c_new, None);
            if e_new.norm_squared() < cost {
                r = r_new;
                phi0 = phi_new;
                coeffs = c_new;
                improved = true;
                break;
            }
            lambda *= 0.5;
        }
        if !improved {
            break;
        }
        e = residuals(r, &phi0, &coeffs, Some(&mut jac));
        let new_cost = e.norm_squared();
        let done = (cost - new_cost) <= 1e-12 * cost.max(1e-300);
        cost = new_cost;
        if done {
            break;
        }
    }
    let airgap = FourierReluctance::new(coeffs[0], coeffs[1..].to_vec(), k)?;
    Ok(RunningFit {
        resistance_ohm: r,
        model: SeparableModel::from_parts(iron, airgap),
        rms_residual_a: (cost / rows as f64).sqrt(),
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_fit_recovers_resistance_and_reluctance() {
        // The RS-1410 turning at π rad/s under a flux-tracking controller (25 kHz); the fit starts
        // from R_1 and r 10 % off and finds the plant's.
        let plant = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap();
        let layout = crate::PhaseLayout::new(3, 2.0 * core::f64::consts::PI / 150.0);
        let (r, w, t, sub) = (1.5, core::f64::consts::PI, 40e-6, 40);
        let mut fast = crate::ConstantSpeedRk4::new(&plant, &layout, r, 0.003, w, t / sub as f64).unwrap();
        let mut rec = RunningRecord::with_capacity(3, t, 400);
        let mut flux = [0.4, 0.5, 0.6];
        let mut cur = [0.0; 3];
        for n in 0..400 {
            fast.currents_and_torque(&flux, &mut cur);
            rec.position.push(fast.position());
            rec.current_a.extend_from_slice(&cur);
            let target =
                |j: usize, tt: f64| 0.45 + 0.25 * (2.0 * core::f64::consts::PI * tt / 5e-3 + j as f64 * 2.1).sin();
            let v: Vec<f64> = (0..3)
                .map(|j| ((target(j, (n + 1) as f64 * t) - flux[j]) / t + r * cur[j]).clamp(-300.0, 300.0))
                .collect();
            for _ in 0..sub {
                fast.currents_and_torque(&flux, &mut cur);
                fast.step(&mut flux, &v, &cur);
            }
            rec.voltage_v.extend_from_slice(&v);
        }
        fast.currents_and_torque(&flux, &mut cur);
        rec.position.push(fast.position());
        rec.current_a.extend_from_slice(&cur);
        let guess = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.6, 0.9, -0.2], 150.0).unwrap();
        let fit = fit_running(&rec, layout.shift, &guess, 1.65).unwrap();
        assert!((fit.resistance_ohm - 1.5).abs() < 2e-3, "{fit:?}");
        let c = fit.model.airgap().cos();
        assert!((c[0] + 6.0).abs() < 5e-3 && (c[1] - 0.9).abs() < 5e-3 && (c[2] + 0.2).abs() < 5e-3, "{fit:?}");
        assert!(fit.model.airgap().r0().abs() < 5e-3, "{fit:?}");
        // Too short a record is refused, naming why.
        let mut short = rec.clone();
        short.voltage_v.truncate(3 * 5);
        assert!(fit_running(&short, layout.shift, &guess, 1.65).unwrap_err().to_string().contains("samples"));
    }

    fn model(k: f64) -> SeparableModel {
        SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], k).unwrap()
    }

    fn opts(method: Method, k: f64) -> IdentifyOptions {
        IdentifyOptions { method, k, resistance_ohm: 1.5, harmonics: None, poly: None }
    }

    #[test]
    fn round_trip_without_noise_recovers_the_model() {
        let k = 150.0;
        let period = 2.0 * std::f64::consts::PI / k;
        let m = model(k);
        let quiet = CampaignOptions {
            voltage_noise_v: 0.0,
            current_noise_a: 0.0,
            current_offset_a: 0.0,
            torque_noise: (0.0, 0.0),
            ..Default::default()
        };
        let (f, t) = campaign(&m, period, 1.5, &quiet).unwrap();
        let id = identify(&f, &t, &opts(Method::B, k)).unwrap();
        for (a, b) in id.model.airgap().cos().iter().zip(m.airgap().cos()) {
            assert!((a - b).abs() < 0.01 * b.abs().max(0.2), "{:?}", id.model.airgap().cos());
        }
        assert!(
            id.torque_error_percent < 0.1 && id.current_error_percent < 0.05,
            "{} {}",
            id.torque_error_percent,
            id.current_error_percent
        );
        let id = identify(&f, &t, &opts(Method::A, k)).unwrap();
        // Method A: R0 takes the place of F_1 (R° = F_1 + R).
        assert!((id.model.airgap().r0() - 9.0).abs() < 0.1, "{}", id.model.airgap().r0());
        assert!((id.model.airgap().cos()[0] + 6.0).abs() < 0.06);
    }

    #[test]
    fn flux_from_37_is_symmetric_and_free_of_drift() {
        let k = 150.0;
        let m = model(k);
        let o = CampaignOptions { flux_positions: 3, current_offset_a: 0.05, ..Default::default() };
        let (f, _) = campaign(&m, 2.0 * std::f64::consts::PI / k, 1.5, &o).unwrap();
        let curves = flux_curves(&f, 1.5).unwrap();
        for c in &curves {
            assert!((c.current_offset_a - 0.05).abs() < 0.005, "{}", c.current_offset_a);
            let (mx, mn) = c.flux_wb.iter().fold((f64::MIN, f64::MAX), |(a, b), p| (a.max(*p), b.min(*p)));
            assert!((mx + mn).abs() < 5e-3 * mx, "{mx} {mn}");
            // One period apart the flux is the same (no drift).
            let n = c.time_s.len() / 3;
            assert!((c.flux_wb[2 * n] - c.flux_wb[0]).abs() < 2e-3 * mx, "{} {}", c.flux_wb[2 * n], c.flux_wb[0]);
        }
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let k = 150.0;
        let m = model(k);
        let (f, t) = campaign(
            &m,
            2.0 * std::f64::consts::PI / k,
            1.5,
            &CampaignOptions { flux_positions: 5, ..Default::default() },
        )
        .unwrap();
        // Too many harmonics for 5 positions (method A).
        let e = identify(&f, &t, &IdentifyOptions { harmonics: Some(3), ..opts(Method::A, k) }).unwrap_err();
        assert!(e.to_string().contains("2L+1"), "{e}");
        // Non-positive resistance.
        assert!(identify(&f, &t, &IdentifyOptions { resistance_ohm: 0.0, ..opts(Method::B, k) })
            .unwrap_err()
            .to_string()
            .contains("resistance"));
        // A torque current outside the flux curves.
        let mut t2 = t.clone();
        t2[3].current_a = 500.0;
        let e = identify(&f, &t2, &opts(Method::B, k)).unwrap_err();
        assert!(e.to_string().contains("torque row 3") && e.to_string().contains("within the flux curve"), "{e}");
        // Time going backwards.
        let mut f2 = f.clone();
        f2[10].time_s = f2[9].time_s;
        assert!(identify(&f2, &t, &opts(Method::B, k)).unwrap_err().to_string().contains("flux row 10"));
        // Less than one period recorded.
        let short: Vec<FluxRow> = f.iter().filter(|r| r.time_s < 0.02).copied().collect();
        assert!(identify(&short, &t, &opts(Method::B, k)).unwrap_err().to_string().contains("whole period"));
        // NaN.
        let mut f3 = f.clone();
        f3[7].current_a = f64::NAN;
        assert!(identify(&f3, &t, &opts(Method::B, k)).unwrap_err().to_string().contains("flux row 7"));
        // Method B without torque rows.
        assert!(identify(&f, &[], &opts(Method::B, k)).is_err());
    }

    #[test]
    fn more_harmonics_and_a_linear_motor_round_trip() {
        // Five harmonics, a linear motor (k = 2π / 5 mm), other coefficients: order selection finds them.
        let k = 2.0 * std::f64::consts::PI / 0.005;
        let m =
            SeparableModel::new(vec![6.0, 0.0, 15.0, 0.0, 60.0], 0.0, vec![-4.0, 0.8, -0.3, 0.15, -0.08], k).unwrap();
        let o = CampaignOptions {
            flux_positions: 24,
            voltage_amplitude_v: 60.0,
            currents_a: vec![1.0, 2.0, 3.0],
            torque_noise: (0.05, 0.002),
            ..Default::default()
        };
        let (f, t) = campaign(&m, 0.005, 2.0, &o).unwrap();
        let id = identify(
            &f,
            &t,
            &IdentifyOptions { method: Method::B, k, resistance_ohm: 2.0, harmonics: None, poly: None },
        )
        .unwrap();
        assert_eq!(id.harmonics, 5, "{:?}", id.model.airgap().cos());
        for (a, b) in id.model.airgap().cos().iter().zip(m.airgap().cos()) {
            assert!((a - b).abs() < 0.05 * 4.0, "{:?}", id.model.airgap().cos());
        }
        assert!(
            id.torque_error_percent < 1.0 && id.current_error_percent < 0.5,
            "{} {}",
            id.torque_error_percent,
            id.current_error_percent
        );
    }
}

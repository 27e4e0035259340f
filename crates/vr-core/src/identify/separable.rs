//! The separable fit: methods A (III-A) and B (III-B), the orders chosen from the data.

use nalgebra::{DMatrix, DVector};

use super::{
    bad, current_error, flux_curves, torque_errors, FluxCurve, FluxRow, Identification, IdentifyOptions, Method,
    TorqueRow,
};
use crate::magnetics::MagneticModel;
use crate::separable::{FourierReluctance, IronPolynomial, SeparableModel};
use crate::{CoreError, Result};

/// Least squares `min |A c - b|` by SVD; refuses a rank-deficient system.
pub(super) fn least_squares(a: &DMatrix<f64>, b: &DVector<f64>, what: &str) -> Result<DVector<f64>> {
    // nalgebra's SVD panics on an empty matrix and on a non-finite entry: refuse them first.
    if a.nrows() == 0 || a.ncols() == 0 || a.nrows() < a.ncols() {
        return Err(CoreError::Inconsistent {
            field: what.into(),
            reason: format!("{} equations for {} unknowns: not enough data for this fit", a.nrows(), a.ncols()),
        });
    }
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(CoreError::Inconsistent {
            field: what.into(),
            reason: "the data overflow to a non-finite number (check the resistance and the measured values)".into(),
        });
    }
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

/// The highest polynomial order `H` a fit takes.
pub const MAX_POLY: usize = 20;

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
        Some(h) if (lo..=MAX_POLY).contains(&h) => vec![h],
        Some(h) => {
            return Err(bad(
                "poly",
                h,
                &format!("an order from {lo} to {MAX_POLY} (higher orders are rank-deficient in floating point)"),
            ))
        }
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

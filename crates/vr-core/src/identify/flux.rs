//! Flux by eq. (37) from the flux experiment's voltage and current.

use super::{bad, FluxCurve, FluxRow};
use crate::Result;

/// Group the flux rows by position (consecutive rows with the same position) and compute each
/// position's flux by (37).
pub fn flux_curves(rows: &[FluxRow], resistance_ohm: f64) -> Result<Vec<FluxCurve>> {
    if !(resistance_ohm.is_finite() && resistance_ohm > 0.0 && resistance_ohm <= 1e6) {
        return Err(bad("resistance", resistance_ohm, "a positive resistance in Ω, at most 1 MΩ"));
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
    let ups = upward_crossings(&t, &v);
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
    if phi.iter().any(|p| !p.is_finite()) || !offset.is_finite() {
        return Err(bad(
            &format!("flux experiment at position {}", rows[0].position),
            "a flux by (37) that overflows",
            "voltages, currents and times whose integral is a finite number",
        ));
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

/// Upward zero crossings of a noisy periodic voltage, `(sample index, time)`. A crossing counts only
/// when the voltage rises from below `-θ` to above `+θ` (θ = 30 % of the largest |v|), so noise near
/// zero cannot make several; its time is where a least-squares line through the samples in between
/// meets zero (the sensor noise averages out over them).
fn upward_crossings(t: &[f64], v: &[f64]) -> Vec<(usize, f64)> {
    let theta = 0.3 * v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut ups = Vec::new();
    let mut last_low = None;
    for n in 0..v.len() {
        if v[n] < -theta {
            last_low = Some(n);
        } else if v[n] > theta {
            if let Some(a) = last_low.take() {
                let seg = a..=n;
                let m = (n - a + 1) as f64;
                let tm = seg.clone().map(|k| t[k]).sum::<f64>() / m;
                let vm = seg.clone().map(|k| v[k]).sum::<f64>() / m;
                let stt: f64 = seg.clone().map(|k| (t[k] - tm).powi(2)).sum();
                let stv: f64 = seg.map(|k| (t[k] - tm) * (v[k] - vm)).sum();
                if stt > 0.0 && stv > 0.0 {
                    ups.push((n, tm - vm * stt / stv));
                }
            }
        }
    }
    ups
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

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
//!
//! One concern per file: `flux` (flux by (37) from the recorded voltage and current), `separable`
//! (methods A and B, order selection), `flux_map` (a tabulated model straight from the flux curves),
//! `campaign` (the virtual test bench), `running` (the running fit from a drive's own records).

use crate::magnetics::MagneticModel;
use crate::separable::SeparableModel;
use crate::CoreError;

mod campaign;
mod flux;
mod flux_map;
mod running;
mod separable;

pub use campaign::{campaign, campaign_with_progress, CampaignOptions};
pub use flux::flux_curves;
pub use flux_map::{identify_flux_map, FluxMapIdentification, FluxMapOptions};
pub use running::{fit_running, RunningFit, RunningRecord};
pub use separable::identify;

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

impl IdentifyOptions {
    /// Method B with the orders chosen from the data, for teeth of spatial frequency `k` and winding
    /// resistance `resistance_ohm` (the two things only the user knows).
    pub fn new(k: f64, resistance_ohm: f64) -> Self {
        IdentifyOptions { method: Method::B, k, resistance_ohm, harmonics: None, poly: None }
    }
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

/// What the flux experiment's positions say about the tooth period `period` they are said to have:
/// warnings, empty when they agree. Positions covering well under one period (too few teeth given),
/// or two positions one period apart (or nearly the same phase) whose flux curves differ (too many),
/// contradict it.
pub fn periodicity_warnings(curves: &[FluxCurve], period: f64) -> Vec<alloc::string::String> {
    let mut out = Vec::new();
    if curves.len() < 2 || !(period > 0.0) {
        return out;
    }
    let xs: Vec<f64> = curves.iter().map(|c| c.position).collect();
    let (lo, hi) = xs.iter().fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)));
    let spacing = (hi - lo) / (xs.len() - 1) as f64;
    let covered = hi - lo + spacing;
    if covered < 0.8 * period {
        out.push(alloc::format!(
            "the flux experiment's positions cover {covered:.6} of the tooth period {period:.6} ({:.0} %): the \
             teeth or pitch given contradict the data, which look periodic over {covered:.6}",
            100.0 * covered / period
        ));
        return out;
    }
    // The peak current of each curve (the position's signature under the same voltage), against the
    // others at the same phase.
    let peak = |c: &FluxCurve| c.current_corrected_a.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    let scale = curves.iter().map(peak).fold(0.0f64, f64::max).max(1e-300);
    let mut worst = (0.0f64, 0.0, 0.0);
    for (a, ca) in curves.iter().enumerate() {
        for cb in &curves[a + 1..] {
            let d = (cb.position - ca.position).rem_euclid(period);
            if d.min(period - d) < 0.02 * period {
                let diff = (peak(ca) - peak(cb)).abs() / scale;
                if diff > worst.0 {
                    worst = (diff, ca.position, cb.position);
                }
            }
        }
    }
    if worst.0 > 0.05 {
        out.push(alloc::format!(
            "positions {} and {} are at the same phase of the tooth period {period:.6}, but their peak currents \
             differ by {:.0} %: the teeth or pitch given contradict the data",
            worst.1,
            worst.2,
            100.0 * worst.0
        ));
    }
    out
}

fn bad(field: &str, value: impl ToString, expected: &str) -> CoreError {
    CoreError::out_of_range(field, value, expected)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_fit_recovers_resistance_and_reluctance() {
        use crate::Kernel;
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

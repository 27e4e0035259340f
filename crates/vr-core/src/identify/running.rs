//! Identification from a running drive's own records.

use nalgebra::{DMatrix, DVector};

use super::separable::least_squares;
use crate::magnetics::MagneticModel;
use crate::separable::FourierReluctance;
use crate::separable::SeparableModel;
use crate::{CoreError, Result};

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

//! The figures a torque-sharing profile is reported with, computed in one place for every command
//! that shows them (`vrd profile` and its `--compare` and `--family`, `vrd demo`, `vrd map`), so
//! that each prints the same numbers for the same design point (docs/CONTRACT.md, "Figures, defined
//! once").
//!
//! Two peaks are reported, each named for what it is: `peak_voltage_v`, the back-EMF peak
//! `w max |dPhi/dx|` (the paper's figure, eq. 28, the ohmic drop left out), and `peak_bus_voltage_v`,
//! what the inverter must supply, `max |w dPhi/dx + r i|`. A profile with a jump has neither: its
//! peak grows without bound as the samples are refined, so both are `None` with the reason. These
//! are the library's own [`vr_control::ProfileMetrics`] (`SampledProfile::metrics_with_jump`), the one
//! source of the numbers.
//!
//! ```
//! use vr_drive::control::design::{DesignPoint, Strategy};
//! let motor = vr_drive::tables::load_motor(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/vr-rs1410/rs1410.ron")).unwrap();
//! let point = DesignPoint { torque: 170.0, speed: 6.283185307179586, samples: 120, bus_voltage_v: Some(300.0) };
//! let (_, f) = vr_drive::figures::design_with_figures(&motor, Strategy::MinCopper, &point, Some(point.speed)).unwrap();
//! assert!(f.peak_voltage_v.is_none() && f.peak_voltage_reason.is_some());
//! ```

use std::time::Instant;

use serde::Serialize;
use vr_control::design::{design, has_jump, DesignPoint, Strategy};
use vr_control::SampledProfile;
use vr_core::{MagneticModel, Motor};

pub use vr_control::profile::{JUMP_REASON, NO_SPEED_REASON};

/// A profile's reported figures: the keys of `vrd profile --json` (docs/CONTRACT.md).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProfileFigures {
    /// The strategy that designed the profile (its command-line name, or the design's own label).
    pub strategy: String,
    /// Mean of the summed phase torque over the samples (N·m or N).
    pub torque_mean: f64,
    /// `100 (max T - min T) / |T~|` over the samples.
    pub torque_ripple_pp_percent: f64,
    /// Mean over the samples of `r sum_j i_j²` (W).
    pub mean_copper_loss_w: f64,
    /// The back-EMF peak `w max |dPhi/dx|` (V), the ohmic drop left out; `None` when the profile
    /// jumps or no speed was given (see `peak_voltage_reason`).
    pub peak_voltage_v: Option<f64>,
    /// The bus peak `max |w dPhi/dx + r i|` (V), what the inverter supplies; `None` as above.
    pub peak_bus_voltage_v: Option<f64>,
    /// Why the peak voltages are `None`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_voltage_reason: Option<String>,
    /// Largest flux of the profile (Wb).
    pub max_flux_wb: f64,
    /// Smallest flux of the profile (Wb).
    pub min_flux_wb: f64,
    /// Largest phase current (A).
    pub peak_current_a: f64,
    /// Time spent designing (s), the jump check left out.
    pub seconds: f64,
    /// What the design could not do as asked (a fallback, say); empty when it did.
    pub warnings: Vec<String>,
}

impl ProfileFigures {
    /// The figures of `profile` at `speed` (`None`: no peak voltage, with the reason); `jump` says
    /// whether the profile jumps ([`has_jump`]), so that its peaks are unbounded at any speed above
    /// zero. At speed zero there is no back-EMF: the figure is the ohmic drop, jump or not.
    pub fn of<M: MagneticModel>(
        motor: &Motor<M>,
        profile: &SampledProfile,
        speed: Option<f64>,
        jump: bool,
        seconds: f64,
    ) -> Self {
        // The library's figures are the one source: its peaks are `None` with the reason.
        let m = profile.metrics_with_jump(motor, speed, jump);
        ProfileFigures {
            strategy: profile.strategy.clone(),
            torque_mean: m.mean_torque,
            torque_ripple_pp_percent: m.torque_ripple_pp_percent,
            mean_copper_loss_w: m.mean_copper_loss_w,
            peak_voltage_v: m.peak_voltage_v,
            peak_bus_voltage_v: m.peak_bus_voltage_v,
            peak_voltage_reason: m.peak_voltage_reason.map(str::to_string),
            max_flux_wb: m.max_flux_wb,
            min_flux_wb: m.min_flux_wb,
            peak_current_a: m.peak_current_a,
            seconds,
            warnings: profile.notes.clone(),
        }
    }
}

/// Design `strategy` at `point`, check it for a jump, and report it as `vrd profile --json` does,
/// the peaks at `speed` (`None`: not computed, with the reason). The one path from a design point
/// to reported figures.
pub fn design_with_figures<M: MagneticModel>(
    motor: &Motor<M>,
    strategy: Strategy,
    point: &DesignPoint,
    speed: Option<f64>,
) -> vr_control::Result<(SampledProfile, ProfileFigures)> {
    let t0 = Instant::now();
    let profile = design(motor, strategy, point)?;
    let seconds = t0.elapsed().as_secs_f64();
    let jump = has_jump(motor, strategy, point, &profile)?;
    let figures = ProfileFigures::of(motor, &profile, speed, jump, seconds);
    Ok((profile, figures))
}

/// [`design_with_figures`] for a torque of either sign: a negative (generating, braking) torque
/// takes the profile of `|T|` mirrored about alignment, `Phi_neg(x) = Phi(-x)` (sample `n` from
/// sample `N - n`), exact for a motor whose torque is odd about alignment (every cosine-series
/// model; a flux map measured symmetric). Its figures are computed on the mirrored profile itself
/// with the motor's own torque, so an asymmetric table shows as ripple and a mean off the command,
/// and a warning says so (as one does for a bus the mirrored profile's peak exceeds: the ohmic drop
/// adds to the other edge). What `vrd profile` and the Python package's `profile` report.
pub fn design_signed_with_figures<M: MagneticModel>(
    motor: &Motor<M>,
    strategy: Strategy,
    point: &DesignPoint,
    speed: Option<f64>,
) -> vr_control::Result<(SampledProfile, ProfileFigures)> {
    if !(point.torque < 0.0) {
        return design_with_figures(motor, strategy, point, speed);
    }
    if !point.torque.is_finite() {
        return Err(vr_control::ControlError::out_of_range("torque", point.torque, "a finite torque"));
    }
    let t0 = Instant::now();
    let positive = DesignPoint { torque: -point.torque, ..*point };
    let (pos, _) = design_with_figures(motor, strategy, &positive, speed)?;
    let n = pos.samples();
    let mut neg = pos.clone();
    neg.flux_wb = (0..n).map(|k| pos.flux_wb[(n - k) % n]).collect();
    neg.design_torque = point.torque;
    neg.strategy = format!("{} (generating: mirrored)", pos.strategy);
    let jump = has_jump(motor, strategy, &positive, &pos)?;
    let mut f = ProfileFigures::of(motor, &neg, speed, jump, t0.elapsed().as_secs_f64());
    if (f.torque_mean - point.torque).abs() > 0.01 * point.torque.abs() {
        f.warnings.push(format!(
            "the motor's torque is not odd about alignment: the mirrored profile delivers {:.4} instead of {} (the \
             table is asymmetric; a profile designed for it is not implemented)",
            f.torque_mean, point.torque
        ));
    }
    if let (Some(bus), Some(peak)) = (point.bus_voltage_v, f.peak_bus_voltage_v) {
        if peak > bus * (1.0 + 1e-6) {
            f.warnings.push(format!(
                "mirrored, the profile's bus peak is {peak:.2} V, above the {bus} V bus (the ohmic drop now adds to the \
                 other edge)"
            ));
        }
    }
    Ok((neg, f))
}

/// The best classic shape of the design scan at `point` by `objective`
/// ([`vr_control::design::best_classic`]), reported as `vrd profile --json` does, with the same jump
/// check (the same shape, overlap and turn-on on twice the samples). `None` when no shape carries
/// the torque (or fits under the bus).
pub fn best_classic_with_figures<M: MagneticModel>(
    motor: &Motor<M>,
    point: &DesignPoint,
    objective: vr_control::design::ClassicObjective,
    speed: Option<f64>,
) -> vr_control::Result<Option<(SampledProfile, ProfileFigures)>> {
    let t0 = Instant::now();
    let found = vr_control::design::best_classic(motor, point.torque, point.speed, point.samples, objective)?;
    let seconds = t0.elapsed().as_secs_f64();
    let Some((profile, shape, options)) = found else { return Ok(None) };
    // The jump check of `has_jump`: the same shape on twice, then four times the samples.
    let refined = |k: usize| vr_control::design::classic(motor, shape, point.torque, k * point.samples, &options);
    let (fine, finer) = (refined(2)?, refined(4)?);
    let jump =
        point.speed != 0.0 && vr_control::design::jumps(&profile, &fine) && vr_control::design::jumps(&fine, &finer);
    let figures = ProfileFigures::of(motor, &profile, speed, jump, seconds);
    Ok(Some((profile, figures)))
}

//! Sampled torque-sharing flux profiles, their figures, and the table a drive looks them up in.

use alloc::string::String;
use alloc::vec::Vec;

use serde::Serialize;
use vr_core::math;
use vr_core::{MagneticModel, Motor, TorqueCoefficient};

use crate::{ControlError, Result};

/// One motor step of phase 0's flux set point, sampled at `x_n = n * period / N`; phase `j` uses the
/// same profile shifted by `j * period / n_phases` (paper, Section IV). `N` is a multiple of the
/// number of phases, so every phase sits on the grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampledProfile {
    /// Strategy that made it.
    pub strategy: String,
    /// Tooth period (rad or m).
    pub period: f64,
    /// Phases.
    pub n_phases: usize,
    /// Torque the profile delivers (N·m or N), the `T~` of eq. (20).
    pub design_torque: f64,
    /// Speed it was designed for (rad/s or m/s); 0 where speed plays no part.
    pub design_speed: f64,
    /// `Phi(x_n)` (Wb), `N` samples.
    pub flux_wb: Vec<f64>,
    /// What the design could not do as asked, in words (a fallback to another strategy, say); empty
    /// when it did.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// Why a profile with a jump has no peak voltage (the text `vrd profile --json` gives).
pub const JUMP_REASON: &str = "the profile has a jump or an infinite slope: its peak voltage grows without bound as \
                               the samples are refined (a grid artifact), so no bus carries it at any speed above \
                               zero";

/// Why a profile reported without a speed has no peak voltage.
pub const NO_SPEED_REASON: &str =
    "no --speed given: the peak voltage is w max |dPhi/dx| (plus the ohmic drop), so it needs a speed";

/// The figures of a profile (docs/CONTRACT.md, "Figures, defined once"); `vrd profile --json`
/// reports these.
///
/// A profile with a jump (min-copper's switch-on edge, a classic shape's corner) has no peak voltage:
/// its sampled slope grows without bound as the samples are refined, so the number on one grid is a
/// grid artifact. Both peaks are then `None`, and `peak_voltage_reason` says why.
///
/// ```
/// use vr_control::design::{min_copper, min_voltage, SlpOptions};
/// let motor = vr_rs1410::rs1410();
/// let w = 2.0 * std::f64::consts::PI;
/// let jumps = min_copper(&motor, 170.0, 120).unwrap().metrics(&motor, w);
/// assert_eq!((jumps.peak_voltage_v, jumps.peak_voltage_reason), (None, Some(vr_control::profile::JUMP_REASON)));
/// let smooth = min_voltage(&motor, 170.0, w, 120, &SlpOptions::default()).unwrap().metrics(&motor, w);
/// assert!(smooth.peak_voltage_v.is_some_and(|v| v < 250.0) && smooth.peak_voltage_reason.is_none());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProfileMetrics {
    /// `100 (max T - min T) / |T~|` over the samples.
    pub torque_ripple_pp_percent: f64,
    /// Mean over samples of `r Σ_j i_j²`, `i_j` from (11a) (W).
    pub mean_copper_loss_w: f64,
    /// `w max_n |Phi(n+1) - Phi(n-1)| / (2 period / N)` (V), ohmic drop left out as in eq. (28);
    /// `None` for a profile with a jump at a speed above zero (unbounded), see `peak_voltage_reason`.
    pub peak_voltage_v: Option<f64>,
    /// What the inverter must really supply: `max_n |w (Phi(n+1) - Phi(n-1)) / (2 period / N) + r i(n)|`
    /// (V); `None` as `peak_voltage_v`.
    pub peak_bus_voltage_v: Option<f64>,
    /// Why the peaks are `None` ([`JUMP_REASON`], [`NO_SPEED_REASON`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_voltage_reason: Option<&'static str>,
    /// Largest flux (Wb).
    pub max_flux_wb: f64,
    /// Smallest flux (Wb).
    pub min_flux_wb: f64,
    /// Largest phase current (A).
    pub peak_current_a: f64,
    /// Mean torque over the samples (N·m or N).
    pub mean_torque: f64,
}

impl SampledProfile {
    /// Number of samples `N`.
    pub fn samples(&self) -> usize {
        self.flux_wb.len()
    }
    /// Sample spacing `period / N`.
    pub fn spacing(&self) -> f64 {
        self.period / self.samples() as f64
    }
    /// Position of sample `n`.
    pub fn position(&self, n: usize) -> f64 {
        n as f64 * self.spacing()
    }
    /// Flux of phase `j` at sample `n` of phase 0's grid: `Phi(n + j N / P)`.
    pub fn phase_flux(&self, n: usize, j: usize) -> f64 {
        let big_n = self.samples();
        self.flux_wb[(n + j * big_n / self.n_phases) % big_n]
    }
    /// Torque at each sample, eq. (31): `T(n) = Σ_j T_j(x_n + j shift, Phi(n + j N/P))`.
    pub fn torque_at_samples<M: MagneticModel>(&self, motor: &Motor<M>) -> Vec<f64> {
        (0..self.samples())
            .map(|n| {
                (0..self.n_phases)
                    .map(|j| motor.magnetics().torque(motor.phase_position(self.position(n), j), self.phase_flux(n, j)))
                    .sum()
            })
            .collect()
    }
    /// Current of phase 0 at each sample, (11a).
    pub fn current_a<M: MagneticModel>(&self, motor: &Motor<M>) -> Vec<f64> {
        self.flux_wb.iter().enumerate().map(|(n, phi)| motor.magnetics().current(self.position(n), *phi)).collect()
    }
    /// `(Phi(n+1) - Phi(n-1)) / (2 period / N)` at sample `n` (periodic): `dPhi/dx` there (Wb/rad or Wb/m).
    fn central_slope(&self, n: usize) -> f64 {
        let len = self.samples();
        (self.flux_wb[(n + 1) % len] - self.flux_wb[(n + len - 1) % len]) / (2.0 * self.spacing())
    }
    /// `max_n |Phi(n+1) - Phi(n-1)| / (2 period / N)`: the peak voltage per unit speed (V per rad/s).
    pub fn peak_slope(&self) -> f64 {
        (0..self.samples()).map(|n| self.central_slope(n).abs()).fold(0.0, f64::max)
    }
    /// The figures of the contract at speed `speed`. Whether the profile jumps (so that its peaks
    /// are `None`, unbounded) is found as [`crate::design::has_jump`] finds it: a profile of a
    /// strategy that bounds its slope (min-voltage, speed-scheduled, min-bus-voltage) does not; one
    /// of min-copper or a classic shape is designed again on twice the samples, a jump doubling its
    /// peak slope. A profile whose `strategy` is none of these names (made by hand) is not checked:
    /// use [`SampledProfile::metrics_with_jump`] to say.
    pub fn metrics<M: MagneticModel>(&self, motor: &Motor<M>, speed: f64) -> ProfileMetrics {
        let jump = speed != 0.0 && self.has_jump(motor).unwrap_or(false);
        self.metrics_with_jump(motor, Some(speed), jump)
    }

    /// Whether the profile has a jump (see [`SampledProfile::metrics`]); `None` when its strategy is
    /// not a known one (or its redesign on twice the samples fails), so that it cannot be checked.
    #[cfg(feature = "std")]
    pub fn has_jump<M: MagneticModel>(&self, motor: &Motor<M>) -> Option<bool> {
        let strategy = crate::design::Strategy::from_cli_name(&self.strategy).ok()?;
        let point = crate::design::DesignPoint {
            torque: self.design_torque,
            speed: self.design_speed,
            samples: self.samples(),
            bus_voltage_v: None,
        };
        crate::design::has_jump(motor, strategy, &point, self).ok()
    }

    /// Without `std` there is no design to check against: `None`.
    #[cfg(not(feature = "std"))]
    pub fn has_jump<M: MagneticModel>(&self, _motor: &Motor<M>) -> Option<bool> {
        None
    }

    /// The figures at `speed` (`None`: no peaks, [`NO_SPEED_REASON`]), the caller saying whether the
    /// profile jumps (then the peaks are `None` at any speed above zero, [`JUMP_REASON`]; at speed zero
    /// there is no back-EMF and the peak is the ohmic drop, jump or not). No design is run.
    pub fn metrics_with_jump<M: MagneticModel>(
        &self,
        motor: &Motor<M>,
        speed: Option<f64>,
        jump: bool,
    ) -> ProfileMetrics {
        let torque = self.torque_at_samples(motor);
        let current = self.current_a(motor);
        let n = self.samples() as f64;
        let (tmax, tmin) = torque.iter().fold((f64::MIN, f64::MAX), |(a, b), t| (a.max(*t), b.min(*t)));
        let scale = if self.design_torque != 0.0 { self.design_torque.abs() } else { 1.0 };
        // Every phase carries the same profile, so the mean of Σ_j i_j² is P times the mean of i_0².
        let loss = motor.resistance_ohm() * self.n_phases as f64 * current.iter().map(|i| i * i).sum::<f64>() / n;
        let reason = match speed {
            None => Some(NO_SPEED_REASON),
            Some(w) if jump && w != 0.0 => Some(JUMP_REASON),
            Some(_) => None,
        };
        let w = speed.filter(|_| reason.is_none());
        ProfileMetrics {
            torque_ripple_pp_percent: 100.0 * (tmax - tmin) / scale,
            mean_copper_loss_w: loss,
            peak_voltage_v: w.map(|w| w.abs() * self.peak_slope()),
            peak_bus_voltage_v: w.map(|w| {
                (0..self.samples())
                    .map(|n| (w * self.central_slope(n) + motor.resistance_ohm() * current[n]).abs())
                    .fold(0.0, f64::max)
            }),
            peak_voltage_reason: reason,
            max_flux_wb: self.flux_wb.iter().copied().fold(f64::MIN, f64::max),
            min_flux_wb: self.flux_wb.iter().copied().fold(f64::MAX, f64::min),
            peak_current_a: current.iter().map(|i| i.abs()).fold(0.0, f64::max),
            mean_torque: torque.iter().sum::<f64>() / n,
        }
    }
}

/// Interpolation between the samples of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, Serialize)]
pub enum Interpolation {
    /// Periodic linear interpolation of `Phi²` (so that the sum of phase torques stays exact where
    /// `h` is linear between samples).
    #[default]
    Linear,
    /// Periodic cubic Hermite (Catmull-Rom) on `Phi`: smooth, continuous slope.
    Smooth,
}

/// What a table does with a torque above its design torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, Serialize)]
pub enum AboveDesign {
    /// Deliver the design torque and report saturation.
    #[default]
    Saturate,
    /// Keep scaling by `sqrt(K)` (ripple-free as long as no phase passes the flux limit).
    Extrapolate,
}

/// A profile as a drive looks it up: periodic interpolation, the `sqrt(K)` scaling of eq. (20) for
/// torques below the design torque, the mirror image for negative torque, a defined behaviour above.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileTable {
    positive: SampledProfile,
    negative: Option<SampledProfile>,
    /// Interpolation between samples.
    pub interpolation: Interpolation,
    /// Behaviour above the design torque.
    pub above_design: AboveDesign,
    /// `1 / period` and the samples per phase shift, cached for the lookup.
    inv_period: f64,
    per_phase: usize,
}

impl ProfileTable {
    /// A table from a positive-torque profile; negative torque uses the mirror image
    /// `Phi_neg(x) = Phi(-x)`, exact for motors whose `h` is odd about alignment (cosine series).
    pub fn new(positive: SampledProfile) -> Result<Self> {
        if positive.design_torque <= 0.0 || !positive.design_torque.is_finite() {
            return Err(ControlError::out_of_range("design_torque", positive.design_torque, "a positive torque"));
        }
        if positive.samples() < positive.n_phases || positive.samples() % positive.n_phases != 0 {
            return Err(ControlError::out_of_range("samples", positive.samples(), "a multiple of the phase count"));
        }
        let inv_period = 1.0 / positive.period;
        let per_phase = positive.samples() / positive.n_phases;
        Ok(ProfileTable {
            positive,
            negative: None,
            interpolation: Interpolation::Linear,
            above_design: AboveDesign::Saturate,
            inv_period,
            per_phase,
        })
    }
    /// Use a profile of its own for negative torque (`design_torque` < 0).
    pub fn with_negative(mut self, negative: SampledProfile) -> Result<Self> {
        if !(negative.design_torque < 0.0)
            || negative.samples() != self.positive.samples()
            || negative.period != self.positive.period
            || negative.n_phases != self.positive.n_phases
        {
            return Err(ControlError::out_of_range(
                "negative.design_torque",
                negative.design_torque,
                "a negative torque on the same sample grid",
            ));
        }
        self.negative = Some(negative);
        Ok(self)
    }
    /// Choose the interpolation.
    #[must_use]
    pub fn interpolation(mut self, i: Interpolation) -> Self {
        self.interpolation = i;
        self
    }
    /// Choose the behaviour above the design torque.
    #[must_use]
    pub fn above_design(mut self, a: AboveDesign) -> Self {
        self.above_design = a;
        self
    }
    /// The positive-torque profile.
    pub fn profile(&self) -> &SampledProfile {
        &self.positive
    }
    /// Design torque `T~`.
    pub fn design_torque(&self) -> f64 {
        self.positive.design_torque
    }

    /// Flux of the phase at phase-local position `x` for torque `torque`; the flag is true when the
    /// torque was saturated at the design torque.
    #[inline]
    pub fn flux(&self, x: f64, torque: f64) -> (f64, bool) {
        let (profile, sign, scale, saturated) = self.scaling(torque);
        (self.interpolate(profile, sign * x) * scale, saturated)
    }

    /// Which profile, the sign of the position for the mirror image, the sqrt(K) scale (20) and the
    /// saturation flag, for a torque.
    #[inline]
    fn scaling(&self, torque: f64) -> (&SampledProfile, f64, f64, bool) {
        let (profile, sign, td) = match (&self.negative, torque < 0.0) {
            (Some(neg), true) => (neg, 1.0, -neg.design_torque),
            (None, true) => (&self.positive, -1.0, self.positive.design_torque),
            _ => (&self.positive, 1.0, self.positive.design_torque),
        };
        let mut k = torque.abs() / td;
        let mut saturated = false;
        if k > 1.0 && self.above_design == AboveDesign::Saturate {
            k = 1.0;
            saturated = true;
        }
        (profile, sign, math::sqrt(k), saturated)
    }

    #[inline]
    fn interpolate(&self, p: &SampledProfile, x: f64) -> f64 {
        let (i0, t) = self.locate(p, x);
        self.interpolate_at(p, i0, t)
    }

    /// The sample at or before `x` and the fraction of the way to the next one (both profiles of a
    /// table share the period and the grid).
    #[inline]
    fn locate(&self, p: &SampledProfile, x: f64) -> (usize, f64) {
        let n = p.flux_wb.len();
        let u = x * self.inv_period;
        let s = (u - math::floor_fast(u)) * n as f64;
        let i0 = (s as usize).min(n - 1);
        (i0, s - i0 as f64)
    }

    /// Interpolate between sample `i0` and the next, a fraction `t` of the way.
    #[inline]
    fn interpolate_at(&self, p: &SampledProfile, i0: usize, t: f64) -> f64 {
        let n = p.flux_wb.len();
        let f = &p.flux_wb;
        let i1 = if i0 + 1 == n { 0 } else { i0 + 1 };
        match self.interpolation {
            Interpolation::Linear => {
                let (a, b) = (f[i0] * f[i0], f[i1] * f[i1]);
                math::sqrt((a + t * (b - a)).max(0.0))
            }
            Interpolation::Smooth => {
                let im = if i0 == 0 { n - 1 } else { i0 - 1 };
                let i2 = if i1 + 1 == n { 0 } else { i1 + 1 };
                let (p0, p1, p2, p3) = (f[im], f[i0], f[i1], f[i2]);
                let t2 = t * t;
                let t3 = t2 * t;
                0.5 * (2.0 * p1
                    + (p2 - p0) * t
                    + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t2
                    + (3.0 * p1 - p0 - 3.0 * p2 + p3) * t3)
            }
        }
    }

    /// The square of [`Self::interpolate_at`], without its square root where the interpolation is
    /// linear in `Phi²` (a blend in `Phi²` of several tables takes one root, not one a table).
    #[inline(always)]
    fn interpolate_sq_at(&self, p: &SampledProfile, i0: usize, t: f64) -> f64 {
        match self.interpolation {
            Interpolation::Linear => {
                let n = p.flux_wb.len();
                let f = &p.flux_wb;
                let i1 = if i0 + 1 == n { 0 } else { i0 + 1 };
                let (a, b) = (f[i0] * f[i0], f[i1] * f[i1]);
                (a + t * (b - a)).max(0.0)
            }
            Interpolation::Smooth => {
                let v = self.interpolate_at(p, i0, t);
                v * v
            }
        }
    }

    /// The squares of [`Self::phase_fluxes`] (the scale's square, `K`, applied as such): every
    /// phase's `Phi²` at motor position `x` into `flux_sq`.
    #[inline]
    fn phase_flux_squares(&self, x: f64, torque: f64, flux_sq: &mut [f64]) -> bool {
        self.phase_samples(x, torque, flux_sq, |p, i, t, scale| self.interpolate_sq_at(p, i, t) * (scale * scale))
    }

    /// Every phase's flux at motor position `x` into `flux`, phase `j` at `x + j shift` (the table
    /// one step long, `shift` a whole number of its samples): the sample and fraction are found once.
    #[inline]
    fn phase_fluxes(&self, x: f64, torque: f64, flux: &mut [f64]) -> bool {
        self.phase_samples(x, torque, flux, |p, i, t, scale| self.interpolate_at(p, i, t) * scale)
    }

    /// `value(profile, sample, fraction, scale)` of every phase at motor position `x` into `out`
    /// ([`Self::phase_fluxes`]); the saturation flag returned.
    #[inline(always)]
    fn phase_samples(
        &self,
        x: f64,
        torque: f64,
        out: &mut [f64],
        value: impl Fn(&SampledProfile, usize, f64, f64) -> f64,
    ) -> bool {
        let (profile, sign, scale, saturated) = self.scaling(torque);
        let n = profile.flux_wb.len();
        let per_phase = self.per_phase;
        let (i0, t) = self.locate(profile, sign * x);
        let mut off = 0;
        for f in out.iter_mut() {
            // sign * (x + j shift) is j * per_phase samples after (or, mirrored, before) sign * x;
            // no integer division on this path.
            let mut i = if sign > 0.0 { i0 + off } else { i0 + n - off };
            if i >= n {
                i -= n;
            }
            *f = value(profile, i, t, scale);
            off += per_phase;
            if off >= n {
                off -= n;
            }
        }
        saturated
    }
}

/// Turns a torque set point, the position and the speed into one flux set point per phase: the
/// feedforward compensator of Fig. 2. Object-safe, so a drive file can choose one.
pub trait FeedforwardStrategy: Send + Sync {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// Flux set points (Wb) of every phase at motor position `x` into `flux`; returns true when the
    /// torque was saturated.
    fn flux_set_points(&self, torque: f64, x: f64, speed: f64, flux: &mut [f64]) -> bool;
    /// True for conventional angle control ([`crate::drive::AngleFeedforward`]): its torque ripple is
    /// its own (not the inner loop's switching, so a run does not judge it against the loop), and a
    /// phase current past the flux map's largest current stops the run with an error instead of
    /// being extrapolated. False by default.
    fn angle_control(&self) -> bool {
        false
    }
    /// What the strategy could not do as asked, or should be told, in words (a run adds them to its
    /// warnings). None by default.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
    /// The table this feedforward scales by `sqrt(K)` (eq. 20) for torques below its design torque,
    /// if it does: [`crate::drive::DriveBuilder::build`] measures the error this makes on the
    /// controller's model ([`sqrt_scaling_error`]) and refuses a feedforward that is wrong there.
    /// `None` (the default) for a feedforward that does not scale, or accepts the error.
    fn sqrt_scaled_table(&self) -> Option<&ProfileTable> {
        None
    }
}

/// How far the `sqrt(K)` scaling of eq. (20) is from the command on a model: exact for a torque
/// `Phi² h(x)` (the paper's separable model), wrong once the iron saturates (a flux map, a `psi(i, x)`
/// model of one's own). Measured by [`sqrt_scaling_error`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScalingError {
    /// The command `K T~` (N·m or N).
    pub command: f64,
    /// The mean torque the scaled profile gives on the model over the table's samples.
    pub mean_torque: f64,
    /// `100 |mean - command| / command`.
    pub mean_error_percent: f64,
    /// `100 (max T - min T) / command` over the samples.
    pub ripple_pp_percent: f64,
    /// The profile's own ripple at its design torque (percent), for comparison.
    pub design_ripple_pp_percent: f64,
}

impl ScalingError {
    /// Worse than 1 % in the mean, or more than 1 % (p-p) of ripple added to the profile's own: what
    /// a drive refuses.
    pub fn is_significant(&self) -> bool {
        self.exceeds(1.0)
    }
    /// Worse than `percent` in the mean, or more than `percent` (p-p) of ripple added to the
    /// profile's own.
    pub fn exceeds(&self, percent: f64) -> bool {
        !(self.mean_error_percent <= percent && self.ripple_pp_percent <= self.design_ripple_pp_percent + percent)
    }
}

/// The torque `table`'s `sqrt(K)` scaling gives on `motor` at `fraction` of its design torque, at the
/// table's samples: `(mean, ripple)` against the command (see [`ScalingError`]).
///
/// ```
/// use vr_control::profile::{sqrt_scaling_error, ProfileTable};
/// let motor = vr_rs1410::rs1410(); // separable: Phi² h(x), sqrt(K) exact
/// let table = ProfileTable::new(vr_control::design::min_copper(&motor, 170.0, 120).unwrap()).unwrap();
/// let e = sqrt_scaling_error(&table, &motor, 0.5);
/// assert!(e.mean_error_percent < 1e-9 && !e.is_significant());
/// ```
pub fn sqrt_scaling_error<M: MagneticModel>(table: &ProfileTable, motor: &Motor<M>, fraction: f64) -> ScalingError {
    let p = table.profile();
    let measure = |command: f64| {
        let mut flux = alloc::vec![0.0; p.n_phases];
        let torques: Vec<f64> = (0..p.samples())
            .map(|k| {
                let x = p.position(k);
                table.phase_fluxes(x, command, &mut flux);
                motor.torque(x, &flux)
            })
            .collect();
        let (mx, mn) = torques.iter().fold((f64::MIN, f64::MAX), |(a, b), v| (a.max(*v), b.min(*v)));
        (torques.iter().sum::<f64>() / torques.len() as f64, 100.0 * (mx - mn) / command.abs())
    };
    let command = fraction * table.design_torque();
    let (mean, ripple) = measure(command);
    let (_, design_ripple) = measure(table.design_torque());
    ScalingError {
        command,
        mean_torque: mean,
        mean_error_percent: 100.0 * (mean - command).abs() / command.abs(),
        ripple_pp_percent: ripple,
        design_ripple_pp_percent: design_ripple,
    }
}

/// The `sqrt(K)` error of `ff` on the controller's model `motor`, as an error when it is significant
/// at a quarter, half or three quarters of the design torque (the figures at half, or at the worst
/// fraction if half is fine). Called by [`crate::drive::DriveBuilder::build`].
pub fn check_sqrt_scaling<M: MagneticModel>(ff: &dyn FeedforwardStrategy, motor: &Motor<M>) -> Result<()> {
    let Some(table) = ff.sqrt_scaled_table() else { return Ok(()) };
    if table.profile().n_phases != motor.n_phases() {
        return Ok(());
    }
    let errors = [0.25, 0.5, 0.75].map(|f| sqrt_scaling_error(table, motor, f));
    let Some(bad) =
        (if errors[1].is_significant() { Some(errors[1]) } else { errors.into_iter().find(|e| e.is_significant()) })
    else {
        return Ok(());
    };
    let unit = vr_core::PhaseGeometry::kind(motor.geometry()).torque_unit();
    Err(ControlError::out_of_range(
        "feedforward",
        alloc::format!("\"{}\", one profile scaled by sqrt(K)", ff.name()),
        alloc::format!(
            "a feedforward exact on this model: sqrt(K) scaling (eq. 20) is exact only for a torque Phi² h(x), \
             and on {:?} at {:.0} % of the design torque {:.4} {unit} it gives {:.4} instead of {:.4} {unit} ({:.1} % \
             off) with {:.1} % p-p ripple (the profile has {:.2} % at its design torque); use a LeveledFeedforward, \
             profiles at several torque levels (vr_control::profile::design_feedforward builds the right one for any \
             model), or TableFeedforward::accept_scaling_error to run this one anyway",
            motor.name(),
            100.0 * bad.command / table.design_torque(),
            table.design_torque(),
            bad.mean_torque,
            bad.command,
            bad.mean_error_percent,
            bad.ripple_pp_percent,
            bad.design_ripple_pp_percent,
        ),
    ))
}

/// A [`ProfileTable`] as a feedforward strategy: one profile, scaled by `sqrt(K)` (eq. 20) below its
/// design torque. Exact for the paper's separable model (torque `Phi² h(x)`); on any other model a
/// drive refuses it when the scaling is off by more than 1 % ([`check_sqrt_scaling`]): use
/// [`LeveledFeedforward`] there, or [`design_feedforward`], which chooses.
#[derive(Debug, Clone)]
pub struct TableFeedforward {
    name: String,
    table: ProfileTable,
    shift: f64,
    accept_scaling_error: bool,
}

impl TableFeedforward {
    /// From a table and the motor's phase shift.
    pub fn new(name: impl Into<String>, table: ProfileTable) -> Self {
        let p = table.profile();
        let shift = p.period / p.n_phases as f64;
        TableFeedforward { name: name.into(), table, shift, accept_scaling_error: false }
    }
    /// Run this table on a model where its `sqrt(K)` scaling is wrong (a study of that error): the
    /// drive's check ([`check_sqrt_scaling`]) is skipped.
    #[must_use]
    pub fn accept_scaling_error(mut self) -> Self {
        self.accept_scaling_error = true;
        self
    }
    /// The table.
    pub fn table(&self) -> &ProfileTable {
        &self.table
    }
}

impl FeedforwardStrategy for TableFeedforward {
    fn name(&self) -> &str {
        &self.name
    }
    fn sqrt_scaled_table(&self) -> Option<&ProfileTable> {
        (!self.accept_scaling_error).then_some(&self.table)
    }
    #[inline]
    fn flux_set_points(&self, torque: f64, x: f64, _speed: f64, flux: &mut [f64]) -> bool {
        if flux.len() == self.table.profile().n_phases {
            return self.table.phase_fluxes(x, torque, flux);
        }
        let (profile, sign, scale, saturated) = self.table.scaling(torque);
        for (j, f) in flux.iter_mut().enumerate() {
            *f = self.table.interpolate(profile, sign * (x + j as f64 * self.shift)) * scale;
        }
        saturated
    }
}

/// How a speed-scheduled feedforward chooses between its tables at a speed between two of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, Serialize)]
pub enum SpeedBlend {
    /// `Phi²` linear in speed between the two nearest tables: smooth in speed, ripple-free (the torque
    /// is linear in `Phi²`). The feasible set at a slope bound is convex in `Phi²`, so between speeds
    /// `w_a < w_b` the peak voltage at `w` is at most `V w / w_a`, and exactly at most `V` at the
    /// table speeds: a dense speed grid keeps it close to the bus.
    #[default]
    Interpolate,
    /// The table of the next faster speed: never above the bus at any speed up to the top one (its
    /// slope bound is the tighter), at the price of steps in the set point between speeds.
    NextFaster,
}

/// Speed-scheduled feedforward: one profile table per speed, chosen or blended by speed (see
/// [`SpeedBlend`]); below the first speed the first table is used, above the last the last (see
/// [`crate::design::ScheduledFamily`], whose `top_speed` tells where the bus runs out).
#[derive(Debug, Clone)]
pub struct ScheduledFeedforward {
    name: String,
    speeds: Vec<f64>,
    tables: Vec<ProfileTable>,
    shift: f64,
    /// Blending between speeds.
    pub blend: SpeedBlend,
}

impl ScheduledFeedforward {
    /// From increasing non-negative speeds and one table per speed, all on the same grid and with
    /// the same design torque.
    pub fn new(name: impl Into<String>, speeds: Vec<f64>, tables: Vec<ProfileTable>) -> Result<Self> {
        if speeds.is_empty()
            || speeds.len() != tables.len()
            || speeds.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || speeds.windows(2).any(|w| !(w[1] > w[0]))
        {
            return Err(ControlError::out_of_range(
                "speeds",
                alloc::format!("{speeds:?} with {} tables", tables.len()),
                "increasing non-negative speeds, one table each",
            ));
        }
        let first = tables[0].profile();
        for t in &tables[1..] {
            let p = t.profile();
            if p.samples() != first.samples()
                || p.n_phases != first.n_phases
                || p.period != first.period
                || p.design_torque != first.design_torque
            {
                return Err(ControlError::out_of_range(
                    "tables",
                    p.design_speed,
                    "profiles on one grid with one design torque",
                ));
            }
        }
        let shift = first.period / first.n_phases as f64;
        Ok(ScheduledFeedforward { name: name.into(), speeds, tables, shift, blend: SpeedBlend::Interpolate })
    }
    /// Choose the blending between speeds.
    #[must_use]
    pub fn blend(mut self, blend: SpeedBlend) -> Self {
        self.blend = blend;
        self
    }
    /// The speeds of the tables.
    pub fn speeds(&self) -> &[f64] {
        &self.speeds
    }
    /// The tables.
    pub fn tables(&self) -> &[ProfileTable] {
        &self.tables
    }
    /// The tables blended at `speed` and their weight: `(lower, upper, t)`.
    #[inline]
    fn bracket(&self, speed: f64) -> (usize, usize, f64) {
        let s = speed.abs();
        let k = self.speeds.partition_point(|w| *w <= s);
        let last = self.speeds.len() - 1;
        if k == 0 {
            (0, 0, 0.0)
        } else if k > last {
            (last, last, 0.0)
        } else {
            match self.blend {
                SpeedBlend::Interpolate => {
                    let (w0, w1) = (self.speeds[k - 1], self.speeds[k]);
                    (k - 1, k, (s - w0) / (w1 - w0))
                }
                SpeedBlend::NextFaster => (k, k, 0.0),
            }
        }
    }
}

impl FeedforwardStrategy for ScheduledFeedforward {
    fn name(&self) -> &str {
        &self.name
    }
    /// The slowest speed's table: every table of the family is scaled by `sqrt(K)` alike.
    fn sqrt_scaled_table(&self) -> Option<&ProfileTable> {
        self.tables.first()
    }
    #[inline]
    fn flux_set_points(&self, torque: f64, x: f64, speed: f64, flux: &mut [f64]) -> bool {
        let (a, b, t) = self.bracket(speed);
        let (ta, tb) = (&self.tables[a], &self.tables[b]);
        let (pa, sign, scale, saturated) = ta.scaling(torque);
        let (pb, _, _, _) = tb.scaling(torque);
        for (j, f) in flux.iter_mut().enumerate() {
            let xj = sign * (x + j as f64 * self.shift);
            let fa = ta.interpolate(pa, xj);
            let fb = if t > 0.0 { tb.interpolate(pb, xj) } else { fa };
            *f = math::sqrt(((1.0 - t) * fa * fa + t * fb * fb).max(0.0)) * scale;
        }
        saturated
    }
}

/// Current set points from flux set points through (11a).
pub fn current_set_points<M: MagneticModel>(motor: &Motor<M>, x: f64, flux: &[f64], current: &mut [f64]) {
    // The all-phase path of the model: one sine and cosine for every phase, no torque.
    motor.currents(x, flux, current);
}

/// `h(x_n)` on the grid of `n` samples over one step.
pub fn torque_coefficients<M: TorqueCoefficient>(motor: &Motor<M>, n: usize) -> Vec<f64> {
    (0..n).map(|k| motor.magnetics().torque_coefficient(k as f64 * motor.period() / n as f64)).collect()
}

/// A feedforward for models whose torque is not `Phi² h(x)` (flux maps, saturation): profiles at
/// several torque levels `T~ l / L`, `l = 1..L`, each ripple-free in the model, and between the two
/// nearest levels (level 0 is zero flux) a blend of the two. The `sqrt(K)` scaling of eq. (20) is
/// exact only for the separable model, and so is a blend linear in `Phi²`: under saturation the
/// phase torque is not linear in `Phi²`, and such a blend misses the command between levels.
///
/// So between two table levels `a` and `b` a third profile is built, midway in torque: at every
/// sample each phase's flux is the one at which the model's own phase torque is the mean of its
/// torques at the two levels (found by bisection where the torque is monotone in the flux across
/// the band; elsewhere the `Phi²` blend is kept, see `midway`). Its phase torques then sum to the
/// mean of the two levels' torques, exactly where every phase found its flux. The command's `Phi²` is then
/// the quadratic through the three (`w` the command's fraction of the way from `a` to `b`):
/// `Phi² = Phi_a² (1-w)(1-2w) + 4 Phi_m² w(1-w) + Phi_b² w(2w-1)`, exact at `w = 0, 1/2, 1`, and
/// off by the third-order remainder elsewhere. The error is measured when the table is built, at
/// a quarter, a half and three quarters of each band ([`LeveledFeedforward::interpolation_error`]).
/// Speed-scheduled levels blend linearly in `Phi²` (their profiles change with the speed). Above
/// the top level the command saturates; negative torque uses the mirror image, as [`ProfileTable`]
/// does.
#[derive(Debug, Clone)]
pub struct LeveledFeedforward {
    name: String,
    levels: Vec<f64>,
    parts: Vec<LevelPart>,
    /// Per level `k`, the profile midway in torque between level `k - 1` (zero flux for `k = 0`)
    /// and level `k`, where both are tables.
    mids: Vec<Option<ProfileTable>>,
    shift: f64,
    n_phases: usize,
    /// The worst torque error between levels found when building, percent of the command:
    /// `(ripple p-p, |mean - command|)`.
    error: (f64, f64),
    /// When every level and midway profile is a table one step of all the phases on one grid,
    /// linear in `Phi²`, with no profile of its own for negative torque: their `Phi²` samples side
    /// by side, looked up together ([`SharedGrid`]).
    shared: Option<SharedGrid>,
}

/// The levels' and midway profiles' `Phi²` samples on their one grid, for one lookup of all three
/// a set point blends (one sample search, no scaling: each is looked up at its own design torque).
#[derive(Debug, Clone)]
struct SharedGrid {
    /// `Phi²` of level `k`, sample by sample.
    levels: Vec<Vec<f64>>,
    /// `Phi²` of the profile midway below level `k`, where there is one.
    mids: Vec<Option<Vec<f64>>>,
    inv_period: f64,
    per_phase: usize,
}

impl SharedGrid {
    /// The grid of `parts` and `mids` when they share one ([`LeveledFeedforward::shared`]).
    fn of(parts: &[LevelPart], mids: &[Option<ProfileTable>], p: usize, shift: f64) -> Option<SharedGrid> {
        let first = match parts.first()? {
            LevelPart::Table(t) => t.profile(),
            LevelPart::Scheduled(_) => return None,
        };
        let fits = |t: &ProfileTable| {
            let prof = t.profile();
            t.negative.is_none()
                && t.interpolation == Interpolation::Linear
                && prof.n_phases == p
                && prof.period / prof.n_phases as f64 == shift
                && prof.samples() == first.samples()
                && prof.period == first.period
        };
        let squares = |t: &ProfileTable| t.profile().flux_wb.iter().map(|f| f * f).collect::<Vec<f64>>();
        let mut levels = Vec::with_capacity(parts.len());
        for part in parts {
            match part {
                LevelPart::Table(t) if fits(t) => levels.push(squares(t)),
                _ => return None,
            }
        }
        let mut mid_sq = Vec::with_capacity(mids.len());
        for m in mids {
            match m {
                Some(t) if fits(t) => mid_sq.push(Some(squares(t))),
                Some(_) => return None,
                None => mid_sq.push(None),
            }
        }
        let table = match &parts[0] {
            LevelPart::Table(t) => t,
            LevelPart::Scheduled(_) => return None,
        };
        Some(SharedGrid { levels, mids: mid_sq, inv_period: table.inv_period, per_phase: table.per_phase })
    }

    /// [`LeveledFeedforward::flux_set_points`] of `p` phases on the shared grid: the blend of
    /// `lower`'s (zero flux when `None`), `mid`'s (`None`: a blend linear in `Phi²`) and `upper`'s
    /// `Phi²` with the weights `(ca, cm, cb)`, each interpolated as [`ProfileTable::phase_flux_squares`]
    /// does (the same values, the same operations).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn blend(
        &self,
        x: f64,
        sign: f64,
        lower: Option<&[f64]>,
        mid: Option<&[f64]>,
        upper: &[f64],
        (ca, cm, cb): (f64, f64, f64),
        flux: &mut [f64],
    ) {
        let n = upper.len();
        let u = sign * x * self.inv_period;
        let sf = (u - math::floor_fast(u)) * n as f64;
        let i0 = (sf as usize).min(n - 1);
        let t = sf - i0 as f64;
        let lerp = |f: &[f64], i: usize, i1: usize| (f[i] + t * (f[i1] - f[i])).max(0.0);
        let mut off = 0;
        for out in flux.iter_mut() {
            let mut i = if sign > 0.0 { i0 + off } else { i0 + n - off };
            if i >= n {
                i -= n;
            }
            let i1 = if i + 1 == n { 0 } else { i + 1 };
            let a = lower.map_or(0.0, |f| lerp(f, i, i1));
            let b = lerp(upper, i, i1);
            *out = match mid {
                Some(m) => math::sqrt((ca * a + cm * lerp(m, i, i1) + cb * b).max(0.0)),
                None => math::sqrt((ca * a + cb * b).max(0.0)),
            };
            off += self.per_phase;
            if off >= n {
                off -= n;
            }
        }
    }
}

/// What gives the fluxes of one torque level: one profile, or a speed-scheduled family.
#[derive(Debug, Clone)]
enum LevelPart {
    Table(ProfileTable),
    Scheduled(ScheduledFeedforward),
}

/// Most phases a leveled feedforward takes (its blend works on stack buffers).
pub const MAX_LEVELED_PHASES: usize = 16;

impl LeveledFeedforward {
    /// From profiles at increasing positive design torques on one grid; the error between levels is
    /// measured on `motor`, midway between each pair.
    pub fn new<M: MagneticModel>(
        name: impl Into<String>,
        profiles: Vec<SampledProfile>,
        motor: &Motor<M>,
    ) -> Result<Self> {
        let levels: Vec<f64> = profiles.iter().map(|p| p.design_torque).collect();
        let first = profiles.first().cloned().ok_or_else(|| ControlError::out_of_range("levels", 0, "at least one"))?;
        let parts = profiles.into_iter().map(|p| ProfileTable::new(p).map(LevelPart::Table)).collect::<Result<_>>()?;
        Self::from_parts(name.into(), levels, parts, &first, motor, 0.0)
    }

    /// From speed-scheduled families ([`crate::design::ScheduledFamily::feedforward`]) at increasing
    /// positive design torques `levels`, `first` one of their profiles (for the grid); the error between
    /// levels is measured on `motor` at the families' lowest speed.
    pub fn scheduled<M: MagneticModel>(
        name: impl Into<String>,
        levels: Vec<f64>,
        families: Vec<ScheduledFeedforward>,
        first: &SampledProfile,
        motor: &Motor<M>,
    ) -> Result<Self> {
        let speed = families.first().and_then(|f| f.speeds.first().copied()).unwrap_or(0.0);
        let parts = families.into_iter().map(LevelPart::Scheduled).collect();
        Self::from_parts(name.into(), levels, parts, first, motor, speed)
    }

    fn from_parts<M: MagneticModel>(
        name: String,
        levels: Vec<f64>,
        parts: Vec<LevelPart>,
        first: &SampledProfile,
        motor: &Motor<M>,
        speed: f64,
    ) -> Result<Self> {
        if levels.is_empty()
            || levels.len() != parts.len()
            || levels.windows(2).any(|w| !(w[1] > w[0]))
            || !(levels[0] > 0.0)
        {
            return Err(ControlError::out_of_range(
                "levels",
                levels.len(),
                "profiles at increasing positive design torques",
            ));
        }
        let p = first.n_phases;
        if p > MAX_LEVELED_PHASES {
            return Err(ControlError::out_of_range(
                "phases",
                p,
                alloc::format!("at most {MAX_LEVELED_PHASES} for a leveled feedforward"),
            ));
        }
        let shift = first.period / p as f64;
        let mids: Vec<Option<ProfileTable>> =
            (0..levels.len()).map(|k| Self::midway(&parts, &levels, k, motor)).collect::<Result<_>>()?;
        let shared = SharedGrid::of(&parts, &mids, p, shift);
        let mut ff = LeveledFeedforward { name, levels, parts, mids, shift, n_phases: p, error: (0.0, 0.0), shared };
        let n = first.samples();
        let mut flux = alloc::vec![0.0; p];
        let mut worst = (0.0f64, 0.0f64);
        let mut lo = 0.0;
        for &hi in &ff.levels {
            for w in [0.25, 0.5, 0.75] {
                let t = lo + w * (hi - lo);
                let mut torques = Vec::with_capacity(n);
                for k in 0..n {
                    let x = k as f64 * first.period / n as f64;
                    ff.flux_set_points(t, x, speed, &mut flux);
                    torques.push(motor.torque(x, &flux));
                }
                let (mx, mn) = torques.iter().fold((f64::MIN, f64::MAX), |(a, b), v| (a.max(*v), b.min(*v)));
                let mean = torques.iter().sum::<f64>() / n as f64;
                worst.0 = worst.0.max(100.0 * (mx - mn) / t);
                worst.1 = worst.1.max(100.0 * (mean - t).abs() / t);
            }
            lo = hi;
        }
        ff.error = worst;
        Ok(ff)
    }

    /// The profile midway in torque between level `k - 1` (zero flux for `k = 0`) and level `k`, when
    /// both are tables on one grid: at each sample the flux between the two levels' fluxes at which
    /// the phase's torque `motor.torque(x, Phi)` is the mean of its torques at the two (such a flux
    /// exists: the mean lies between the two, and the torque is continuous in the flux), when the
    /// torque is monotone in the flux across the band ([`monotone_root`]). Where it is not (a
    /// table's noise near the unaligned and aligned positions, where the torque is nearly zero at
    /// every flux), several fluxes give it and the noise places them anywhere in the band: the
    /// phase keeps the `Phi²` blend of the two levels there, which is continuous in the position.
    /// So does a phase whose torque changes across the band by less than 1 % of the band's torque
    /// step (it carries none of the change worth placing), and so do both ends of any step of the
    /// midway profile more than 1.5 times as steep as the levels' own there (its slope, hence the
    /// voltage it needs, stays that of the levels).
    fn midway<M: MagneticModel>(
        parts: &[LevelPart],
        levels: &[f64],
        k: usize,
        motor: &Motor<M>,
    ) -> Result<Option<ProfileTable>> {
        let LevelPart::Table(b) = &parts[k] else { return Ok(None) };
        let pb = b.profile();
        let below = match k.checked_sub(1).map(|i| &parts[i]) {
            None => None,
            Some(LevelPart::Table(a)) => Some(a.profile()),
            Some(LevelPart::Scheduled(_)) => return Ok(None),
        };
        if below.is_some_and(|a| a.samples() != pb.samples() || a.period != pb.period) {
            return Ok(None);
        }
        let n = pb.samples();
        let m = motor.magnetics();
        // A phase whose own torque changes across the band by less than 1 % of the band's torque
        // step carries none of the change worth placing: it is near the aligned or unaligned
        // position, where the torque is nearly zero at every flux and a table's noise bends its
        // level sets. It keeps the `Phi²` blend (continuous in the position).
        let lower = k.checked_sub(1).map_or(0.0, |i| levels[i]);
        let step = levels[k] - lower;
        let level = |i: usize| (below.map_or(0.0, |a| a.flux_wb[i % n]), pb.flux_wb[i % n]);
        let blend: Vec<f64> = (0..n)
            .map(|i| {
                let (fa, fb) = level(i);
                math::sqrt(0.5 * (fa * fa + fb * fb))
            })
            .collect();
        let mut flux_wb: Vec<f64> = (0..n)
            .map(|i| {
                let x = i as f64 * pb.period / n as f64;
                let (fa, fb) = level(i);
                let (ta, tb) = (m.torque(x, fa), m.torque(x, fb));
                if (tb - ta).abs() < 1e-2 * step {
                    return blend[i];
                }
                let target = 0.5 * (ta + tb);
                monotone_root(|f| m.torque(x, f) - target, fa.min(fb), fa.max(fb)).unwrap_or(blend[i])
            })
            .collect();
        // No steeper than the levels: where a step of the midway profile is more than 1.5 times the
        // larger of the two levels' steps there (a noisy table's torque placing neighbouring roots
        // apart), both its ends keep the blend, until no step is (at worst the blend everywhere).
        for _ in 0..n {
            let mut changed = false;
            for i in 0..n {
                let j = (i + 1) % n;
                let ((a0, b0), (a1, b1)) = (level(i), level(j));
                let limit = 1.5 * (a1 - a0).abs().max((b1 - b0).abs()) + 1e-12 * b0.abs().max(b1.abs());
                if (flux_wb[j] - flux_wb[i]).abs() > limit && (flux_wb[i] != blend[i] || flux_wb[j] != blend[j]) {
                    (flux_wb[i], flux_wb[j]) = (blend[i], blend[j]);
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let profile =
            SampledProfile { design_torque: 0.5 * (lower + levels[k]), flux_wb, notes: Vec::new(), ..pb.clone() };
        Ok(Some(ProfileTable::new(profile)?.interpolation(b.interpolation)))
    }
    /// The design torques of the levels.
    pub fn levels(&self) -> &[f64] {
        &self.levels
    }
    /// Worst `(ripple p-p %, mean torque error %)` midway between levels, in the model.
    pub fn interpolation_error(&self) -> (f64, f64) {
        self.error
    }
    /// Whether `table` is one step of `p` phases at this feedforward's phase shift (then
    /// [`ProfileTable::phase_fluxes`] finds every phase's flux from one sample search).
    fn one_step(&self, table: &ProfileTable, p: usize) -> bool {
        let prof = table.profile();
        p == prof.n_phases && prof.period / prof.n_phases as f64 == self.shift
    }
    /// Level `k`'s `Phi²` at its own design torque (signed) into `out` (the blend is in `Phi²`).
    #[inline]
    fn level_flux_squares(&self, k: usize, torque: f64, x: f64, speed: f64, out: &mut [f64]) {
        match &self.parts[k] {
            // Every phase from one sample search, as `TableFeedforward` does, when the table is one
            // step of all the phases.
            LevelPart::Table(t) if self.one_step(t, out.len()) => {
                t.phase_flux_squares(x, torque, out);
            }
            LevelPart::Table(t) => {
                for (j, o) in out.iter_mut().enumerate() {
                    let f = t.flux(x + j as f64 * self.shift, torque).0;
                    *o = f * f;
                }
            }
            LevelPart::Scheduled(f) => {
                f.flux_set_points(torque, x, speed, out);
                for o in out.iter_mut() {
                    *o *= *o;
                }
            }
        }
    }
}

/// The flux in `[lo, hi]` at which the continuous `g` is zero when `g` is monotone on the band
/// (checked at 33 points, up to wiggles of 2 % of its change across the band, a table's noise),
/// found by bisection to 4e-15 of the band; `None` when it is not monotone there.
fn monotone_root(g: impl Fn(f64) -> f64, lo: f64, hi: f64) -> Option<f64> {
    if !(hi > lo) {
        return Some(lo);
    }
    let (g_lo, g_hi) = (g(lo), g(hi));
    let rising = g_hi > g_lo;
    let wiggle = 0.02 * (g_hi - g_lo).abs();
    // The running extreme in the direction of `g`'s change: no point may fall back below it by more
    // than the wiggle.
    let mut extreme = g_lo;
    for i in 1..=32 {
        let v = g(lo + (hi - lo) * i as f64 / 32.0);
        let back = if rising { extreme - v } else { v - extreme };
        if back > wiggle {
            return None;
        }
        extreme = if rising { extreme.max(v) } else { extreme.min(v) };
    }
    let (mut a, mut b) = (lo, hi);
    for _ in 0..48 {
        let mid = 0.5 * (a + b);
        if (g(mid) < 0.0) == rising {
            a = mid;
        } else {
            b = mid;
        }
    }
    Some(0.5 * (a + b))
}

impl FeedforwardStrategy for LeveledFeedforward {
    fn name(&self) -> &str {
        &self.name
    }
    fn flux_set_points(&self, torque: f64, x: f64, speed: f64, flux: &mut [f64]) -> bool {
        let a = torque.abs();
        let sign = if torque < 0.0 { -1.0 } else { 1.0 };
        let top = self.levels.len() - 1;
        let saturated = a > self.levels[top];
        let k = self.levels.partition_point(|l| *l < a).min(top);
        let (t0, t1) = if k == 0 { (0.0, self.levels[0]) } else { (self.levels[k - 1], self.levels[k]) };
        let w = if saturated { 1.0 } else { ((a - t0) / (t1 - t0)).clamp(0.0, 1.0) };
        let p = self.n_phases.min(flux.len());
        if let Some(g) = &self.shared {
            let lower = k.checked_sub(1).map(|i| &g.levels[i][..]);
            let (mid, weights) = match &g.mids[k] {
                Some(m) if !saturated => {
                    (Some(&m[..]), ((1.0 - w) * (1.0 - 2.0 * w), 4.0 * w * (1.0 - w), w * (2.0 * w - 1.0)))
                }
                _ => (None, (1.0 - w, 0.0, w)),
            };
            g.blend(x, sign, lower, mid, &g.levels[k], weights, &mut flux[..p]);
            return saturated;
        }
        // The levels' `Phi²` (the blend is in `Phi²`: one square root a phase, none a table).
        let (mut fa, mut fb) = ([0.0; MAX_LEVELED_PHASES], [0.0; MAX_LEVELED_PHASES]);
        self.level_flux_squares(k, sign * self.levels[k], x, speed, &mut fb[..p]);
        if k > 0 {
            self.level_flux_squares(k - 1, sign * self.levels[k - 1], x, speed, &mut fa[..p]);
        }
        match &self.mids[k] {
            Some(mid) if !saturated => {
                // The quadratic in `w` through the two levels and the profile midway between them.
                let (ca, cm, cb) = ((1.0 - w) * (1.0 - 2.0 * w), 4.0 * w * (1.0 - w), w * (2.0 * w - 1.0));
                let t = sign * mid.design_torque();
                let mut fm = [0.0; MAX_LEVELED_PHASES];
                if self.one_step(mid, p) {
                    mid.phase_flux_squares(x, t, &mut fm[..p]);
                } else {
                    for (j, f) in fm[..p].iter_mut().enumerate() {
                        let v = mid.flux(x + j as f64 * self.shift, t).0;
                        *f = v * v;
                    }
                }
                for j in 0..p {
                    flux[j] = math::sqrt((ca * fa[j] + cm * fm[j] + cb * fb[j]).max(0.0));
                }
            }
            _ => {
                for j in 0..p {
                    flux[j] = math::sqrt(((1.0 - w) * fa[j] + w * fb[j]).max(0.0));
                }
            }
        }
        saturated
    }
}

/// Torque levels of the leveled feedforward that drive files and [`design_feedforward`] build for a
/// model whose torque is not `Phi² h(x)`.
pub const FEEDFORWARD_LEVELS: usize = 8;

/// Most levels [`LeveledFeedforward::design`] adds below its lowest, each at half the torque of the
/// one above, where `sqrt(K)` scaling of the lowest level is off by more than 0.25 %.
pub const SUB_LEVELS: usize = 6;

/// One design of a feedforward done, as told to a progress observer (see [`design_feedforward`]).
/// The first report, `done == 0`, comes before the first design.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct DesignProgress<'a> {
    /// Designs done (0 before the first).
    pub done: usize,
    /// Designs in all, as planned so far (one per torque level; a level added below the lowest
    /// raises it by one).
    pub total: usize,
    /// The design torque of the design just done (N·m or N); before the first, the top one.
    pub torque: f64,
    /// The strategy's name.
    pub strategy: &'a str,
    /// Seconds since the feedforward's design began.
    pub elapsed_s: f64,
}

/// A progress observer: called once before the first design and once after each.
#[cfg(feature = "std")]
pub type ProgressFn<'a> = &'a mut dyn FnMut(&DesignProgress<'_>);

/// Calls the observer, timing from its creation.
#[cfg(feature = "std")]
struct Reporter<'a, 'b> {
    observer: Option<ProgressFn<'b>>,
    strategy: &'a str,
    total: usize,
    done: usize,
    start: std::time::Instant,
}

#[cfg(feature = "std")]
impl<'a, 'b> Reporter<'a, 'b> {
    fn new(observer: Option<ProgressFn<'b>>, strategy: &'a str, total: usize, top: f64) -> Self {
        let mut r = Reporter { observer, strategy, total, done: 0, start: std::time::Instant::now() };
        r.report(top);
        r
    }
    fn report(&mut self, torque: f64) {
        if let Some(o) = self.observer.as_mut() {
            o(&DesignProgress {
                done: self.done,
                total: self.total,
                torque,
                strategy: self.strategy,
                elapsed_s: self.start.elapsed().as_secs_f64(),
            });
        }
    }
    fn step(&mut self, torque: f64) {
        self.done += 1;
        self.report(torque);
    }
}

/// The torques `top l / levels`, `l = 1..=levels`.
#[cfg(feature = "std")]
fn level_torques(top: f64, levels: usize) -> Result<Vec<f64>> {
    if levels == 0 || levels > 1000 {
        return Err(ControlError::out_of_range("levels", levels, "1 to 1000 torque levels"));
    }
    if !(top.is_finite() && top > 0.0) {
        return Err(ControlError::out_of_range("torque", top, "a positive design torque"));
    }
    Ok((1..=levels).map(|l| top * l as f64 / levels as f64).collect())
}

/// Design `f(torque)` at every level, the top one first (an infeasible torque fails before the
/// other levels are designed), reporting each.
#[cfg(feature = "std")]
fn design_levels<T>(
    levels: &[f64],
    reporter: &mut Reporter<'_, '_>,
    mut f: impl FnMut(f64) -> Result<T>,
) -> Result<Vec<T>> {
    let top = levels.len() - 1;
    let last = f(levels[top])?;
    reporter.step(levels[top]);
    let mut out = Vec::with_capacity(levels.len());
    for &t in &levels[..top] {
        out.push(f(t)?);
        reporter.step(t);
    }
    out.push(last);
    Ok(out)
}

#[cfg(feature = "std")]
impl LeveledFeedforward {
    /// Design `strategy` at `levels` torque levels `point.torque l / levels` on `motor` (the
    /// controller's model), each table interpolated by `interpolation`, and build the feedforward:
    /// what drive files build for a model whose torque is not `Phi² h(x)` ([`FEEDFORWARD_LEVELS`]
    /// levels). Below the lowest level the command scales its fluxes by `sqrt(K)`; where that is off
    /// by more than 0.25 % on `motor` (a motor saturated at the lowest level already), up to
    /// [`SUB_LEVELS`] levels are added, each at half the torque of the lowest, as long as each cuts the
    /// error to 80 % or less (the error of a model saturating from zero current falls as the square
    /// root of the torque, as the current does). `progress` hears of each design.
    ///
    /// ```
    /// use vr_control::design::{DesignPoint, Strategy};
    /// use vr_control::profile::{Interpolation, LeveledFeedforward};
    /// let motor = vr_rs1410::rs1410();
    /// let point = DesignPoint { torque: 170.0, speed: 6.28, samples: 60, bus_voltage_v: None };
    /// let mut seen = Vec::new();
    /// let ff = LeveledFeedforward::design(&motor, Strategy::MinCopper, &point, 4, Interpolation::Linear,
    ///     Some(&mut |p| seen.push((p.done, p.total)))).unwrap();
    /// assert_eq!(ff.levels(), &[42.5, 85.0, 127.5, 170.0]);
    /// assert_eq!(seen, [(0, 4), (1, 4), (2, 4), (3, 4), (4, 4)]);
    /// ```
    pub fn design<M: MagneticModel>(
        motor: &Motor<M>,
        strategy: crate::design::Strategy,
        point: &crate::design::DesignPoint,
        levels: usize,
        interpolation: Interpolation,
        progress: Option<ProgressFn<'_>>,
    ) -> Result<Self> {
        let designer = |s: crate::design::Strategy, p: &crate::design::DesignPoint| crate::design::design(motor, s, p);
        Self::design_with(motor, strategy, point, levels, interpolation, progress, &designer)
    }

    /// [`LeveledFeedforward::design`] with the profiles made by `designer` (drive files: the
    /// profile cache, `crate::drive::design_cached`).
    pub(crate) fn design_with<M: MagneticModel>(
        motor: &Motor<M>,
        strategy: crate::design::Strategy,
        point: &crate::design::DesignPoint,
        levels: usize,
        interpolation: Interpolation,
        progress: Option<ProgressFn<'_>>,
        designer: Designer<'_>,
    ) -> Result<Self> {
        let mut torques = level_torques(point.torque, levels)?;
        let name = strategy.cli_name();
        let mut reporter = Reporter::new(progress, name, levels, point.torque);
        let at = |t: f64| designer(strategy, &crate::design::DesignPoint { torque: t, ..*point });
        let mut profiles = design_levels(&torques, &mut reporter, at)?;
        // Below the lowest level the fluxes are its own scaled by sqrt(K): where that is off (the iron
        // saturates already at the lowest level), levels at half the lowest torque are added, until
        // the scaling is within 0.25 % midway, SUB_LEVELS are added, or a level added did not cut the
        // error to 80 % (a flux map whose small-current torque is not Phi² h(x) on its first cell).
        let mut last_error = f64::INFINITY;
        for _ in 0..SUB_LEVELS {
            let e = sqrt_scaling_error(&ProfileTable::new(profiles[0].clone())?, motor, 0.5);
            let error = e.mean_error_percent.max(e.ripple_pp_percent - e.design_ripple_pp_percent);
            if !e.exceeds(0.25) || error > 0.8 * last_error {
                break;
            }
            last_error = error;
            let t = 0.5 * torques[0];
            reporter.total += 1;
            profiles.insert(0, at(t)?);
            torques.insert(0, t);
            reporter.step(t);
        }
        let first = profiles[0].clone();
        let parts = profiles
            .into_iter()
            .map(|p| ProfileTable::new(p).map(|t| LevelPart::Table(t.interpolation(interpolation))))
            .collect::<Result<_>>()?;
        Self::from_parts(name.into(), torques, parts, &first, motor, 0.0)
    }

    /// Design a speed-scheduled family ([`crate::design::ScheduledFamily`], minimum copper loss
    /// under `bus_voltage_v` at each of `speeds`) at `levels` torque levels up to `torque`, and build
    /// the feedforward: what a drive file's `Scheduled` feedforward builds for a model whose torque is
    /// not `Phi² h(x)`.
    #[allow(clippy::too_many_arguments)]
    pub fn design_scheduled<M: MagneticModel>(
        motor: &Motor<M>,
        torque: f64,
        speeds: &[f64],
        bus_voltage_v: f64,
        samples: usize,
        levels: usize,
        tables: (Interpolation, SpeedBlend),
        progress: Option<ProgressFn<'_>>,
    ) -> Result<Self> {
        let torques = level_torques(torque, levels)?;
        let name = crate::design::Strategy::SpeedScheduled.cli_name();
        let mut reporter = Reporter::new(progress, name, levels, torque);
        let o = crate::design::SlpOptions::default();
        let families = design_levels(&torques, &mut reporter, |t| {
            crate::design::ScheduledFamily::design(motor, t, speeds, bus_voltage_v, samples, &o)
        })?;
        let first = families
            .iter()
            .find_map(|f| f.profiles.first().cloned())
            .ok_or_else(|| ControlError::out_of_range("feedforward.speeds", "none", "a speed"))?;
        let parts = families.iter().map(|f| f.feedforward(tables.0, tables.1)).collect::<Result<Vec<_>>>()?;
        Self::scheduled(name, torques, parts, &first, motor)
    }
}

/// The feedforward for `strategy` at `point` on `motor` (the controller's model), the right one for
/// the model: one table scaled by `sqrt(K)` ([`TableFeedforward`], eq. 20) when the torque is
/// `Phi² h(x)` (the paper's separable model without a current limit), else a [`LeveledFeedforward`]
/// over [`FEEDFORWARD_LEVELS`] torque levels. Drive files build their `Profile` feedforward with it.
/// `progress` hears of each design (one, or one per level).
///
/// ```
/// use vr_control::design::{DesignPoint, Strategy};
/// use vr_control::profile::{design_feedforward, Interpolation};
/// let motor = vr_rs1410::rs1410();
/// let point = DesignPoint { torque: 170.0, speed: 6.28, samples: 120, bus_voltage_v: None };
/// let ff = design_feedforward(&motor, Strategy::MinCopper, &point, Interpolation::Linear, None).unwrap();
/// // The separable RS-1410: one table, sqrt(K) exact; at half torque, on the grid, ripple-free.
/// let (mut flux, x) = ([0.0; 3], 7.0 * motor.period() / 120.0);
/// ff.flux_set_points(85.0, x, 0.0, &mut flux);
/// assert!((motor.torque(x, &flux) - 85.0).abs() < 1e-9);
/// ```
#[cfg(feature = "std")]
pub fn design_feedforward<M: MagneticModel>(
    motor: &Motor<M>,
    strategy: crate::design::Strategy,
    point: &crate::design::DesignPoint,
    interpolation: Interpolation,
    progress: Option<ProgressFn<'_>>,
) -> Result<alloc::boxed::Box<dyn FeedforwardStrategy>> {
    let designer = |s: crate::design::Strategy, p: &crate::design::DesignPoint| crate::design::design(motor, s, p);
    design_feedforward_with(motor, strategy, point, interpolation, progress, &designer)
}

/// Makes a profile for a strategy at a design point (the design itself, or a cache of designs).
#[cfg(feature = "std")]
pub(crate) type Designer<'a> =
    &'a dyn Fn(crate::design::Strategy, &crate::design::DesignPoint) -> Result<crate::SampledProfile>;

/// [`design_feedforward`] with the profiles made by `designer`.
#[cfg(feature = "std")]
pub(crate) fn design_feedforward_with<M: MagneticModel>(
    motor: &Motor<M>,
    strategy: crate::design::Strategy,
    point: &crate::design::DesignPoint,
    interpolation: Interpolation,
    progress: Option<ProgressFn<'_>>,
    designer: Designer<'_>,
) -> Result<alloc::boxed::Box<dyn FeedforwardStrategy>> {
    if crate::design::separable_torque(motor).is_none() {
        let ff = LeveledFeedforward::design_with(
            motor,
            strategy,
            point,
            FEEDFORWARD_LEVELS,
            interpolation,
            progress,
            designer,
        )?;
        return Ok(alloc::boxed::Box::new(ff));
    }
    let mut reporter = Reporter::new(progress, strategy.cli_name(), 1, point.torque);
    let profile = designer(strategy, point)?;
    reporter.step(point.torque);
    let table = ProfileTable::new(profile)?.interpolation(interpolation);
    Ok(alloc::boxed::Box::new(TableFeedforward::new(strategy.cli_name(), table)))
}

/// The speed-scheduled feedforward at `torque` on `motor`, the right one for the model: one family
/// ([`ScheduledFeedforward`]) for a torque `Phi² h(x)`, else a [`LeveledFeedforward`] over
/// [`FEEDFORWARD_LEVELS`] families. Drive files build their `Scheduled` feedforward with it.
#[cfg(feature = "std")]
pub fn design_scheduled_feedforward<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speeds: &[f64],
    bus_voltage_v: f64,
    samples: usize,
    tables: (Interpolation, SpeedBlend),
    progress: Option<ProgressFn<'_>>,
) -> Result<alloc::boxed::Box<dyn FeedforwardStrategy>> {
    if crate::design::separable_torque(motor).is_none() {
        let ff = LeveledFeedforward::design_scheduled(
            motor,
            torque,
            speeds,
            bus_voltage_v,
            samples,
            FEEDFORWARD_LEVELS,
            tables,
            progress,
        )?;
        return Ok(alloc::boxed::Box::new(ff));
    }
    let name = crate::design::Strategy::SpeedScheduled.cli_name();
    let mut reporter = Reporter::new(progress, name, 1, torque);
    let o = crate::design::SlpOptions::default();
    let family = crate::design::ScheduledFamily::design(motor, torque, speeds, bus_voltage_v, samples, &o)?;
    reporter.step(torque);
    Ok(alloc::boxed::Box::new(family.feedforward(tables.0, tables.1)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{design, ClassicShape, DesignPoint, Strategy};

    /// The leveled feedforward's lookup on the levels' shared grid ([`SharedGrid`]) is the blend of
    /// each table's own lookup ([`ProfileTable::flux`], one phase at a time, its own sample search,
    /// mirror and root): below the first level, in every band (through the midway profile), at the
    /// levels, above the top one (saturated) and at negative torques, at positions off the grid.
    #[test]
    fn the_shared_grid_lookup_is_each_tables_own_blend() {
        let motor = vr_rs1410::rs1410();
        let profiles: Vec<SampledProfile> = [40.0, 90.0, 150.0]
            .iter()
            .map(|&torque| {
                let point = DesignPoint { torque, speed: 3.0, samples: 120, bus_voltage_v: None };
                design(&motor, Strategy::Classic(ClassicShape::Cubic), &point).unwrap()
            })
            .collect();
        let ff = LeveledFeedforward::new("cubic", profiles, &motor).unwrap();
        assert!(ff.shared.is_some() && ff.mids.iter().any(Option::is_some));
        let (p, shift) = (ff.n_phases, ff.shift);
        let mut flux = vec![0.0; p];
        for command in [12.0, 40.0, 52.0, 65.0, 77.5, 90.0, 120.0, 150.0, 190.0, -30.0, -90.0, -133.0] {
            let a = f64::abs(command);
            let sign = command.signum();
            let top = ff.levels.len() - 1;
            let k = ff.levels.partition_point(|l| *l < a).min(top);
            let (t0, t1) = if k == 0 { (0.0, ff.levels[0]) } else { (ff.levels[k - 1], ff.levels[k]) };
            let saturated = a > ff.levels[top];
            let w = if saturated { 1.0 } else { ((a - t0) / (t1 - t0)).clamp(0.0, 1.0) };
            let table = |i: usize| match &ff.parts[i] {
                LevelPart::Table(t) => t,
                LevelPart::Scheduled(_) => unreachable!(),
            };
            for n in 0..97 {
                let x = -0.3 * motor.period() + n as f64 * 0.0131 * motor.period();
                assert_eq!(ff.flux_set_points(command, x, 3.0, &mut flux), saturated);
                for (j, got) in flux.iter().enumerate() {
                    let xj = x + j as f64 * shift;
                    let sq = |t: &ProfileTable, torque: f64| t.flux(xj, torque).0.powi(2);
                    let fa = if k > 0 { sq(table(k - 1), sign * ff.levels[k - 1]) } else { 0.0 };
                    let fb = sq(table(k), sign * ff.levels[k]);
                    let want = match &ff.mids[k] {
                        Some(mid) if !saturated => {
                            let fm = sq(mid, sign * mid.design_torque());
                            ((1.0 - w) * (1.0 - 2.0 * w) * fa + 4.0 * w * (1.0 - w) * fm + w * (2.0 * w - 1.0) * fb)
                                .max(0.0)
                                .sqrt()
                        }
                        _ => ((1.0 - w) * fa + w * fb).max(0.0).sqrt(),
                    };
                    assert!((got - want).abs() <= 1e-12 * (1.0 + want), "{command} at {x}, phase {j}: {got} vs {want}");
                }
            }
        }
    }
}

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

/// The figures of a profile (docs/CONTRACT.md, "Figures, defined once").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProfileMetrics {
    /// `100 (max T - min T) / |T~|` over the samples.
    pub torque_ripple_pp_percent: f64,
    /// Mean over samples of `r Σ_j i_j²`, `i_j` from (11a) (W).
    pub mean_copper_loss_w: f64,
    /// `w max_n |Phi(n+1) - Phi(n-1)| / (2 period / N)` (V), ohmic drop left out as in eq. (28).
    pub peak_voltage_v: f64,
    /// What the inverter must really supply: `max_n |w (Phi(n+1) - Phi(n-1)) / (2 period / N) + r i(n)|` (V).
    pub peak_bus_voltage_v: f64,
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
    /// The figures of the contract at speed `speed`.
    pub fn metrics<M: MagneticModel>(&self, motor: &Motor<M>, speed: f64) -> ProfileMetrics {
        let torque = self.torque_at_samples(motor);
        let current = self.current_a(motor);
        let n = self.samples() as f64;
        let (tmax, tmin) = torque.iter().fold((f64::MIN, f64::MAX), |(a, b), t| (a.max(*t), b.min(*t)));
        let scale = if self.design_torque != 0.0 { self.design_torque.abs() } else { 1.0 };
        // Every phase carries the same profile, so the mean of Σ_j i_j² is P times the mean of i_0².
        let loss = motor.resistance_ohm() * self.n_phases as f64 * current.iter().map(|i| i * i).sum::<f64>() / n;
        ProfileMetrics {
            torque_ripple_pp_percent: 100.0 * (tmax - tmin) / scale,
            mean_copper_loss_w: loss,
            peak_voltage_v: speed.abs() * self.peak_slope(),
            peak_bus_voltage_v: (0..self.samples())
                .map(|n| (speed * self.central_slope(n) + motor.resistance_ohm() * current[n]).abs())
                .fold(0.0, f64::max),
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

    /// Every phase's flux at motor position `x` into `flux`, phase `j` at `x + j shift` (the table
    /// one step long, `shift` a whole number of its samples): the sample and fraction are found once.
    #[inline]
    fn phase_fluxes(&self, x: f64, torque: f64, flux: &mut [f64]) -> bool {
        let (profile, sign, scale, saturated) = self.scaling(torque);
        let n = profile.flux_wb.len();
        let per_phase = self.per_phase;
        let (i0, t) = self.locate(profile, sign * x);
        let mut off = 0;
        for f in flux.iter_mut() {
            // sign * (x + j shift) is j * per_phase samples after (or, mirrored, before) sign * x;
            // no integer division on this path.
            let mut i = if sign > 0.0 { i0 + off } else { i0 + n - off };
            if i >= n {
                i -= n;
            }
            *f = self.interpolate_at(profile, i, t) * scale;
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
}

/// A [`ProfileTable`] as a feedforward strategy.
#[derive(Debug, Clone)]
pub struct TableFeedforward {
    name: String,
    table: ProfileTable,
    shift: f64,
}

impl TableFeedforward {
    /// From a table and the motor's phase shift.
    pub fn new(name: impl Into<String>, table: ProfileTable) -> Self {
        let p = table.profile();
        let shift = p.period / p.n_phases as f64;
        TableFeedforward { name: name.into(), table, shift }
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
/// several torque levels `T~ l / L`, `l = 1..L`, each ripple-free in the model, and `Phi²` linear in
/// the command between the two nearest levels (level 0 is zero flux). The `sqrt(K)` scaling of
/// eq. (20) is exact only for the separable model; here the error between levels is measured when
/// the table is built ([`LeveledFeedforward::interpolation_error`]). Above the top level the command
/// saturates; negative torque uses the mirror image, as [`ProfileTable`] does.
#[derive(Debug, Clone)]
pub struct LeveledFeedforward {
    name: String,
    levels: Vec<f64>,
    parts: Vec<LevelPart>,
    shift: f64,
    n_phases: usize,
    /// The worst torque error between levels found when building, percent of the command:
    /// `(ripple p-p, |mean - command|)`.
    error: (f64, f64),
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
        let mut ff = LeveledFeedforward { name, levels, parts, shift, n_phases: p, error: (0.0, 0.0) };
        let n = first.samples();
        let mut flux = alloc::vec![0.0; p];
        let mut worst = (0.0f64, 0.0f64);
        let mut lo = 0.0;
        for &hi in &ff.levels {
            let t = 0.5 * (lo + hi);
            lo = hi;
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
        ff.error = worst;
        Ok(ff)
    }
    /// The design torques of the levels.
    pub fn levels(&self) -> &[f64] {
        &self.levels
    }
    /// Worst `(ripple p-p %, mean torque error %)` midway between levels, in the model.
    pub fn interpolation_error(&self) -> (f64, f64) {
        self.error
    }
    /// Level `k`'s fluxes at its own design torque (signed) into `out`.
    fn level_flux(&self, k: usize, torque: f64, x: f64, speed: f64, out: &mut [f64]) {
        match &self.parts[k] {
            LevelPart::Table(t) => {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = t.flux(x + j as f64 * self.shift, torque).0;
                }
            }
            LevelPart::Scheduled(f) => {
                f.flux_set_points(torque, x, speed, out);
            }
        }
    }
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
        let (mut fa, mut fb) = ([0.0; MAX_LEVELED_PHASES], [0.0; MAX_LEVELED_PHASES]);
        self.level_flux(k, sign * self.levels[k], x, speed, &mut fb[..p]);
        if k > 0 {
            self.level_flux(k - 1, sign * self.levels[k - 1], x, speed, &mut fa[..p]);
        }
        for j in 0..p {
            flux[j] = math::sqrt(((1.0 - w) * fa[j] * fa[j] + w * fb[j] * fb[j]).max(0.0));
        }
        saturated
    }
}

//! Inner loops (current sliding mode, hysteresis band, PI with PWM, model-based deadbeat flux) and the
//! inverter they command.

use alloc::vec;
use alloc::vec::Vec;

#[cfg(feature = "std")]
use core::cell::RefCell;

#[cfg(feature = "std")]
use vr_core::tabulated::CellHint;
#[cfg(feature = "std")]
use vr_core::SeparableController;
use vr_core::{MagneticModel, Motor};

/// Bridge topology of each phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
pub enum Bridge {
    /// Asymmetric half-bridge (the default: the SRM's usual converter): +V, 0, -V; the current cannot reverse (no -V once it reaches zero).
    #[default]
    AsymmetricHalfBridge,
    /// Full bridge: +V, 0, -V in either current direction.
    FullBridge,
}

/// The inverter: bus voltage and bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inverter {
    /// Bus voltage (V), positive.
    pub bus_voltage_v: f64,
    /// Bridge of each phase.
    pub bridge: Bridge,
}

impl Default for Inverter {
    /// A 300 V bus (the paper's) on asymmetric half-bridges.
    fn default() -> Self {
        Inverter { bus_voltage_v: 300.0, bridge: Bridge::AsymmetricHalfBridge }
    }
}

impl Inverter {
    /// The voltage a phase really sees for a command `v` at current `i`.
    #[inline]
    pub fn apply(&self, v: f64, i: f64) -> f64 {
        self.apply_held(v.clamp(-self.bus_voltage_v, self.bus_voltage_v), i)
    }
    /// [`Inverter::apply`] for a command already within the bus: the bridge's rule only (an
    /// asymmetric half-bridge cannot drive a current below zero; its diodes leave the phase open).
    #[inline]
    pub fn apply_held(&self, v: f64, i: f64) -> f64 {
        match self.bridge {
            Bridge::AsymmetricHalfBridge if v < 0.0 && i <= 0.0 => 0.0,
            _ => v,
        }
    }
}

/// What an inner loop asks of one phase for the next control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhaseCommand {
    /// A switching state held for the period (V).
    Level(f64),
    /// An average voltage (V) realized by one centre-aligned PWM pulse over the period.
    Pwm(f64),
}

/// The controller's model of the motor as an inner loop sees it: the drive's estimate, passed in
/// every [`LoopInput`], so no loop keeps a copy of its own (object-safe; implemented for every
/// [`Motor`]). Positions are phase-local, as [`MagneticModel`]'s.
pub trait ControllerModel {
    /// Phase-local position of phase `j` at motor position `x`.
    fn phase_position(&self, x: f64, j: usize) -> f64;
    /// Phase current (A) at phase-local `x` and flux `phi`, eq. (11a).
    fn current(&self, x: f64, phi: f64) -> f64;
    /// `∂i/∂Phi` (1/H).
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64;
    /// The flux (Wb) that carries current `i` at `x` (the inverse of (11a)).
    fn flux_at_current(&self, x: f64, i: f64) -> f64;
    /// [`ControllerModel::flux_at_current`] from a nearby flux `guess` (a loop that observes the flux
    /// knows one), for the models that invert by iteration; the same root.
    fn flux_at_current_near(&self, x: f64, i: f64, guess: f64) -> f64 {
        let _ = guess;
        self.flux_at_current(x, i)
    }
    /// The fluxes of every phase at motor position `x` carrying `current` (from the nearby
    /// `guess`es, non-finite for none) into `flux`: [`ControllerModel::flux_at_current_near`] of
    /// each phase, which a model may do at once.
    fn fluxes_at_currents(&self, x: f64, current: &[f64], guess: &[f64], flux: &mut [f64]) {
        for (j, f) in flux.iter_mut().enumerate() {
            *f = self.flux_at_current_near(self.phase_position(x, j), current[j], guess[j]);
        }
    }
    /// The currents (11a) of every phase at motor position `x` carrying `flux`, into `current`.
    fn currents(&self, x: f64, flux: &[f64], current: &mut [f64]) {
        for (j, i) in current.iter_mut().enumerate() {
            *i = self.current(self.phase_position(x, j), flux[j]);
        }
    }
    /// `∂i/∂Phi` (1/H) of every phase at motor position `x` and flux `flux`, into `out`.
    fn dcurrents_dfluxes(&self, x: f64, flux: &[f64], out: &mut [f64]) {
        for (j, d) in out.iter_mut().enumerate() {
            *d = self.dcurrent_dflux(self.phase_position(x, j), flux[j]);
        }
    }
    /// Phase resistance (Ω).
    fn resistance_ohm(&self) -> f64;
}

impl<M: MagneticModel> ControllerModel for Motor<M> {
    fn phase_position(&self, x: f64, j: usize) -> f64 {
        Motor::phase_position(self, x, j)
    }
    fn current(&self, x: f64, phi: f64) -> f64 {
        self.magnetics().current(x, phi)
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        self.magnetics().dcurrent_dflux(x, phi)
    }
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        self.magnetics().flux_at_current(x, i)
    }
    fn flux_at_current_near(&self, x: f64, i: f64, guess: f64) -> f64 {
        match self.magnetics().as_separable() {
            Some(m) => m.flux_at_current_near(x, i, guess),
            None => self.magnetics().flux_at_current(x, i),
        }
    }
    fn fluxes_at_currents(&self, x: f64, current: &[f64], guess: &[f64], flux: &mut [f64]) {
        match self.magnetics().as_separable() {
            Some(m) => m.fluxes_at_currents_near(x, self.layout(), current, guess, flux),
            None => {
                // A flux map's flux is the table's at the current: all phases at once, no guess.
                #[cfg(feature = "std")]
                if let Some(t) = self.magnetics().as_tabulated() {
                    return t.fluxes_at_currents(x, self.layout(), current, flux);
                }
                for (j, f) in flux.iter_mut().enumerate() {
                    *f = self.magnetics().flux_at_current(Motor::phase_position(self, x, j), current[j]);
                }
            }
        }
    }
    fn currents(&self, x: f64, flux: &[f64], current: &mut [f64]) {
        Motor::currents(self, x, flux, current)
    }
    fn dcurrents_dfluxes(&self, x: f64, flux: &[f64], out: &mut [f64]) {
        match self.magnetics().as_separable() {
            Some(m) => m.dcurrents_dfluxes(x, self.layout(), flux, out),
            None => {
                for (j, d) in out.iter_mut().enumerate() {
                    *d = self.magnetics().dcurrent_dflux(Motor::phase_position(self, x, j), flux[j]);
                }
            }
        }
    }
    fn resistance_ohm(&self) -> f64 {
        Motor::resistance_ohm(self)
    }
}

/// The drive's estimate as its loops see it in one period: the motor, and for a separable model
/// of up to four phases its evaluations in the plant kernel's forms, made once for the period
/// ([`SeparableController`]: the currents (11a) and the observer's inverse, the model's own values
/// to rounding); everything else the motor's own. (The running drive's: std only.)
#[cfg(feature = "std")]
pub(crate) struct PeriodEstimate<'a, M> {
    pub(crate) motor: &'a Motor<M>,
    pub(crate) fast: Option<&'a SeparableController>,
    /// For a flux map: each phase's last evaluation of the current, where the next starts.
    pub(crate) hints: Option<&'a RefCell<Vec<CellHint>>>,
}

#[cfg(feature = "std")]
impl<M: MagneticModel> PeriodEstimate<'_, M> {
    /// The evaluations of the estimate `motor`, if it has them (made when a run starts and when
    /// the adaptation rebuilds the estimate).
    pub(crate) fn evaluations(motor: &Motor<M>) -> Option<SeparableController> {
        motor.magnetics().as_separable().and_then(|m| SeparableController::new(m, motor.layout()))
    }
}

#[cfg(feature = "std")]
impl<M: MagneticModel> ControllerModel for PeriodEstimate<'_, M> {
    fn phase_position(&self, x: f64, j: usize) -> f64 {
        Motor::phase_position(self.motor, x, j)
    }
    fn current(&self, x: f64, phi: f64) -> f64 {
        ControllerModel::current(self.motor, x, phi)
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        ControllerModel::dcurrent_dflux(self.motor, x, phi)
    }
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        ControllerModel::flux_at_current(self.motor, x, i)
    }
    fn flux_at_current_near(&self, x: f64, i: f64, guess: f64) -> f64 {
        ControllerModel::flux_at_current_near(self.motor, x, i, guess)
    }
    fn fluxes_at_currents(&self, x: f64, current: &[f64], guess: &[f64], flux: &mut [f64]) {
        match self.fast {
            Some(f) => f.fluxes_at_currents(x, current, guess, flux),
            None => ControllerModel::fluxes_at_currents(self.motor, x, current, guess, flux),
        }
    }
    fn currents(&self, x: f64, flux: &[f64], current: &mut [f64]) {
        if let Some(f) = self.fast {
            return f.currents(x, flux, current);
        }
        if let (Some(m), Some(h)) = (self.motor.magnetics().as_tabulated(), self.hints) {
            if let Ok(mut h) = h.try_borrow_mut() {
                if h.len() >= flux.len() {
                    return m.currents_near(x, self.motor.layout(), flux, &mut h, current);
                }
            }
        }
        ControllerModel::currents(self.motor, x, flux, current)
    }
    fn dcurrents_dfluxes(&self, x: f64, flux: &[f64], out: &mut [f64]) {
        ControllerModel::dcurrents_dfluxes(self.motor, x, flux, out)
    }
    fn resistance_ohm(&self) -> f64 {
        Motor::resistance_ohm(self.motor)
    }
}

/// What an inner loop knows at a sample.
pub struct LoopInput<'a> {
    /// The controller's model of the motor (the drive's estimate, which may differ from the plant).
    pub estimate: &'a dyn ControllerModel,
    /// Time (s).
    pub t: f64,
    /// Position (rad or m), measured.
    pub x: f64,
    /// Speed, measured.
    pub speed: f64,
    /// Phase currents (A), measured.
    pub current_a: &'a [f64],
    /// True when the commands computed now act only over the next period (one period of computation
    /// delay); `pending_v` then acts over the coming one.
    pub delayed: bool,
    /// Average voltages (V) already commanded for the coming period (with a computation delay).
    pub pending_v: &'a [f64],
    /// Flux set points (Wb) two control periods ahead (filled only with a computation delay).
    pub flux_ref_after_next: &'a [f64],
    /// Flux set points (Wb) at this sample.
    pub flux_ref: &'a [f64],
    /// Flux set points one control period ahead (Wb).
    pub flux_ref_next: &'a [f64],
    /// Current set points (A) at this sample, from (11a) with the controller's model.
    pub current_ref: &'a [f64],
    /// Average voltages (V) applied over the last period.
    pub applied_v: &'a [f64],
    /// Bus voltage (V).
    pub bus_voltage_v: f64,
}

/// A closed inner loop: each control period, a command per phase. Object-safe, chosen by drive files.
///
/// Every shipped loop is built the same way, from its own parameters only (`X::new(rate, ..)`): the
/// phase count comes from the drive ([`InnerLoop::prepare`], called when a run starts) and the
/// controller's model from each [`LoopInput`].
pub trait InnerLoop: Send {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// Size the per-phase state for `n_phases` phases and start afresh (the drive calls it when a run
    /// starts, so that [`InnerLoop::step`] allocates nothing). A loop that was not prepared sizes
    /// itself on its first step.
    fn prepare(&mut self, n_phases: usize) {
        let _ = n_phases;
    }
    /// Control (and PWM) rate (Hz).
    fn sample_rate_hz(&self) -> f64;
    /// Commands for the next period into `out`.
    fn step(&mut self, input: &LoopInput<'_>, out: &mut [PhaseCommand]);
    /// The flux ripple (Wb, peak to peak) the loop's own switching leaves on a phase of incremental
    /// inductance `inductance_h` (H) under `bus_voltage_v`: what the loop expects of itself, against
    /// which a run's torque ripple is judged (`SimSummary::torque_ripple_expected_pp`). The default is
    /// a sampled two-level loop's at its worst: the error may just have changed sign at a sample, and
    /// a whole period at the bus carries the flux up to `V / f` past the set point on either side,
    /// `2 V / f` peak to peak.
    fn expected_flux_ripple_wb(&self, bus_voltage_v: f64, inductance_h: f64) -> f64 {
        let _ = inductance_h;
        2.0 * bus_voltage_v / self.sample_rate_hz()
    }
}

/// The flux ripple of centre-aligned PWM at its worst duty (one half): the flux leaves the
/// period's straight line by `V d (1 - d) / f` peak to peak, at most `V / (4 f)`.
fn pwm_flux_ripple_wb(bus_voltage_v: f64, pwm_hz: f64) -> f64 {
    0.25 * bus_voltage_v / pwm_hz
}

/// The paper's sampled current sliding mode: the sign of the current error picks `+V` or `-V` each
/// sample (Section VI; the paper's references 17 and 20).
#[derive(Debug, Clone)]
pub struct SlidingModeCurrent {
    /// Sample rate (Hz).
    pub sample_rate_hz: f64,
}

impl SlidingModeCurrent {
    /// A loop sampled at `sample_rate_hz`.
    pub fn new(sample_rate_hz: f64) -> Self {
        SlidingModeCurrent { sample_rate_hz }
    }
}

impl InnerLoop for SlidingModeCurrent {
    fn name(&self) -> &str {
        "sliding-mode current"
    }
    fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }
    fn step(&mut self, u: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        for (j, o) in out.iter_mut().enumerate() {
            let e = u.current_ref[j] - u.current_a[j];
            *o = PhaseCommand::Level(if e >= 0.0 { u.bus_voltage_v } else { -u.bus_voltage_v });
        }
    }
}

/// The sampled sliding-mode current loop with a one-period prediction: of the two levels `+V` and
/// `-V`, the one whose predicted flux at the next sample lands closer to the set point there. With
/// the flux estimated from the current error, `Phi ≈ Phi*(x) + (i - i*) / (∂i/∂Phi)` (controller's
/// model), that is the sign of `(i* - i) / (∂i/∂Phi) + Phi*(x + w T) - Phi*(x) + r i T`: the current
/// error, biased by the flux the set point needs over the period. Where the bus leaves little
/// margin over the back-EMF (high speed) the plain sign of the error overshoots on one side and
/// recovers slowly; the prediction does not.
#[derive(Debug, Clone)]
pub struct PredictiveSlidingMode {
    /// Sample rate (Hz).
    pub sample_rate_hz: f64,
    /// `∂i/∂Phi` of each phase at its set point (a buffer).
    slope: Vec<f64>,
}

impl PredictiveSlidingMode {
    /// A loop sampled at `sample_rate_hz`.
    pub fn new(sample_rate_hz: f64) -> Self {
        PredictiveSlidingMode { sample_rate_hz, slope: Vec::new() }
    }
}

impl InnerLoop for PredictiveSlidingMode {
    fn name(&self) -> &str {
        "predictive sliding-mode current"
    }
    fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }
    fn prepare(&mut self, n_phases: usize) {
        self.slope = vec![0.0; n_phases];
    }
    fn step(&mut self, u: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if self.slope.len() != out.len() {
            self.prepare(out.len());
        }
        let dt = 1.0 / self.sample_rate_hz;
        let r = u.estimate.resistance_ohm();
        u.estimate.dcurrents_dfluxes(u.x, u.flux_ref, &mut self.slope);
        for (j, o) in out.iter_mut().enumerate() {
            let d = self.slope[j];
            let s = (u.current_ref[j] - u.current_a[j]) / d
                + (u.flux_ref_next[j] - u.flux_ref[j])
                + r * u.current_a[j] * dt;
            *o = PhaseCommand::Level(if s >= 0.0 { u.bus_voltage_v } else { -u.bus_voltage_v });
        }
    }
}

/// What a hysteresis loop applies when the current leaves its band on the high side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
pub enum Chopping {
    /// `+V` below the band, `-V` above it (both switches open: the current returns through the
    /// diodes). The default, and the loop's old behaviour.
    #[default]
    Hard,
    /// `+V` below the band, `0` above it (one switch open: the current freewheels through a switch
    /// and a diode), and `-V` where the set point is zero (the phase switched off, demagnetized
    /// through the diodes). Less ripple and fewer losses when motoring; when generating the back-EMF
    /// drives the current up even at `0`, so it cannot hold it.
    Soft,
}

/// Hysteresis-band current control: switch to `+V` below the band, `-V` (hard chopping) or `0`
/// (soft chopping, see [`Chopping`]) above it, keep the state inside it (sampled).
#[derive(Debug, Clone)]
pub struct HysteresisCurrent {
    /// Sample rate (Hz).
    pub sample_rate_hz: f64,
    /// Half-width of the band (A).
    pub band_a: f64,
    /// Hard or soft chopping.
    pub chopping: Chopping,
    state: Vec<f64>,
}

impl HysteresisCurrent {
    /// A loop sampled at `sample_rate_hz` with a band of half-width `band_a` (A), hard chopping.
    pub fn new(sample_rate_hz: f64, band_a: f64) -> Self {
        HysteresisCurrent { sample_rate_hz, band_a, chopping: Chopping::Hard, state: Vec::new() }
    }
    /// Choose hard or soft chopping.
    #[must_use]
    pub fn with_chopping(mut self, chopping: Chopping) -> Self {
        self.chopping = chopping;
        self
    }
}

impl InnerLoop for HysteresisCurrent {
    fn name(&self) -> &str {
        match self.chopping {
            Chopping::Hard => "hysteresis current",
            Chopping::Soft => "hysteresis current (soft chopping)",
        }
    }
    fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }
    fn prepare(&mut self, n_phases: usize) {
        self.state = vec![0.0; n_phases];
    }
    fn step(&mut self, u: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if self.state.len() != out.len() {
            self.prepare(out.len());
        }
        let high = match self.chopping {
            Chopping::Hard => -u.bus_voltage_v,
            Chopping::Soft => 0.0,
        };
        for (j, o) in out.iter_mut().enumerate() {
            let e = u.current_ref[j] - u.current_a[j];
            if self.chopping == Chopping::Soft && u.current_ref[j] <= 0.0 {
                // Switched off: both switches open, the diodes return the energy to the bus.
                self.state[j] = -u.bus_voltage_v;
            } else if e > self.band_a {
                self.state[j] = u.bus_voltage_v;
            } else if e < -self.band_a {
                self.state[j] = high;
            }
            *o = PhaseCommand::Level(self.state[j]);
        }
    }
    /// The band (twice its half-width, through the inductance) plus a period's overshoot at the bus
    /// on either side.
    fn expected_flux_ripple_wb(&self, bus_voltage_v: f64, inductance_h: f64) -> f64 {
        2.0 * self.band_a * inductance_h + 2.0 * bus_voltage_v / self.sample_rate_hz
    }
}

/// PI current control with centre-aligned PWM, back-calculation anti-windup from the voltage really
/// applied (the output is computed first, the state updated with what the inverter delivered).
#[derive(Debug, Clone)]
pub struct PiCurrent {
    /// PWM and control rate (Hz).
    pub pwm_hz: f64,
    /// Proportional gain (V/A).
    pub kp: f64,
    /// Integral gain (V/(A·s)).
    pub ki: f64,
    integral: Vec<f64>,
    last_unclamped: Vec<f64>,
}

impl PiCurrent {
    /// A loop with PWM at `pwm_hz` and gains `kp` (V/A), `ki` (V/(A·s)).
    pub fn new(pwm_hz: f64, kp: f64, ki: f64) -> Self {
        PiCurrent { pwm_hz, kp, ki, integral: Vec::new(), last_unclamped: Vec::new() }
    }
}

impl InnerLoop for PiCurrent {
    fn name(&self) -> &str {
        "PI current"
    }
    fn sample_rate_hz(&self) -> f64 {
        self.pwm_hz
    }
    fn prepare(&mut self, n_phases: usize) {
        self.integral = vec![0.0; n_phases];
        self.last_unclamped = vec![0.0; n_phases];
    }
    fn step(&mut self, u: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if self.integral.len() != out.len() {
            self.prepare(out.len());
        }
        let dt = 1.0 / self.pwm_hz;
        for (j, o) in out.iter_mut().enumerate() {
            // Anti-windup: take back what the inverter could not deliver last period.
            if self.kp > 0.0 {
                self.integral[j] += (u.applied_v[j] - self.last_unclamped[j]) / self.kp * self.ki * dt;
            }
            let e = u.current_ref[j] - u.current_a[j];
            self.integral[j] += self.ki * e * dt;
            let v = self.kp * e + self.integral[j];
            self.last_unclamped[j] = v;
            *o = PhaseCommand::Pwm(v);
        }
    }
    fn expected_flux_ripple_wb(&self, bus_voltage_v: f64, _inductance_h: f64) -> f64 {
        pwm_flux_ripple_wb(bus_voltage_v, self.pwm_hz)
    }
}

/// How the flux loop knows the flux.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
pub enum FluxObserver {
    /// Invert the controller's model (11a) at the measured current and position (the default).
    #[default]
    Model,
    /// Integrate the applied voltage less the estimated ohmic drop, eq. (37).
    Integrator,
}

/// Model-based deadbeat flux control with centre-aligned PWM: the average voltage that takes the
/// observed flux to the set point one period ahead, `v = (Phi*(x + w T) - Phi^) / T + r^ i`; with a
/// one-period computation delay, from the flux predicted at the start of the period the voltage acts
/// over to the set point two periods ahead.
#[derive(Debug, Clone)]
pub struct DeadbeatFlux {
    /// PWM and control rate (Hz).
    pub pwm_hz: f64,
    /// Flux observer.
    pub observer: FluxObserver,
    flux: Vec<f64>,
    /// Per phase: the flux the last sample's flux and voltage lead to, and the current at the
    /// target flux.
    integrated: Vec<f64>,
    i_target: Vec<f64>,
    started: bool,
}

impl DeadbeatFlux {
    /// A loop with PWM at `pwm_hz` and the flux from `observer`.
    pub fn new(pwm_hz: f64, observer: FluxObserver) -> Self {
        DeadbeatFlux {
            pwm_hz,
            observer,
            flux: Vec::new(),
            integrated: Vec::new(),
            i_target: Vec::new(),
            started: false,
        }
    }
}

impl InnerLoop for DeadbeatFlux {
    fn name(&self) -> &str {
        "deadbeat flux"
    }
    fn sample_rate_hz(&self) -> f64 {
        self.pwm_hz
    }
    fn prepare(&mut self, n_phases: usize) {
        self.flux = vec![0.0; n_phases];
        self.integrated = vec![f64::NAN; n_phases];
        self.i_target = vec![0.0; n_phases];
        self.started = false;
    }
    fn step(&mut self, u: &LoopInput<'_>, out: &mut [PhaseCommand]) {
        if self.flux.len() != out.len() {
            self.prepare(out.len());
        }
        let dt = 1.0 / self.pwm_hz;
        let est = u.estimate;
        let r = est.resistance_ohm();
        // The flux the last sample's flux and the period's voltage lead to (eq. 37, one step).
        if self.started {
            for (j, g) in self.integrated.iter_mut().enumerate() {
                *g = self.flux[j] + (u.applied_v[j] - r * u.current_a[j]) * dt;
            }
        }
        match (self.observer, self.started) {
            (FluxObserver::Integrator, true) => self.flux.copy_from_slice(&self.integrated),
            // The model's inverse at the measured currents, from the integrated fluxes (a warm
            // start: the same roots in fewer Newton steps); at the first sample from no guess.
            _ => est.fluxes_at_currents(u.x, u.current_a, &self.integrated, &mut self.flux),
        }
        // With a computation delay the voltage computed now acts over the next period: predict
        // the flux at its start from the voltage already commanded, and aim one period further.
        let (target, ahead) = if u.delayed { (u.flux_ref_after_next, 2.0) } else { (u.flux_ref_next, 1.0) };
        // The ohmic drop over the period, at the mean of the present and the target current.
        est.currents(u.x + ahead * u.speed * dt, target, &mut self.i_target);
        for (j, o) in out.iter_mut().enumerate() {
            let phi = self.flux[j];
            let from = if u.delayed { phi + (u.pending_v[j] - r * u.current_a[j]) * dt } else { phi };
            let v = (target[j] - from) / dt + r * 0.5 * (u.current_a[j] + self.i_target[j]);
            *o = PhaseCommand::Pwm(v);
        }
        self.started = true;
    }
    fn expected_flux_ripple_wb(&self, bus_voltage_v: f64, _inductance_h: f64) -> f64 {
        pwm_flux_ripple_wb(bus_voltage_v, self.pwm_hz)
    }
}

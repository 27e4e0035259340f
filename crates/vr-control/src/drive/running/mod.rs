//! A drive advanced one controller period at a time: [`RunningDrive`]. [`Drive::run`] is a loop over
//! [`RunningDrive::step_period`]; co-simulation, hardware-in-the-loop and learning loops call it
//! themselves and change the command, the speed or the load between periods.
//!
//! The files: this one holds the state and the stepping API; `control.rs` the period's control
//! step (sample, outer loop, feedforward, (11a), inner loop, PWM edges), `plant.rs` the plant's
//! integration over the period (the constant-speed kernels, the segment steps, the exact input),
//! `stats.rs` the running sums and the summary, `lanes.rs` lanes of drives run together
//! ([`run_lanes`]).

use core::borrow::BorrowMut;
use core::marker::PhantomData;
use std::time::Instant;

use vr_core::identify::RunningRecord;
use vr_core::math::GaussianNoise;
use vr_core::{AdaptiveOptions, DormandPrince, MagneticModel, Motor, Rk4, SeparableController, SpeedMode};

use super::loops::{Bridge, PeriodEstimate, PhaseCommand};
use super::sim::{Drive, Integration, Load, SimSummary, TorqueCommand, Trace, MAX_TRACE_ROWS};
use super::validate;
use crate::{ControlError, Result};

mod control;
mod lanes;
mod plant;
mod stats;

pub use lanes::{run_lanes, run_lanes_counted, LaneCounts, LANES};
use plant::{flux_step_bound, Fast};
use stats::Stats;

/// The state of a running drive at a controller sample (the end of the last period).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct DriveState<'a> {
    /// Time since the start (s).
    pub time_s: f64,
    /// Position (rad or m).
    pub position: f64,
    /// Speed (rad/s or m/s).
    pub speed: f64,
    /// Phase fluxes (Wb).
    pub flux_wb: &'a [f64],
    /// Phase currents (A), of the plant (what the sensors measure before noise).
    pub current_a: &'a [f64],
    /// Phase voltages (V) the inverter applied, averaged over the last period.
    pub voltage_v: &'a [f64],
    /// Electromagnetic torque (N·m or N).
    pub torque: f64,
    /// The torque command of the last period (N·m or N).
    pub torque_command: f64,
    /// The current set points of the last period (A).
    pub current_ref_a: &'a [f64],
    /// Controller periods done.
    pub periods: usize,
}

/// A drive in the middle of a run, advanced by [`RunningDrive::step_period`] or
/// [`RunningDrive::advance`]; made by [`Drive::start`] (borrowing the drive) or
/// [`Drive::into_running`] (owning it).
///
/// Between periods the torque command, the speed and the load may change; every change is checked as
/// the builder checks it. The figures ([`RunningDrive::summary`]) are those of [`Drive::run`]: over
/// the run after the first quarter of the drive's `duration_s` (the statistics window), with the
/// energy audit over the whole run.
///
/// ```
/// use vr_control::drive::{DriveBuilder, Load, SlidingModeCurrent, TorqueCommand};
/// use vr_control::{design::min_copper, ProfileTable, TableFeedforward};
///
/// let motor = vr_rs1410::rs1410();
/// let profile = min_copper(&motor, 100.0, 360).unwrap();
/// let mut drive = DriveBuilder::new(motor)
///     .feedforward(Box::new(TableFeedforward::new("min-copper", ProfileTable::new(profile).unwrap())))
///     .inner_loop(Box::new(SlidingModeCurrent::new(50_000.0)))
///     .load(Load::ConstantSpeed { speed: 1.0 })
///     .torque_command(TorqueCommand::Constant(50.0))
///     .duration_s(0.02)
///     .build()
///     .unwrap();
/// let mut running = drive.start(None).unwrap();
/// running.advance(0.01).unwrap();
/// assert!((running.state().time_s - 0.01).abs() < 1e-12);
/// running.set_torque_command(TorqueCommand::Constant(80.0)).unwrap();
/// running.advance(0.01).unwrap();
/// let s = running.state();
/// assert!((s.torque - 80.0).abs() < 10.0, "{}", s.torque);
/// ```
pub struct RunningDrive<M, D = Drive<M>> {
    pub(in crate::drive) drive: D,
    pub(in crate::drive) s: RunState,
    pub(in crate::drive) _model: PhantomData<fn() -> M>,
}

pub(in crate::drive) struct RunState {
    pub(in crate::drive) p: usize,
    pub(in crate::drive) period: f64,
    pub(in crate::drive) planned_periods: usize,
    /// Periods done.
    pub(in crate::drive) k: usize,
    pub(in crate::drive) t_stats: f64,
    /// `flux.., speed, position`.
    pub(in crate::drive) y: Vec<f64>,
    pub(in crate::drive) mode: SpeedMode,
    pub(in crate::drive) inertia_scale: f64,
    /// The ODE's voltage buffer, lent to a `MotorOde` for each period.
    pub(in crate::drive) ode_v: Vec<f64>,
    pub(in crate::drive) rk: Rk4,
    pub(in crate::drive) dp: Option<DormandPrince>,
    /// Boxed: the period takes it out of the state and puts it back, a pointer's move.
    pub(in crate::drive) fast: Option<Box<Fast>>,
    /// The controller's evaluations of a separable estimate (rebuilt with the estimate).
    pub(in crate::drive) est_fast: Option<SeparableController>,
    /// A flux-map estimate's last evaluations of each phase's current (the controller's warm starts).
    pub(in crate::drive) est_hints: core::cell::RefCell<Vec<vr_core::tabulated::CellHint>>,
    /// Three and four phases take the segment steps specialised to their count
    /// ([`RunState::substeps_fixed`]); off, the general ones (a test compares the two).
    pub(in crate::drive) fixed_phases: bool,
    pub(in crate::drive) noise: GaussianNoise,
    pub(in crate::drive) record: Option<RunningRecord>,
    pub(in crate::drive) adapt_samples: usize,
    pub(in crate::drive) adaptations: usize,
    pub(in crate::drive) adapt_done: bool,
    pub(in crate::drive) measured: Vec<f64>,
    pub(in crate::drive) pending: Vec<PhaseCommand>,
    pub(in crate::drive) cmds: Vec<PhaseCommand>,
    pub(in crate::drive) flux_ref: Vec<f64>,
    pub(in crate::drive) flux_next: Vec<f64>,
    pub(in crate::drive) flux_next2: Vec<f64>,
    /// Where `flux_next` was looked up, `(torque, position, speed)`, and whether it was clamped: the
    /// next sample's own set points when it lands there (see `period_inner`).
    pub(in crate::drive) flux_next_at: Option<(f64, f64, f64, bool)>,
    pub(in crate::drive) pending_avg: Vec<f64>,
    pub(in crate::drive) current: Vec<f64>,
    pub(in crate::drive) current_ref: Vec<f64>,
    pub(in crate::drive) applied: Vec<f64>,
    pub(in crate::drive) avg_applied: Vec<f64>,
    pub(in crate::drive) last_level: Vec<f64>,
    pub(in crate::drive) changes: Vec<usize>,
    pub(in crate::drive) edges: Vec<f64>,
    pub(in crate::drive) on_at: Vec<(f64, f64, f64)>,
    pub(in crate::drive) seg_cmd: Vec<f64>,
    pub(in crate::drive) flux_start: Vec<f64>,
    /// `Integration::Segments`: the longest step the flux dynamics allow (s), and the plant's tooth
    /// period (the longest step at a speed is a 256th of it over the speed).
    pub(in crate::drive) h_flux: f64,
    pub(in crate::drive) tooth_period: f64,
    /// The figures by Simpson's rule, at each step's midpoint (`Integration::Segments`, whose steps
    /// are long), and what the midpoint needs: the last step's start and the held voltage.
    pub(in crate::drive) simpson: bool,
    pub(in crate::drive) prev_flux: Vec<f64>,
    pub(in crate::drive) prev_current: Vec<f64>,
    pub(in crate::drive) prev_voltage: Vec<f64>,
    pub(in crate::drive) mid_flux: Vec<f64>,
    pub(in crate::drive) mid_current: Vec<f64>,
    /// Each phase's `∫ i² dt` over the statistics window (A² s): the RMS current's trapezoidal, or
    /// Simpson's, sum with the currents at the last substep's end (`prev_current`).
    pub(in crate::drive) isq: Vec<f64>,
    /// The largest torque a command may ask ([`validate::torque_bound`]), found at the first new
    /// command: a scan of the plant's torque (about 0.7e6 instructions on the RS-1410, 4 % of a
    /// 0.05 s run), which a run that takes no new command never needs.
    pub(in crate::drive) torque_bound: Option<f64>,
    /// The bridge cannot drive a current below zero (a demagnetizing phase stops at zero flux).
    pub(in crate::drive) half_bridge: bool,
    /// The plant's currents and torque at `y` (the next sample).
    pub(in crate::drive) sample_current: Vec<f64>,
    pub(in crate::drive) sample_torque: f64,
    /// The plant's current limit (A), infinite without one.
    pub(in crate::drive) current_limit: f64,
    pub(in crate::drive) trace: Option<Trace>,
    pub(in crate::drive) decimate: Option<usize>,
    pub(in crate::drive) trace_truncated: bool,
    pub(in crate::drive) w0: f64,
    pub(in crate::drive) max_pos_err: f64,
    pub(in crate::drive) last_speed_err: f64,
    pub(in crate::drive) saturated: usize,
    pub(in crate::drive) clamped: usize,
    pub(in crate::drive) over_limit: usize,
    /// The largest torque ripple (p-p) the inner loop's own flux ripple gives at a sample.
    pub(in crate::drive) ripple_expected: f64,
    /// The commands of the last three periods (the present one first).
    pub(in crate::drive) recent_commands: [f64; 3],
    pub(in crate::drive) stats: Stats,
    /// The period the statistics started at (0, or the last `restart_statistics`).
    pub(in crate::drive) k_stats: usize,
    pub(in crate::drive) wall: Instant,
    pub(in crate::drive) failed: Option<ControlError>,
}

impl<M: MagneticModel> Drive<M> {
    /// Start a run that borrows the drive: steady state at the first command's set points, at the
    /// start position. `decimate = Some(n)` records every n-th integration step.
    pub fn start(&mut self, decimate: Option<usize>) -> Result<RunningDrive<M, &mut Drive<M>>> {
        let s = RunState::new(self, decimate)?;
        Ok(RunningDrive { drive: self, s, _model: PhantomData })
    }
    /// Start a run that owns the drive ([`RunningDrive::into_inner`] gives it back).
    pub fn into_running(mut self, decimate: Option<usize>) -> Result<RunningDrive<M>> {
        let s = RunState::new(&mut self, decimate)?;
        Ok(RunningDrive { drive: self, s, _model: PhantomData })
    }
}

impl RunState {
    fn new<M: MagneticModel>(d: &mut Drive<M>, decimate: Option<usize>) -> Result<RunState> {
        let wall = Instant::now();
        d.validate()?;
        let p = d.plant.n_phases();
        d.inner.prepare(p);
        let period = 1.0 / d.inner.sample_rate_hz();
        let subs = (period / d.step_s).round() as usize;
        let planned_periods = (d.duration_s / period).round().max(1.0) as usize;
        if let Some(n) = decimate {
            if n == 0 {
                return Err(ControlError::out_of_range("decimate", 0, "at least 1"));
            }
            let total_steps = planned_periods * subs;
            if total_steps / n > MAX_TRACE_ROWS {
                return Err(ControlError::out_of_range(
                    "decimate",
                    n,
                    format!(
                        "at least {} for a trace of at most {MAX_TRACE_ROWS} rows",
                        total_steps / MAX_TRACE_ROWS + 1
                    ),
                ));
            }
        }
        let mut y = vec![0.0; p + 2];
        y[p + 1] = d.start_position;
        let (mode, inertia_scale) = load_mode(&d.plant, &d.load, &mut y);
        // Start in steady state: the fluxes at their set points.
        let mut flux_ref = vec![0.0; p];
        let first = d.outer.torque(0.0, y[p + 1], y[p], 0.0);
        d.feedforward.flux_set_points(first, y[p + 1], y[p], &mut flux_ref);
        y[..p].copy_from_slice(&flux_ref);
        let fast = Fast::new(d, mode, y[p + 1], y[p]).map(Box::new);
        let dp = match d.integration {
            Integration::Rk4 | Integration::Segments => None,
            Integration::Adaptive { rtol, atol } => {
                Some(DormandPrince::new(p + 2, AdaptiveOptions { rtol, atol, h_max: d.step_s, ..Default::default() }))
            }
        };
        // Online re-identification: the record of one window, allocated here.
        let adapt_samples = d.adaptation.as_ref().map_or(0, |a| (a.window_s / period).round().max(1.0) as usize);
        let record = d.adaptation.as_ref().map(|_| RunningRecord::with_capacity(p, period, adapt_samples + 1));
        let mut sample_current = vec![0.0; p];
        let sample_torque = match &fast {
            Some(f) => f.currents_and_torque(&y[..p], &mut sample_current),
            None => d.plant.currents_and_torque(y[p + 1], &y[..p], &mut sample_current),
        };
        let w0 = d.plant.magnetic_energy(y[p + 1], &y[..p]);
        Ok(RunState {
            p,
            period,
            planned_periods,
            k: 0,
            // The statistics window starts on a period boundary after the first quarter of the run.
            t_stats: (planned_periods / 4) as f64 * period,
            y,
            mode,
            inertia_scale,
            ode_v: vec![0.0; p],
            rk: Rk4::new(p + 2),
            dp,
            fast,
            est_fast: PeriodEstimate::evaluations(&d.estimate),
            est_hints: core::cell::RefCell::new(vec![Default::default(); p]),
            fixed_phases: true,
            noise: GaussianNoise::new(d.measurement.seed),
            record,
            adapt_samples,
            adaptations: 0,
            adapt_done: false,
            measured: vec![0.0; p],
            pending: vec![PhaseCommand::Level(0.0); p],
            cmds: vec![PhaseCommand::Level(0.0); p],
            flux_ref,
            flux_next: vec![0.0; p],
            flux_next2: vec![0.0; p],
            flux_next_at: None,
            pending_avg: vec![0.0; p],
            current: vec![0.0; p],
            current_ref: vec![0.0; p],
            applied: vec![0.0; p],
            avg_applied: vec![0.0; p],
            last_level: vec![f64::NAN; p],
            changes: vec![0; p],
            edges: Vec::with_capacity(2 * p + 2),
            on_at: vec![(0.0, 0.0, 0.0); p],
            seg_cmd: vec![0.0; p],
            flux_start: vec![0.0; p],
            h_flux: flux_step_bound(&d.plant),
            tooth_period: d.plant.period(),
            half_bridge: d.inverter.bridge == Bridge::AsymmetricHalfBridge,
            torque_bound: None,
            simpson: matches!(d.integration, Integration::Segments),
            prev_flux: vec![0.0; p],
            prev_current: vec![0.0; p],
            prev_voltage: vec![0.0; p],
            mid_flux: vec![0.0; p],
            mid_current: vec![0.0; p],
            isq: vec![0.0; p],
            sample_current,
            sample_torque,
            current_limit: d.plant.current_limit_a().unwrap_or(f64::INFINITY),
            trace: decimate.map(|_| Trace { n_phases: p, rows: Vec::new() }),
            decimate,
            trace_truncated: false,
            w0,
            max_pos_err: 0.0,
            last_speed_err: 0.0,
            saturated: 0,
            clamped: 0,
            over_limit: 0,
            ripple_expected: 0.0,
            recent_commands: [first; 3],
            stats: Stats::fresh(0),
            k_stats: 0,
            wall,
            failed: None,
        })
    }
}

/// The speed mode and inertia scale of a load; a held speed is written into `y`.
fn load_mode<M: MagneticModel>(plant: &Motor<M>, load: &Load, y: &mut [f64]) -> (SpeedMode, f64) {
    let p = y.len() - 2;
    match *load {
        Load::ConstantSpeed { speed } => {
            y[p] = speed;
            (SpeedMode::Constant, 1.0)
        }
        Load::Inertia { extra_inertia, .. } => {
            let j = plant.mechanics().inertia;
            (SpeedMode::Free, j / (j + extra_inertia))
        }
    }
}

impl<M: MagneticModel, D: BorrowMut<Drive<M>>> RunningDrive<M, D> {
    /// The drive (its fields as they are now: an adaptation may have rebuilt the controller).
    pub fn drive(&self) -> &Drive<M> {
        self.drive.borrow()
    }
    /// The drive back, the run abandoned.
    pub fn into_inner(self) -> D {
        self.drive
    }
    /// The controller period (s).
    pub fn period_s(&self) -> f64 {
        self.s.period
    }
    /// The periods in the drive's `duration_s` (what [`Drive::run`] takes).
    pub fn planned_periods(&self) -> usize {
        self.s.planned_periods
    }
    /// The state at the present sample.
    pub fn state(&self) -> DriveState<'_> {
        let (s, p) = (&self.s, self.s.p);
        DriveState {
            time_s: s.k as f64 * s.period,
            position: s.y[p + 1],
            speed: s.y[p],
            flux_wb: &s.y[..p],
            current_a: &s.sample_current,
            voltage_v: &s.avg_applied,
            torque: s.sample_torque,
            torque_command: s.recent_commands[0],
            current_ref_a: &s.current_ref,
            periods: s.k,
        }
    }
    /// The trace so far, if one is recorded.
    pub fn trace(&self) -> Option<&Trace> {
        self.s.trace.as_ref()
    }

    /// A new torque command from the next period on (an open command, or a velocity or position
    /// loop, starting afresh; its times are times of the run).
    pub fn set_torque_command(&mut self, c: TorqueCommand) -> Result<()> {
        let bound = match self.s.torque_bound {
            Some(b) => b,
            None => *self.s.torque_bound.insert(validate::torque_bound(&self.drive.borrow().plant)),
        };
        validate::torque_command(&c, bound)?;
        self.drive.borrow_mut().outer = c.into_outer();
        Ok(())
    }

    /// The speed from now on: the speed the dynamometer holds ([`Load::ConstantSpeed`]), or, on a free
    /// load, the rotor's present speed (the dynamics go on from it).
    pub fn set_speed(&mut self, speed: f64) -> Result<()> {
        let load = match self.drive().load {
            Load::ConstantSpeed { .. } => Load::ConstantSpeed { speed },
            free @ Load::Inertia { .. } => {
                if !speed.is_finite() {
                    return Err(ControlError::out_of_range("speed", speed, "a finite number"));
                }
                let p = self.s.p;
                self.s.y[p] = speed;
                free
            }
        };
        self.set_load(load)
    }

    /// A new load from now on, checked as the builder checks it (on a [`Load::ConstantSpeed`] the
    /// speed jumps to the one held; from a held speed to a free load the rotor goes on at its speed).
    pub fn set_load(&mut self, load: Load) -> Result<()> {
        let d = self.drive.borrow_mut();
        let old = core::mem::replace(&mut d.load, load);
        if let Err(e) = d.validate() {
            d.load = old;
            return Err(e);
        }
        let s = &mut self.s;
        let (mode, scale) = load_mode(&d.plant, &d.load, &mut s.y);
        s.mode = mode;
        s.inertia_scale = scale;
        let p = s.p;
        s.fast = Fast::new(d, mode, s.y[p + 1], s.y[p]).map(Box::new);
        Ok(())
    }

    /// Advance by whole controller periods, the fewest that cover `dt_s` (to 1e-9 of a period);
    /// returns how many were taken.
    pub fn advance(&mut self, dt_s: f64) -> Result<usize> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ControlError::out_of_range("dt_s", dt_s, "a non-negative finite time in s"));
        }
        let n = (dt_s / self.s.period - 1e-9).ceil().max(0.0);
        // The drive's cap on integration steps bounds one call, as it bounds a run.
        let d = self.drive.borrow();
        let steps_per_period = (self.s.period / d.step_s).round().max(1.0);
        let most = (d.max_steps as f64 / steps_per_period).floor();
        if n > most {
            return Err(ControlError::out_of_range(
                "dt_s",
                dt_s,
                format!(
                    "at most {:.6e} s in one call ({most} periods of {} integration steps, the drive's max_steps)",
                    most * self.s.period,
                    steps_per_period
                ),
            ));
        }
        let n = n as usize;
        for _ in 0..n {
            self.step_period()?;
        }
        Ok(n)
    }

    /// Advance one controller period: sample, outer loop, feedforward, (11a), inner loop, then the
    /// plant through the inverter over the period.
    pub fn step_period(&mut self) -> Result<()> {
        if let Some(e) = &self.s.failed {
            return Err(e.clone());
        }
        let r = self.period_inner();
        if let Err(e) = &r {
            self.s.failed = Some(e.clone());
        }
        r
    }

    /// Start the statistics afresh from the present sample: [`RunningDrive::summary`] then covers
    /// only the periods from here on (every figure, the shares of saturated, clamped and over-limit
    /// periods, the expected ripple and the energy audit, from the magnetic energy now), so that the
    /// transient of a command change is not counted against the steady state after it. Call it
    /// after the transient; a summary before it gives the segment before. The integration steps
    /// and the trace go on.
    ///
    /// ```
    /// use vr_control::drive::{DeadbeatFlux, DriveBuilder, FluxObserver, Load, TorqueCommand};
    /// use vr_control::design::{design, ClassicShape, DesignPoint, Strategy};
    /// use vr_control::{ProfileTable, TableFeedforward};
    /// let motor = vr_rs1410::rs1410();
    /// let point = DesignPoint { torque: 170.0, speed: 1.0, samples: 360, bus_voltage_v: None };
    /// let table = ProfileTable::new(design(&motor, Strategy::Classic(ClassicShape::Cubic), &point).unwrap()).unwrap();
    /// let mut drive = DriveBuilder::new(motor)
    ///     .feedforward(Box::new(TableFeedforward::new("cubic", table)))
    ///     .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
    ///     .load(Load::ConstantSpeed { speed: 1.0 })
    ///     .torque_command(TorqueCommand::Constant(50.0))
    ///     .build()
    ///     .unwrap();
    /// let mut running = drive.start(None).unwrap();
    /// // Count from the start (the run starts in steady state; by default the window opens after
    /// // a quarter of `duration_s`).
    /// running.restart_statistics();
    /// running.advance(0.004).unwrap();
    /// let before = running.summary();
    /// running.set_torque_command(TorqueCommand::Constant(120.0)).unwrap();
    /// running.advance(0.002).unwrap(); // the step's transient
    /// running.restart_statistics();
    /// running.advance(0.004).unwrap();
    /// let after = running.summary();
    /// assert!((before.torque_mean - 50.0).abs() < 1.0, "{before:?}");
    /// assert!((after.torque_mean - 120.0).abs() < 2.0, "{after:?}");
    /// assert!((after.torque_command_mean - 120.0).abs() < 1e-9);
    /// ```
    pub fn restart_statistics(&mut self) {
        let d = self.drive.borrow();
        let p = self.s.p;
        let s = &mut self.s;
        s.stats = Stats::fresh(s.stats.steps);
        s.k_stats = s.k;
        s.t_stats = s.k as f64 * s.period;
        s.saturated = 0;
        s.clamped = 0;
        s.over_limit = 0;
        s.changes.fill(0);
        s.isq.fill(0.0);
        s.ripple_expected = 0.0;
        s.max_pos_err = 0.0;
        s.w0 = d.plant.magnetic_energy(s.y[p + 1], &s.y[..p]);
    }

    /// The figures so far ([`Drive::run`]'s, on the periods done).
    pub fn summary(&self) -> SimSummary {
        self.s.summary(self.drive.borrow())
    }

    /// End the run: its figures and its trace.
    pub fn finish(mut self) -> (SimSummary, Option<Trace>) {
        let summary = self.summary();
        (summary, self.s.trace.take())
    }
}

//! Operating maps: at each torque and speed, whether a strategy delivers the torque ripple-free under
//! the bus voltage and the flux limit, with its loss, peak voltage and peak current; and, with a
//! drive file, the closed loop's ripple and switching at each feasible point.
//!
//! What a map shares, all of it exact (each cell is what `vrd profile --json` and `vrd simulate
//! --speed W --torque T --json` give at that point; `tests/it/map.rs` checks sampled cells):
//!
//! - **One design per torque for the strategies whose profile does not depend on the speed.**
//!   Min-copper (eqs. 21-25) and the classic shapes take no speed at all; min-voltage (eqs. 29-36)
//!   minimizes `max |dPhi/dx|`, which the speed only scales (its `design_speed` is a label). Their
//!   profile and its jump check are made once per torque; each speed only evaluates the figures
//!   ([`ProfileFigures::of`]).
//! - **One [`ScheduledDesigner`] per speed-scheduled torque.** Its constraint `|w dPhi/dx + r i| <=
//!   V` mixes speed and ohmic drop, so no scaling maps one speed's optimum onto another's and each
//!   point solves its own convex problems; but what they start from and are checked against is
//!   speed-free and made once per torque: the min-copper profile and its jump check, the classic
//!   scan (each shape's loss and ohmic drops: a speed only evaluates its bus peak), the
//!   min-voltage profile. Each point's profile is [`vr_control::design::speed_scheduled`]'s there,
//!   bit for bit. Min-bus-voltage is designed at every point.
//! - **Every design through the profile cache** ([`vr_control::drive::design_cached`]): within one
//!   process each design is made once, and with a disk store (`--profile-cache DIR`) a map made
//!   again designs nothing.
//! - **Only what is printed**: the text table (the highest feasible speed at each torque) needs each
//!   torque's points from the top speed down to the first feasible one ([`frontier`]), not the
//!   whole map ([`compute`]).
//! - **One closed loop per operating point** ([`closed_loops`]): the run depends on the torque and
//!   speed only, so a point feasible for several strategies runs once; the runs go in lanes across
//!   cores, each lane building the drive once and running it again at each of its points.
//!
//! Points run in parallel (rayon).

use std::cell::OnceCell;
use std::collections::HashMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;
use vr_control::design::{has_jump, DesignPoint, ScheduledDesigner, SlpOptions, Strategy};
use vr_control::drive::{
    design_cached, design_cached_by, run_lanes, Drive, DriveFile, Load, SimSummary, TorqueCommand, LANES,
};
use vr_control::SampledProfile;
use vr_core::{Magnetics, Motor};

use crate::figures::ProfileFigures;

/// One point of a map.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct MapPoint {
    pub strategy: String,
    pub torque: f64,
    pub speed: f64,
    pub feasible: bool,
    pub reason: String,
    pub mean_copper_loss_w: f64,
    /// The back-EMF peak `w max |dPhi/dx|` (the paper's figure); `None` (JSON `null`, an empty CSV
    /// field) when the profile jumps or the design failed.
    pub peak_voltage_v: Option<f64>,
    /// The inverter's peak: back-EMF and ohmic drop, `max |w dPhi/dx + r i|`; `None` as above.
    pub peak_bus_voltage_v: Option<f64>,
    /// Why the peaks are `None` for a profile that was designed (it jumps); as `vrd profile --json`.
    pub peak_voltage_reason: Option<String>,
    pub peak_current_a: f64,
    pub closed_loop_ripple_pp_percent: Option<f64>,
    pub closed_loop_switching_hz: Option<f64>,
}

/// Most points along one axis of a range.
pub const MAX_RANGE_POINTS: usize = 1000;

/// `A:B:N`: N values from A to B (N >= 1, A <= B).
pub fn parse_range(name: &str, s: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(':').collect();
    if parts.len() != 3 {
        return Err(format!("--{name} {s}: expected A:B:N"));
    }
    let a: f64 = parts[0].trim().parse().map_err(|_| format!("--{name} {s}: '{}' is not a number", parts[0]))?;
    let b: f64 = parts[1].trim().parse().map_err(|_| format!("--{name} {s}: '{}' is not a number", parts[1]))?;
    let n: usize =
        parts[2].trim().parse().map_err(|_| format!("--{name} {s}: N = '{}' is not a whole number", parts[2]))?;
    if n < 1 {
        return Err(format!("--{name} {s}: N must be at least 1"));
    }
    if n > MAX_RANGE_POINTS {
        return Err(format!("--{name} {s}: N = {n}: at most {MAX_RANGE_POINTS} points (a map is read by eye)"));
    }
    if !(a.is_finite() && b.is_finite()) || a > b {
        return Err(format!("--{name} {s}: A must be at most B"));
    }
    if n == 1 && a != b {
        return Err(format!("--{name} {s}: one point needs A = B"));
    }
    Ok((0..n).map(|k| if n == 1 { a } else { a + (b - a) * k as f64 / (n - 1) as f64 }).collect())
}

/// Whether `s` designs the same profile at every speed: min-copper and the classic shapes take no
/// speed, min-voltage's speed only scales its reported peak ([`vr_control::design::min_voltage`]).
pub fn speed_free(s: Strategy) -> bool {
    matches!(s, Strategy::MinCopper | Strategy::MinVoltage | Strategy::Classic(_))
}

/// A design and its jump check ([`has_jump`]), through the profile cache.
type Designed = vr_control::Result<(SampledProfile, bool)>;

/// The design of `s` at `point` and its jump check, through the profile cache; a speed-free
/// strategy ([`speed_free`]) is designed at speed zero without a bus (its cache key then serves
/// every speed and bus) and its profile labelled with the point's speed.
fn designed(motor: &Motor<Magnetics>, s: Strategy, point: &DesignPoint) -> Designed {
    let at = if speed_free(s) { DesignPoint { speed: 0.0, bus_voltage_v: None, ..*point } } else { *point };
    let mut profile = design_cached(motor, s, &at)?;
    let jump = has_jump(motor, s, &at, &profile)?;
    if s == Strategy::MinVoltage {
        profile.design_speed = point.speed;
    }
    Ok((profile, jump))
}

/// A point of `s` at `torque` and `speed` with no figures yet.
fn blank(s: Strategy, torque: f64, speed: f64) -> MapPoint {
    MapPoint {
        strategy: s.cli_name().into(),
        torque,
        speed,
        feasible: false,
        reason: String::new(),
        mean_copper_loss_w: f64::NAN,
        peak_voltage_v: None,
        peak_bus_voltage_v: None,
        peak_voltage_reason: None,
        peak_current_a: f64::NAN,
        closed_loop_ripple_pp_percent: None,
        closed_loop_switching_hz: None,
    }
}

/// A map point of `s` at `torque` and `speed` from its design (or the design's error).
fn point_from(motor: &Motor<Magnetics>, s: Strategy, torque: f64, speed: f64, bus: f64, design: &Designed) -> MapPoint {
    let mut p = blank(s, torque, speed);
    match design {
        Ok((profile, jump)) => {
            // The figures of `vrd profile --json` at this point (crate::figures), the design's time
            // left out (a map does not show it).
            let f = ProfileFigures::of(motor, profile, Some(speed), *jump, 0.0);
            p.mean_copper_loss_w = f.mean_copper_loss_w;
            p.peak_current_a = f.peak_current_a;
            p.peak_voltage_v = f.peak_voltage_v;
            p.peak_bus_voltage_v = f.peak_bus_voltage_v;
            match f.peak_bus_voltage_v {
                // A profile with a jump or an infinite slope has no peak voltage at any speed above zero.
                None => p.reason = "unbounded peak voltage: the profile jumps (a grid artifact)".into(),
                Some(v) if v <= bus * (1.0 + 1e-9) => p.feasible = true,
                Some(v) => p.reason = format!("needs {v:.1} V (ohmic drop included)"),
            }
            p.peak_voltage_reason = f.peak_voltage_reason;
        }
        Err(e) => p.reason = e.to_string(),
    }
    p
}

/// One point: design the strategy at `torque` and `speed` (through the profile cache), check it
/// against the bus. Its figures are those of `vrd profile --json` at the same point
/// ([`crate::figures`]).
pub fn point_of(motor: &Motor<Magnetics>, s: Strategy, torque: f64, speed: f64, bus: f64, samples: usize) -> MapPoint {
    point_at(motor, s, torque, speed, bus, samples, &Row::Each)
}

/// What the points of one strategy at one torque share.
enum Row<'a> {
    /// A speed-free strategy's one design ([`speed_free`]).
    Shared(Designed),
    /// Speed-scheduled: a designer of the row's torque, made at the first point the profile cache
    /// does not hold ([`ScheduledDesigner`]: the speed-free work done once for the row).
    Scheduled(Box<OnceCell<vr_control::Result<ScheduledDesigner<'a, Magnetics>>>>),
    /// Nothing: each point designed on its own.
    Each,
}

/// [`point_of`], with what the row shares.
fn point_at<'a>(
    motor: &'a Motor<Magnetics>,
    s: Strategy,
    torque: f64,
    speed: f64,
    bus: f64,
    samples: usize,
    row: &Row<'a>,
) -> MapPoint {
    if torque <= 0.0 {
        let mut p = blank(s, torque, speed);
        p.reason = "torque must be positive".into();
        return p;
    }
    let point = DesignPoint { torque, speed, samples, bus_voltage_v: Some(bus) };
    match row {
        Row::Shared(d) => {
            let d = match d {
                Ok((profile, jump)) => {
                    let mut profile = profile.clone();
                    if s == Strategy::MinVoltage {
                        profile.design_speed = speed;
                    }
                    Ok((profile, *jump))
                }
                Err(e) => Err(e.clone()),
            };
            point_from(motor, s, torque, speed, bus, &d)
        }
        Row::Scheduled(designer) => {
            // The cache's key is the point's, as for `design`: the designer makes exactly that
            // design (a speed-scheduled profile never jumps: `has_jump` is false without a design).
            let make = || match designer
                .get_or_init(|| ScheduledDesigner::new(motor, torque, samples, &SlpOptions::default()))
            {
                Ok(d) => d.design(speed, bus),
                Err(e) => Err(e.clone()),
            };
            let d = design_cached_by(motor, s, &point, make)
                .and_then(|profile| has_jump(motor, s, &point, &profile).map(|jump| (profile, jump)));
            point_from(motor, s, torque, speed, bus, &d)
        }
        Row::Each => point_from(motor, s, torque, speed, bus, &designed(motor, s, &point)),
    }
}

/// What the points of `s` at `torque` share: a speed-free strategy's one design, a speed-scheduled
/// row's designer, or nothing (min-bus-voltage; a torque that is not positive, refused at each
/// point).
fn row_for<'a>(motor: &'a Motor<Magnetics>, s: Strategy, torque: f64, bus: f64, samples: usize) -> Row<'a> {
    if !(torque > 0.0) {
        Row::Each
    } else if speed_free(s) {
        let point = DesignPoint { torque, speed: 0.0, samples, bus_voltage_v: Some(bus) };
        Row::Shared(designed(motor, s, &point))
    } else if s == Strategy::SpeedScheduled {
        Row::Scheduled(Box::default())
    } else {
        Row::Each
    }
}

/// Whether a map designs `s` a row (one torque, every speed) at a time.
fn by_rows(s: Strategy) -> bool {
    speed_free(s) || s == Strategy::SpeedScheduled
}

/// One unit of a map's work: a row of a strategy that shares its work along a torque's speeds
/// ([`by_rows`]), or one point.
enum Job {
    Row(Strategy, f64),
    Point(Strategy, f64, f64),
}

/// Every point of `strategies x torques x speeds` (in that order), in parallel; `each` is called
/// after each point (a progress bar, say). Speed-free strategies are designed once per torque, a
/// speed-scheduled row of speeds shares one [`ScheduledDesigner`].
pub fn compute(
    motor: &Motor<Magnetics>,
    strategies: &[Strategy],
    torques: &[f64],
    speeds: &[f64],
    bus_voltage_v: f64,
    samples: usize,
    each: &(dyn Fn(&mut MapPoint) + Sync),
) -> Vec<MapPoint> {
    let mut jobs = Vec::new();
    for s in strategies {
        for t in torques {
            if by_rows(*s) {
                jobs.push(Job::Row(*s, *t));
            } else {
                jobs.extend(speeds.iter().map(|w| Job::Point(*s, *t, *w)));
            }
        }
    }
    let done = |mut p: MapPoint| {
        each(&mut p);
        p
    };
    let chunks: Vec<Vec<MapPoint>> = jobs
        .par_iter()
        .map(|job| match *job {
            Job::Row(s, t) => {
                let row = row_for(motor, s, t, bus_voltage_v, samples);
                speeds.iter().map(|w| done(point_at(motor, s, t, *w, bus_voltage_v, samples, &row))).collect()
            }
            Job::Point(s, t, w) => vec![done(point_at(motor, s, t, w, bus_voltage_v, samples, &Row::Each))],
        })
        .collect();
    chunks.into_iter().flatten().collect()
}

/// The points the table of highest feasible speeds needs: for each strategy and torque, from the
/// top speed down to the first feasible point (all of them where none is), in increasing speed,
/// rows in the order of `strategies x torques`. The highest feasible speed at each torque is
/// exactly that of the whole map ([`compute`]), at a fraction of its designs.
pub fn frontier(
    motor: &Motor<Magnetics>,
    strategies: &[Strategy],
    torques: &[f64],
    speeds: &[f64],
    bus_voltage_v: f64,
    samples: usize,
    each: &(dyn Fn(&mut MapPoint) + Sync),
) -> Vec<MapPoint> {
    let rows: Vec<(Strategy, f64)> = strategies.iter().flat_map(|s| torques.iter().map(move |t| (*s, *t))).collect();
    let chunks: Vec<Vec<MapPoint>> = rows
        .par_iter()
        .map(|&(s, t)| {
            let row = row_for(motor, s, t, bus_voltage_v, samples);
            let mut out = Vec::new();
            for w in speeds.iter().rev() {
                let mut p = point_at(motor, s, t, *w, bus_voltage_v, samples, &row);
                each(&mut p);
                let feasible = p.feasible;
                out.push(p);
                if feasible {
                    break;
                }
            }
            out.reverse();
            out
        })
        .collect();
    chunks.into_iter().flatten().collect()
}

/// `file` at one operating point: its load held at `speed`, a constant torque command `torque`
/// (what `vrd map --closed-loop` runs at each point, and `vrd simulate --speed W --torque T` on a
/// constant-speed, constant-command file).
pub fn drive_file_at(file: &DriveFile, torque: f64, speed: f64) -> DriveFile {
    let mut f = file.clone();
    f.load = Load::ConstantSpeed { speed };
    f.torque_command = TorqueCommand::Constant(torque);
    f
}

/// The closed loop of `file` (read from `path`: motor files are relative to it) at each `(torque,
/// speed)` of `points`, in lanes across cores ([`closed_loops_in`], one lane per thread of rayon's
/// pool: `RAYON_NUM_THREADS` sets it); `each` is called after each run.
pub fn closed_loops(
    path: &Path,
    file: &DriveFile,
    points: &[(f64, f64)],
    each: &(dyn Fn() + Sync),
) -> Vec<Result<SimSummary, String>> {
    closed_loops_in(lanes_for(points.len()), path, file, points, each)
}

/// The lanes [`closed_loops`] runs `points` closed loops in: one per thread of rayon's pool, at most
/// one per point.
pub fn lanes_for(points: usize) -> usize {
    rayon::current_num_threads().clamp(1, points.max(1))
}

/// How fast a map's closed loops ran (issue 22's throughput): `vrd map --closed-loop` prints it and
/// gives it as JSON `closed_loops`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Throughput {
    /// Closed loops that ran.
    pub runs: usize,
    /// Closed loops that failed (their cells are empty).
    pub failed: usize,
    /// The simulated time of the runs, `runs` times the drive file's `duration_s` (s).
    pub simulated_s: f64,
    /// Wall time of all the closed loops, the lanes together (s).
    pub wall_s: f64,
    /// The runs' own wall times summed (s): the lanes' busy time, at most `wall_s` times `lanes`.
    pub run_s: f64,
    /// Lanes (threads, one a core) the closed loops ran in ([`lanes_for`]).
    pub lanes: usize,
    /// `simulated_s / (wall_s lanes)`; `None` (JSON `null`) when nothing ran.
    pub simulated_s_per_wall_s_per_core: Option<f64>,
}

impl Throughput {
    /// The throughput of `runs`, the closed loops of `file` that took `wall_s` in `lanes` lanes.
    pub fn of(file: &DriveFile, runs: &[Result<SimSummary, String>], wall_s: f64, lanes: usize) -> Self {
        let ok: Vec<&SimSummary> = runs.iter().filter_map(|r| r.as_ref().ok()).collect();
        let simulated_s = ok.len() as f64 * file.duration_s;
        let per_core = simulated_s / (wall_s * lanes as f64);
        Throughput {
            runs: ok.len(),
            failed: runs.len() - ok.len(),
            simulated_s,
            wall_s,
            run_s: ok.iter().map(|s| s.seconds).sum(),
            lanes,
            simulated_s_per_wall_s_per_core: (!ok.is_empty() && per_core.is_finite()).then_some(per_core),
        }
    }
}

/// [`closed_loops`], timed: the runs and their [`Throughput`].
pub fn closed_loops_timed(
    path: &Path,
    file: &DriveFile,
    points: &[(f64, f64)],
    each: &(dyn Fn() + Sync),
) -> (Vec<Result<SimSummary, String>>, Throughput) {
    let lanes = lanes_for(points.len());
    let start = std::time::Instant::now();
    let runs = closed_loops_in(lanes, path, file, points, each);
    let wall_s = start.elapsed().as_secs_f64();
    let throughput = Throughput::of(file, &runs, wall_s, lanes);
    (runs, throughput)
}

/// [`closed_loops`] in `lanes` threads, each taking the next [`LANES`] points not yet taken and
/// running them together ([`run_lanes`]: stepped in lockstep, the plant's steps of the points
/// side by side, each point's figures those of its own run to the bit). A thread builds its drives
/// once and runs them again at its next points, the load and command set afresh: a run starts
/// from the drive's parts alone (the inner loop is prepared afresh, the feedforward keeps no
/// state), so the summary is the one a drive built for that point gives (`seconds` aside). A
/// drive that adapts its controller's model during a run (`adaptation`) is built afresh at every
/// point.
pub fn closed_loops_in(
    lanes: usize,
    path: &Path,
    file: &DriveFile,
    points: &[(f64, f64)],
    each: &(dyn Fn() + Sync),
) -> Vec<Result<SimSummary, String>> {
    closed_loops_together(lanes, LANES, path, file, points, each)
}

/// [`closed_loops_in`] with `together` points run together a thread (1: one after the other, the
/// scalar path alone; [`LANES`] is what [`closed_loops_in`] takes).
pub fn closed_loops_together(
    lanes: usize,
    together: usize,
    path: &Path,
    file: &DriveFile,
    points: &[(f64, f64)],
    each: &(dyn Fn() + Sync),
) -> Vec<Result<SimSummary, String>> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let together = together.max(1);
    // The points in order of speed (then torque): the points run together then share a speed, so
    // their periods take as many steps (98.7 % of the 21 x 21 map's lane-periods step together,
    // 95.5 % in the map's own order). Each result goes back to its point.
    let mut order: Vec<usize> = (0..points.len()).collect();
    if together > 1 {
        order.sort_by(|&a, &b| points[a].1.total_cmp(&points[b].1).then(points[a].0.total_cmp(&points[b].0)));
    }
    // One thread: the points not yet taken, `together` at a time, on its drives.
    let lane = || {
        let mut pool: Vec<Lane> = Vec::new();
        let mut done = Vec::new();
        loop {
            let k0 = next.fetch_add(together, Ordering::Relaxed);
            if k0 >= points.len() {
                break;
            }
            let ks = &order[k0..(k0 + together).min(points.len())];
            let group: Vec<(f64, f64)> = ks.iter().map(|&k| points[k]).collect();
            for (&k, r) in ks.iter().zip(run_group(&mut pool, path, file, &group)) {
                done.push((k, r));
                each();
            }
        }
        done
    };
    let lanes = lanes.clamp(1, points.len().max(1));
    let done: Vec<(usize, Result<SimSummary, String>)> = if lanes == 1 {
        lane()
    } else {
        std::thread::scope(|sc| {
            let handles: Vec<_> = (0..lanes).map(|_| sc.spawn(lane)).collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
                .collect()
        })
    };
    let mut out: Vec<Option<Result<SimSummary, String>>> = (0..points.len()).map(|_| None).collect();
    for (k, r) in done {
        out[k] = Some(r);
    }
    out.into_iter().map(|r| r.unwrap_or_else(|| Err("not run".into()))).collect()
}

/// A thread's drive, kept for its next point, and the largest command it runs as a drive built for
/// that command would ([`command_bound`]: the plant's, which a thread never changes, so found once).
struct Lane {
    drive: Drive<Magnetics>,
    bound: f64,
}

/// The closed loops at `points` (`(torque, speed)`), run together ([`run_lanes`]) on the thread's
/// drives from `pool` (built where there is none that can serve a point), kept in `pool` for its
/// next points.
fn run_group(
    pool: &mut Vec<Lane>,
    path: &Path,
    file: &DriveFile,
    points: &[(f64, f64)],
) -> Vec<Result<SimSummary, String>> {
    let mut out: Vec<Option<Result<SimSummary, String>>> = (0..points.len()).map(|_| None).collect();
    let (mut drives, mut bounds, mut slots) = (Vec::new(), Vec::new(), Vec::new());
    for (i, &(torque, speed)) in points.iter().enumerate() {
        let got = match pool.pop() {
            Some(Lane { mut drive, bound }) if reusable(&drive, bound, torque) => {
                drive.load = Load::ConstantSpeed { speed };
                drive.outer = TorqueCommand::Constant(torque).into_outer();
                Ok((drive, bound))
            }
            _ => crate::tables::build_drive(path, drive_file_at(file, torque, speed))
                .map(|d| {
                    let bound = command_bound(&d);
                    (d, bound)
                })
                .map_err(|e| e.to_string()),
        };
        match got {
            Ok((d, b)) => {
                drives.push(d);
                bounds.push(b);
                slots.push(i);
            }
            Err(e) => out[i] = Some(Err(e)),
        }
    }
    let runs = run_lanes(&mut drives);
    for (((d, bound), i), r) in drives.into_iter().zip(bounds).zip(slots).zip(runs) {
        out[i] = Some(r.map_err(|e| format!("{}: {e}", path.display())));
        if d.adaptation.is_none() {
            pool.push(Lane { drive: d, bound });
        }
    }
    out.into_iter().map(|r| r.unwrap_or_else(|| Err("not run".into()))).collect()
}

/// The builder's bound on a command's torque ([`vr_control::drive::torque_bound`]: a command past it
/// is refused by a fresh build, with its message).
fn command_bound(d: &Drive<Magnetics>) -> f64 {
    vr_control::drive::torque_bound(&d.plant)
}

/// Whether a built drive runs a constant command `torque` as a drive built for it would: no
/// adaptation, and the command within `bound` ([`command_bound`] of its plant).
fn reusable(d: &Drive<Magnetics>, bound: f64, torque: f64) -> bool {
    d.adaptation.is_none() && torque.is_finite() && torque.abs() <= bound
}

/// The distinct `(torque, speed)` of the feasible points of a map, in the order met: where its
/// closed loops run (the run depends on the operating point only, not on the strategy).
pub fn operating_points(points: &[MapPoint]) -> Vec<(f64, f64)> {
    let mut seen = std::collections::HashSet::new();
    points
        .iter()
        .filter(|p| p.feasible && seen.insert((p.torque.to_bits(), p.speed.to_bits())))
        .map(|p| (p.torque, p.speed))
        .collect()
}

/// Set each feasible point's closed-loop ripple and switching from `runs`, the closed loops at
/// `ops` ([`operating_points`] of `points`); a run that failed leaves them `None`.
pub fn set_closed_loops(points: &mut [MapPoint], ops: &[(f64, f64)], runs: &[Result<SimSummary, String>]) {
    let index: HashMap<(u64, u64), usize> =
        ops.iter().enumerate().map(|(k, (t, w))| ((t.to_bits(), w.to_bits()), k)).collect();
    for p in points.iter_mut().filter(|p| p.feasible) {
        if let Some(Ok(s)) = index.get(&(p.torque.to_bits(), p.speed.to_bits())).and_then(|&k| runs.get(k)) {
            p.closed_loop_ripple_pp_percent = Some(s.torque_ripple_pp_percent);
            p.closed_loop_switching_hz = Some(s.max_switching_hz);
        }
    }
}

/// Run `file`'s closed loop at every feasible point of `points`, once per distinct torque and speed
/// ([`operating_points`], [`closed_loops`]), and set each point's closed-loop figures
/// ([`set_closed_loops`]). Returns the operating points and their runs.
#[allow(clippy::type_complexity)]
pub fn add_closed_loops(
    path: &Path,
    file: &DriveFile,
    points: &mut [MapPoint],
    each: &(dyn Fn() + Sync),
) -> (Vec<(f64, f64)>, Vec<Result<SimSummary, String>>) {
    let ops = operating_points(points);
    let runs = closed_loops(path, file, &ops, each);
    set_closed_loops(points, &ops, &runs);
    (ops, runs)
}

//! Operating maps (`cargo bench --bench map`), side by side in one run:
//!
//! - a 21 x 21 map of the RS-1410, minimum copper loss, 120 samples per design, cold (the profile
//!   cache cleared at each iteration), both cores;
//! - issue 22's target: the 21 x 21 closed-loop map of the best loop (`vrd map
//!   crates/vr-rs1410/rs1410.ron --strategy speed-scheduled --closed-loop
//!   examples/configs/rs1410-best.ron --torque 20:200:21 --speed 0.5:6.5:21 --bus-voltage 300
//!   --json`: every point designed and, where feasible, run for 0.05 s), **cold** (no disk store,
//!   the memory cache cleared: all 441 designs made, each speed-scheduled row of speeds with one
//!   `ScheduledDesigner`), against **20 single runs** of that drive. A single run is as
//!   `benches/speed.rs` times it: in process, the drive file read, its profile designed afresh (the
//!   profile cache cleared), built and run for 0.05 s, one core. Criterion times a single run and
//!   the map with a warm disk profile cache (`--profile-cache`, made again: nothing to design); the
//!   cold map takes tens of seconds, so it is timed in three pairs (20 single runs, then the cold
//!   map) after criterion's figures, each pair printing the ratio and the closed loops' throughput
//!   in simulated seconds per wall second per core; then the warm map and the text table's map
//!   (`vrd map` without `--json`: the frontier points and their closed loops) once.
//!
//! Last, the same ratios in CPU time (the map's split over the cores), which the machine's other
//! load does not change. First of all, whether lanes of closed loops stepped together would pay
//! (the switching instants of eight points of the map, [`lanes_in_lockstep`]).

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use vr_drive::control::design::Strategy;
use vr_drive::control::drive::{clear_profile_cache, set_profile_store, DriveFile};
use vr_drive::core::{Magnetics, Motor};
use vr_drive::map::MapPoint;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The best loop's drive file.
fn best() -> (PathBuf, DriveFile) {
    let path = root().join("examples/configs/rs1410-best.ron");
    let file = vr_drive::tables::read_drive_file(&path).expect("drive file");
    (path, file)
}

/// One single run of the best loop: the file read, its profile designed afresh, 0.05 s.
fn single_run() -> f64 {
    clear_profile_cache();
    let (path, file) = best();
    let mut d = vr_drive::tables::build_drive(&path, file).expect("drive");
    d.run(None).expect("runs").0.torque_mean
}

/// What the map's closed loops did: runs, and the simulated seconds they cover.
struct Loops {
    runs: usize,
    simulated_s: f64,
}

/// The 21 x 21 closed-loop map of the best loop, every point (`--json`) or the frontier (the text
/// table); the memory cache cleared first (a fresh process), the disk store as set.
fn map_21(motor: &Motor<Magnetics>, every: bool) -> (Vec<MapPoint>, Loops) {
    clear_profile_cache();
    let torques: Vec<f64> = (0..21).map(|k| 20.0 + 9.0 * k as f64).collect();
    let speeds: Vec<f64> = (0..21).map(|k| 0.5 + 0.3 * k as f64).collect();
    let s = [Strategy::SpeedScheduled];
    let mut points = if every {
        vr_drive::map::compute(motor, &s, &torques, &speeds, 300.0, 360, &|_| {})
    } else {
        vr_drive::map::frontier(motor, &s, &torques, &speeds, 300.0, 360, &|_| {})
    };
    let (path, file) = best();
    let (_, runs) = vr_drive::map::add_closed_loops(&path, &file, &mut points, &|| {});
    let ok = runs.iter().filter(|r| r.is_ok()).count();
    (points, Loops { runs: ok, simulated_s: ok as f64 * file.duration_s })
}

/// The process's CPU time so far (user and system, s), from `/proc/self/stat` (Linux, in clock
/// ticks of 10 ms); `None` elsewhere. On a shared machine it counts this process's work alone,
/// where wall time counts the other processes' too.
fn cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the command's closing parenthesis: utime and stime are the 12th and 13th.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Back the profile cache with a disk store in `dir` (`None`: no store).
fn disk(dir: Option<&Path>) {
    set_profile_store(None);
    if let Some(d) = dir {
        vr_drive::cache::use_disk_store(Some(d)).expect("disk store");
    }
}

/// Whether lanes of closed loops stepped together would pay (issue 22, item 3): the best loop at
/// eight points of the map, every integration step recorded. Each period (40 µs, the 25 kHz PWM) a
/// lane integrates one segment between switching instants at a time. Stepped together at the same
/// instants, every lane would step at the union of all lanes' instants; stepped together by segment
/// index (each lane its own segment lengths), every lane would need the same number of segments in
/// that period. Prints, for 2, 4 and 8 lanes, the lane-steps of the first against lanes stepping alone,
/// and the share of periods the second can take.
fn lanes_in_lockstep() {
    use std::collections::BTreeSet;
    let (path, file) = best();
    let period = 1.0 / 25_000.0;
    let points =
        [(20.0, 0.5), (56.0, 2.0), (92.0, 3.5), (128.0, 5.0), (164.0, 6.2), (110.0, 3.5), (38.0, 6.5), (146.0, 1.1)];
    // Each lane's step instants (ns from its period's start), period by period.
    let lanes: Vec<Vec<BTreeSet<i64>>> = points
        .iter()
        .map(|&(t, w)| {
            let mut d = vr_drive::tables::build_drive(&path, vr_drive::map::drive_file_at(&file, t, w)).expect("drive");
            let trace = d.run(Some(1)).expect("runs").1.expect("trace");
            let periods = (file.duration_s / period).round() as usize;
            let mut per = vec![BTreeSet::new(); periods];
            for time in trace.column("time_s").expect("time").skip(1) {
                let k = (((time - 1e-12) / period).floor() as usize).min(periods - 1);
                per[k].insert(((time - k as f64 * period) * 1e9).round() as i64);
            }
            per
        })
        .collect();
    let periods = lanes[0].len();
    for k in [2, 4, 8] {
        let (mut alone, mut union, mut same) = (0, 0, 0);
        for p in 0..periods {
            let sets: Vec<&BTreeSet<i64>> = lanes[..k].iter().map(|l| &l[p]).collect();
            alone += sets.iter().map(|s| s.len()).sum::<usize>();
            union += sets.iter().fold(BTreeSet::new(), |u, s| u.union(s).copied().collect()).len();
            same += usize::from(sets.iter().all(|s| s.len() == sets[0].len()));
        }
        eprintln!(
            "lanes of {k} best-loop points: steps a period {:.2} alone, {:.2} at the union of their instants (lane-steps \
             {:.2} x alone, against a SIMD width of {k}); the same number of segments in every lane in {:.1} % of periods",
            alone as f64 / (k * periods) as f64,
            union as f64 / periods as f64,
            (k * union) as f64 / alone as f64,
            100.0 * same as f64 / periods as f64
        );
    }
}

fn bench(c: &mut Criterion) {
    lanes_in_lockstep();
    let motor = vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON).expect("motor");
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    let torques: Vec<f64> = (0..21).map(|k| 10.0 + 9.0 * k as f64).collect();
    let speeds: Vec<f64> = (0..21).map(|k| 0.4 * k as f64).collect();
    g.bench_function("21 x 21 map, min-copper, 120 samples", |b| {
        b.iter(|| {
            clear_profile_cache();
            vr_drive::map::compute(&motor, &[Strategy::MinCopper], &torques, &speeds, 300.0, 120, &|_| {})
        })
    });
    g.bench_function("single run of the best loop, 0.05 s, design included", |b| b.iter(|| black_box(single_run())));
    // A store made once: the warm map designs nothing.
    let dir = std::env::temp_dir().join(format!("vrd-bench-map-{}", std::process::id()));
    disk(Some(&dir));
    let (cold_points, _) = map_21(&motor, true);
    g.bench_function("21 x 21 closed-loop map of the best loop, warm profile cache, both cores", |b| {
        b.iter(|| black_box(map_21(&motor, true).1.runs))
    });
    disk(None);
    g.finish();

    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        t.elapsed().as_secs_f64()
    };
    let cores = rayon::current_num_threads();
    let per_core = |l: &Loops, s: f64| l.simulated_s / (s * cores as f64);
    let twenty = || {
        (0..20).for_each(|_| {
            black_box(single_run());
        })
    };
    // Issue 22's target, side by side: 20 single runs, then the cold map (no store, the memory
    // cache cleared: every design made), three pairs.
    for pair in 0..3 {
        let single = time(&mut || twenty());
        let mut points = Vec::new();
        let mut loops = Loops { runs: 0, simulated_s: 0.0 };
        let cold = time(&mut || (points, loops) = map_21(&motor, true));
        let same = points.len() == cold_points.len()
            && points.iter().zip(&cold_points).all(|(a, b)| format!("{a:?}") == format!("{b:?}"));
        eprintln!(
            "pair {pair}: 20 single runs {single:.2} s; 21 x 21 closed-loop map, cold (every design made, {} closed \
             loops, {cores} cores) {cold:.2} s: {:.2} x 20 single runs ({:.0} single runs); {:.2} simulated s per wall \
             s per core (points as with the store: {same})",
            loops.runs,
            cold / single,
            20.0 * cold / single,
            per_core(&loops, cold)
        );
    }
    {
        let single = time(&mut || {
            black_box(single_run());
        });
        disk(Some(&dir));
        let mut loops = Loops { runs: 0, simulated_s: 0.0 };
        let warm = time(&mut || loops = map_21(&motor, true).1);
        disk(None);
        eprintln!(
            "single run {single:.3} s; 21 x 21 closed-loop map, warm profile cache {warm:.3} s ({} closed loops, \
             {cores} cores): {:.1} single runs; {:.2} simulated s per wall s per core",
            loops.runs,
            warm / single,
            per_core(&loops, warm)
        );
        let mut points = Vec::new();
        let text = time(&mut || (points, loops) = map_21(&motor, false));
        eprintln!(
            "the text table's map cold ({} points designed, {} closed loops) {text:.2} s: {:.1} single runs",
            points.len(),
            loops.runs,
            text / single
        );
    }
    // CPU time, robust to the machine's other load: 20 single runs against the cold map and the
    // warm one, the map's CPU time split over the cores (what it takes on them if they split evenly).
    if let Some(c0) = cpu_s() {
        twenty();
        let single = cpu_s().unwrap_or(c0) - c0;
        let c1 = cpu_s().unwrap_or(c0);
        let (_, loops) = map_21(&motor, true);
        let cold = cpu_s().unwrap_or(c1) - c1;
        disk(Some(&dir));
        let c2 = cpu_s().unwrap_or(c1);
        let (_, _) = map_21(&motor, true);
        let warm = cpu_s().unwrap_or(c2) - c2;
        disk(None);
        eprintln!(
            "CPU time: 20 single runs {single:.2} s; 21 x 21 closed-loop map cold {cold:.2} s, {:.2} s a core on \
             {cores}: {:.2} x 20 single runs, {:.2} simulated s per CPU s; warm {warm:.2} s, {:.2} s a core: {:.2} x 20 \
             single runs",
            cold / cores as f64,
            cold / cores as f64 / single,
            loops.simulated_s / cold,
            warm / cores as f64,
            warm / cores as f64 / single
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! Issue 22's targets, side by side in one run (`cargo bench --bench speed`):
//!
//! - the 2 s paper drive (`vrd simulate examples/configs/rs1410-sliding-mode.ron --speed 3.14159
//!   --duration 2.0`), whole process (file, design, run), against `numba_drive.py` (RK4 at 1 µs,
//!   compiled with numba; found at `$NUMBA_DRIVE` or `../shared/bench/numba_drive.py`, skipped when
//!   it or numba is missing);
//! - the best loop (deadbeat, 25 kHz, `rs1410-best.ron`) for 2 s the same way;
//! - the flux-map deadbeat drive against the separable one, per phase and step (drives built once);
//! - a 21 x 21 closed-loop map of the best loop (0.05 s per point, `vrd map ... --closed-loop`)
//!   against one single run of that drive (file, design, 0.05 s).
//!
//! After criterion's figures it prints the ratios, each from pairs timed one after the other.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use vr_drive::control::design::Strategy;
use vr_drive::control::drive::{clear_profile_cache, Drive, Load, SimSummary, TorqueCommand};
use vr_drive::core::Magnetics;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn config(name: &str) -> PathBuf {
    root().join("examples/configs").join(name)
}

/// Build a drive file with the CLI's overrides; `cold` forgets every designed profile first.
fn build(name: &str, speed: Option<f64>, torque: Option<f64>, duration_s: Option<f64>, cold: bool) -> Drive<Magnetics> {
    if cold {
        clear_profile_cache();
    }
    let path = config(name);
    let mut f = vr_drive::tables::read_drive_file(&path).expect("drive file");
    if let Some(w) = speed {
        f.load = Load::ConstantSpeed { speed: w };
    }
    if let Some(t) = torque {
        f.torque_command = TorqueCommand::Constant(t);
    }
    if let Some(d) = duration_s {
        f.duration_s = d;
    }
    vr_drive::tables::build_drive(&path, f).expect("drive")
}

/// `vrd simulate NAME --speed 3.14159 --duration 2.0`, in process, designing afresh (3.14159 is the
/// speed of the command line and of the numba run, not π).
#[allow(clippy::approx_constant)]
fn whole_2s(name: &str) -> SimSummary {
    build(name, Some(3.14159), None, Some(2.0), true).run(None).expect("runs").0
}

/// Phase 0's profile at 360 samples as a NumPy `.npy` file (format 1.0, little-endian f64).
fn write_npy(path: &Path, data: &[f64]) {
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({},), }}", data.len());
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).expect("npy");
}

/// The numba loop's own timing of 2 million RK4 steps (s), or why it cannot run.
fn numba_seconds(script: &Path, npy: &Path) -> Result<f64, String> {
    let out = Command::new("python3")
        .arg(script)
        .arg(npy)
        .args(["3.14159", "2000000", "numba"])
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string());
    }
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    j["seconds"].as_f64().ok_or_else(|| "no seconds in its output".into())
}

fn numba_script() -> Option<PathBuf> {
    let p = std::env::var_os("NUMBA_DRIVE")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/bench/numba_drive.py"));
    p.exists().then_some(p)
}

/// `vrd map crates/vr-rs1410/rs1410.ron --strategy speed-scheduled --closed-loop
/// examples/configs/rs1410-best.ron --torque 20:200:21 --speed 0.5:6.5:21 --bus-voltage 300`, cold
/// (the profile cache cleared: every design made), as `vrd map` does it: the map's points designed
/// in parallel, then with `closed_loop` the closed loops at its feasible points in lanes across the
/// cores ([`vr_drive::map::closed_loops_timed`]), their throughput returned.
fn map_21(closed_loop: bool) -> (Vec<vr_drive::map::MapPoint>, Option<vr_drive::map::Throughput>) {
    let motor = vr_drive::tables::load_motor(&root().join("crates/vr-rs1410/rs1410.ron")).expect("motor");
    let torques: Vec<f64> = (0..21).map(|k| 20.0 + 9.0 * k as f64).collect();
    let speeds: Vec<f64> = (0..21).map(|k| 0.5 + 0.3 * k as f64).collect();
    clear_profile_cache();
    let points = vr_drive::map::compute(&motor, &[Strategy::SpeedScheduled], &torques, &speeds, 300.0, 360, &|_| {});
    let throughput = closed_loop.then(|| closed_loops(&points));
    (points, throughput)
}

/// The closed loops of the map at its feasible points, as `vrd map --closed-loop` runs them (once
/// per operating point, in lanes across the cores, each lane re-running one built drive), and
/// their throughput.
fn closed_loops(points: &[vr_drive::map::MapPoint]) -> vr_drive::map::Throughput {
    let path = config("rs1410-best.ron");
    let file = vr_drive::tables::read_drive_file(&path).expect("drive file");
    let ops = vr_drive::map::operating_points(points);
    vr_drive::map::closed_loops_timed(&path, &file, &ops, &|| {}).1
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("issue 22");
    g.sample_size(10);
    g.bench_function("2 s paper drive, whole process, default integration", |b| {
        b.iter(|| black_box(whole_2s("rs1410-sliding-mode.ron")))
    });
    g.bench_function("2 s best loop, whole process, default integration", |b| {
        b.iter(|| black_box(whole_2s("rs1410-best.ron")))
    });
    let npy = std::env::temp_dir().join(format!("vrd-bench-profile-{}.npy", std::process::id()));
    let profile = vr_drive::control::design::min_voltage(
        &vr_drive::rs1410::rs1410(),
        170.0,
        2.0 * std::f64::consts::PI,
        360,
        &vr_drive::control::design::SlpOptions::default(),
    )
    .expect("profile");
    write_npy(&npy, &profile.flux_wb);
    let numba = numba_script().ok_or_else(|| "numba_drive.py not found".to_string()).and_then(|s| {
        numba_seconds(&s, &npy).map(|_| s) // one run to find out whether it runs at all
    });
    match &numba {
        Ok(script) => {
            g.bench_function("numba_drive.py, 2 s paper drive, RK4 1 µs (its own timing)", |b| {
                b.iter_custom(|n| {
                    (0..n)
                        .map(|_| std::time::Duration::from_secs_f64(numba_seconds(script, &npy).unwrap_or(f64::NAN)))
                        .sum()
                })
            });
        }
        Err(e) => eprintln!("numba_drive.py skipped: {e}"),
    }
    let mut map86 = build("srm-8-6-deadbeat.ron", None, None, None, false);
    let mut sep = build("rs1410-best.ron", None, None, None, false);
    g.bench_function("0.05 s deadbeat drive, flux map 8/6, default integration", |b| {
        b.iter(|| black_box(map86.run(None).expect("runs")))
    });
    g.bench_function("0.05 s deadbeat drive, separable RS-1410, default integration", |b| {
        b.iter(|| black_box(sep.run(None).expect("runs")))
    });
    g.bench_function("single run of the best loop, 0.05 s, whole process", |b| {
        b.iter(|| black_box(build("rs1410-best.ron", None, None, None, true).run(None).expect("runs")))
    });
    // The whole map takes minutes, nearly all of it the map's own speed-scheduled designs (one a
    // point): timed once below; criterion times its closed loops.
    let (open_points, _) = map_21(false);
    g.bench_function("21 x 21 closed-loop map of the best loop: its closed loops, both cores", |b| {
        b.iter(|| black_box(closed_loops(&open_points).runs))
    });
    g.finish();

    // The ratios, from pairs timed one after the other.
    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        t.elapsed().as_secs_f64()
    };
    for pair in 0..3 {
        let ours = time(&mut || {
            black_box(whole_2s("rs1410-sliding-mode.ron"));
        });
        let best = time(&mut || {
            black_box(whole_2s("rs1410-best.ron"));
        });
        match &numba {
            Ok(script) => match numba_seconds(script, &npy) {
                Ok(nb) => eprintln!(
                    "pair {pair}: paper drive 2 s whole process {ours:.3} s, best loop {best:.3} s, numba {nb:.3} s: \
                     {:.1}x and {:.1}x numba",
                    nb / ours,
                    nb / best
                ),
                Err(e) => eprintln!("pair {pair}: numba failed: {e}"),
            },
            Err(_) => eprintln!("pair {pair}: paper drive 2 s whole process {ours:.3} s, best loop {best:.3} s"),
        }
        // Each drive's fastest of five runs, the two alternating: one 0.05 s run (10 ms) is often
        // preempted on a loaded machine, and the minimum is the run that was not.
        let per = |s: &SimSummary, p: usize| s.seconds / (s.steps as f64 * p as f64);
        let (p86, psep) = (map86.plant.n_phases(), sep.plant.n_phases());
        let (mut t86, mut tsep) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            t86 = t86.min(per(&map86.run(None).expect("runs").0, p86));
            tsep = tsep.min(per(&sep.run(None).expect("runs").0, psep));
        }
        eprintln!(
            "pair {pair}: per phase and step (fastest of 5 runs each): flux map {:.1} ns, separable {:.1} ns: {:.2}x",
            1e9 * t86,
            1e9 * tsep,
            t86 / tsep
        );
        let single = time(&mut || {
            black_box(build("rs1410-best.ron", None, None, None, true).run(None).expect("runs"));
        });
        let t = closed_loops(&open_points);
        let rate = t.simulated_s_per_wall_s_per_core.unwrap_or(0.0);
        eprintln!(
            "pair {pair}: the 21 x 21 map's {} closed loops {:.3} s, single run {single:.3} s: {:.1} single runs; \
             {rate:.2} simulated s per wall s per core on {} cores",
            t.runs,
            t.wall_s,
            t.wall_s / single,
            t.lanes
        );
        if pair == 0 {
            let mut ran = 0;
            let whole = time(&mut || ran = map_21(true).1.map_or(0, |t| t.runs));
            eprintln!(
                "pair {pair}: the whole 21 x 21 closed-loop map, cold {whole:.1} s ({ran} closed loops): {:.1} single runs",
                whole / single
            );
        }
    }
    let _ = std::fs::remove_file(&npy);
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! Speed side by side (issue 19): the Rust min-voltage design against a SciPy/HiGHS sequential LP
//! on the same problem, and the voltage-limited designs on the shipped 4-phase flux map.
//!
//! `cargo bench --bench versus_scipy`
//!
//! 1. RS-1410 at 170 N·m, 2π rad/s, 360 samples: the problem (h at every sample, flux limit,
//!    torque, samples, phases, period, speed) is written as JSON to `CARGO_TARGET_TMPDIR`; the Rust
//!    `min_voltage` is timed by criterion; then, if `python3 -c "import scipy"` works,
//!    `benches/scipy/min_voltage_slp.py` solves the same JSON several times and one line compares
//!    the seconds and the optimal peak voltages. Without scipy that half is skipped (with how to
//!    install it), never failed.
//! 2. `examples/motors/srm-8-6.ron` (4 phases, flux map) at 360 samples: min-voltage,
//!    speed-scheduled (300 V bus; points where the bus is too low are skipped) and min-bus-voltage at
//!    50 % and 90 % of its largest ripple-free torque, at 7.85 and 78.54 rad/s. The target is
//!    any of these within 1 s. The group has criterion's smallest sample size (10, flat sampling) and a
//!    short measurement time: criterion warns that it cannot finish in the time and runs the 10
//!    samples anyway. Min-bus-voltage took about 40 s a design when this bench was written (10
//!    samples of 4 points: half an hour), so it is timed once per point outside criterion and listed
//!    at the end; `VERSUS_SCIPY_FULL=1 cargo bench --bench versus_scipy` puts it under criterion.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};
use vr_drive::control::design::{min_bus_voltage, min_voltage, speed_scheduled, SlpOptions};
use vr_drive::control::profile::SampledProfile;
use vr_drive::control::ControlError;
use vr_drive::core::{MagneticModel, TorqueCoefficient};

const TORQUE: f64 = 170.0;
const SPEED: f64 = 2.0 * std::f64::consts::PI;
const SAMPLES: usize = 360;
/// Processes of the SciPy script (each solves once; the median is compared).
const SCIPY_RUNS: usize = 5;

/// Largest ripple-free torque of the shipped 8/6 flux map (N·m), as `vrd info examples/motors/srm-8-6.ron`
/// prints it.
const SRM86_MAX_TORQUE: f64 = 18.172;
const SRM86_SPEEDS: [f64; 2] = [7.85, 78.54];
const SRM86_BUS_V: f64 = 300.0;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Per-iteration seconds of every criterion batch of the Rust min-voltage run.
static RUST_SECONDS: Mutex<Vec<f64>> = Mutex::new(Vec::new());

/// The optimizer's bound `max(|Phi(n+1) - Phi(n-1)|, 2 |Phi(n+1) - Phi(n)|)` (periodic).
fn peak_difference(phi: &[f64]) -> f64 {
    let n = phi.len();
    (0..n)
        .map(|k| {
            let c = (phi[(k + 1) % n] - phi[(k + n - 1) % n]).abs();
            let f = 2.0 * (phi[(k + 1) % n] - phi[k]).abs();
            c.max(f)
        })
        .fold(0.0, f64::max)
}

/// Write the RS-1410 problem for the SciPy script; returns its path.
fn write_problem() -> PathBuf {
    let motor = vr_drive::rs1410::rs1410();
    let sep = motor.magnetics().as_separable().expect("the RS-1410 is separable");
    let period = motor.period();
    let h: Vec<f64> = (0..SAMPLES).map(|n| sep.torque_coefficient(n as f64 * period / SAMPLES as f64)).collect();
    let problem = serde_json::json!({
        "motor": "RS-1410 (vr_drive::rs1410::rs1410)",
        "h": h,
        "flux_limit_wb": motor.flux_limit_wb(),
        "torque": TORQUE,
        "samples": SAMPLES,
        "phases": motor.n_phases(),
        "period": period,
        "speed": SPEED,
    });
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("versus_scipy_rs1410.json");
    std::fs::write(&path, problem.to_string()).expect("write the problem JSON");
    path
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One SciPy run: (seconds, peak voltage, E, LPs).
fn scipy_once(script: &Path, problem: &Path) -> Result<(f64, f64, f64, u64), String> {
    let out = Command::new("python3").arg(script).arg(problem).output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    let num = |k: &str| v[k].as_f64().ok_or_else(|| format!("no {k} in {v}"));
    if v["converged"].as_bool() != Some(true) {
        return Err(format!("the SciPy SLP did not converge: {v}"));
    }
    Ok((num("seconds")?, num("peak_voltage_v")?, num("e")?, v["lps"].as_u64().unwrap_or(0)))
}

fn versus_scipy(c: &mut Criterion) {
    let problem = write_problem();
    let motor = vr_drive::rs1410::rs1410();
    let rust = min_voltage(&motor, TORQUE, SPEED, SAMPLES, &SlpOptions::default()).expect("Rust min-voltage");
    let mut g = c.benchmark_group("versus-scipy");
    g.sample_size(10).sampling_mode(SamplingMode::Flat);
    g.bench_function("rust min-voltage, RS-1410, 170 N·m, 360 samples", |b| {
        b.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                std::hint::black_box(min_voltage(&motor, TORQUE, SPEED, SAMPLES, &SlpOptions::default()).ok());
            }
            let d = t.elapsed();
            RUST_SECONDS.lock().expect("lock").push(d.as_secs_f64() / iters as f64);
            d
        })
    });
    g.finish();

    let mut rust_s = std::mem::take(&mut *RUST_SECONDS.lock().expect("lock"));
    // Criterion's test mode (`cargo test --benches`) and a filter that leaves the Rust run out: no comparison.
    if rust_s.is_empty() || !bench_mode() {
        return;
    }
    let rust_t = median(&mut rust_s);
    let rust_v = rust.peak_slope() * SPEED;
    let rust_e = peak_difference(&rust.flux_wb);
    println!("\nRust min-voltage: median {rust_t:.4} s, peak {rust_v:.3} V at {SPEED:.4} rad/s (E {rust_e:.6e} Wb)");

    let scipy_ok =
        Command::new("python3").args(["-c", "import scipy, numpy"]).output().is_ok_and(|o| o.status.success());
    if !scipy_ok {
        println!(
            "SciPy baseline skipped: `python3 -c \"import scipy, numpy\"` fails. Install them with \
             `pip install scipy numpy` and run `cargo bench --bench versus_scipy` again."
        );
        return;
    }
    let script = root().join("benches/scipy/min_voltage_slp.py");
    let mut runs = Vec::new();
    for _ in 0..SCIPY_RUNS {
        match scipy_once(&script, &problem) {
            Ok(r) => runs.push(r),
            Err(e) => {
                println!("SciPy baseline failed (not a bench failure): {e}");
                return;
            }
        }
    }
    let mut secs: Vec<f64> = runs.iter().map(|r| r.0).collect();
    let scipy_t = median(&mut secs);
    let (_, scipy_v, scipy_e, lps) = runs[0];
    let diff = (rust_v - scipy_v) / scipy_v;
    println!(
        "SciPy/HiGHS SLP:  median {scipy_t:.4} s of {SCIPY_RUNS} runs (fastest {:.4} s), {lps} LPs, peak {scipy_v:.3} V \
         (E {scipy_e:.6e} Wb)",
        secs[0]
    );
    println!(
        "side by side: Rust {rust_t:.4} s | SciPy {scipy_t:.4} s | SciPy/Rust {:.2}x | peak Rust {rust_v:.3} V, SciPy \
         {scipy_v:.3} V, difference {:+.3} % {}\n",
        scipy_t / rust_t,
        100.0 * diff,
        if diff.abs() <= 0.005 { "(agree within 0.5 %)" } else { "(DISAGREE by more than 0.5 %)" }
    );
}

/// One design of the flux-map bench, or why the point is skipped.
fn check(what: &str, r: vr_drive::control::Result<SampledProfile>) -> bool {
    match r {
        Ok(_) => true,
        Err(e @ ControlError::BusTooLow { .. }) => {
            println!("{what}: skipped ({e})");
            false
        }
        Err(e) => panic!("{what}: {e}"),
    }
}

/// Whether criterion runs benchmark `id` (no filter on the command line, or one it contains; a
/// substring stands in for criterion's regex): the work done outside criterion follows the filter.
fn selected(id: &str) -> bool {
    const WITH_VALUE: [&str; 12] = [
        "--save-baseline",
        "--baseline",
        "--baseline-lenient",
        "--load-baseline",
        "--measurement-time",
        "--warm-up-time",
        "--sample-size",
        "--nresamples",
        "--noise-threshold",
        "--confidence-level",
        "--significance-level",
        "--profile-time",
    ];
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut filters = Vec::new();
    let mut i = 0;
    while i < args.len() {
        if WITH_VALUE.contains(&args[i].as_str()) {
            i += 1;
        } else if !args[i].starts_with('-') {
            filters.push(args[i].as_str());
        }
        i += 1;
    }
    filters.is_empty() || filters.iter().any(|f| id.contains(f))
}

/// `cargo bench` (not criterion's test mode, `cargo test --benches`, which runs every benchmark once).
fn bench_mode() -> bool {
    std::env::args().any(|a| a == "--bench")
}

const GROUP: &str = "srm-8-6 flux map, 360 samples";

fn flux_map(c: &mut Criterion) {
    let motor = vr_drive::tables::load_motor(&root().join("examples/motors/srm-8-6.ron")).expect("srm-8-6.ron");
    let o = SlpOptions::default();
    let mut g = c.benchmark_group(GROUP);
    // Flat: every sample the same iteration count, so a 1 s design runs 10 times, not 55.
    g.sample_size(10).sampling_mode(SamplingMode::Flat);
    g.measurement_time(Duration::from_secs(2));
    g.warm_up_time(Duration::from_millis(1));
    let full = std::env::var_os("VERSUS_SCIPY_FULL").is_some();
    let mut one_shots = Vec::new();
    for share in [0.5, 0.9] {
        let t = share * SRM86_MAX_TORQUE;
        let pct = format!("{:.0}% torque", 100.0 * share);
        // The speed only scales min-voltage's reported voltage: one speed is enough.
        g.bench_with_input(BenchmarkId::new("min-voltage", &pct), &t, |b, &t| {
            b.iter(|| min_voltage(&motor, t, SRM86_SPEEDS[0], SAMPLES, &o))
        });
        for w in SRM86_SPEEDS {
            let id = format!("{pct}, {w} rad/s");
            let name = format!("speed-scheduled {SRM86_BUS_V} V");
            if selected(&format!("{GROUP}/{name}/{id}"))
                && check(&format!("{name}, {id}"), speed_scheduled(&motor, t, w, SRM86_BUS_V, SAMPLES, &o))
            {
                g.bench_with_input(BenchmarkId::new(&name, &id), &(t, w), |b, &(t, w)| {
                    b.iter(|| speed_scheduled(&motor, t, w, SRM86_BUS_V, SAMPLES, &o))
                });
            }
            // About 40 s a design when this was written: 10 criterion samples of the four points
            // would take half an hour. One timed design each instead, unless VERSUS_SCIPY_FULL is set.
            if full {
                g.bench_with_input(BenchmarkId::new("min-bus-voltage", &id), &(t, w), |b, &(t, w)| {
                    b.iter(|| min_bus_voltage(&motor, t, w, SAMPLES, &o))
                });
            } else if bench_mode() && selected(&format!("{GROUP}/min-bus-voltage/{id}")) {
                let start = Instant::now();
                let r = min_bus_voltage(&motor, t, w, SAMPLES, &o);
                let s = start.elapsed().as_secs_f64();
                let v = match &r {
                    Ok(p) => format!("{:.2} V bus", p.metrics(&motor, w).peak_bus_voltage_v.unwrap_or(f64::INFINITY)),
                    Err(e) => format!("error: {e}"),
                };
                println!("{GROUP}/min-bus-voltage/{id}: one design {s:.2} s ({v})");
                one_shots.push((id, s, v));
            }
        }
    }
    g.finish();
    if !one_shots.is_empty() {
        println!("\nmin-bus-voltage on {GROUP}, one timed design each (target: within 1 s; VERSUS_SCIPY_FULL=1 for criterion):");
        for (id, s, v) in one_shots {
            println!("  {id}: {s:.2} s ({v})");
        }
    }
}

criterion_group!(benches, versus_scipy, flux_map);
criterion_main!(benches);

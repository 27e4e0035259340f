//! Profile optimizer benchmarks: the RS-1410 at 170 N·m, and the voltage-limited designs on 4-phase
//! flux maps at 360 samples (issue 19's "within 1 s"): the shipped 8/6 and its quirky noisy-current
//! table, at half and nine tenths of each one's largest ripple-free torque, 78.54 rad/s (its rated
//! 750 rpm), 298 V bus.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use vr_drive::control::design::{min_bus_voltage, min_copper, min_voltage, speed_scheduled, SlpOptions};

fn profiles(c: &mut Criterion) {
    let motor = vr_drive::rs1410::rs1410();
    let mut g = c.benchmark_group("min-copper");
    for n in [180, 360, 720, 1440, 3600] {
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| b.iter(|| min_copper(&motor, 170.0, n)));
    }
    g.finish();
    let mut g = c.benchmark_group("min-voltage");
    g.sample_size(10);
    for n in [180, 360, 720, 1440] {
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| min_voltage(&motor, 170.0, 2.0 * std::f64::consts::PI, n, &SlpOptions::default()))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("speed-scheduled at pi rad/s, 300 V");
    g.sample_size(10);
    for n in [180, 360, 720] {
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| speed_scheduled(&motor, 170.0, std::f64::consts::PI, 300.0, n, &SlpOptions::default()))
        });
    }
    g.finish();
}

fn flux_maps(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let options = SlpOptions::default();
    let (speed, bus) = (78.54, 298.0);
    for file in ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-8-6-noisy-current.ron"] {
        let motor = match vr_drive::tables::load_motor(&root.join(file)) {
            Ok(m) => m,
            Err(e) => panic!("{file}: {e}"),
        };
        let name = file.rsplit('/').next().unwrap_or(file).trim_end_matches(".ron");
        let top = motor.max_ripple_free_torque();
        let mut g = c.benchmark_group(format!("{name}, 360 samples, {speed} rad/s, {bus} V"));
        g.sample_size(10);
        for fraction in [0.5, 0.9] {
            let t = fraction * top;
            let at = format!("{:.0} %", 100.0 * fraction);
            g.bench_function(BenchmarkId::new("min-voltage", &at), |b| {
                b.iter(|| min_voltage(&motor, t, speed, 360, &options))
            });
            g.bench_function(BenchmarkId::new("min-bus-voltage", &at), |b| {
                b.iter(|| min_bus_voltage(&motor, t, speed, 360, &options))
            });
            g.bench_function(BenchmarkId::new("speed-scheduled", &at), |b| {
                b.iter(|| speed_scheduled(&motor, t, speed, bus, 360, &options))
            });
        }
        g.finish();
    }
}

criterion_group!(benches, profiles, flux_maps);
criterion_main!(benches);

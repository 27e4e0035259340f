//! Profile optimizer benchmarks on the RS-1410 at 170 N·m.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use vr_drive::control::design::{min_copper, min_voltage, speed_scheduled, SlpOptions};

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

criterion_group!(benches, profiles);
criterion_main!(benches);

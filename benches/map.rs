//! A 21 x 21 operating map of the RS-1410 (minimum copper loss, 120 samples per design), both cores.

use criterion::{criterion_group, criterion_main, Criterion};
use vr_drive::control::design::Strategy;

fn bench(c: &mut Criterion) {
    let motor = vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON).expect("motor");
    let torques: Vec<f64> = (0..21).map(|k| 10.0 + 9.0 * k as f64).collect();
    let speeds: Vec<f64> = (0..21).map(|k| 0.4 * k as f64).collect();
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.bench_function("21 x 21 map, min-copper, 120 samples", |b| {
        b.iter(|| vr_drive::map::compute(&motor, &[Strategy::MinCopper], &torques, &speeds, 300.0, 120, &|_| {}))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

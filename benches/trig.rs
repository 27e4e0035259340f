//! sin_cos: libm against the table-and-Taylor version the model uses.
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut x = 0.3f64;
    c.bench_function("libm sin_cos", |b| {
        b.iter(|| {
            x += 1e-3;
            black_box(black_box(x).sin_cos())
        })
    });
    c.bench_function("fast_sin_cos", |b| {
        b.iter(|| {
            x += 1e-3;
            black_box(vr_drive::core::fast_sin_cos(black_box(x)))
        })
    });
}
criterion_group!(benches, bench);
criterion_main!(benches);

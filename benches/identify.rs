//! Identification of a campaign shaped like the shared one (24 positions x 1500 samples, 192 torque
//! samples), made by the virtual test bench from the RS-1410 reference motor.

use criterion::{criterion_group, criterion_main, Criterion};
use vr_drive::core::identify::{campaign, identify, CampaignOptions, IdentifyOptions, Method};

fn bench(c: &mut Criterion) {
    let motor = vr_drive::rs1410::rs1410();
    let (flux, torque) =
        campaign(motor.magnetics(), motor.period(), 1.5, &CampaignOptions::default()).expect("campaign");
    for (name, method) in
        [("identify method B, 36000 samples", Method::B), ("identify method A, 36000 samples", Method::A)]
    {
        let o = IdentifyOptions { method, k: 150.0, resistance_ohm: 1.5, harmonics: None, poly: None };
        c.bench_function(name, |b| b.iter(|| identify(&flux, &torque, &o).expect("identifies")));
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);

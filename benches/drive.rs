//! Drive benchmarks: one controller step (profile lookup, (11a), sliding-mode decision, 3 phases) and
//! 2 s of the paper's sliding-mode drive (2 million RK4 steps at 1 µs, no trace).

use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use vr_drive::control::design::{min_voltage, SlpOptions};
use vr_drive::control::drive::{
    Bridge, DriveBuilder, InnerLoop, Integration, Inverter, Load, LoopInput, PhaseCommand, SlidingModeCurrent,
    TorqueCommand,
};
use vr_drive::control::{current_set_points, FeedforwardStrategy, ProfileTable, TableFeedforward};

fn bench(c: &mut Criterion) {
    let motor = vr_drive::rs1410::rs1410();
    let profile = min_voltage(&motor, 170.0, 2.0 * PI, 360, &SlpOptions::default()).expect("profile");
    let ff = TableFeedforward::new("min-voltage", ProfileTable::new(profile).expect("table"));
    let mut sm = SlidingModeCurrent::new(50_000.0);
    let (mut flux, mut iref, mut cmds) = ([0.0; 3], [0.0; 3], [PhaseCommand::Level(0.0); 3]);
    let measured = [3.0, 4.0, 10.0];
    let mut x = 0.0;
    c.bench_function("controller step: lookup + (11a) + sliding mode, 3 phases", |b| {
        b.iter(|| {
            x += 6.0e-5;
            ff.flux_set_points(black_box(150.0), x, PI, &mut flux);
            current_set_points(&motor, x, &flux, &mut iref);
            let u = LoopInput {
                estimate: &motor,
                t: 0.0,
                x,
                speed: PI,
                current_a: &measured,
                delayed: false,
                pending_v: &[0.0; 3],
                flux_ref_after_next: &flux,
                flux_ref: &flux,
                flux_ref_next: &flux,
                current_ref: &iref,
                applied_v: &[0.0; 3],
                bus_voltage_v: 300.0,
            };
            sm.step(&u, &mut cmds);
            black_box(&cmds);
        })
    });
    let mut g = c.benchmark_group("drive");
    g.sample_size(10);
    let table = ff.table().clone();
    g.bench_function("2 s sliding-mode drive, RK4 1 µs, no trace", |b| {
        b.iter(|| {
            let profile = table.profile().clone();
            let mut d = DriveBuilder::new(motor.clone())
                .feedforward(Box::new(TableFeedforward::new("min-voltage", ProfileTable::new(profile).expect("table"))))
                .inner_loop(Box::new(SlidingModeCurrent::new(50_000.0)))
                .inverter(Inverter { bus_voltage_v: 300.0, bridge: Bridge::AsymmetricHalfBridge })
                .load(Load::ConstantSpeed { speed: PI })
                .torque_command(TorqueCommand::Constant(170.0))
                .duration_s(2.0)
                .integration(Integration::Rk4)
                .build()
                .expect("drive");
            black_box(d.run(None).expect("runs"))
        })
    });
    // The drive step on a flux map against the separable model: the shipped deadbeat drives (flux map:
    // 8/6, 4 phases, 20 kHz; separable: RS-1410, 3 phases, 25 kHz), 1 µs steps, 0.05 s each.
    let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs");
    for (name, file) in [("flux map 8/6", "srm-8-6-deadbeat.ron"), ("separable RS-1410", "rs1410-best.ron")] {
        let text = std::fs::read_to_string(configs.join(file)).expect("config");
        let mut df = vr_drive::control::drive::parse_drive_file(&text).expect("drive file");
        // What this benchmark measured before the default integration came in (issue 22).
        df.integration = Integration::Rk4;
        // Built once (the flux map's design is not what is measured); each run starts afresh from the
        // start position.
        let mut d = df
            .into_drive(|src| match src {
                vr_drive::control::drive::MotorSource::File(f) => {
                    Ok(vr_drive::tables::load_motor(&configs.join(f)).expect("motor"))
                }
                _ => Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON).expect("motor")),
            })
            .expect("drive");
        g.bench_function(format!("0.05 s deadbeat drive, {name}, RK4 1 µs"), |b| {
            b.iter(|| black_box(d.run(None).expect("runs")))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

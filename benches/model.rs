//! Model benchmarks: one RK4 step of the three-phase RS-1410 (generic, and the constant-speed path
//! of the drive), and one evaluation of its phases.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use vr_drive::core::{ConstantSpeedRk4, Kernel, MagneticModel, MotorOde, Rk4};

fn rk4_step(c: &mut Criterion) {
    let motor = vr_drive::rs1410::rs1410();
    let mut ode = MotorOde::new(&motor);
    ode.voltages_v.copy_from_slice(&[120.0, -80.0, 40.0]);
    let mut rk = Rk4::new(5);
    let mut y = [0.4, 0.2, 0.6, 3.0, 0.01];
    c.bench_function("rk4 step, RS-1410 (3 phases)", |b| {
        b.iter(|| {
            rk.step(black_box(&ode), 0.0, &mut y, 1e-6);
            // Keep the state bounded so every iteration does the same work.
            y[0] = y[0].clamp(-0.8, 0.8);
        })
    });
    // The drive's path at constant speed: currents and torque at the step's start, then one step.
    let sep = motor.magnetics().clone();
    let mut fast = ConstantSpeedRk4::new(&sep, motor.layout(), 1.5, 0.01, 3.0, 1e-6).expect("separable");
    let mut flux = [0.4, 0.2, 0.6];
    let mut cur = [0.0; 3];
    c.bench_function("constant-speed rk4 step with currents and torque, RS-1410 (3 phases)", |b| {
        b.iter(|| {
            let t = fast.currents_and_torque(&flux, &mut cur);
            fast.step(&mut flux, black_box(&[120.0, -80.0, 40.0]), &cur);
            flux[0] = flux[0].clamp(-0.8, 0.8);
            black_box(t)
        })
    });
    let mut i = [0.0; 3];
    c.bench_function("currents and torque, RS-1410 (3 phases)", |b| {
        b.iter(|| black_box(motor.currents_and_torque(black_box(0.0123), black_box(&[0.4, 0.2, 0.6]), &mut i)))
    });
}

/// The flux-map 8/6 against the separable RS-1410: one all-phase evaluation, one generic RK4 step
/// (what the drive does per step for a model without a constant-speed fast path), the drive's
/// constant-speed substep, and the flux at given currents (the deadbeat observer's).
fn tabulated(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let srm = vr_drive::tables::load_motor(&dir.join("srm-8-6.ron")).expect("srm-8-6.ron");
    let mut i = [0.0; 4];
    c.bench_function("currents and torque, 8/6 flux map (4 phases)", |b| {
        b.iter(|| black_box(srm.currents_and_torque(black_box(0.0123), black_box(&[0.4, 0.2, 0.05, 0.3]), &mut i)))
    });
    let mut ode = MotorOde::new(&srm);
    ode.voltages_v.copy_from_slice(&[120.0, -80.0, 40.0, 10.0]);
    let mut rk = Rk4::new(6);
    let mut y = [0.4, 0.2, 0.05, 0.3, 3.0, 0.01];
    c.bench_function("rk4 step, 8/6 flux map (4 phases)", |b| {
        b.iter(|| {
            rk.step(black_box(&ode), 0.0, &mut y, 1e-6);
            y[0] = y[0].clamp(-0.45, 0.45);
        })
    });
    // The drive's path at constant speed (what a flux-map drive does per integration step): the
    // currents and torque at the step's start, the voltages, and the RK4 step, with the stepper's
    // kept evaluations; the voltages switch sign every 2000 steps so the fluxes sweep the table.
    let tab = srm.magnetics().as_tabulated().expect("a flux map");
    let mut fast =
        vr_drive::core::tabulated::ConstantSpeedTabulated::new(tab, srm.layout(), srm.resistance_ohm(), 0.01, 30.0);
    let (mut flux, mut cur, mut applied) = ([0.1, 0.3, 0.05, 0.2], [0.0; 4], [0.0; 4]);
    let mut k = 0u32;
    c.bench_function("constant-speed rk4 substep with currents and torque, 8/6 flux map (4 phases)", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let v = if k / 2000 % 2 == 0 { 300.0 } else { -300.0 };
            let t = fast.substep(&mut flux, |j, _| if j % 2 == 0 { v } else { -v }, 1e-6, &mut cur, &mut applied);
            for f in flux.iter_mut() {
                *f = f.clamp(0.0, 0.55);
            }
            black_box(t)
        })
    });
    c.bench_function("flux at current, 8/6 flux map (4 phases)", |b| {
        b.iter(|| {
            let x = black_box(0.0123);
            black_box([2.0, 7.5, 13.0, 19.5].map(|i| srm.magnetics().flux_at_current(x, i)))
        })
    });
}

criterion_group!(benches, rk4_step, tabulated);
criterion_main!(benches);

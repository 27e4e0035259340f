//! Physics of the motor model: energy balance, torque from energy, periodicity, symmetry, integrators.

use proptest::prelude::*;
use vr_drive::core::conformance::{self, ConformanceOptions};
use vr_drive::core::{
    AdaptiveOptions, DormandPrince, MagneticModel, Magnetics, Motor, MotorOde, OdeSystem, Rk4, SeparableModel,
};

use crate::{motors, SplitMix};

/// The motor ODE with three more states: ∫Σ v i, ∫Σ r i², ∫D ω².
struct WithEnergy<'a>(MotorOde<'a, Magnetics>);

impl OdeSystem for WithEnergy<'_> {
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) {
        let m = self.0.motor;
        let p = m.n_phases();
        self.0.rhs(t, &y[..p + 2], &mut dy[..p + 2]);
        let mut i = vec![0.0; p];
        m.currents_and_torque(y[p + 1], &y[..p], &mut i);
        dy[p + 2] = i.iter().zip(&self.0.voltages_v).map(|(i, v)| v * i).sum();
        dy[p + 3] = i.iter().map(|i| m.resistance_ohm() * i * i).sum();
        dy[p + 4] = m.mechanics().damping * y[p] * y[p];
    }
}

/// Run `steps` RK4 steps of 1 µs with voltages redrawn every 20 µs in ±`v_max`; return
/// (residual, ∫|Σ v i|).
fn energy_residual(motor: &Motor<Magnetics>, v_max: f64, steps: usize, seed: u64) -> (f64, f64) {
    let p = motor.n_phases();
    let mut sys = WithEnergy(MotorOde::new(motor));
    let mut y = vec![0.0; p + 5];
    y[p] = 0.3 * motor.period() * 10.0; // some initial speed: a tenth of a step per 0.1 s... free rotor
    y[p + 1] = 0.123 * motor.period();
    let w0 = motor.magnetic_energy(y[p + 1], &y[..p]);
    let k0 = motor.kinetic_energy(y[p]);
    let mut rng = SplitMix(seed);
    let mut rk = Rk4::new(p + 5);
    let h = 1e-6;
    let mut abs_in = 0.0;
    for k in 0..steps {
        if k % 20 == 0 {
            for v in sys.0.voltages_v.iter_mut() {
                *v = v_max * (2.0 * rng.next_f64() - 1.0);
            }
        }
        let before = y[p + 2];
        rk.step(&sys, k as f64 * h, &mut y, h);
        abs_in += (y[p + 2] - before).abs();
    }
    let w1 = motor.magnetic_energy(y[p + 1], &y[..p]);
    let k1 = motor.kinetic_energy(y[p]);
    let residual = y[p + 2] - (y[p + 3] + (w1 - w0) + (k1 - k0) + y[p + 4]);
    (residual.abs(), abs_in)
}

#[test]
fn energy_balance_over_rk4_run_with_free_rotor() {
    for (motor, v_max) in motors().iter().zip([200.0, 60.0]) {
        let (res, scale) = energy_residual(motor, v_max, 40_000, 7);
        assert!(scale > 0.05, "{}: the run must move energy ({scale} J)", motor.name());
        eprintln!("{}: energy residual {res:.3e} J of {scale:.3e} J ({:.2e})", motor.name(), res / scale);
        assert!(res <= 1e-6 * scale, "{}: residual {res:.3e} J of {scale:.3e} J", motor.name());
    }
}

#[test]
fn rk4_converges_at_fourth_order_on_the_motor() {
    for motor in motors() {
        let p = motor.n_phases();
        let mut ode = MotorOde::new(&motor);
        for (j, v) in ode.voltages_v.iter_mut().enumerate() {
            *v = 30.0 + 20.0 * j as f64;
        }
        let run = |n: usize| {
            let mut y = vec![0.0; p + 2];
            y[p + 1] = 0.2 * motor.period();
            let t_end = 0.01;
            Rk4::new(p + 2).integrate(&ode, 0.0, &mut y, t_end / n as f64, n);
            y
        };
        let reference = run(1 << 14);
        let err = |n| {
            let y = run(n);
            y.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
        };
        let (e1, e2) = (err(64), err(128));
        let order = (e1 / e2).log2();
        assert!((3.6..4.4).contains(&order), "{}: order {order} ({e1:.3e}, {e2:.3e})", motor.name());
    }
}

#[test]
fn adaptive_integrator_meets_its_tolerance_on_the_motor() {
    for motor in motors() {
        let p = motor.n_phases();
        let mut ode = MotorOde::new(&motor);
        ode.voltages_v[0] = 25.0;
        ode.voltages_v[1] = -10.0;
        let mut y0 = vec![0.0; p + 2];
        y0[p + 1] = 0.3 * motor.period();
        let mut reference = y0.clone();
        Rk4::new(p + 2).integrate(&ode, 0.0, &mut reference, 1e-6, 20_000);
        for rtol in [1e-5, 1e-8] {
            let mut y = y0.clone();
            let mut dp = DormandPrince::new(p + 2, AdaptiveOptions { rtol, atol: 1e-12, ..Default::default() });
            dp.integrate(&ode, 0.0, &mut y, 0.02).expect("integrates");
            for (a, b) in y.iter().zip(&reference) {
                assert!((a - b).abs() <= 100.0 * rtol * b.abs().max(1e-3), "{}: rtol {rtol}: {a} vs {b}", motor.name());
            }
        }
    }
}

#[test]
fn conformance_kit_passes_on_both_motors() {
    for motor in motors() {
        let r = conformance::check(
            motor.magnetics(),
            motor.period(),
            motor.flux_limit_wb(),
            &ConformanceOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", motor.name()));
        assert!(r.min_dcurrent_dflux > 0.0);
    }
}

/// A deliberately broken model: one of each defect, switched on by `defect`.
struct Broken {
    inner: SeparableModel,
    defect: u8,
}
impl MagneticModel for Broken {
    fn current(&self, x: f64, phi: f64) -> f64 {
        let i = self.inner.current(x, phi);
        match self.defect {
            2 => i + 0.3 * x,                // not periodic
            3 => i - 20.0 * phi * phi.abs(), // folds back at high flux
            _ => i,
        }
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        let d = self.inner.dcurrent_dflux(x, phi);
        match self.defect {
            1 => 1.05 * d, // wrong derivative
            3 => d - 40.0 * phi.abs(),
            _ => d,
        }
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        match self.defect {
            0 => -self.inner.torque(x, phi),            // wrong sign
            2 => self.inner.torque(x, phi) - 0.3 * phi, // -d/dx of the energy's 0.3 x phi
            _ => self.inner.torque(x, phi),
        }
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        let w = self.inner.energy(x, phi);
        match self.defect {
            2 => w + 0.3 * x * phi, // the integral of the current's 0.3 x: consistent, only not periodic
            3 => w - 20.0 / 3.0 * phi.abs().powi(3),
            _ => w,
        }
    }
}

#[test]
fn conformance_kit_fails_on_broken_models() {
    let motor = vr_drive::rs1410::rs1410();
    let expected = [
        "torque = -dW/dx at constant flux",
        "dcurrent_dflux = di/dPhi",
        "periodic over one step",
        "current strictly increasing in flux",
    ];
    for (defect, check) in expected.iter().enumerate() {
        let broken = Broken { inner: motor.magnetics().clone(), defect: defect as u8 };
        let e = conformance::check(&broken, motor.period(), motor.flux_limit_wb(), &ConformanceOptions::default())
            .expect_err("a broken model must fail");
        assert_eq!(e.check, *check, "defect {defect}: {e}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn torque_is_minus_energy_derivative(u in 0.0..1.0f64, f in -1.0..1.0f64, which in 0usize..2) {
        let motor = &motors()[which];
        let m = motor.magnetics();
        let (x, phi) = (u * motor.period(), f * motor.flux_limit_wb());
        let dx = 1e-6 * motor.period();
        let dw = (m.energy(x + dx, phi) - m.energy(x - dx, phi)) / (2.0 * dx);
        let scale = motor.peak_torque_coefficient() * motor.flux_limit_wb().powi(2);
        prop_assert!((m.torque(x, phi) + dw).abs() <= 1e-6 * scale);
        // And the co-energy route at constant current: T = +dW'/dx.
        let i = m.current(x, phi);
        let co = |x: f64| m.coenergy(x, m.flux_at_current(x, i));
        let dco = (co(x + dx) - co(x - dx)) / (2.0 * dx);
        prop_assert!((m.torque(x, phi) - dco).abs() <= 1e-5 * scale);
    }

    #[test]
    fn periodic_over_one_step(u in -3.0..3.0f64, f in -1.0..1.0f64, which in 0usize..2) {
        let motor = &motors()[which];
        let m = motor.magnetics();
        let (x, phi) = (u * motor.period(), f * motor.flux_limit_wb());
        let t = motor.period();
        prop_assert!((m.current(x + t, phi) - m.current(x, phi)).abs() <= 1e-9 * (1.0 + m.current(x, phi).abs()));
        prop_assert!((m.torque(x + t, phi) - m.torque(x, phi)).abs() <= 1e-9 * (1.0 + m.torque(x, phi).abs()));
    }

    #[test]
    fn phase_symmetry(u in 0.0..1.0f64, a in -1.0..1.0f64, b in -1.0..1.0f64, c in -1.0..1.0f64, which in 0usize..2) {
        let motor = &motors()[which];
        let lim = motor.flux_limit_wb();
        let x = u * motor.period();
        let shift = motor.period() / 3.0;
        let flux = [a * lim, b * lim, c * lim];
        // Shifting the rotor by one phase shift is relabelling the phases.
        let rotated = [c * lim, a * lim, b * lim];
        let t1 = motor.torque(x + shift, &flux);
        let t2 = motor.torque(x, &rotated);
        let scale = motor.peak_torque_coefficient() * lim * lim;
        prop_assert!((t1 - t2).abs() <= 1e-9 * scale);
        // Mirror symmetry of the cosine series: torque is odd about alignment, current even.
        let m = motor.magnetics();
        prop_assert!((m.torque(-x, a * lim) + m.torque(x, a * lim)).abs() <= 1e-9 * scale);
        prop_assert!((m.current(-x, a * lim) - m.current(x, a * lim)).abs() <= 1e-9 * (1.0 + m.current(x, a * lim).abs()));
        // Odd in flux: current reverses with flux, torque does not.
        prop_assert!((m.current(x, -a * lim) + m.current(x, a * lim)).abs() <= 1e-12 * (1.0 + m.current(x, a * lim).abs()));
        prop_assert!((m.torque(x, -a * lim) - m.torque(x, a * lim)).abs() <= 1e-12 * scale);
    }

    #[test]
    fn fast_all_phase_path_matches_per_phase(u in -2.0..2.0f64, a in -1.0..1.0f64, b in -1.0..1.0f64, c in -1.0..1.0f64, which in 0usize..2) {
        let motor = &motors()[which];
        let lim = motor.flux_limit_wb();
        let x = u * motor.period();
        let flux = [a * lim, b * lim, c * lim];
        let mut i = [0.0; 3];
        let t = motor.currents_and_torque(x, &flux, &mut i);
        for j in 0..3 {
            let slow = motor.magnetics().current(motor.phase_position(x, j), flux[j]);
            prop_assert!((i[j] - slow).abs() <= 1e-9 * (1.0 + slow.abs()));
        }
        prop_assert!((t - motor.torque(x, &flux)).abs() <= 1e-8 * (1.0 + t.abs()));
        // The currents-only path gives the same currents.
        let mut only = [0.0; 3];
        motor.currents(x, &flux, &mut only);
        for j in 0..3 {
            prop_assert!((only[j] - i[j]).abs() <= 1e-12 * (1.0 + i[j].abs()));
        }
    }
}

#[test]
fn monotonicity_is_proved_not_sampled() {
    // A 96th harmonic of 20 A/Wb makes the incremental reluctance negative between the points of
    // any fixed 96-position grid: the bound sees it; the RS-1410 itself passes.
    let motor = |cos: Vec<f64>| {
        let list = cos.iter().map(|c| format!("{c:?}")).collect::<Vec<_>>().join(", ");
        vr_drive::core::file::parse_motor(&format!(
            "Motor(name: \"m\", geometry: Rotating(teeth: 150, phases: 3), resistance_ohm: 1.5, \
             magnetics: Separable(iron: Polynomial([9.0, 0.0, 3.0, 0.0, 10.0]), airgap: Fourier(r0: 0.0, cos: [{list}])), \
             flux_limit_wb: 0.85, mechanics: Rotor(inertia_kg_m2: 0.05, damping_nm_s_per_rad: 0.02))"
        ))
    };
    assert!(motor(vec![-6.0, 0.9, -0.2]).is_ok());
    let mut cos = vec![0.0; 96];
    cos[..3].copy_from_slice(&[-6.0, 0.9, -0.2]);
    cos[95] = 20.0;
    let e = motor(cos.clone()).unwrap_err().to_string();
    assert!(e.contains("increasing") || e.contains("monoton"), "{e}");
    // R >= -(6 + 0.9 + 0.2 + 1.5) = -8.6 > -F_1: monotone, accepted.
    cos[95] = 1.5;
    assert!(motor(cos).is_ok());
}

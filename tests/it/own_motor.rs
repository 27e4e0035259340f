//! A motor of one's own (issue 20): the `psi(x, i)` adapter against an independent computation, and
//! each mistake a newcomer makes refused where it is made, with a message naming its cause.

use vr_drive::core::conformance::{self, ConformanceOptions};
use vr_drive::core::{
    FluxLinkage, FluxLinkageModel, Geometry, MagneticModel, Mechanics, Motor, MotorParams, PhaseLayout,
};

/// The 6/4 of the issue: `psi = a(x) (1 - exp(-b i)) + L_u i`, `a(x) = a0 + a1 cos(4 x)`.
#[derive(Debug, Clone, Copy)]
struct Srm64;
impl FluxLinkage for Srm64 {
    fn flux_linkage(&self, x: f64, i: f64) -> f64 {
        // -expm1 for 1 - exp: accurate to the last bit at small currents too.
        -(0.25 + 0.2 * (4.0 * x).cos()) * (-0.1 * i).exp_m1() + 0.01 * i
    }
}

const PERIOD: f64 = std::f64::consts::FRAC_PI_2;

fn model() -> FluxLinkageModel<Srm64> {
    FluxLinkageModel::new(Srm64, PERIOD, 10.0).unwrap()
}

fn params<M>(magnetics: M, teeth: u32) -> MotorParams<M> {
    MotorParams {
        name: "my 6/4".into(),
        geometry: Geometry::rotating(teeth, 3).unwrap(),
        magnetics,
        resistance_ohm: 0.5,
        flux_limit_wb: 0.6,
        mechanics: Mechanics { inertia: 0.002, damping: 0.001 },
    }
}

/// `∫_0^i psi(x, ι) dι` by composite Simpson on 20 000 intervals: independent of the adapter's
/// Gauss–Legendre rule.
fn simpson_coenergy(x: f64, i: f64) -> f64 {
    let n = 20_000;
    let h = i / n as f64;
    let s: f64 = (0..=n)
        .map(|k| {
            let w = if k == 0 || k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            w * Srm64.flux_linkage(x, k as f64 * h)
        })
        .sum();
    s * h / 3.0
}

#[test]
fn psi_adapter_matches_a_plain_quadrature_and_its_finite_difference() {
    let m = model();
    for k in 0..12 {
        let x = 0.05 + 0.13 * k as f64;
        for phi in [0.05, 0.3, 0.6] {
            let i = m.current(x, phi);
            let wc = simpson_coenergy(x, i);
            assert!((m.coenergy(x, phi) - wc).abs() < 1e-10 * wc, "x {x} phi {phi}: {} vs {wc}", m.coenergy(x, phi));
            assert!((m.energy(x, phi) - (phi * i - wc)).abs() < 1e-10 * wc, "energy at x {x} phi {phi}");
            // T = dW'/dx at constant current, by a central difference of the plain quadrature.
            let h = 1e-4;
            let t_ref = (simpson_coenergy(x + h, i) - simpson_coenergy(x - h, i)) / (2.0 * h);
            let t = m.torque(x, phi);
            assert!((t - t_ref).abs() < 1e-6 * t_ref.abs().max(1e-3), "torque at x {x} phi {phi}: {t} vs {t_ref}");
            // Odd symmetry: the energy and the torque are even in the flux.
            assert_eq!(m.torque(x, -phi), t);
            assert_eq!(m.current(x, -phi), -i);
        }
    }
}

#[test]
fn psi_inversion_is_bracketed_to_machine_precision() {
    let m = model();
    let mut worst = 0.0f64;
    for k in 0..200 {
        let x = 0.0123 * k as f64 - 0.7;
        for phi in [1e-9, 1e-4, 0.02, 0.3, 0.6, 2.0, 50.0] {
            let i = m.current(x, phi);
            let r = (Srm64.flux_linkage(x, i) - phi).abs() / phi;
            worst = worst.max(r);
            // The root lies within 4 ulp of i: psi brackets phi there.
            let u = 4.0 * f64::EPSILON * i;
            assert!(Srm64.flux_linkage(x, i - u) <= phi && Srm64.flux_linkage(x, i + u) >= phi, "x {x} phi {phi}: {i}");
        }
    }
    assert!(worst <= 4.0 * f64::EPSILON, "worst relative residual {worst:e}");
    assert_eq!(m.flux_at_current(0.3, m.current(0.3, 0.4)), Srm64.flux_linkage(0.3, m.current(0.3, 0.4)));
}

#[test]
fn one_inversion_per_phase_gives_the_same_currents_and_torque() {
    let m = model();
    let layout = PhaseLayout::new(3, PERIOD);
    let flux = [0.4, -0.2, 0.55];
    let (mut fast, mut slow) = ([0.0; 3], [0.0; 3]);
    let t_fast = m.currents_and_torque(0.21, &layout, &flux, &mut fast);
    let mut t_slow = 0.0;
    for j in 0..3 {
        let x = 0.21 + j as f64 * layout.shift;
        slow[j] = m.current(x, flux[j]);
        t_slow += m.torque(x, flux[j]);
    }
    assert_eq!(fast, slow);
    assert!((t_fast - t_slow).abs() <= 1e-14 * t_slow.abs(), "{t_fast} vs {t_slow}");
}

#[test]
fn own_motor_passes_the_conformance_kit() {
    let motor = Motor::new(params(model(), 4)).unwrap();
    assert!(motor.warnings().is_empty(), "{:?}", motor.warnings());
    let r = conformance::check_motor(&motor, &ConformanceOptions::default()).unwrap();
    assert!(r.torque_energy_error < 1e-6 && r.dcurrent_error < 1e-6, "{r:?}");
    assert!(motor.max_ripple_free_torque() > 1.0);
}

#[test]
fn the_stator_pole_count_as_teeth_is_refused_naming_both_periods() {
    // The "6" of "6/4" as the rotor's teeth: the model repeats every 2π/4, the geometry every 2π/6.
    let e = Motor::new(params(model(), 6)).unwrap_err().to_string();
    for key in ["Rotating(teeth: 6)", "not periodic", "4 rotor teeth", "set teeth: 4", "1.047198 rad"] {
        assert!(e.contains(key), "{key:?} missing from: {e}");
    }
    // Too few teeth: the model repeats within the geometry's period already.
    let e = Motor::new(params(model(), 2)).unwrap_err().to_string();
    assert!(e.contains("repeats within it already") && e.contains("set teeth: 4"), "{e}");
}

/// A model with one mistake, switched by `defect`.
#[derive(Debug)]
struct Mistaken {
    inner: FluxLinkageModel<Srm64>,
    defect: u8,
}
impl MagneticModel for Mistaken {
    fn current(&self, x: f64, phi: f64) -> f64 {
        if self.defect == 1 && phi < 0.0 {
            0.0 // "currents are never negative"
        } else {
            self.inner.current(x, phi)
        }
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        if self.defect == 1 && phi < 0.0 {
            0.0
        } else {
            self.inner.dcurrent_dflux(x, phi)
        }
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        match self.defect {
            0 => -self.inner.torque(x, phi), // dW'/dx taken as -dW'/dx
            _ => self.inner.torque(x, phi),
        }
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        self.inner.energy(x, phi)
    }
}

#[test]
fn a_wrong_torque_sign_is_refused_in_words() {
    let e = Motor::new(params(Mistaken { inner: model(), defect: 0 }, 4)).unwrap_err().to_string();
    for key in ["opposite sign of -dW/dx at constant flux", "T = ", "-dW/dx = ", "negate the torque"] {
        assert!(e.contains(key), "{key:?} missing from: {e}");
    }
}

#[test]
fn the_conformance_kit_reports_a_sign_error_relative_to_the_local_scale_with_both_values() {
    let bad = Mistaken { inner: model(), defect: 0 };
    let e = conformance::check(&bad, PERIOD, 0.6, &ConformanceOptions::default()).unwrap_err();
    assert_eq!(e.check, "torque = -dW/dx at constant flux");
    assert_eq!((e.value_name, e.reference_name), ("T", "-dW/dx"));
    // A 200 % error reads as one, wherever it is found.
    assert!((e.error - 2.0).abs() < 1e-3, "{e}");
    assert!((e.value + e.reference).abs() < 1e-6 * e.value.abs(), "{e}");
    let s = e.to_string();
    for key in ["T = ", "but -dW/dx = ", "relative error 2.000e0", "signs are opposite"] {
        assert!(s.contains(key), "{key:?} missing from: {s}");
    }
}

#[test]
fn zero_current_at_negative_flux_is_named() {
    let e = Motor::new(params(Mistaken { inner: model(), defect: 1 }, 4)).unwrap_err().to_string();
    for key in ["not strictly increasing", "negative flux", "i(x, -Phi) = -i(x, Phi)", "not 0 A"] {
        assert!(e.contains(key), "{key:?} missing from: {e}");
    }
    let bad = Mistaken { inner: model(), defect: 1 };
    let e = conformance::check(&bad, PERIOD, 0.6, &ConformanceOptions::default()).unwrap_err().to_string();
    assert!(e.contains("negative flux is evaluated too") && e.contains("not 0 A"), "{e}");
}

#[test]
fn a_bad_psi_is_refused_when_wrapped() {
    #[derive(Debug)]
    struct Offset;
    impl FluxLinkage for Offset {
        fn flux_linkage(&self, _x: f64, i: f64) -> f64 {
            0.1 + 0.01 * i
        }
    }
    let e = FluxLinkageModel::new(Offset, PERIOD, 10.0).unwrap_err().to_string();
    assert!(e.contains("must be 0 at zero current"), "{e}");
    let e = FluxLinkageModel::new(Srm64, -1.0, 10.0).unwrap_err().to_string();
    assert!(e.contains("period = -1"), "{e}");
}

#[test]
fn every_shipped_motor_passes_the_checks_of_motor_new_and_the_kit() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for dir in ["examples/motors", "crates/vr-rs1410", "crates/vr-linear"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "ron") {
                let m = vr_drive::tables::load_motor(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(m.warnings().iter().all(|w| !w.contains("-dW/dx")), "{}: {:?}", path.display(), m.warnings());
                n += 1;
            }
        }
    }
    assert!(n >= 4, "{n} motor files");
    for motor in crate::motors() {
        conformance::check_motor(&motor, &ConformanceOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", motor.name()));
    }
}

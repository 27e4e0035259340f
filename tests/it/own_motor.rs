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

// ---- From a psi(i, x) model to a drive file: the own motor everywhere a shipped motor goes. ----

use vr_drive::control::design::{min_copper, DesignPoint, Strategy};
use vr_drive::control::drive::{DeadbeatFlux, DriveBuilder, FluxObserver, Load, TorqueCommand};
use vr_drive::control::profile::{sqrt_scaling_error, DesignProgress, FEEDFORWARD_LEVELS};
use vr_drive::control::{
    design_feedforward, FeedforwardStrategy, Interpolation, LeveledFeedforward, ProfileTable, TableFeedforward,
};
use vr_drive::core::Magnetics;
use vr_drive::tables::MotorRegistry;

fn own_motor() -> Motor<FluxLinkageModel<Srm64>> {
    Motor::new(params(model(), 4)).unwrap()
}

/// The design torque of the tests: 80 % of the largest ripple-free torque.
fn top(motor: &Motor<impl MagneticModel>) -> f64 {
    0.8 * motor.max_ripple_free_torque()
}

/// The torque `flux` gives at every sample of `profile`'s grid, summed over the phases by hand
/// (phase j at x + j period / 3), with `scale` on every flux: a plain loop, not the library's.
fn plain_torques(motor: &Motor<FluxLinkageModel<Srm64>>, flux_wb: &[f64], scale: f64) -> Vec<f64> {
    let n = flux_wb.len();
    (0..n)
        .map(|k| {
            (0..3)
                .map(|j| {
                    motor
                        .magnetics()
                        .torque((k + j * n / 3) as f64 * PERIOD / n as f64, scale * flux_wb[(k + j * n / 3) % n])
                })
                .sum()
        })
        .collect()
}

#[test]
fn sqrt_scaling_on_the_own_motor_is_refused_with_the_error_it_makes() {
    let motor = own_motor();
    let t = top(&motor);
    let profile = min_copper(&motor, t, 60).unwrap();
    // sqrt(K) at half the design torque, by hand: every flux times sqrt(1/2), summed torque.
    let torques = plain_torques(&motor, &profile.flux_wb, 0.5f64.sqrt());
    let mean = torques.iter().sum::<f64>() / torques.len() as f64;
    let (mx, mn) = torques.iter().fold((f64::MIN, f64::MAX), |(a, b), v| (a.max(*v), b.min(*v)));
    let table = ProfileTable::new(profile).unwrap();
    let e = sqrt_scaling_error(&table, &motor, 0.5);
    assert!((e.mean_torque - mean).abs() < 1e-9 * mean, "{e:?} vs {mean}");
    assert!((e.ripple_pp_percent - 100.0 * (mx - mn) / (0.5 * t)).abs() < 1e-6, "{e:?}");
    // The saturating model: sqrt(K) is far off (the issue measured 4.78 instead of 5.33 N·m).
    assert!(e.mean_error_percent > 5.0 && e.ripple_pp_percent > 10.0, "{e:?}");
    let build = |ff: TableFeedforward| {
        DriveBuilder::new(own_motor())
            .feedforward(Box::new(ff))
            .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
            .build()
    };
    let msg = build(TableFeedforward::new("min-copper", table.clone())).err().unwrap().to_string();
    for key in [
        "feedforward",
        "sqrt(K) scaling (eq. 20) is exact only for a torque Phi² h(x)",
        "at 50 % of the design torque",
        &format!("it gives {:.4} instead of {:.4} N·m", e.mean_torque, e.command),
        "LeveledFeedforward",
        "design_feedforward",
        "accept_scaling_error",
    ] {
        assert!(msg.contains(key), "{key:?} missing from: {msg}");
    }
    // Accepted on purpose (a study of the error): it builds.
    assert!(build(TableFeedforward::new("min-copper", table).accept_scaling_error()).is_ok());
    // On the separable RS-1410 the same scaling is exact and nothing is refused.
    let rs = vr_drive::rs1410::rs1410();
    let t = ProfileTable::new(min_copper(&rs, 170.0, 120).unwrap()).unwrap();
    for f in [0.25, 0.5, 0.75] {
        let e = sqrt_scaling_error(&t, &rs, f);
        assert!(e.mean_error_percent < 1e-9 && !e.is_significant(), "{e:?}");
    }
}

#[test]
fn design_feedforward_chooses_the_leveled_one_for_the_own_motor_and_reports_progress() {
    let motor = own_motor();
    let t = top(&motor);
    let point = DesignPoint { torque: t, speed: 5.0, samples: 60, bus_voltage_v: None };
    let mut seen: Vec<(usize, usize, f64)> = Vec::new();
    let mut observe = |p: &DesignProgress<'_>| seen.push((p.done, p.total, p.torque));
    let ff =
        design_feedforward(&motor, Strategy::MinCopper, &point, Interpolation::Linear, Some(&mut observe)).unwrap();
    assert!(ff.sqrt_scaled_table().is_none(), "the own motor is not Phi² h(x): no sqrt(K) table");
    // One report before the first design, one after each; the top level first (fails fast), the
    // levels added below the lowest last, each raising the total.
    let last = *seen.last().unwrap();
    assert!(seen.len() > FEEDFORWARD_LEVELS && last.0 == last.1, "{seen:?}");
    assert!(seen.iter().enumerate().all(|(k, s)| s.0 == k && s.1 >= FEEDFORWARD_LEVELS), "{seen:?}");
    assert_eq!(seen[1].2, t);
    // Between levels the fluxes are blended through the profile midway in torque: the error the
    // table states at a quarter, a half and three quarters of each band is the one a plain sum over
    // the phases finds there; at a level the torque is exact, and midway too but for the phases
    // whose torque barely changes across the band (they keep the Phi² blend).
    let leveled =
        LeveledFeedforward::design(&motor, Strategy::MinCopper, &point, 8, Interpolation::Linear, None).unwrap();
    let torque_at = |command: f64| -> Vec<f64> {
        let mut flux = [0.0; 3];
        (0..60)
            .map(|k| {
                let x = k as f64 * PERIOD / 60.0;
                leveled.flux_set_points(command, x, 0.0, &mut flux);
                (0..3).map(|j| motor.magnetics().torque(x + j as f64 * PERIOD / 3.0, flux[j])).sum::<f64>()
            })
            .collect()
    };
    let (mut ripple, mut mean_err) = (0.0f64, 0.0f64);
    let mut lo = 0.0;
    for &level in leveled.levels() {
        let exact = torque_at(level);
        assert!(exact.iter().all(|v| (v - level).abs() < 1e-8 * level), "at level {level}: {exact:?}");
        for w in [0.25, 0.5, 0.75] {
            let mid = lo + w * (level - lo);
            let tq = torque_at(mid);
            let (mx, mn) = tq.iter().fold((f64::MIN, f64::MAX), |(a, b), v| (a.max(*v), b.min(*v)));
            ripple = ripple.max(100.0 * (mx - mn) / mid);
            mean_err = mean_err.max(100.0 * (tq.iter().sum::<f64>() / 60.0 - mid).abs() / mid);
            if w == 0.5 {
                assert!(
                    tq.iter().all(|v| (v - mid).abs() < 1e-4 * mid),
                    "midway to {level}: {mid} vs {:?}",
                    tq.iter().map(|v| v - mid).fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a })
                );
            }
        }
        lo = level;
    }
    let stated = leveled.interpolation_error();
    assert!(
        (stated.0 - ripple).abs() < 1e-9 * ripple && (stated.1 - mean_err).abs() < 1e-9 * mean_err.max(1e-3),
        "{stated:?} vs {ripple} {mean_err}"
    );
    // The levels it added below T/8 (the model saturates there already): the sqrt(K) scaling of
    // the lowest is close midway down to zero.
    let levels = leveled.levels();
    assert!(levels.len() > FEEDFORWARD_LEVELS && levels[0] < t / 8.0, "{levels:?}");
    let lowest = ProfileTable::new(min_copper(&motor, levels[0], 60).unwrap()).unwrap();
    let e = sqrt_scaling_error(&lowest, &motor, 0.5);
    assert!(e.mean_error_percent < 1.0, "{levels:?}: {e:?}");
    // Everywhere between levels far better than one table scaled by sqrt(K): at 3/4 of a band.
    let one = ProfileTable::new(min_copper(&motor, t, 60).unwrap()).unwrap();
    for f in [0.03, 0.09, 0.34, 0.59] {
        let tq = torque_at(f * t);
        let err = 100.0 * (tq.iter().sum::<f64>() / 60.0 - f * t).abs() / (f * t);
        let scaled = sqrt_scaling_error(&one, &motor, f).mean_error_percent;
        assert!(err < 1.0 && err < 0.2 * scaled, "at {f} T: leveled {err} % vs sqrt(K) {scaled} %");
    }
}

/// The drive file of the tests: the own motor by name, a min-copper feedforward designed in the file.
fn custom_drive_text(name: &str, torque: f64) -> String {
    format!(
        r#"Drive(
    motor: Custom("{name}"),
    feedforward: Profile(strategy: "min-copper", torque: {torque}, speed: 5.0, samples: 60),
    inner_loop: DeadbeatFlux(pwm_hz: 25000.0, observer: Model),
    inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
    load: ConstantSpeed(speed: 5.0),
    torque_command: Constant({command}),
    duration_s: 0.008,
)"#,
        command = 0.6 * torque
    )
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vr-own-motor-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_drive_file_names_the_own_motor_and_gives_the_same_drive_as_code() {
    let motor = own_motor();
    let t = top(&motor);
    let mut registry = MotorRegistry::new();
    registry.register("my-6-4", own_motor()).unwrap();
    let dir = temp_dir("file");
    let path = dir.join("my-drive.ron");
    std::fs::write(&path, custom_drive_text("my-6-4", t)).unwrap();
    let mut reports = Vec::new();
    let mut observe = |p: &DesignProgress<'_>| reports.push((p.done, p.total));
    let mut from_file = vr_drive::tables::load_drive_observed(&path, &registry, Some(&mut observe)).unwrap();
    let last = *reports.last().unwrap();
    assert!(reports.len() > FEEDFORWARD_LEVELS && last.0 == last.1, "{reports:?}");
    assert!(matches!(from_file.plant.magnetics(), Magnetics::Custom(c) if c.name() == "my 6/4"));
    assert_eq!(from_file.torque_command(), Some(TorqueCommand::Constant(0.6 * t)));
    // The same drive built in code on the model itself (no registry, no wrapper).
    let point = DesignPoint { torque: t, speed: 5.0, samples: 60, bus_voltage_v: Some(300.0) };
    let ff = design_feedforward(&motor, Strategy::MinCopper, &point, Interpolation::Linear, None).unwrap();
    let mut from_code = DriveBuilder::new(motor)
        .feedforward(ff)
        .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
        .load(Load::ConstantSpeed { speed: 5.0 })
        .torque_command(TorqueCommand::Constant(0.6 * t))
        .duration_s(0.008)
        .build()
        .unwrap();
    let (a, _) = from_file.run(None).unwrap();
    let (b, _) = from_code.run(None).unwrap();
    assert_eq!(
        (a.torque_mean, a.torque_ripple_pp, a.copper_loss_w),
        (b.torque_mean, b.torque_ripple_pp, b.copper_loss_w)
    );
    assert!((a.torque_mean - 0.6 * t).abs() < 0.02 * 0.6 * t, "{a:?}");
    assert!(a.energy_residual_percent < 1e-3, "{a:?}");
    // An unknown name is named, with the registered ones; without a registry (as vrd loads) too.
    std::fs::write(&path, custom_drive_text("my-8-6", t)).unwrap();
    let e = vr_drive::tables::load_drive_with(&path, &registry).err().unwrap().to_string();
    for key in [path.display().to_string().as_str(), "Custom(\"my-8-6\")", "registered are \"my-6-4\"", "MotorRegistry"]
    {
        assert!(e.contains(key), "{key:?} missing from: {e}");
    }
    let e = vr_drive::tables::load_drive(&path).err().unwrap().to_string();
    assert!(e.contains("Custom(\"my-8-6\")") && e.contains("none is registered"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_own_motor_steps_and_restarts_its_statistics_after_a_command_change() {
    let motor = own_motor();
    let t = top(&motor);
    let mut registry = MotorRegistry::new();
    registry.register("my-6-4", own_motor()).unwrap();
    let dir = temp_dir("step");
    let path = dir.join("my-drive.ron");
    std::fs::write(&path, custom_drive_text("my-6-4", t)).unwrap();
    let drive = vr_drive::tables::load_drive_with(&path, &registry).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let mut running = drive.into_running(None).unwrap();
    running.advance(0.004).unwrap();
    let (low, high) = (0.6 * t, 0.9 * t);
    running.set_torque_command(TorqueCommand::Constant(high)).unwrap();
    assert_eq!(running.drive().torque_command(), Some(TorqueCommand::Constant(high)));
    running.advance(0.001).unwrap();
    let mixed = running.summary();
    running.restart_statistics();
    running.advance(0.004).unwrap();
    let after = running.summary();
    // The mixed window averages both commands; the restarted one sees the new command alone, as a
    // run at that command from the start does.
    assert!(mixed.torque_command_mean < high - 0.05 * (high - low), "{mixed:?}");
    assert!((after.torque_command_mean - high).abs() < 1e-9 * high, "{after:?}");
    assert!((after.torque_mean - high).abs() < 0.02 * high, "{after:?}");
    let mut steady = vr_drive::tables::load_drive_with(
        &{
            let d = temp_dir("steady");
            let p = d.join("d.ron");
            std::fs::write(
                &p,
                custom_drive_text("my-6-4", t).replace(&format!("Constant({low})"), &format!("Constant({high})")),
            )
            .unwrap();
            p
        },
        &registry,
    )
    .unwrap();
    let (s, _) = steady.run(None).unwrap();
    assert!((after.torque_mean - s.torque_mean).abs() < 0.005 * high, "{after:?} vs {s:?}");
    assert!(after.torque_ripple_pp < 2.0 * s.torque_ripple_pp.max(1e-3 * high), "{after:?} vs {s:?}");
    assert!(after.energy_residual_percent < 1e-3, "the audit restarts too: {after:?}");
    assert!(after.warnings.iter().all(|w| !w.contains("off the mean command")), "{:?}", after.warnings);
}

#[test]
fn the_own_motors_figures_say_unbounded_for_a_jump_and_the_jump_is_real() {
    let motor = vr_drive::core::CustomMagnetics::motor(own_motor()).unwrap();
    let t = top(&motor);
    let point = DesignPoint { torque: t, speed: 5.0, samples: 60, bus_voltage_v: None };
    let (p, f) = vr_drive::figures::design_with_figures(&motor, Strategy::MinCopper, &point, Some(5.0)).unwrap();
    let m = p.metrics(&motor, 5.0);
    assert_eq!(m.peak_voltage_v, f.peak_voltage_v);
    assert_eq!(m.peak_voltage_reason.map(str::to_string), f.peak_voltage_reason);
    if m.peak_voltage_v.is_none() {
        // Unbounded indeed: refining the grid keeps raising the sampled slope.
        let slope = |n| min_copper(&motor, t, n).unwrap().peak_slope();
        let (a, b, c) = (slope(60), slope(120), slope(240));
        // (The own motor's min-copper edge: 1.41 then 1.24 times per doubling, a square-root edge.)
        assert!(b > 1.2 * a && c > 1.1 * b, "{a} {b} {c}");
    } else {
        assert!(m.peak_voltage_reason.is_none());
    }
    assert!(m.torque_ripple_pp_percent < 1e-6, "{m:?}");
}

#[test]
fn the_docs_list_every_shipped_motor_and_drive_file() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let drive_files = std::fs::read_to_string(root.join("docs/drive-files.md")).unwrap();
    let mut n = 0;
    for (dir, docs) in [("examples/motors", vec![&readme]), ("examples/configs", vec![&readme, &drive_files])] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            if name.ends_with(".ron") {
                for doc in &docs {
                    assert!(doc.contains(&name), "{dir}/{name} is not listed in the docs");
                }
                n += 1;
            }
        }
    }
    assert!(n >= 9, "{n} shipped files");
}

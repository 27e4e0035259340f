//! Flux-map motors on synthetic tables that behave like real ones (strongly saturated 6/4, 8/6 and
//! 12/8, written in the FEA formats of CONTRACT.md): the table's own flux at its nodes, the torque
//! against an independent co-energy quadrature, the conformance kit, the energy balance, and bad
//! tables refused naming file and line.

#[allow(dead_code)]
#[path = "../../examples/make_srm_table.rs"]
pub(crate) mod make_srm_table;

use make_srm_table::AnalyticSrm;
use vr_drive::core::conformance::{self, ConformanceOptions};
use vr_drive::core::file::TableKind;
use vr_drive::core::tabulated::{Alignment, TabulatedModel};
use vr_drive::core::{MagneticModel, Magnetics, Motor, MotorOde, Rk4};
use vr_drive::tables::parse_table;

pub fn srm() -> Motor<Magnetics> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    vr_drive::tables::load_motor(&dir.join("srm-8-6.ron")).unwrap()
}

/// A table of `m` as text in one of the FEA layouts.
fn layout(m: &AnalyticSrm, which: &str) -> (String, Alignment) {
    let step = 360.0 / m.teeth as f64;
    match which {
        // Degrees, both end points, 1° or finer.
        "degrees-with-end" => (m.table(120, 31, 0.0), Alignment::At(0.0)),
        // A Maxwell header, a sweep that starts at 10°, negative currents (odd), no 0 A row.
        "maxwell" => {
            let mut s = String::from("Moving1.Position[deg],I_aa[A],FluxLinkage(A)[Wb]\n");
            let n = 90;
            for a in 0..n {
                let deg = 10.0 + a as f64 * step / n as f64;
                for b in (-25..=25).filter(|b| *b != 0) {
                    let i = m.i_max * b as f64 / 25.0;
                    let phi = m.flux(deg.to_radians(), i.abs()).copysign(i);
                    s.push_str(&format!("{deg:.8},{i:.6},{phi:.12}\n"));
                }
            }
            // The sweep starts at 10° of the motor's own frame: alignment is still at 0.
            (s, Alignment::At(0.0))
        }
        // Half a period from alignment, radians, 0.25° steps.
        "half-period" => {
            let mut s = String::from("position_rad,current_a,flux_wb\n");
            let n = (step / 2.0 / 0.25) as usize;
            for a in 0..=n {
                let x = (a as f64 * 0.25).to_radians();
                for b in 0..=40 {
                    let i = m.i_max * b as f64 / 40.0;
                    s.push_str(&format!("{x:.12},{i:.6},{:.12}\n", m.flux(x, i)));
                }
            }
            (s, Alignment::Auto)
        }
        _ => unreachable!(),
    }
}

fn model(m: &AnalyticSrm, which: &str) -> TabulatedModel {
    let (text, align) = layout(m, which);
    let t = parse_table(&text, which, TableKind::Flux).unwrap();
    TabulatedModel::from_table(&t, m.period(), align, None).unwrap_or_else(|e| panic!("{which}: {e}"))
}

const MACHINES: [(&str, AnalyticSrm); 3] =
    [("6/4", AnalyticSrm::SRM_6_4), ("8/6", AnalyticSrm::SRM_8_6), ("12/8", AnalyticSrm::SRM_12_8)];

#[test]
fn the_synthetic_machines_saturate_like_real_ones() {
    for (name, m) in MACHINES {
        let l0 = (m.flux(0.0, 1e-6)) / 1e-6;
        let ratio = l0 * m.i_max / m.flux(0.0, m.i_max);
        assert!((3.0..=6.0).contains(&ratio), "{name}: linear extrapolation / flux at the top current = {ratio}");
    }
}

#[test]
fn flux_at_the_nodes_and_torque_against_a_quadrature() {
    for (name, m) in MACHINES {
        for which in ["degrees-with-end", "maxwell", "half-period"] {
            let t = model(&m, which);
            let (nx, ni) = t.grid_size();
            // The table's own flux at its nodes.
            for a in (0..nx).step_by(7) {
                let x = t.node_position(a);
                for (b, &i) in t.table_currents().iter().enumerate() {
                    let phi = t.node_flux(a, b);
                    assert!((t.flux_at_current(x, i) - phi).abs() <= 1e-9, "{name} {which}: node ({a}, {b})");
                    assert!((t.current(x, phi) - i).abs() <= 1e-9 * m.i_max, "{name} {which}: node ({a}, {b})");
                }
            }
            // Torque within 1 % of the quadrature where it is above 5 % of its peak, at positions
            // between the nodes and currents between the tabulated ones, up to the top current.
            let peak = (0..720).map(|k| m.torque(k as f64 * m.period() / 720.0, m.i_max).abs()).fold(0.0, f64::max);
            let mut worst = 0.0f64;
            for k in 0..97 {
                let x = (k as f64 + 0.37) * m.period() / 97.0;
                for q in 1..=12 {
                    let i = m.i_max * (q as f64 - 0.41) / 12.0;
                    let exact = m.torque(x, i);
                    if exact.abs() < 0.05 * peak {
                        continue;
                    }
                    let phi = t.flux_at_current(x, i);
                    let model = t.torque(x, phi);
                    worst = worst.max(((model - exact) / exact).abs());
                }
            }
            assert!(worst < 0.01, "{name} {which} ({nx}x{ni}): worst torque error {:.3} %", 100.0 * worst);
        }
    }
}

#[test]
fn flux_map_models_pass_the_conformance_kit() {
    for (name, m) in MACHINES {
        let t = model(&m, "degrees-with-end");
        let r = conformance::check(
            &t,
            m.period(),
            t.peak_table_flux() * 1.2,
            &ConformanceOptions { derivative_tolerance: 1e-4, ..Default::default() },
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(r.min_dcurrent_dflux > 0.0);
    }
}

#[test]
fn a_large_fea_grid_loads() {
    // 0.125° over a 90° step with the end point (721 positions) x 201 currents: 145 000 rows.
    let m = AnalyticSrm::SRM_6_4;
    let t = parse_table(&m.table(720, 201, 0.0), "big.csv", TableKind::Flux).unwrap();
    let model = TabulatedModel::from_table(&t, m.period(), Alignment::At(0.0), None).unwrap();
    assert_eq!(model.grid_size(), (720, 201));
    let x = 0.3 * m.period();
    assert!((model.flux_at_current(x, 17.0) - m.flux(x, 17.0)).abs() < 1e-6);
}

#[test]
fn the_torque_file_cross_check_reports_the_tools_torque() {
    let m = AnalyticSrm::SRM_8_6;
    let flux = parse_table(&m.table(60, 21, 0.0), "flux.csv", TableKind::Flux).unwrap();
    let mut s = String::from("position_deg,current_a,torque_nm\n");
    for a in 0..60 {
        for b in [5.0, 10.0, 20.0] {
            let deg = a as f64;
            s.push_str(&format!("{deg},{b},{}\n", m.torque(deg.to_radians(), b)));
        }
    }
    let torque = parse_table(&s, "torque.csv", TableKind::Torque).unwrap();
    let model = TabulatedModel::from_table(&flux, m.period(), Alignment::At(0.0), Some(&torque)).unwrap();
    let c = model.torque_check().unwrap();
    assert_eq!(c.points, 180);
    assert!(!c.sign_flipped && c.rms_percent < 0.5 && c.max_percent < 2.0, "{c:?}");
}

#[test]
fn shipped_table_is_the_generators() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let shipped = std::fs::read_to_string(dir.join("srm-8-6-fluxmap.csv")).unwrap();
    assert_eq!(shipped, make_srm_table::table());
}

#[test]
fn shipped_srm_is_strongly_saturated_and_exact_at_its_table() {
    let m = srm();
    assert_eq!(m.n_phases(), 4);
    assert_eq!(m.current_limit_a(), Some(20.0));
    let a = AnalyticSrm::SRM_8_6;
    // At alignment and 6 A the table's flux, not a linear extension.
    assert!((m.magnetics().flux_at_current(0.0, 6.0) - a.flux(0.0, 6.0)).abs() < 1e-9);
    // Peak torque within the limits against the quadrature's (at the top current).
    let (peak, _) = m.peak_torque();
    let exact = (0..3600).map(|k| a.torque(k as f64 * a.period() / 3600.0, 20.0)).fold(0.0, f64::max);
    assert!((peak - exact).abs() < 0.005 * exact, "peak {peak} vs quadrature {exact}");
}

#[test]
fn tabulated_srm_keeps_the_energy_balance() {
    let m = srm();
    let p = m.n_phases();
    let mut ode = MotorOde::new(&m);
    let mut y = vec![0.0; p + 2];
    y[p + 1] = 0.1;
    let w0 = m.magnetic_energy(y[p + 1], &y[..p]);
    let mut rk = Rk4::new(p + 2);
    let h = 1e-6;
    let (mut e_in, mut e_cu, mut e_d, mut scale) = (0.0, 0.0, 0.0, 0.0);
    let mut i = vec![0.0; p];
    let power = |y: &[f64], v: &[f64], i: &mut [f64]| {
        m.currents_and_torque(y[p + 1], &y[..p], i);
        let vi: f64 = v.iter().zip(i.iter()).map(|(v, i)| v * i).sum();
        let cu: f64 = i.iter().map(|i| m.resistance_ohm() * i * i).sum();
        (vi, cu, m.mechanics().damping * y[p] * y[p])
    };
    for k in 0..20_000 {
        for (j, v) in ode.voltages_v.iter_mut().enumerate() {
            *v = 150.0 * (2.0 * std::f64::consts::PI * k as f64 / 8000.0 + j as f64).sin().signum();
        }
        let a = power(&y, &ode.voltages_v, &mut i);
        rk.step(&ode, k as f64 * h, &mut y, h);
        let b = power(&y, &ode.voltages_v, &mut i);
        e_in += 0.5 * (a.0 + b.0) * h;
        scale += 0.5 * (a.0.abs() + b.0.abs()) * h;
        e_cu += 0.5 * (a.1 + b.1) * h;
        e_d += 0.5 * (a.2 + b.2) * h;
    }
    assert!(y[..p].iter().any(|f| f.abs() > 0.3), "the run reaches saturation: {:?}", &y[..p]);
    let dw = m.magnetic_energy(y[p + 1], &y[..p]) - w0;
    let dk = m.kinetic_energy(y[p]);
    let residual = (e_in - (e_cu + dw + dk + e_d)).abs();
    assert!(residual < 1e-4 * scale, "residual {residual:.3e} of {scale:.3e} J");
}

#[test]
fn bad_flux_maps_are_refused_with_file_and_line() {
    let m = AnalyticSrm::SRM_8_6;
    let good = m.table(12, 6, 0.0);
    let check = |text: &str, want: &str| {
        let t = parse_table(text, "bad.csv", TableKind::Flux);
        let e = match t {
            Err(e) => e.to_string(),
            Ok(t) => TabulatedModel::from_table(&t, m.period(), Alignment::At(0.0), None).unwrap_err().to_string(),
        };
        assert!(e.contains("bad.csv") && e.contains(want), "{want}: {e}");
    };
    let lines: Vec<&str> = good.lines().collect();
    // Not rectangular: one row missing.
    let missing: Vec<&str> = lines.iter().enumerate().filter(|(n, _)| *n != 9).map(|(_, l)| *l).collect();
    check(&missing.join("\n"), "not rectangular");
    // Flux not increasing in current.
    let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    l[9] = format!("{},{}", l[9].rsplit_once(',').unwrap().0, l[8].rsplit_once(',').unwrap().1);
    check(&l.join("\n"), "bad.csv:10");
    // Positions not covering a period.
    let short: Vec<&str> = lines.iter().take(1 + 6 * 9).copied().collect();
    check(&short.join("\n"), "cover neither");
    // Not a number.
    let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    l[4] = "0,3,abc".into();
    check(&l.join("\n"), "bad.csv:5");
}

/// The shipped strongly saturated 6/4 flux-map motor (FEA layout: degrees, end point, `aligned_at:
/// Auto`), for the design tests.
pub fn srm_6_4() -> Motor<Magnetics> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    vr_drive::tables::load_motor(&dir.join("srm-6-4.ron")).unwrap()
}

#[test]
fn every_strategy_is_ripple_free_on_saturated_flux_maps() {
    use vr_drive::control::design::{design, DesignPoint, Strategy};
    for motor in [srm(), srm_6_4()] {
        let top = motor.max_ripple_free_torque();
        // The largest ripple-free torque is the true torque's: checked by brute force on a fine
        // grid of positions, each phase at the flux of the current limit.
        let brute = (0..7200)
            .map(|k| {
                let x = k as f64 * motor.period() / 7200.0;
                (0..motor.n_phases())
                    .map(|j| {
                        let xj = motor.phase_position(x, j);
                        let f = motor.magnetics().flux_at_current(xj, motor.current_limit_a().unwrap());
                        motor.magnetics().torque(xj, f.min(motor.flux_limit_wb())).max(0.0)
                    })
                    .sum::<f64>()
            })
            .fold(f64::INFINITY, f64::min);
        assert!((top - brute).abs() < 1e-3 * brute, "{}: {top} vs brute force {brute}", motor.name());
        for frac in [0.5, 0.9] {
            let torque = frac * top;
            for s in Strategy::ALL {
                let mut point = DesignPoint { torque, speed: 20.0, samples: 240, bus_voltage_v: Some(1e4) };
                let p = match design(&motor, s, &point) {
                    Ok(p) => p,
                    // A classic shape has a lower limit of its own (its fixed sharing): refused naming
                    // it, and feasible just below it.
                    Err(vr_drive::control::ControlError::InfeasibleTorque { largest_feasible, .. })
                        if matches!(s, Strategy::Classic(_)) && largest_feasible < torque =>
                    {
                        point.torque = 0.999 * largest_feasible;
                        design(&motor, s, &point).unwrap()
                    }
                    Err(e) => panic!("{} {s:?} {frac}: {e}", motor.name()),
                };
                let torque = point.torque;
                let m = p.metrics(&motor, 20.0);
                assert!(
                    m.torque_ripple_pp_percent <= 0.01,
                    "{} {s:?} {frac}: ripple {}",
                    motor.name(),
                    m.torque_ripple_pp_percent
                );
                assert!(
                    (m.mean_torque - torque).abs() <= 1e-4 * torque,
                    "{} {s:?}: mean {}",
                    motor.name(),
                    m.mean_torque
                );
                assert!(
                    m.peak_current_a <= motor.current_limit_a().unwrap() * (1.0 + 1e-9),
                    "{s:?}: current {}",
                    m.peak_current_a
                );
            }
        }
        // Above the largest ripple-free torque: refused, naming it.
        let e = design(
            &motor,
            Strategy::MinCopper,
            &DesignPoint { torque: 1.01 * top, speed: 0.0, samples: 240, bus_voltage_v: None },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("largest feasible"), "{e}");
    }
}

#[test]
fn min_copper_on_a_flux_map_is_the_brute_force_optimum() {
    use vr_drive::control::design::min_copper;
    // At a few groups of samples, the pairwise-exchange optimum against a brute-force search over
    // the torque shares of the phases (4 phases: a 3-D grid of shares).
    let motor = srm();
    let top = motor.max_ripple_free_torque();
    let torque = 0.6 * top;
    let p = min_copper(&motor, torque, 240).unwrap();
    let loss = |x: f64, fluxes: &[f64]| -> f64 {
        fluxes.iter().enumerate().map(|(j, f)| motor.magnetics().current(motor.phase_position(x, j), *f).powi(2)).sum()
    };
    let mut rng = crate::SplitMix(7);
    for g in [3usize, 17, 31, 44] {
        let x = p.position(g);
        let got: Vec<f64> = (0..4).map(|j| p.phase_flux(g, j)).collect();
        let best_design = loss(x, &got);
        // Random search over fluxes meeting the torque (the last positive phase closes the torque).
        let caps: Vec<f64> = (0..4).map(|j| motor.flux_cap(motor.phase_position(x, j))).collect();
        let mut best = f64::INFINITY;
        for _ in 0..20_000 {
            let mut f: Vec<f64> = caps.iter().map(|c| c * rng.next_f64()).collect();
            let t: f64 = (0..4).map(|j| motor.magnetics().torque(motor.phase_position(x, j), f[j])).sum();
            if t <= 0.0 {
                continue;
            }
            // Scale fluxes of positive-torque phases to meet the torque (bisection on a common factor).
            let (mut lo, mut hi) = (0.0, 4.0);
            for _ in 0..60 {
                let s = 0.5 * (lo + hi);
                let tt: f64 = (0..4)
                    .map(|j| {
                        let xj = motor.phase_position(x, j);
                        motor.magnetics().torque(xj, (s * f[j]).min(caps[j]))
                    })
                    .sum();
                if tt > torque {
                    hi = s;
                } else {
                    lo = s;
                }
            }
            for (j, v) in f.iter_mut().enumerate() {
                *v = (lo * *v).min(caps[j]);
            }
            let t: f64 = (0..4).map(|j| motor.magnetics().torque(motor.phase_position(x, j), f[j])).sum();
            if (t - torque).abs() < 1e-6 * torque {
                best = best.min(loss(x, &f));
            }
        }
        assert!(best_design <= best * (1.0 + 1e-6), "group {g}: design {best_design} vs random search {best}");
    }
}

#[test]
fn a_closed_loop_drive_on_a_flux_map_delivers_its_command() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/srm-8-6-deadbeat.ron");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vrd"))
        .args(["simulate", path.to_str().unwrap(), "--torque", "5", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mean = v["torque_mean"].as_f64().unwrap();
    assert!((mean - 5.0).abs() < 0.02 * 5.0, "mean torque {mean}");
    assert!(v["torque_ripple_pp_percent"].as_f64().unwrap() < 5.0);
    assert!(v["energy_residual_percent"].as_f64().unwrap().abs() < 1e-4, "{v}");
    // The minimum-peak-voltage profile rides the 20 A current limit (the flux cap) near alignment;
    // the deadbeat loop's own PWM ripple may pass it by a little, never more than 0.2 %.
    assert!(v["peak_current_a"].as_f64().unwrap() <= 20.0 * 1.002, "{v}");
}

#[test]
fn shipped_6_4_table_is_the_generators_and_loads_with_auto_alignment() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let shipped = std::fs::read_to_string(dir.join("srm-6-4-fluxmap.csv")).unwrap();
    assert_eq!(shipped, make_srm_table::table_6_4());
    let m = vr_drive::tables::load_motor(&dir.join("srm-6-4.ron")).unwrap();
    // Auto alignment: no torque at x = 0 and the table's own flux there.
    let a = AnalyticSrm::SRM_6_4;
    assert!(m.magnetics().torque(0.0, 0.5).abs() < 1e-6, "{}", m.magnetics().torque(0.0, 0.5));
    assert!((m.magnetics().flux_at_current(0.0, 12.0) - a.flux(0.0, 12.0)).abs() < 1e-9);
    assert_eq!(m.current_limit_a(), Some(30.0));
}

#[test]
fn a_saturating_motor_is_identified_as_a_flux_map_from_its_locked_rotor_campaign() {
    use vr_drive::core::identify::{campaign, identify_flux_map, CampaignOptions, FluxMapOptions};
    // The virtual bench on the shipped 8/6 (peak current 20 A at every position), then the flux map
    // from the flux experiment alone; its torque against the analytic motor's own co-energy quadrature.
    let m = srm();
    let o =
        CampaignOptions { peak_current_a: Some(20.0), currents_a: vec![5.0, 10.0, 15.0, 20.0], ..Default::default() };
    let (flux, torque) = campaign(m.magnetics(), m.period(), m.resistance_ohm(), &o).unwrap();
    let id = identify_flux_map(&flux, &torque, &FluxMapOptions::new(m.period(), m.resistance_ohm())).unwrap();
    assert_eq!(id.top_current_a, 20.0);
    assert!(id.torque_error_percent < 2.0, "torque error {}", id.torque_error_percent);
    let a = AnalyticSrm::SRM_8_6;
    let peak = (0..200).map(|n| a.torque(a.period() * n as f64 / 200.0, 20.0).abs()).fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for n in 0..48 {
        let x = a.period() * (n as f64 + 0.37) / 48.0;
        for i in [4.0, 9.5, 13.0, 18.0] {
            let truth = a.torque(x, i);
            if truth.abs() > 0.05 * peak {
                let phi = id.model.flux_at_current(x, i);
                worst = worst.max((id.model.torque(x, phi) - truth).abs() / peak);
            }
        }
    }
    eprintln!("identified flux map: worst torque error {:.3} % of the peak", 100.0 * worst);
    assert!(worst < 0.02, "worst torque error {:.3} % of the peak", 100.0 * worst);
}

#[test]
fn vrd_identify_writes_a_flux_map_motor_that_loads_and_matches_the_original() {
    let dir = std::env::temp_dir().join(format!("vrd-idmap-{}", std::process::id()));
    let motor = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors/srm-8-6.ron");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vrd")).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        out
    };
    let d = dir.to_str().unwrap();
    run(&["campaign", motor.to_str().unwrap(), "--out", d, "--peak-current", "20", "--currents", "5,10,15,20"]);
    let (f, t, o) = (dir.join("flux_experiment.csv"), dir.join("torque_experiment.csv"), dir.join("id.ron"));
    let out = run(&[
        "identify",
        "--model",
        "flux-map",
        "--flux",
        f.to_str().unwrap(),
        "--torque",
        t.to_str().unwrap(),
        "--teeth",
        "6",
        "--phases",
        "4",
        "--resistance",
        "0.5",
        "--out",
        o.to_str().unwrap(),
        "--json",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["model"], "flux-map");
    assert_eq!(j["torque_points_left_out"], 0);
    let identified = vr_drive::tables::load_motor(&o).unwrap();
    assert!(identified.warnings().is_empty(), "{:?}", identified.warnings());
    assert_eq!(identified.current_limit_a(), Some(20.0));
    let (a, b) = (identified.max_ripple_free_torque(), srm().max_ripple_free_torque());
    assert!((a - b).abs() < 0.01 * b, "max ripple-free {a} vs {b}");
    // Its own inputs are never overwritten.
    let (ok, _, err) = crate::cli::vrd(&[
        "identify",
        "--model",
        "flux-map",
        "--flux",
        f.to_str().unwrap(),
        "--teeth",
        "6",
        "--phases",
        "4",
        "--resistance",
        "0.5",
        "--out",
        f.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("also an input"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_constant_speed_flux_map_stepper_is_the_generic_rk4() {
    // The drive's fast path against the generic RK4 on the motor ODE, at 30 rad/s under voltages
    // that drive every phase through saturation and beyond the table's top current: the same
    // integration, to rounding.
    use vr_drive::core::tabulated::ConstantSpeedTabulated;
    use vr_drive::core::{Kernel, SpeedMode};
    let m = srm();
    let p = m.n_phases();
    let tab = m.magnetics().as_tabulated().expect("a flux map");
    let (w, h) = (30.0, 1e-6);
    let mut fast = ConstantSpeedTabulated::new(tab, m.layout(), m.resistance_ohm(), 0.1, w);
    let mut ode = MotorOde::new(&m);
    ode.speed_mode = SpeedMode::Constant;
    let mut rk = Rk4::new(p + 2);
    let mut y = vec![0.0; p + 2];
    (y[p], y[p + 1]) = (w, 0.1);
    let mut flux = vec![0.0; p];
    let (mut cur, mut applied, mut generic) = (vec![0.0; p], vec![0.0; p], vec![0.0; p]);
    let mut worst = 0.0f64;
    for k in 0..30_000 {
        let v: Vec<f64> = (0..p)
            .map(|j| 300.0 * (2.0 * std::f64::consts::PI * k as f64 / 9000.0 + j as f64).sin().signum())
            .collect();
        let tf = fast.substep(&mut flux, |j, _| v[j], h, &mut cur, &mut applied);
        let tg = m.currents_and_torque(y[p + 1], &y[..p], &mut generic);
        ode.voltages_v.copy_from_slice(&v);
        rk.step(&ode, k as f64 * h, &mut y, h);
        worst = worst.max((tf - tg).abs());
        for j in 0..p {
            worst = worst.max((cur[j] - generic[j]).abs()).max((flux[j] - y[j]).abs());
        }
    }
    assert!(flux.iter().any(|f| f.abs() > 0.6), "reaches beyond the table: {flux:?}");
    assert!((fast.position() - y[p + 1]).abs() < 1e-12);
    assert!(worst < 1e-9, "largest difference {worst:e}");
}

#[test]
fn a_speed_scheduled_feedforward_on_a_flux_map_is_leveled_not_scaled() {
    // `Scheduled` on a flux map: a family at each torque level (sqrt(K) would be wrong here), so a
    // command between levels, at a speed between the family's speeds, stays nearly ripple-free in
    // the model.
    let text = format!(
        r#"Drive(
            motor: File("{}"),
            estimate: Exact,
            feedforward: Scheduled(torque: 16.0, speeds: [10.0, 30.0, 60.0], samples: 240, interpolation: Linear),
            inner_loop: DeadbeatFlux(pwm_hz: 20000.0, observer: Model),
            inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
            load: ConstantSpeed(speed: 30.0),
            torque_command: Constant(9.0),
            step_s: 1e-6,
            duration_s: 0.01,
        )"#,
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors/srm-8-6.ron").display()
    );
    let f = vr_drive::control::drive::parse_drive_file(&text).unwrap();
    let d = f
        .into_drive(|src| match src {
            vr_drive::control::drive::MotorSource::File(p) => {
                Ok(vr_drive::tables::load_motor(std::path::Path::new(p)).unwrap())
            }
            _ => unreachable!(),
        })
        .unwrap();
    let m = srm();
    for (command, speed) in [(9.0, 20.0), (5.0, 30.0), (13.0, 45.0)] {
        let mut flux = vec![0.0; 4];
        let torques: Vec<f64> = (0..600)
            .map(|k| {
                let x = m.period() * k as f64 / 600.0;
                d.feedforward.flux_set_points(command, x, speed, &mut flux);
                m.torque(x, &flux)
            })
            .collect();
        let mean = torques.iter().sum::<f64>() / 600.0;
        let (mx, mn) = torques.iter().fold((f64::MIN, f64::MAX), |(a, b), t| (a.max(*t), b.min(*t)));
        eprintln!("command {command} at {speed}: mean {mean:.4}, ripple {:.3} % p-p", 100.0 * (mx - mn) / command);
        assert!((mean - command).abs() < 0.01 * command, "command {command}: mean {mean}");
        assert!(100.0 * (mx - mn) / command < 2.0, "command {command}: ripple {} %", 100.0 * (mx - mn) / command);
    }
}

#[test]
fn vrd_info_reports_the_torque_file_cross_check_of_a_motor_file() {
    // A motor file with `torque_file`, the tool's torque written with the opposite sign convention:
    // `vrd info --json` compares it with the model's co-energy torque and says the sign is flipped.
    let dir = std::env::temp_dir().join(format!("vrd-tqfile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let a = AnalyticSrm::SRM_8_6;
    std::fs::write(dir.join("flux.csv"), a.table(60, 21, 0.0)).unwrap();
    let mut t = String::from("position_deg,current_a,torque_nm\n");
    for k in 0..60 {
        let deg = k as f64;
        for i in [4.0, 8.0, 12.0, 16.0, 20.0] {
            t.push_str(&format!("{deg},{i},{}\n", -a.torque(f64::to_radians(deg), i)));
        }
    }
    std::fs::write(dir.join("torque.csv"), t).unwrap();
    let motor = "Motor(name: \"8/6 with torque\", geometry: Rotating(teeth: 6, phases: 4), resistance_ohm: 0.5, \
                 magnetics: Tabulated(file: \"flux.csv\", torque_file: \"torque.csv\"), flux_limit_wb: 0.6, \
                 mechanics: Rotor(inertia_kg_m2: 0.01, damping_nm_s_per_rad: 0.0))";
    std::fs::write(dir.join("m.ron"), motor).unwrap();
    let (ok, out, err) = crate::cli::vrd(&["info", dir.join("m.ron").to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let c = &j["torque_check"];
    assert_eq!(c["points"], 300, "{j}");
    assert_eq!(c["sign_flipped"], true, "{j}");
    assert!(c["rms_percent"].as_f64().unwrap() < 1.0, "{j}");
    std::fs::remove_dir_all(&dir).ok();
}

//! The tabulated 8/6 SRM: the shipped table is what its generator makes, the motor file loads, the
//! conformance kit passes, and the energy balance holds over a free-rotor run.

#[allow(dead_code)]
#[path = "../../examples/make_srm_table.rs"]
mod make_srm_table;

use vr_drive::core::conformance::{self, ConformanceOptions};
use vr_drive::core::tabulated::FluxMapRow;
use vr_drive::core::{Magnetics, Motor, MotorOde, Rk4};

fn rows(text: &str) -> Vec<FluxMapRow> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            FluxMapRow {
                position: rec[0].parse().unwrap(),
                current_a: rec[1].parse().unwrap(),
                flux_wb: rec[2].parse().unwrap(),
            }
        })
        .collect()
}

fn srm() -> Motor<Magnetics> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let text = std::fs::read_to_string(dir.join("srm-8-6.ron")).unwrap();
    vr_drive::core::file::parse_motor_file(&text)
        .unwrap()
        .into_motor_with(|f| Ok(rows(&std::fs::read_to_string(dir.join(f)).unwrap())))
        .unwrap()
}

#[test]
fn shipped_table_is_the_generators() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let shipped = std::fs::read_to_string(dir.join("srm-8-6-fluxmap.csv")).unwrap();
    assert_eq!(shipped, make_srm_table::table());
}

#[test]
fn tabulated_srm_passes_the_conformance_kit() {
    let m = srm();
    assert_eq!(m.n_phases(), 4);
    let lim = match m.magnetics() {
        Magnetics::Tabulated(t) => t.max_table_flux(),
        _ => panic!("tabulated expected"),
    };
    let r = conformance::check(
        m.magnetics(),
        m.period(),
        lim,
        &ConformanceOptions { derivative_tolerance: 2e-5, ..Default::default() },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(r.min_dcurrent_dflux > 0.0);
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
            *v = 40.0 * (((k / 50) + j) % 3) as f64 - 40.0;
        }
        let a = power(&y, &ode.voltages_v, &mut i);
        rk.step(&ode, k as f64 * h, &mut y, h);
        let b = power(&y, &ode.voltages_v, &mut i);
        e_in += 0.5 * (a.0 + b.0) * h;
        scale += 0.5 * (a.0.abs() + b.0.abs()) * h;
        e_cu += 0.5 * (a.1 + b.1) * h;
        e_d += 0.5 * (a.2 + b.2) * h;
    }
    let dw = m.magnetic_energy(y[p + 1], &y[..p]) - w0;
    let dk = m.kinetic_energy(y[p]);
    let residual = (e_in - (e_cu + dw + dk + e_d)).abs();
    assert!(residual < 1e-4 * scale, "residual {residual:.3e} of {scale:.3e} J");
}

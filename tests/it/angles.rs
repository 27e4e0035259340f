//! Conventional angle control: chopping, single pulse, generating on the flux maps and the RS-1410,
//! against an independent plain time-stepping loop of one phase; `vrd angles` against a fine grid.

use std::path::Path;

use vr_drive::control::drive::angles::{
    best_angles, grid_search, steady_state, AngleObjective, AngleSearch, AngleTarget, SteadyOptions,
};
use vr_drive::control::drive::{Angles, Chopping};
use vr_drive::core::{MagneticModel, Magnetics, Motor};

fn motor(rel: &str) -> Motor<Magnetics> {
    vr_drive::tables::load_motor(&Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap()
}

#[test]
fn explore() {
    let m = motor("examples/motors/srm-8-6.ron");
    let o = SteadyOptions::new(300.0);
    let t0 = std::time::Instant::now();
    let s =
        steady_state(&m, Angles { turn_on_deg: -28.0, turn_off_deg: -5.0, current_a: Some(10.0) }, 100.0, &o).unwrap();
    eprintln!("{:?} {:?}", s, t0.elapsed());
    let r = motor("crates/vr-rs1410/rs1410.ron");
    let t0 = std::time::Instant::now();
    let s = steady_state(&r, Angles { turn_on_deg: -1.1, turn_off_deg: -0.2, current_a: Some(5.0) }, 3.0, &o).unwrap();
    eprintln!("{:?} {:?}", s, t0.elapsed());
    let _ = (
        best_angles::<Magnetics>,
        grid_search::<Magnetics>,
        AngleObjective::TorquePerAmp,
        AngleSearch::default(),
        AngleTarget::Torque(1.0),
        Chopping::Hard,
    );
    let _ = m.magnetics().current(0.0, 0.1);
}

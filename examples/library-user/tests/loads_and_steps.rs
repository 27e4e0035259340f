//! The library alone loads every shipped drive file and the tabulated motor with one call each, and
//! a drive stepped period by period gives `Drive::run`'s figures (which `vrd simulate` prints).

use std::path::Path;

use vr_drive::core::MagneticModel;

fn examples() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

#[test]
fn every_shipped_drive_file_and_the_flux_map_motor_load_with_one_call() {
    let mut n = 0;
    for entry in std::fs::read_dir(examples().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            let d = vr_drive::tables::load_drive(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(d.plant.n_phases() >= 3);
            n += 1;
        }
    }
    assert!(n >= 7, "{n} drive files");
    let m = vr_drive::tables::load_motor(&examples().join("motors/srm-8-6.ron")).unwrap();
    assert!(m.magnetics().as_tabulated().is_some() && m.n_phases() == 4);
}

#[test]
fn a_stepped_drive_gives_the_figures_of_a_run() {
    for file in ["configs/srm-8-6-deadbeat.ron", "configs/rs1410-sliding-mode.ron"] {
        let path = examples().join(file);
        let mut a = vr_drive::tables::load_drive(&path).unwrap();
        a.duration_s = 0.01;
        let mut b = vr_drive::tables::load_drive(&path).unwrap();
        b.duration_s = 0.01;
        let (whole, _) = a.run(None).unwrap();
        let mut running = b.start(None).unwrap();
        while running.state().periods < running.planned_periods() {
            running.step_period().unwrap();
        }
        let (stepped, _) = running.finish();
        assert_eq!(whole.torque_mean, stepped.torque_mean, "{file}");
        assert_eq!(whole.torque_ripple_pp_percent, stepped.torque_ripple_pp_percent, "{file}");
        assert_eq!(whole.copper_loss_w, stepped.copper_loss_w, "{file}");
        assert_eq!(whole.max_switching_hz, stepped.max_switching_hz, "{file}");
    }
}

//! `vrd demo`: the main job on built-in defaults.

use std::path::Path;

use anyhow::Result;
use vr_drive::core::{file::parse_motor, MotorOde, Rk4};

pub fn run(_out: &Path) -> Result<()> {
    let motor = parse_motor(vr_drive::rs1410::RS1410_RON)?;
    crate::info::print_info(&crate::info::motor_info(&motor));
    println!("  (reference parameters of MODEL.md, not manufacturer data)\n");

    // Open loop: 15 V on phase 0 with the rotor free, a quarter step before alignment.
    let p = motor.n_phases();
    let mut ode = MotorOde::new(&motor);
    ode.voltages_v[0] = 15.0;
    let mut y = vec![0.0; p + 2];
    y[p + 1] = -0.25 * motor.period();
    let mut rk = Rk4::new(p + 2);
    let h = 1e-6;
    let mut current = vec![0.0; p];
    println!("open loop: 15 V on phase 0, free rotor from a quarter step before alignment");
    println!(
        "{:>8} {:>10} {:>10} {:>11} {:>12} {:>12}",
        "t (ms)", "flux (Wb)", "i (A)", "T (N·m)", "w (rad/s)", "x (mrad)"
    );
    for k in 0..=200_000usize {
        if k % 20_000 == 0 {
            let t = motor.currents_and_torque(y[p + 1], &y[..p], &mut current);
            println!(
                "{:8.1} {:10.4} {:10.3} {:11.2} {:12.4} {:12.4}",
                k as f64 * h * 1e3,
                y[0],
                current[0],
                t,
                y[p],
                y[p + 1] * 1e3
            );
        }
        rk.step(&ode, k as f64 * h, &mut y, h);
    }
    Ok(())
}

//! `vrd angles`: the best turn-on, turn-off and current of conventional angle control at a torque and
//! speed, under a bus and the motor's current limit (docs/CONTRACT.md, "Angle control").

use std::path::PathBuf;

use anyhow::{anyhow, Result};
use vr_drive::control::drive::angles::{
    best_angles, grid_search, AngleObjective, AngleSearch, AngleTarget, BestAngles, Losses, SteadyOptions,
};
use vr_drive::control::drive::Chopping;
use vr_drive::core::{Magnetics, Motor, PhaseGeometry};

/// Options of `vrd angles`.
#[derive(clap::Args)]
pub struct AnglesArgs {
    /// The motor file (RON).
    pub motor: PathBuf,
    /// Speed (rad/s or m/s, or with a unit: 750rpm), positive.
    #[arg(long, value_parser = crate::parse_speed)]
    pub speed: f64,
    /// Inverter bus voltage (V).
    #[arg(long)]
    pub bus_voltage: f64,
    /// Mean torque to deliver (N·m or N); negative: generating.
    #[arg(long, allow_negative_numbers = true, required_unless_present = "max_torque", conflicts_with = "max_torque")]
    pub torque: Option<f64>,
    /// The largest torque instead (with --generating: the largest braking torque).
    #[arg(long)]
    pub max_torque: bool,
    /// With --max-torque: generating angles (after alignment).
    #[arg(long)]
    pub generating: bool,
    /// torque-per-amp (least RMS current, the default), efficiency (least loss), ripple.
    #[arg(long, default_value = "torque-per-amp")]
    pub objective: String,
    /// hard (default) or soft.
    #[arg(long, default_value = "hard")]
    pub chopping: String,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Also search an N x N grid of the angles (each at its current) and report how close the
    /// optimizer came to it, and how long each took.
    #[arg(long, value_name = "N")]
    pub grid: Option<usize>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// How each steady-state point is simulated, and the losses beside the copper's.
#[derive(clap::Args, Clone)]
pub struct SimArgs {
    /// Half-width of the hysteresis band (A); default 2 % of the current limit (without one, of the current at the flux limit at alignment).
    #[arg(long)]
    pub band: Option<f64>,
    /// Sample rate of the hysteresis loop (Hz); default 2000 samples per tooth period (20 kHz-1 MHz).
    #[arg(long)]
    pub sample_rate: Option<f64>,
    /// Forward drop of a converter switch (V).
    #[arg(long, default_value_t = 0.0)]
    pub switch_drop: f64,
    /// Forward drop of a converter diode (V).
    #[arg(long, default_value_t = 0.0)]
    pub diode_drop: f64,
    /// Switching energy per transition per ampere (J/A).
    #[arg(long, default_value_t = 0.0)]
    pub switching_energy: f64,
}

impl SimArgs {
    /// The steady-state options on `motor` (its iron-loss law, if its file has one).
    pub fn options(&self, motor: &Motor<Magnetics>, bus: f64, chopping: Chopping) -> Result<SteadyOptions> {
        if !(bus.is_finite() && bus > 0.0) {
            return Err(anyhow!("--bus-voltage {bus}: must be a positive voltage"));
        }
        for (name, v) in [
            ("--switch-drop", self.switch_drop),
            ("--diode-drop", self.diode_drop),
            ("--switching-energy", self.switching_energy),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(anyhow!("{name} {v}: must be a non-negative number"));
            }
        }
        if let Some(b) = self.band {
            if !(b.is_finite() && b > 0.0) {
                return Err(anyhow!("--band {b}: must be a positive current in A"));
            }
        }
        if let Some(r) = self.sample_rate {
            if !(r.is_finite() && (1e3..=1e8).contains(&r)) {
                return Err(anyhow!("--sample-rate {r}: must be between 1 kHz and 100 MHz"));
            }
        }
        let mut o = SteadyOptions::new(bus);
        o.chopping = chopping;
        o.band_a = self.band;
        o.sample_rate_hz = self.sample_rate;
        o.losses = Losses {
            iron: motor.iron_loss(),
            switch_drop_v: self.switch_drop,
            diode_drop_v: self.diode_drop,
            switching_energy_j_per_a: self.switching_energy,
        };
        Ok(o)
    }
}

/// `hard` or `soft`.
pub fn parse_chopping(s: &str) -> Result<Chopping> {
    match s {
        "hard" => Ok(Chopping::Hard),
        "soft" => Ok(Chopping::Soft),
        _ => Err(anyhow!("--chopping {s}: expected hard or soft")),
    }
}

fn parse_objective(s: &str) -> Result<AngleObjective> {
    match s {
        "torque-per-amp" => Ok(AngleObjective::TorquePerAmp),
        "efficiency" => Ok(AngleObjective::Efficiency),
        "ripple" => Ok(AngleObjective::Ripple),
        _ => Err(anyhow!("--objective {s}: expected torque-per-amp, efficiency or ripple")),
    }
}

/// The contract's keys of one result.
pub fn result_json(b: &BestAngles) -> serde_json::Value {
    let s = &b.best.state;
    serde_json::json!({
        "turn_on_deg": s.angles.turn_on_deg,
        "turn_off_deg": s.angles.turn_off_deg,
        "current_a": s.angles.current_a,
        "band_a": s.band_a,
        "chopping": s.chopping,
        "torque_mean": s.torque_mean,
        "torque_ripple_pp_percent": s.torque_ripple_pp_percent,
        "rms_current_a": s.rms_current_a,
        "peak_current_a": s.peak_current_a,
        "copper_loss_w": s.copper_loss_w,
        "iron_loss_w": s.iron_loss_w,
        "converter_loss_w": s.converter_loss_w,
        "efficiency": s.efficiency,
        "mechanical_power_w": s.mechanical_power_w,
        "sample_rate_hz": s.sample_rate_hz,
        "energy_residual_percent": s.energy_residual_percent,
        "evaluations": b.evaluations,
        "simulations": b.simulations,
        "seconds": b.seconds,
    })
}

/// The objective's value of a result (smaller is better), and its name and unit.
fn objective_value(target: AngleTarget, objective: AngleObjective, b: &BestAngles) -> (f64, &'static str) {
    let s = &b.best.state;
    match (target, objective) {
        (AngleTarget::MaxTorque { .. }, _) => (s.torque_mean.abs(), "|torque|"),
        (_, AngleObjective::TorquePerAmp) => (s.rms_current_a, "rms current (A)"),
        (_, AngleObjective::Efficiency) => (s.copper_loss_w + s.iron_loss_w + s.converter_loss_w, "loss (W)"),
        (_, AngleObjective::Ripple) => (s.torque_ripple_pp_percent, "ripple p-p (%)"),
    }
}

pub fn run(a: &AnglesArgs) -> Result<()> {
    let motor = crate::load_motor(&a.motor)?;
    if !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(anyhow!("--speed {}: angle control needs a positive speed (turning forward)", a.speed));
    }
    let chopping = parse_chopping(&a.chopping)?;
    let objective = parse_objective(&a.objective)?;
    let o = a.sim.options(&motor, a.bus_voltage, chopping)?;
    let target = match a.torque {
        Some(t) if t.is_finite() && t != 0.0 => AngleTarget::Torque(t),
        Some(t) => return Err(anyhow!("--torque {t}: expected a finite non-zero torque (negative: generating)")),
        None => AngleTarget::MaxTorque { generating: a.generating },
    };
    if let Some(n) = a.grid {
        if !(2..=200).contains(&n) {
            return Err(anyhow!("--grid {n}: expected 2 to 200 points along each angle"));
        }
    }
    let spin = crate::spinner("searching the angles");
    let best = best_angles(&motor, a.speed, target, objective, &o, AngleSearch::default())?;
    let grid = match a.grid {
        Some(n) => Some(grid_search(&motor, a.speed, target, objective, &o, n)?),
        None => None,
    };
    if let Some(s) = spin {
        s.finish_and_clear();
    }
    let (value, what) = objective_value(target, objective, &best);
    let inputs = serde_json::json!({
        "motor": a.motor.display().to_string(), "speed": a.speed, "bus_voltage_v": a.bus_voltage,
        "torque": a.torque, "max_torque": a.max_torque, "generating": a.generating || a.torque.is_some_and(|t| t < 0.0),
        "objective": a.objective, "chopping": a.chopping, "band_a": a.sim.band, "sample_rate_hz": a.sim.sample_rate,
        "switch_drop_v": a.sim.switch_drop, "diode_drop_v": a.sim.diode_drop,
        "switching_energy_j_per_a": a.sim.switching_energy, "grid": a.grid,
        "iron_loss": o.losses.iron,
    });
    let comparison = grid.as_ref().map(|g| {
        let (gv, _) = objective_value(target, objective, g);
        // How much worse the optimizer is than the grid (percent; negative: better).
        let worse = match target {
            AngleTarget::MaxTorque { .. } => 100.0 * (gv - value) / gv.abs().max(1e-300),
            AngleTarget::Torque(_) => 100.0 * (value - gv) / gv.abs().max(1e-300),
        };
        (g, gv, worse)
    });
    if a.json {
        let mut v = result_json(&best);
        if let Some(o) = v.as_object_mut() {
            o.insert("inputs".into(), inputs);
            o.insert("objective_value".into(), value.into());
            if let Some((g, gv, worse)) = &comparison {
                let mut gj = result_json(g);
                if let Some(m) = gj.as_object_mut() {
                    m.insert("objective_value".into(), (*gv).into());
                    m.insert("points".into(), (a.grid.unwrap_or(0).pow(2)).into());
                }
                o.insert("grid".into(), gj);
                o.insert("worse_than_grid_percent".into(), (*worse).into());
            }
        }
        println!("{v}");
        return Ok(());
    }
    let tu = motor.geometry().kind().torque_unit();
    let s = &best.best.state;
    let current = s.angles.current_a.map_or_else(|| "single pulse".to_string(), |i| format!("{i:.3} A"));
    println!(
        "{}: {} at {} under {} V, {} chopping",
        motor.name(),
        match target {
            AngleTarget::Torque(t) => format!("{t} {tu}"),
            AngleTarget::MaxTorque { generating: false } => "largest motoring torque".into(),
            AngleTarget::MaxTorque { generating: true } => "largest generating torque".into(),
        },
        a.speed,
        a.bus_voltage,
        a.chopping
    );
    println!(
        "turn-on {:.3}°, turn-off {:.3}°, current {current} (band {:.3} A)",
        s.angles.turn_on_deg, s.angles.turn_off_deg, s.band_a
    );
    println!(
        "torque {:.4} {tu}, ripple {:.1} % p-p, rms current {:.3} A, peak {:.3} A",
        s.torque_mean, s.torque_ripple_pp_percent, s.rms_current_a, s.peak_current_a
    );
    println!(
        "losses: copper {:.2} W, iron {:.2} W, converter {:.2} W; efficiency {:.2} %",
        s.copper_loss_w,
        s.iron_loss_w,
        s.converter_loss_w,
        100.0 * s.efficiency
    );
    println!("{} angle pairs, {} steady-state simulations, {:.2} s", best.evaluations, best.simulations, best.seconds);
    if let Some((g, gv, worse)) = comparison {
        println!(
            "grid of {n} x {n}: {what} {gv:.5} (optimizer {value:.5}, {worse:+.2} % worse) at {:.3}°, {:.3}°; {} \
             simulations, {:.2} s",
            g.best.state.angles.turn_on_deg,
            g.best.state.angles.turn_off_deg,
            g.simulations,
            g.seconds,
            n = a.grid.unwrap_or(0)
        );
    }
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

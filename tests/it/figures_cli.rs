//! Honest figures everywhere: `vrd demo`, `vrd profile --compare` and `vrd map` print the numbers
//! `vrd profile --json` gives for the same strategy and design point; an unbounded peak is `null`
//! (or "unbounded") with its reason, never a grid artifact; the back-EMF peak and the bus peak are
//! both there, each under its own name.

use serde_json::Value;

use crate::cli::vrd;

/// The figure keys of `vrd profile --json` (all but `seconds`, the time spent, and `inputs`).
const FIGURES: [&str; 11] = [
    "strategy",
    "torque_mean",
    "torque_ripple_pp_percent",
    "mean_copper_loss_w",
    "peak_voltage_v",
    "peak_bus_voltage_v",
    "peak_voltage_reason",
    "max_flux_wb",
    "min_flux_wb",
    "peak_current_a",
    "warnings",
];

const RS1410: &str = "crates/vr-rs1410/rs1410.ron";
const SRM86: &str = "examples/motors/srm-8-6.ron";

fn json(args: &[&str]) -> Value {
    let (ok, out, err) = vrd(args);
    assert!(ok, "{args:?}: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"))
}

/// `vrd profile MOTOR --strategy S --torque T --speed W --samples N --bus-voltage V --json`: the
/// figures, or the error.
fn try_profile(motor: &str, strategy: &str, torque: f64, speed: f64, samples: u64, bus: f64) -> Result<Value, String> {
    let (t, w, n, b) = (torque.to_string(), speed.to_string(), samples.to_string(), bus.to_string());
    let args =
        ["profile", motor, "--strategy", strategy, "--torque", &t, "--speed", &w, "--samples", &n, "--bus-voltage", &b];
    let (ok, out, err) = vrd(&[&args[..], &["--json"]].concat());
    if ok {
        Ok(serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}")))
    } else {
        Err(err)
    }
}

/// As [`try_profile`], for a design that must succeed.
fn profile(motor: &str, strategy: &str, torque: f64, speed: f64, samples: u64, bus: f64) -> Value {
    try_profile(motor, strategy, torque, speed, samples, bus).unwrap_or_else(|e| panic!("{motor} {strategy}: {e}"))
}

/// Every figure of `got` is the one of `want` (`vrd profile --json`), exactly: the same design.
fn same_figures(got: &Value, want: &Value, what: &str) {
    for k in FIGURES {
        assert_eq!(got.get(k), want.get(k), "{what}: {k} differs from vrd profile --json:\n{got}\n{want}");
    }
}

/// A peak as a table shows it: one decimal, or "unbounded" for `null`.
fn cell(v: &Value) -> String {
    v.as_f64().map_or_else(|| "unbounded".to_string(), |v| format!("{v:.1}"))
}

/// A profile with a jump: no peak, with the reason.
fn unbounded(f: &Value, what: &str) {
    assert!(f["peak_voltage_v"].is_null() && f["peak_bus_voltage_v"].is_null(), "{what}: {f}");
    assert!(f["peak_voltage_reason"].as_str().unwrap_or("").contains("without bound"), "{what}: {f}");
}

/// A speed-scheduled design carries the bus: its bus peak (ohmic drop included) is within it, and
/// its back-EMF peak is a separate figure.
fn within_bus(f: &Value, bus: f64, what: &str) {
    let b = f["peak_bus_voltage_v"].as_f64().unwrap_or_else(|| panic!("{what}: no bus peak: {f}"));
    assert!(b <= bus * (1.0 + 1e-9), "{what}: bus peak {b} V above the {bus} V bus: {f}");
    assert!(f["peak_voltage_v"].as_f64().is_some_and(|v| v != b), "{what}: {f}");
}

/// The table in `out` (its header starts with `header`) names both peaks, and each of `rows` (JSON
/// figures) is a line whose loss, back-EMF peak and bus peak, from column `loss`, are the JSON's to
/// the printed precision.
fn table_shows(out: &str, header: &str, rows: &[Value], loss: usize) {
    let head = out.lines().find(|l| l.starts_with(header)).unwrap_or_else(|| panic!("no table: {out}"));
    assert!(head.contains("back-EMF V") && head.contains("bus V"), "{head}");
    for r in rows {
        let s = r["strategy"].as_str().unwrap();
        let line = out.lines().find(|l| l.starts_with(&format!("{s} "))).unwrap_or_else(|| panic!("{s}: {out}"));
        // The cells after the strategy's own words (a scan's best shape is named in several).
        let cells: Vec<&str> = line.split_whitespace().skip(s.split_whitespace().count() - 1).collect();
        assert_eq!(cells[loss], format!("{:.2}", r["mean_copper_loss_w"].as_f64().unwrap()), "{line}");
        assert_eq!(cells[loss + 1], cell(&r["peak_voltage_v"]), "{line}");
        assert_eq!(cells[loss + 2], cell(&r["peak_bus_voltage_v"]), "{line}");
    }
}

#[test]
fn demo_figures_are_those_of_vrd_profile_on_the_motor_it_identified() {
    let dir = std::env::temp_dir().join(format!("vrd-demo-figures-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let v = json(&["demo", "--out", d, "--json"]);
    let rows = v["profiles"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        let s = r["strategy"].as_str().unwrap();
        let i = &r["inputs"];
        let motor = i["motor"].as_str().unwrap();
        assert!(motor.ends_with("identified.ron"), "{r}");
        let want = profile(
            motor,
            i["strategy"].as_str().unwrap(),
            i["torque"].as_f64().unwrap(),
            i["speed"].as_f64().unwrap(),
            i["samples"].as_u64().unwrap(),
            i["bus_voltage_v"].as_f64().unwrap(),
        );
        same_figures(r, &want, &format!("demo {s}"));
        match s {
            "min-copper" => unbounded(r, "demo min-copper"),
            "speed-scheduled" => within_bus(r, 300.0, "demo speed-scheduled"),
            _ => {}
        }
    }
    // The text table: the same numbers to its precision, both peaks under their names.
    let (ok, out, err) = vrd(&["demo", "--out", d]);
    assert!(ok, "{err}");
    table_shows(&out, "profile ", rows, 2);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn compare_rows_are_those_of_vrd_profile_at_the_same_point() {
    for (motor, torque, speed) in [(RS1410, 170.0, std::f64::consts::PI), (SRM86, 5.0, 100.0)] {
        let (t, w) = (torque.to_string(), speed.to_string());
        let args = ["profile", motor, "--compare", "--torque", &t, "--speed", &w, "--samples", "120", "--bus-voltage"];
        let v = json(&[&args[..], &["300", "--json"]].concat());
        let rows = v["profiles"].as_array().unwrap();
        assert!(rows.len() >= 3, "{motor}: {v}");
        let row = |name: &str| rows.iter().find(|r| r["strategy"].as_str().is_some_and(|s| s.starts_with(name)));
        let figure = |name: &str, key: &str| row(name).and_then(|r| r[key].as_f64());
        // The best classic shapes of the scan: min-voltage's back-EMF peak and speed-scheduled's
        // loss are at most theirs.
        if let (Some(c), Some(v)) = (figure("best back-EMF", "peak_voltage_v"), figure("min-voltage", "peak_voltage_v"))
        {
            assert!(v <= c * (1.0 + 1e-6), "{motor}: min-voltage {v} V above the best classic shape's {c} V");
        }
        if let (Some(c), Some(v)) =
            (figure("best fitting", "mean_copper_loss_w"), figure("speed-scheduled", "mean_copper_loss_w"))
        {
            assert!(
                v <= c * (1.0 + 1e-6),
                "{motor}: speed-scheduled {v} W above the best fitting classic shape's {c} W"
            );
            within_bus(row("best fitting").unwrap(), 300.0, &format!("{motor} compare best fitting"));
        }
        for r in rows {
            let s = r["strategy"].as_str().unwrap();
            if s.starts_with("best ") {
                continue; // a scan's shape at its own overlap and turn-on: no `vrd profile` row to match
            }
            same_figures(r, &profile(motor, s, torque, speed, 120, 300.0), &format!("{motor} compare {s}"));
            if s == "speed-scheduled" {
                within_bus(r, 300.0, &format!("{motor} compare"));
            }
        }
        if motor == RS1410 {
            unbounded(&rows[0], "compare min-copper");
        }
        // The text table: each row's cells are the JSON's, to the printed precision.
        let (ok, out, err) = vrd(&[&args[..], &["300"]].concat());
        assert!(ok, "{err}");
        table_shows(&out, "strategy ", rows, 1);
    }
}

#[test]
fn map_points_are_those_of_vrd_profile_at_the_same_point() {
    let dir = std::env::temp_dir().join(format!("vrd-map-figures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (motor, torques, speeds) in [(RS1410, "100:170:2", "0:6:2"), (SRM86, "5:5:1", "50:100:2")] {
        for s in ["min-copper", "min-voltage", "speed-scheduled"] {
            let csv = dir.join(format!("{s}.csv"));
            let (c, m) = (csv.to_str().unwrap(), motor);
            let args = ["map", m, "--torque", torques, "--speed", speeds, "--bus-voltage", "300", "--samples", "60"];
            let v = json(&[&args[..], &["--strategy", s, "--csv", c, "--json"]].concat());
            let points = v["points"].as_array().unwrap();
            let text = std::fs::read_to_string(&csv).unwrap();
            assert_eq!(text.lines().count(), points.len() + 1, "{text}");
            for (p, line) in points.iter().zip(text.lines().skip(1)) {
                let (t, w) = (p["torque"].as_f64().unwrap(), p["speed"].as_f64().unwrap());
                let what = format!("{motor} map {s} at {t}, {w}");
                let want = match try_profile(motor, s, t, w, 60, 300.0) {
                    Ok(want) => want,
                    Err(e) => {
                        // No design there: the map says so, with the design's own reason.
                        assert!(!p["feasible"].as_bool().unwrap() && p["peak_voltage_v"].is_null(), "{what}: {p}");
                        let reason = p["reason"].as_str().unwrap();
                        assert!(!reason.is_empty() && e.contains(reason), "{what}: {reason} vs {e}");
                        continue;
                    }
                };
                for k in [
                    "mean_copper_loss_w",
                    "peak_voltage_v",
                    "peak_bus_voltage_v",
                    "peak_voltage_reason",
                    "peak_current_a",
                ] {
                    // The map's CSV has a column for the reason: `null` where `vrd profile` leaves the key out.
                    let (got, wanted) = (p.get(k).filter(|v| !v.is_null()), want.get(k).filter(|v| !v.is_null()));
                    assert_eq!(got, wanted, "{what}: {k}:\n{p}\n{want}");
                }
                if p["peak_voltage_v"].is_null() {
                    assert!(!p["feasible"].as_bool().unwrap(), "{what}: {p}");
                    assert!(!line.contains("NaN") && line.contains("without bound"), "{what}: CSV {line}");
                }
                if s == "speed-scheduled" && p["feasible"].as_bool().unwrap() {
                    within_bus(p, 300.0, &what);
                }
            }
            if motor == RS1410 && s == "min-copper" {
                let moving = points.iter().filter(|p| p["speed"].as_f64().unwrap() > 0.0);
                moving.for_each(|p| unbounded(p, "map min-copper"));
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

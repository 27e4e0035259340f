//! Operating maps at scale, every shortcut checked against the unshared computation: a map's cells
//! are what `vrd profile --json` and `vrd simulate --speed W --torque T --json` print at that point;
//! the text table (its frontier points only) is the whole map's; the designs a map shares across
//! speeds are the designs at each speed, bit for bit, on the separable RS-1410, the saturated 8/6
//! flux map and a quirky FEA-like table; a drive run again in a lane is a drive built afresh; a
//! map made again from its disk store designs nothing.

use serde_json::Value;
use vr_drive::control::design::{design, ClassicShape, DesignPoint, Strategy};
use vr_drive::control::drive::{SimSummary, TorqueCommand};
use vr_drive::map::{closed_loops_in, drive_file_at, speed_free};

use crate::cli::vrd;

const RS1410: &str = "crates/vr-rs1410/rs1410.ron";
const SRM86: &str = "examples/motors/srm-8-6.ron";
const QUIRKY: &str = "tests/data/quirks/srm-8-6-flat-noisy.ron";

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn json(args: &[&str]) -> Value {
    let (ok, out, err) = vrd(args);
    assert!(ok, "{args:?}: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"))
}

/// The strategies whose profile does not depend on the speed design the same profile at every
/// speed (their `design_speed` label aside); those whose bus constraint mixes speed and ohmic drop
/// do not, so a map designs them at every point.
#[test]
fn a_speed_free_design_is_the_design_at_every_speed() {
    for (file, torque, speeds, bus) in [
        (RS1410, 150.0, [0.5, 3.0, 6.0], 300.0),
        (SRM86, 10.0, [20.0, 60.0, 120.0], 300.0),
        (QUIRKY, 5.0, [20.0, 60.0, 120.0], 300.0),
    ] {
        let motor = vr_drive::tables::load_motor(&root().join(file)).unwrap();
        let at = |s: Strategy, speed: f64| {
            design(&motor, s, &DesignPoint { torque, speed, samples: 60, bus_voltage_v: Some(bus) })
        };
        for s in [Strategy::MinCopper, Strategy::MinVoltage, Strategy::Classic(ClassicShape::Cubic)] {
            assert!(speed_free(s));
            let shared = design(&motor, s, &DesignPoint { torque, speed: 0.0, samples: 60, bus_voltage_v: None });
            for w in speeds {
                match (&shared, at(s, w)) {
                    (Ok(a), Ok(b)) => {
                        assert_eq!(a.flux_wb, b.flux_wb, "{file} {s:?} at {w}");
                        assert_eq!((&a.strategy, &a.notes, a.design_torque), (&b.strategy, &b.notes, b.design_torque));
                    }
                    (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{file} {s:?} at {w}"),
                    (a, b) => panic!("{file} {s:?} at {w}: {a:?} vs {b:?}"),
                }
            }
        }
        // Speed-scheduled is not speed-free: where the bus binds, its profile changes with the speed.
        assert!(!speed_free(Strategy::SpeedScheduled) && !speed_free(Strategy::MinBusVoltage));
        let profiles: Vec<_> = speeds.iter().filter_map(|w| at(Strategy::SpeedScheduled, *w).ok()).collect();
        assert!(profiles.windows(2).any(|p| p[0].flux_wb != p[1].flux_wb), "{file}");
    }
}

/// Each closed-loop cell of `vrd map --closed-loop` (its lanes run one built drive again at each
/// point) is what `vrd simulate --speed W --torque T --json` prints there (a drive built for that
/// point, in a process of its own): sampled cells, on the RS-1410's best loop and the 8/6 flux map's
/// deadbeat drive. The processes share a profile store (the 8/6 feedforward's design takes seconds;
/// a stored profile reads back bit for bit).
#[test]
fn closed_loop_cells_are_those_of_vrd_simulate() {
    let dir = std::env::temp_dir().join(format!("vrd-map-cells-{}", std::process::id()));
    let store = dir.to_str().unwrap();
    for (motor, drive, torques, speeds) in [
        (RS1410, "examples/configs/rs1410-best.ron", "60:180:3", "1:6:3"),
        (SRM86, "examples/configs/srm-8-6-deadbeat.ron", "6:12:2", "20:60:2"),
    ] {
        let args = [
            "map",
            motor,
            "--strategy",
            "speed-scheduled",
            "--torque",
            torques,
            "--speed",
            speeds,
            "--bus-voltage",
            "300",
            "--samples",
            "60",
            "--closed-loop",
            drive,
            "--json",
            "--profile-cache",
            store,
        ];
        let v = json(&args);
        let points = v["points"].as_array().unwrap();
        let feasible: Vec<&Value> = points.iter().filter(|p| p["feasible"].as_bool().unwrap()).collect();
        assert!(feasible.len() >= 3, "{motor}: {v}");
        for p in points {
            // A closed loop at every feasible point and only there.
            assert_eq!(p["feasible"].as_bool().unwrap(), !p["closed_loop_ripple_pp_percent"].is_null(), "{p}");
        }
        check_throughput(&v["closed_loops"], feasible.len(), drive);
        // The first, the last and a middle feasible cell.
        for p in [feasible[0], feasible[feasible.len() / 2], feasible[feasible.len() - 1]] {
            let (t, w) = (p["torque"].as_f64().unwrap().to_string(), p["speed"].as_f64().unwrap().to_string());
            let s = json(&["simulate", drive, "--speed", &w, "--torque", &t, "--json", "--profile-cache", store]);
            assert_eq!(p["closed_loop_ripple_pp_percent"], s["torque_ripple_pp_percent"], "{drive} at {t}, {w}: {s}");
            assert_eq!(p["closed_loop_switching_hz"], s["max_switching_hz"], "{drive} at {t}, {w}: {s}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `vrd map --closed-loop --json`'s `closed_loops` (issue 22's throughput) for `runs` closed loops of
/// `drive`: every run counted, the simulated time that of the drive file's runs, the lanes' busy time
/// (the runs' own wall times) within the wall time of the lanes together, and the throughput
/// simulated seconds per wall second per core.
fn check_throughput(t: &Value, runs: usize, drive: &str) {
    let file = vr_drive::tables::read_drive_file(&root().join(drive)).unwrap();
    let f = |k: &str| t[k].as_f64().unwrap_or_else(|| panic!("{drive}: closed_loops.{k}: {t}"));
    assert_eq!((t["runs"].as_u64(), t["failed"].as_u64()), (Some(runs as u64), Some(0)), "{drive}: {t}");
    assert!((f("simulated_s") - runs as f64 * file.duration_s).abs() <= 1e-12 * f("simulated_s"), "{drive}: {t}");
    let lanes = f("lanes");
    assert!(lanes >= 1.0 && lanes <= runs as f64, "{drive}: {t}");
    // Each lane runs its points one after the other inside the lanes' wall time.
    assert!(f("run_s") > 0.0 && f("run_s") <= f("wall_s") * lanes, "{drive}: {t}");
    let rate = f("simulated_s_per_wall_s_per_core");
    assert!((rate - f("simulated_s") / (f("wall_s") * lanes)).abs() <= 1e-9 * rate, "{drive}: {t}");
}

/// The summary of a run, its wall time left out.
fn summary(mut s: SimSummary) -> String {
    s.seconds = 0.0;
    format!("{s:?}")
}

/// A lane runs one built drive at point after point; every run is the run of a drive built for its
/// point: the paper's sliding-mode loop, the best loop (deadbeat, PWM) and the 8/6 flux map's
/// deadbeat drive, points out of order.
#[test]
fn a_lane_runs_each_point_as_a_fresh_drive_would() {
    for (name, ops) in [
        ("rs1410-sliding-mode.ron", vec![(170.0, 3.0), (60.0, 0.5), (120.0, 6.0), (170.0, 3.0)]),
        ("rs1410-best.ron", vec![(150.0, 6.0), (30.0, 1.0), (100.0, 3.0)]),
        ("srm-8-6-deadbeat.ron", vec![(12.0, 60.0), (6.0, 20.0), (9.0, 40.0)]),
    ] {
        let path = root().join("examples/configs").join(name);
        let mut file = vr_drive::tables::read_drive_file(&path).unwrap();
        file.duration_s = 0.01;
        // A command past the builder's bound (100 x the phases' peak torque) among them: a fresh
        // build refuses it, and so must a lane's drive built for another point.
        let mut ops = ops;
        ops.insert(1, (1e9, 2.0));
        let fresh: Vec<Result<String, String>> = ops
            .iter()
            .map(|(t, w)| {
                let mut d =
                    vr_drive::tables::build_drive(&path, drive_file_at(&file, *t, *w)).map_err(|e| e.to_string())?;
                Ok(summary(d.run(None).unwrap().0))
            })
            .collect();
        assert!(fresh[1].as_ref().is_err_and(|e| e.contains("100 times the motor's phases at their peak torque")));
        // One lane runs every point on one drive; two share them out.
        for lanes in [1, 2] {
            let runs = closed_loops_in(lanes, &path, &file, &ops, &|| {});
            assert_eq!(runs.len(), ops.len());
            for (((t, w), r), want) in ops.iter().zip(runs).zip(&fresh) {
                assert_eq!(&r.map(summary), want, "{name} at {t}, {w}, {lanes} lanes");
            }
        }
        // The stepping API finds the same bound when first asked (a new command), not at the start.
        let mut d = vr_drive::tables::build_drive(&path, drive_file_at(&file, ops[0].0, ops[0].1)).unwrap();
        let mut running = d.start(None).unwrap();
        let e = running.set_torque_command(TorqueCommand::Constant(1e9)).unwrap_err().to_string();
        let bound = |m: &str| m.split_once('±').map(|x| x.1.split_whitespace().next().unwrap_or("").to_string());
        let built = fresh[1].as_ref().unwrap_err();
        assert!(bound(&e).is_some() && bound(&e) == bound(built), "{e} against {built}");
        running.set_torque_command(TorqueCommand::Constant(ops[2].0)).unwrap();
    }
}

/// The text table of `vrd map` is computed from the frontier points only (each torque's top speed
/// down to its first feasible point): it is the table of the whole map (`--json`), on the RS-1410
/// (where the bus ends the speed-scheduled range below the top speed) and on the 8/6 flux map with
/// three strategies; with `--closed-loop`, its closed-loop table is the whole map's cells there.
#[test]
fn the_text_table_is_that_of_the_whole_map() {
    for (motor, torques, speeds, strategies, drive) in [
        (RS1410, "150:197:3", "4:8:5", vec!["speed-scheduled"], Some("examples/configs/rs1410-best.ron")),
        (SRM86, "5:15:3", "100:300:3", vec!["min-copper", "min-voltage", "speed-scheduled"], None),
    ] {
        for s in &strategies {
            let mut args = vec!["map", motor, "--strategy", s, "--torque", torques, "--speed", speeds];
            args.extend(["--bus-voltage", "300", "--samples", "60"]);
            if let Some(d) = drive {
                args.extend(["--closed-loop", d]);
            }
            let (ok, text, err) = vrd(&args);
            assert!(ok, "{err}");
            let whole = json(&[&args[..], &["--json"]].concat());
            let points = whole["points"].as_array().unwrap();
            // The tables' rows: a torque, then the cells.
            let mut rows =
                text.lines().filter(|l| l.split_whitespace().next().is_some_and(|w| w.parse::<f64>().is_ok()));
            let torques: Vec<f64> = vr_drive::map::parse_range("torque", torques).unwrap();
            let mut frontier_points = Vec::new();
            for t in &torques {
                let top = points
                    .iter()
                    .filter(|p| p["torque"].as_f64() == Some(*t) && p["feasible"].as_bool().unwrap())
                    .max_by(|a, b| a["speed"].as_f64().unwrap().total_cmp(&b["speed"].as_f64().unwrap()));
                let row = rows.next().unwrap_or_else(|| panic!("{motor} {s}: no row for {t}:\n{text}"));
                let cell = row.split_whitespace().nth(1).unwrap();
                match top {
                    Some(p) => assert_eq!(cell, format!("{:.4}", p["speed"].as_f64().unwrap()), "{motor} {s} {t}"),
                    None => assert_eq!(cell, "none", "{motor} {s} {t}"),
                }
                frontier_points.push(top);
            }
            if let Some(d) = drive {
                // The closed loops' throughput, the text's last line, is the JSON's (`check_throughput`)
                // in words (each run counted; the rate is of that process's own runs).
                let line = text.lines().last().unwrap_or_default();
                let runs = frontier_points.iter().flatten().count();
                assert!(
                    line.starts_with(&format!("closed loops: {runs} runs, "))
                        && line.ends_with("simulated s per wall s per core"),
                    "{motor} {s}: {text}"
                );
                check_throughput(&whole["closed_loops"], operating_points_of(points), d);
                for (t, top) in torques.iter().zip(frontier_points) {
                    let row = rows.next().unwrap_or_else(|| panic!("{motor} {s}: no closed-loop row for {t}:\n{text}"));
                    let cells: Vec<&str> = row.split_whitespace().skip(1).collect();
                    match top {
                        Some(p) => {
                            let r = p["closed_loop_ripple_pp_percent"].as_f64().unwrap();
                            let f = p["closed_loop_switching_hz"].as_f64().unwrap();
                            assert_eq!(cells, [format!("{r:.2}"), format!("{:.1}", f / 1e3)], "{motor} {s} {t}");
                        }
                        None => assert_eq!(cells, ["none"], "{motor} {s} {t}"),
                    }
                }
            }
            // Below some torque's top speed the map is infeasible: the frontier is not trivially the top.
            if motor == RS1410 {
                assert!(text.contains("none") || points.iter().any(|p| !p["feasible"].as_bool().unwrap()), "{text}");
            }
        }
    }
}

/// The feasible points of a JSON map (one strategy: one closed loop each).
fn operating_points_of(points: &[Value]) -> usize {
    points.iter().filter(|p| p["feasible"].as_bool().unwrap()).count()
}

/// A map made again with `--profile-cache` designs nothing: every file of the store (the profiles,
/// and the points where the bus is too low) is read, none written again, and the map is the same.
#[test]
fn a_map_made_again_from_its_store_designs_nothing() {
    let dir = std::env::temp_dir().join(format!("vrd-map-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.to_str().unwrap();
    let args = [
        "map",
        RS1410,
        "--strategy",
        "speed-scheduled",
        "--torque",
        "150:190:2",
        "--speed",
        "5:8:2",
        "--bus-voltage",
        "300",
        "--samples",
        "60",
        "--json",
        "--profile-cache",
        d,
    ];
    let first = json(&args);
    let stamps = || {
        let mut v: Vec<(String, std::time::SystemTime)> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap())
            .map(|e| (e.file_name().to_string_lossy().into_owned(), e.metadata().unwrap().modified().unwrap()))
            .collect();
        v.sort();
        v
    };
    let before = stamps();
    let profiles = before.iter().filter(|(n, _)| n.ends_with(".profile")).count();
    let errors = before.iter().filter(|(n, _)| n.ends_with(".error")).count();
    let points = first["points"].as_array().unwrap();
    let too_low = points.iter().filter(|p| p["reason"].as_str().unwrap().contains("too low")).count();
    assert!(too_low >= 1, "{first}");
    assert_eq!(errors, too_low, "{before:?}");
    assert_eq!(profiles + errors, points.len(), "{before:?}");
    std::thread::sleep(std::time::Duration::from_millis(20));
    let again = json(&args);
    assert_eq!(again, first);
    assert_eq!(stamps(), before, "a file of the store was written again: a design was made");
    std::fs::remove_dir_all(&dir).ok();
}

/// A closed-loop drive file that does not build is refused before the map is made, with the
/// build's own error (the file named, the largest feasible torque given), not a map of empty cells.
#[test]
fn a_closed_loop_file_that_does_not_build_is_refused() {
    let dir = std::env::temp_dir().join(format!("vrd-map-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root().join("examples/configs/rs1410-best.ron")).unwrap();
    let motor = root().join("crates/vr-rs1410/rs1410.ron");
    let bad = text
        .replace("torque: 170.0,", "torque: 250.0,")
        .replace("\"../../crates/vr-rs1410/rs1410.ron\"", &format!("{:?}", motor.to_str().unwrap()));
    let path = dir.join("bad.ron");
    std::fs::write(&path, bad).unwrap();
    let args = ["map", RS1410, "--strategy", "min-voltage", "--torque", "100:150:2", "--speed", "1:2:2"];
    let (ok, out, err) = vrd(&[&args[..], &["--bus-voltage", "300", "--closed-loop", path.to_str().unwrap()]].concat());
    assert!(!ok && out.is_empty(), "{out}");
    assert!(err.contains("bad.ron") && err.contains("largest feasible is 197.0966"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A row's [`ScheduledDesigner`] (what `vrd map` designs a speed-scheduled torque's speeds with,
/// its speed-free work done once) designs at each speed exactly what [`speed_scheduled`] designs
/// there alone, bit for bit, its errors included: on the separable RS-1410 (where the copper
/// optimum fits, where the bus binds, where it is too low), the saturated 8/6 flux map and a
/// quirky FEA-like table; speeds out of order, so that no speed's work is another's start.
#[test]
fn a_row_designer_designs_what_speed_scheduled_designs_alone() {
    use vr_drive::control::design::{speed_scheduled, ScheduledDesigner, SlpOptions};
    let o = SlpOptions::default();
    for (file, torque, speeds, bus) in [
        (RS1410, 170.0, vec![6.0, 0.5, 2.0, 0.0, 9.0, 4.0], 300.0),
        (SRM86, 10.0, vec![200.0, 20.0, 400.0], 300.0),
        (QUIRKY, 5.0, vec![150.0, 30.0], 300.0),
    ] {
        let motor = vr_drive::tables::load_motor(&root().join(file)).unwrap();
        let designer = ScheduledDesigner::new(&motor, torque, 48, &o).unwrap();
        let mut kinds = std::collections::BTreeSet::new();
        for w in speeds.iter().copied().chain([-1.0, f64::NAN]) {
            let alone = speed_scheduled(&motor, torque, w, bus, 48, &o);
            let shared = designer.design(w, bus);
            match (&alone, &shared) {
                (Ok(a), Ok(b)) => {
                    assert_eq!(a, b, "{file} at {w}");
                    let copper = vr_drive::control::design::min_copper(&motor, torque, 48).unwrap();
                    kinds.insert(if a.flux_wb == copper.flux_wb { "copper" } else { "under the bus" });
                }
                (Err(a), Err(b)) => {
                    assert_eq!(a.to_string(), b.to_string(), "{file} at {w}");
                    kinds.insert(if a.to_string().contains("too low") { "too low" } else { "refused" });
                }
                _ => panic!("{file} at {w}: {alone:?} vs {shared:?}"),
            }
        }
        // A bad bus, and a torque past the largest feasible one, are refused as alone.
        for (t, v) in [(torque, 0.0), (torque, f64::INFINITY), (1e6, bus)] {
            let alone = speed_scheduled(&motor, t, 1.0, v, 48, &o).unwrap_err().to_string();
            let shared = ScheduledDesigner::new(&motor, t, 48, &o).and_then(|d| d.design(1.0, v));
            assert_eq!(alone, shared.unwrap_err().to_string(), "{file} {t} {v}");
        }
        if file == RS1410 {
            assert_eq!(kinds.len(), 4, "{file}: every branch met: {kinds:?}");
        }
    }
}

/// Where the bus does not bind, speed-scheduled is min-copper itself (eqs. 21-25): min-copper
/// solves the same problem without the bus constraint, so an optimum of that relaxation which
/// meets the constraint is the constrained optimum; and nowhere is speed-scheduled less lossy than
/// min-copper. On every motor here the copper optimum hands the torque from phase to phase with a
/// jump or a square-root edge (its peak slope `dPhi/dx` grows by 1.41 or more each time the samples
/// double: written out here, not `has_jump`), so the
/// bus binds at every speed above zero: at rest (the bus peak `r max i` checked here from the
/// model's currents) the design is the copper profile bit for bit, above zero it is another one,
/// lossier. The RS-1410, the saturated 8/6 and 6/4 flux maps and the linear motor.
#[test]
fn speed_scheduled_is_min_copper_where_the_bus_does_not_bind() {
    use vr_drive::control::design::{min_copper, speed_scheduled, SlpOptions};
    use vr_drive::core::MagneticModel;
    let o = SlpOptions::default();
    for (file, torque, speeds) in [
        (RS1410, 150.0, [0.5, 3.0]),
        (SRM86, 10.0, [20.0, 60.0]),
        ("examples/motors/srm-6-4.ron", 10.0, [20.0, 60.0]),
        ("crates/vr-linear/linear-example.ron", 100.0, [0.1, 1.0]),
    ] {
        let motor = vr_drive::tables::load_motor(&root().join(file)).unwrap();
        let (n, bus) = (48, 300.0);
        let copper = min_copper(&motor, torque, n).unwrap();
        // The peak of `|Phi(n+1) - Phi(n-1)|` on n, 2n and 4n samples: doubling at each refinement.
        let slopes: Vec<f64> = [n, 2 * n, 4 * n]
            .iter()
            .map(|&m| {
                let phi = min_copper(&motor, torque, m).unwrap().flux_wb;
                let d = (0..m).map(|k| (phi[(k + 1) % m] - phi[(k + m - 1) % m]).abs()).fold(0.0, f64::max);
                d * m as f64 / (2.0 * motor.period())
            })
            .collect();
        assert!(slopes[1] > 1.3 * slopes[0] && slopes[2] > 1.3 * slopes[1], "{file}: {slopes:?}");
        let dx = motor.period() / n as f64;
        let drop_v = (0..n)
            .map(|k| motor.resistance_ohm() * motor.magnetics().current(k as f64 * dx, copper.flux_wb[k]).abs())
            .fold(0.0, f64::max);
        assert!(drop_v < bus, "{file}: {drop_v}");
        let at_rest = speed_scheduled(&motor, torque, 0.0, bus, n, &o).unwrap();
        assert_eq!(at_rest.flux_wb, copper.flux_wb, "{file}");
        let copper_loss = copper.metrics(&motor, 0.0).mean_copper_loss_w;
        for w in speeds {
            let p = speed_scheduled(&motor, torque, w, bus, n, &o).unwrap();
            let m = p.metrics(&motor, w);
            assert!(
                p.flux_wb != copper.flux_wb && m.mean_copper_loss_w > copper_loss,
                "{file} at {w}: same {} loss {} copper {copper_loss} strategy {} notes {:?}",
                p.flux_wb == copper.flux_wb,
                m.mean_copper_loss_w,
                p.strategy,
                p.notes
            );
            assert!(m.peak_bus_voltage_v.unwrap() <= bus * (1.0 + 1e-9), "{file} at {w}");
        }
    }
}

/// A whole speed-scheduled map (its rows designed with one designer each, through the profile
/// cache) is the map of points designed one by one (`point_of`, the cache cleared between):
/// the RS-1410 from where the copper optimum fits to where the bus is too low, and the 8/6 flux map.
#[test]
fn a_scheduled_map_is_its_points_designed_one_by_one() {
    use vr_drive::control::drive::clear_profile_cache;
    for (file, torques, speeds, n) in
        [(RS1410, vec![60.0, 185.0], vec![0.5, 4.5, 7.5], 39), (SRM86, vec![8.0], vec![20.0, 250.0], 44)]
    {
        let motor = vr_drive::tables::load_motor(&root().join(file)).unwrap();
        let map = vr_drive::map::compute(&motor, &[Strategy::SpeedScheduled], &torques, &speeds, 300.0, n, &|_| {});
        clear_profile_cache();
        let mut k = 0;
        for t in &torques {
            for w in &speeds {
                let alone = vr_drive::map::point_of(&motor, Strategy::SpeedScheduled, *t, *w, 300.0, n);
                assert_eq!(format!("{:?}", map[k]), format!("{alone:?}"), "{file} at {t}, {w}");
                k += 1;
            }
        }
        if file == RS1410 {
            let reasons: Vec<&str> = map.iter().map(|p| p.reason.as_str()).collect();
            assert!(map.iter().any(|p| p.feasible) && reasons.iter().any(|r| r.contains("too low")), "{reasons:?}");
        }
    }
}

/// A torque above the largest ripple-free one is refused by speed-scheduled under its own name, the
/// largest feasible torque given (197.0966 N·m on the RS-1410, `vrd info`'s 197.1), by `vrd profile`
/// and in the map's cell alike.
#[test]
fn speed_scheduled_refuses_too_high_a_torque_by_its_own_name() {
    let (ok, _, err) = vrd(&[
        "profile",
        RS1410,
        "--strategy",
        "speed-scheduled",
        "--torque",
        "200",
        "--speed",
        "3",
        "--bus-voltage",
        "300",
    ]);
    let expected = "torque 200 is infeasible for the speed-scheduled strategy: the largest feasible is 197.0966";
    assert!(!ok && err.contains(expected), "{err}");
    let v = json(&[
        "map",
        RS1410,
        "--strategy",
        "speed-scheduled",
        "--torque",
        "200:200:1",
        "--speed",
        "1:3:2",
        "--bus-voltage",
        "300",
        "--json",
    ]);
    for p in v["points"].as_array().unwrap() {
        assert!(!p["feasible"].as_bool().unwrap() && p["reason"].as_str().unwrap().starts_with(expected), "{p}");
    }
}

/// The summaries of `drives` run one by one ([`Drive::run`]), their wall time left out.
fn each_alone<M: vr_drive::core::MagneticModel>(drives: &mut [vr_drive::control::drive::Drive<M>]) -> Vec<String> {
    drives.iter_mut().map(|d| summary(d.run(None).unwrap().0)).collect()
}

/// Lanes stepped together (`run_lanes`: the plant's steps of four drives side by side) give each
/// drive the figures of its own run, to the bit: nine points of the 21 x 21 map of the best loop
/// (deadbeat, PWM: each lane's switching instants its own), two groups of four and one alone. The
/// lanes must really step together, nearly every period (a period whose lanes differ in their
/// step count steps alone), and `vrd map`'s closed loops (`closed_loops_in`) take that path.
#[test]
fn lanes_stepped_together_are_each_drives_own_run_to_the_bit() {
    use vr_drive::control::drive::run_lanes_counted;
    let path = root().join("examples/configs/rs1410-best.ron");
    let mut file = vr_drive::tables::read_drive_file(&path).unwrap();
    file.duration_s = 0.02;
    // As `closed_loops_in` groups a map's points: by speed.
    let ops = [
        (20.0, 0.5),
        (191.0, 0.5),
        (56.0, 0.8),
        (128.0, 0.8),
        (164.0, 6.5),
        (110.0, 6.5),
        (38.0, 6.5),
        (146.0, 6.5),
        (92.0, 3.5),
    ];
    let build = |&(t, w): &(f64, f64)| vr_drive::tables::build_drive(&path, drive_file_at(&file, t, w)).unwrap();
    let alone = each_alone(&mut ops.iter().map(build).collect::<Vec<_>>());
    let mut drives: Vec<_> = ops.iter().map(build).collect();
    let (runs, counts) = run_lanes_counted(&mut drives);
    for ((p, r), want) in ops.iter().zip(runs).zip(&alone) {
        assert_eq!(&summary(r.unwrap()), want, "at {p:?}");
    }
    let periods = 500; // 0.02 s at 25 kHz
    assert_eq!(counts.together + counts.alone, ops.len() * periods, "{counts:?}");
    assert!(counts.together >= 8 * periods * 8 / 10, "{counts:?}");
    for lanes in [1, 2] {
        let runs = closed_loops_in(lanes, &path, &file, &ops, &|| {});
        for ((p, r), want) in ops.iter().zip(runs).zip(&alone) {
            assert_eq!(&summary(r.unwrap()), want, "at {p:?}, {lanes} threads");
        }
    }
}

/// The lanes' rare cases, to the bit: a classic linear profile under the deadbeat loop drives
/// phases down to zero flux, where the half-bridge's diodes stop them (the exact input of such a
/// step, Simpson's midpoint of a phase stopped within it); four points stepped together against
/// each run alone. The trace of one run alone shows that phases do stop at zero flux.
#[test]
fn lanes_stepped_together_stop_phases_at_zero_flux_as_a_run_alone_does() {
    use vr_drive::control::drive::{run_lanes_counted, DeadbeatFlux, DriveBuilder, FluxObserver, Load};
    use vr_drive::control::{ProfileTable, TableFeedforward};
    let motor = vr_drive::rs1410::rs1410();
    let point = DesignPoint { torque: 120.0, speed: 3.0, samples: 360, bus_voltage_v: None };
    let table = ProfileTable::new(design(&motor, Strategy::Classic(ClassicShape::Linear), &point).unwrap()).unwrap();
    let build = |&(t, w): &(f64, f64)| {
        DriveBuilder::new(motor.clone())
            .feedforward(Box::new(TableFeedforward::new("linear", table.clone())))
            .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
            .load(Load::ConstantSpeed { speed: w })
            .torque_command(TorqueCommand::Constant(t))
            .duration_s(0.02)
            .build()
            .unwrap()
    };
    let ops = [(100.0, 3.0), (60.0, 3.0), (120.0, 3.0), (80.0, 3.0)];
    let (_, trace) = build(&ops[0]).run(Some(1)).unwrap();
    let trace = trace.unwrap();
    let stopped = trace.iter().filter(|r| (0..3).any(|j| r.flux_wb(j) == Some(0.0))).count();
    assert!(stopped > 100, "{stopped} rows with a phase at zero flux");
    let alone = each_alone(&mut ops.iter().map(build).collect::<Vec<_>>());
    let mut drives: Vec<_> = ops.iter().map(build).collect();
    let (runs, counts) = run_lanes_counted(&mut drives);
    for ((p, r), want) in ops.iter().zip(runs).zip(&alone) {
        assert_eq!(&summary(r.unwrap()), want, "at {p:?}");
    }
    assert!(counts.together >= 4 * 500 * 8 / 10, "{counts:?}");
}

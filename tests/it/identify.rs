//! Identification from the shared campaigns (when `../shared` is beside the repository, as in CI and
//! on the developers' machines) and the `vrd identify` command line.

use std::path::{Path, PathBuf};

use crate::cli::vrd;

fn campaign(name: &str) -> Option<(PathBuf, PathBuf)> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/identification").join(name);
    let f = d.join("flux_experiment.csv");
    let t = d.join("torque_experiment.csv");
    (f.exists() && t.exists()).then_some((f, t))
}

/// `vrd identify --flux F --torque T --teeth 150 --phases 3` with `resistance` and more arguments.
fn identify(f: &Path, t: &Path, resistance: &str, more: &[&str]) -> (bool, String, String) {
    let mut a = vec!["identify", "--flux", f.to_str().unwrap(), "--torque", t.to_str().unwrap()];
    a.extend(["--teeth", "150", "--phases", "3", "--resistance", resistance]);
    a.extend_from_slice(more);
    vrd(&a)
}

fn identify_json(f: &Path, t: &Path, method: &str) -> serde_json::Value {
    let (ok, out, err) = identify(f, t, "1.5", &["--method", method, "--json"]);
    assert!(ok, "{err}");
    serde_json::from_str(&out).expect("one JSON object")
}

#[test]
fn shared_rs1410_campaign_meets_the_targets() {
    let Some((f, t)) = campaign("rs1410") else {
        eprintln!("shared campaigns not present: skipped");
        return;
    };
    let b = identify_json(&f, &t, "b");
    let reference = [-6.0, 0.9, -0.2];
    let cos = b["reluctance_cos"].as_array().unwrap();
    assert_eq!(cos.len(), 3, "{b}");
    for (c, r) in cos.iter().zip(reference) {
        let c = c.as_f64().unwrap();
        assert!((c - r).abs() <= 0.03 * r.abs(), "R: {c} vs {r}");
    }
    assert!(b["torque_error_percent"].as_f64().unwrap() <= 1.0, "{b}");
    assert!(b["current_error_percent"].as_f64().unwrap() <= 0.3, "{b}");
    assert_eq!(b["r0"].as_f64(), Some(0.0));
    let a = identify_json(&f, &t, "a");
    let r1 = a["reluctance_cos"][0].as_f64().unwrap();
    assert!((r1 + 6.0).abs() <= 0.05 * 6.0, "{a}");
}

#[test]
fn identified_motor_file_is_valid_and_errors_name_file_and_line() {
    let Some((f, t)) = campaign("rs1410") else { return };
    let dir = std::env::temp_dir().join(format!("vrd-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("identified.ron");
    let (ok, _, err) =
        identify(&f, &t, "1.5", &["--method", "b", "--out", out.to_str().unwrap(), "--plot", dir.to_str().unwrap()]);
    assert!(ok, "{err}");
    let (ok, msg, err) = vrd(&["check", out.to_str().unwrap()]);
    assert!(ok && msg.contains("ok"), "{err}");
    for fig in ["fig6-flux-curves.svg", "fig7-reluctance.svg", "fig8-iron.svg", "fig9-torque.svg", "fig10-current.svg"]
    {
        assert!(dir.join(fig).exists(), "{fig}");
    }
    // Text in a number field: file, line and column.
    let text = std::fs::read_to_string(&t).unwrap();
    let bad = dir.join("bad_torque.csv");
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let fields: Vec<String> = lines[5].split(',').map(String::from).collect();
    lines[5] = format!("{},{},x1.5", fields[0], fields[1]);
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let (ok, _, err) = identify(&f, &bad, "1.5", &[]);
    assert!(!ok && err.contains("bad_torque.csv:6:3") && err.contains("not a number"), "{err}");
    // A misnamed column.
    let renamed = dir.join("renamed.csv");
    std::fs::write(&renamed, text.replacen("torque_nm", "torque", 1)).unwrap();
    let (ok, _, err) = identify(&f, &renamed, "1.5", &[]);
    assert!(!ok && err.contains("renamed.csv:1:3") && err.contains("torque_nm"), "{err}");
    // Non-positive resistance.
    let (ok, _, err) = identify(&f, &t, "-1", &[]);
    assert!(!ok && err.contains("resistance"), "{err}");
}

#[test]
fn a_tooth_count_the_data_contradict_is_reported_and_strict_refuses_a_poor_fit() {
    let Some((f, t)) = campaign("rs1410") else {
        eprintln!("shared campaigns not present: skipped");
        return;
    };
    let run = |teeth: &str, more: &[&str]| {
        let mut a = vec!["identify", "--flux", f.to_str().unwrap(), "--torque", t.to_str().unwrap()];
        a.extend(["--teeth", teeth, "--phases", "3", "--resistance", "1.5"]);
        a.extend_from_slice(more);
        vrd(&a)
    };
    // 50 teeth: the positions cover a third of the period it implies.
    let (ok, _, err) = run("50", &[]);
    assert!(err.contains("contradict"), "{ok} {err}");
    // 300 teeth: positions half a (true) step apart fall at one phase with different currents.
    let (ok, _, err) = run("300", &[]);
    assert!(ok && err.contains("contradict"), "{err}");
    let (ok, _, err) = run("300", &["--strict"]);
    assert!(!ok && err.contains("--strict"), "{err}");
    // The right count: no warning, and --strict passes.
    let (ok, _, err) = run("150", &["--strict"]);
    assert!(ok && !err.contains("warning"), "{err}");
}

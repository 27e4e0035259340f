//! The `vrd` command line, run as a user runs it.

use std::process::Command;

pub fn vrd(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vrd"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("vrd runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn info_json_has_the_contract_keys() {
    let (ok, out, err) = vrd(&["info", "crates/vr-rs1410/rs1410.ron", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object on stdout");
    assert_eq!(v["phases"], 3);
    assert!((v["period"].as_f64().unwrap_or(0.0) - 2.0 * std::f64::consts::PI / 150.0).abs() < 1e-12);
    assert!((v["max_ripple_free_torque"].as_f64().unwrap_or(0.0) - 197.1).abs() < 0.05);
}

#[test]
fn check_accepts_shipped_files_and_names_errors() {
    for f in ["crates/vr-rs1410/rs1410.ron", "crates/vr-linear/linear-example.ron"] {
        let (ok, out, err) = vrd(&["check", f]);
        assert!(ok && out.contains("ok"), "{f}: {err}");
    }
    let dir = std::env::temp_dir().join(format!("vrd-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let bad = dir.join("bad.ron");
    std::fs::write(&bad, vr_drive::rs1410::RS1410_RON.replace("resistance_ohm: 1.5", "resistance_ohm: -2.0"))
        .expect("write");
    let (ok, out, err) = vrd(&["check", bad.to_str().unwrap_or_default()]);
    assert!(!ok && out.is_empty());
    assert!(err.contains("resistance_ohm") && err.contains("-2") && err.contains("positive"), "{err}");
    let (ok, _, err) = vrd(&["check", "no/such/file.ron"]);
    assert!(!ok && err.contains("cannot read"), "{err}");
}

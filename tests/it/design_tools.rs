//! `vrd export` (compiled as C and as Rust) and `vrd map`.

use std::process::Command;

use crate::cli::vrd;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vrd-tools-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn csv_values(path: &std::path::Path) -> Vec<(f64, f64)> {
    let mut r = csv::Reader::from_path(path).unwrap();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            (rec[1].parse().unwrap(), rec[2].parse().unwrap())
        })
        .collect()
}

#[test]
fn c_header_compiles_and_holds_the_profile() {
    let d = tmp("c");
    let args =
        ["export", "crates/vr-rs1410/rs1410.ron", "--torque", "170", "--speed", "6.283185307179586", "--samples", "60"];
    let csv = d.join("p.csv");
    let (ok, _, err) = vrd(&[&args[..], &["--format", "csv", "--out", csv.to_str().unwrap()]].concat());
    assert!(ok, "{err}");
    let reference = csv_values(&csv);
    for (fx, name) in [(None, "float"), (Some("q15"), "q15"), (Some("q31"), "q31")] {
        let h = d.join(format!("profile_{name}.h"));
        let mut a: Vec<&str> = args.to_vec();
        a.extend(["--format", "c", "--out", h.to_str().unwrap()]);
        if let Some(f) = fx {
            a.extend(["--fixed-point", f]);
        }
        let (ok, _, err) = vrd(&a);
        assert!(ok, "{err}");
        let body = match fx {
            None => "for (int k = 0; k < VRD_SAMPLES; k++) printf(\"%.9g %.9g\\n\", vrd_flux_wb[k], vrd_current_a[k]);",
            Some(_) => "for (int k = 0; k < VRD_SAMPLES; k++) printf(\"%.12g %.12g\\n\", vrd_flux_q[k] * VRD_FLUX_FULL_SCALE_WB / (double)(1LL << VRD_Q_BITS), vrd_current_q[k] * VRD_CURRENT_FULL_SCALE_A / (double)(1LL << VRD_Q_BITS));",
        };
        let src = d.join(format!("main_{name}.c"));
        std::fs::write(&src, format!("#include <stdio.h>\n#include \"{}\"\nint main(void) {{ {body} return VRD_SAMPLES == 60 && VRD_PHASES == 3 && VRD_PHASE_SHIFT_SAMPLES == 20 ? 0 : 1; }}\n", h.display())).unwrap();
        let exe = d.join(format!("main_{name}"));
        let cc = Command::new("cc")
            .args(["-std=c99", "-Wall", "-Werror", "-o", exe.to_str().unwrap(), src.to_str().unwrap()])
            .output()
            .expect("a C compiler");
        assert!(cc.status.success(), "{}", String::from_utf8_lossy(&cc.stderr));
        let run = Command::new(&exe).output().unwrap();
        assert!(run.status.success());
        let text = String::from_utf8_lossy(&run.stdout);
        let tol = match fx {
            None => 1e-6,
            Some("q15") => 2e-4,
            _ => 1e-8,
        };
        for (line, (f, i)) in text.lines().zip(&reference) {
            let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
            assert!((v[0] - f).abs() <= tol * 1.0 && (v[1] - i).abs() <= tol * 16.0, "{name}: {line} vs {f} {i}");
        }
        assert_eq!(text.lines().count(), 60);
    }
}

#[test]
fn rust_output_builds() {
    let d = tmp("rust");
    for fx in [None, Some("q15")] {
        let f = d.join(format!("profile_{}.rs", fx.unwrap_or("float")));
        let mut a = vec![
            "export",
            "crates/vr-rs1410/rs1410.ron",
            "--torque",
            "170",
            "--samples",
            "36",
            "--format",
            "rust",
            "--out",
            f.to_str().unwrap(),
        ];
        if let Some(x) = fx {
            a.extend(["--fixed-point", x]);
        }
        let (ok, _, err) = vrd(&a);
        assert!(ok, "{err}");
        let out = Command::new("rustc")
            .args([
                "--edition",
                "2021",
                "--crate-type",
                "lib",
                "-D",
                "warnings",
                "--out-dir",
                d.to_str().unwrap(),
                f.to_str().unwrap(),
            ])
            .output()
            .expect("rustc");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn export_and_map_refuse_bad_input() {
    let (ok, _, err) = vrd(&[
        "export",
        "crates/vr-rs1410/rs1410.ron",
        "--torque",
        "170",
        "--samples",
        "40002",
        "--fixed-point",
        "q15",
        "--strategy",
        "min-copper",
    ]);
    assert!(!ok && err.contains("too long for q15"), "{err}");
    let (ok, _, err) = vrd(&["export", "crates/vr-rs1410/rs1410.ron", "--torque", "170", "--fixed-point", "q7"]);
    assert!(!ok && err.contains("q15 or q31"), "{err}");
    for (range, needle) in
        [("10:5:3", "A must be at most B"), ("0:10:0", "at least 1"), ("a:2:3", "not a number"), ("1:2", "A:B:N")]
    {
        let (ok, _, err) =
            vrd(&["map", "crates/vr-rs1410/rs1410.ron", "--torque", range, "--speed", "0:1:2", "--bus-voltage", "300"]);
        assert!(!ok && err.contains(needle), "{range}: {err}");
    }
    let (ok, _, err) =
        vrd(&["map", "crates/vr-rs1410/rs1410.ron", "--torque", "10:20:2", "--speed", "0:1:2", "--bus-voltage", "0"]);
    assert!(!ok && err.contains("bus-voltage"), "{err}");
}

#[test]
fn map_finds_the_top_speed_of_each_strategy() {
    let (ok, out, err) = vrd(&[
        "map",
        "crates/vr-rs1410/rs1410.ron",
        "--torque",
        "170:170:1",
        "--speed",
        "0.1:8.1:5",
        "--bus-voltage",
        "300",
        "--json",
        "--strategy",
        "min-voltage",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["inputs"]["bus_voltage_v"], 300.0);
    assert_eq!(v["inputs"]["strategies"][0], "min-voltage");
    let pts = v["points"].as_array().unwrap();
    // 248.35 V at 2π rad/s: feasible up to 300/248.35*2π = 7.59 rad/s.
    for p in pts {
        let w = p["speed"].as_f64().unwrap();
        assert_eq!(p["feasible"].as_bool().unwrap(), w <= 7.59, "{p}");
    }
}

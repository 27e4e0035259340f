//! `vrd export`: firmware tables of a torque-sharing profile (C header, Rust module or CSV).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{anyhow, Result};
use vr_drive::control::design::{design, DesignPoint, Strategy};
use vr_drive::core::PhaseGeometry;

/// Options of `vrd export`.
pub struct ExportArgs {
    pub design: crate::DesignArgs,
    pub format: String,
    pub fixed_point: Option<String>,
    pub out: Option<PathBuf>,
    pub json: bool,
}

/// Fixed-point formats: bits after the sign, and the integer type.
fn fixed(fmt: &str) -> Result<(u32, &'static str, &'static str)> {
    match fmt {
        "q15" => Ok((15, "int16_t", "i16")),
        "q31" => Ok((31, "int32_t", "i32")),
        other => Err(anyhow!("--fixed-point {other}: expected q15 or q31")),
    }
}

/// The generated text.
pub fn render(args: &ExportArgs) -> Result<String> {
    let a = &args.design;
    let fx = args.fixed_point.as_deref().map(fixed).transpose()?;
    if let Some((bits, _, _)) = fx {
        // The table is indexed by a sample number of the same width.
        let max_len = 1usize << bits;
        if a.samples > max_len {
            return Err(anyhow!(
                "--samples {}: too long for {}: at most {max_len} samples",
                a.samples,
                args.fixed_point.as_deref().unwrap_or("")
            ));
        }
    }
    let motor = crate::load_motor(&a.motor)?;
    let s = Strategy::from_cli_name(&a.strategy)?;
    let p = design(
        &motor,
        s,
        &DesignPoint {
            torque: a.torque,
            speed: a.design_speed(&a.strategy, "export")?,
            samples: a.samples,
            bus_voltage_v: a.bus_voltage,
        },
    )?;
    let current = p.current_a(&motor);
    let n = p.samples();
    let kind = motor.geometry().kind();
    let (pu, tu) = (kind.position_unit(), kind.torque_unit());
    let shift = n / p.n_phases;
    let i_max = current.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let f_max = p.flux_wb.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Full scales: the smallest power of two at or above the largest value, so a fixed-point value
    // q stands for q * FULL_SCALE / 2^bits.
    let full = |m: f64| 2f64.powi(m.max(1e-300).log2().ceil() as i32);
    let (i_fs, f_fs) = (full(i_max), full(f_max));
    let quant = |v: f64, fs: f64, bits: u32| -> i64 {
        let q = (v / fs * 2f64.powi(bits as i32)).round() as i64;
        q.clamp(-(1i64 << bits), (1i64 << bits) - 1)
    };
    let sep = motor.magnetics().as_separable();
    let mut meta = Vec::new();
    meta.push(format!("Torque-sharing profile of {} ({} strategy), made by vrd export.", motor.name(), p.strategy));
    meta.push(format!(
        "One motor step of {} {pu}, {n} samples: sample k is at position x = k * STEP / SAMPLES,",
        p.period
    ));
    meta.push(format!("x = 0 at full alignment of phase 0. Phase j uses sample (k + j * PHASE_SHIFT_SAMPLES) mod SAMPLES, i.e. x + j * {} {pu}.", p.period / p.n_phases as f64));
    meta.push(format!(
        "Positive torque ({tu}) drives x upwards. Designed at {} {tu} and {} {}/s.",
        p.design_torque, p.design_speed, pu
    ));
    meta.push(
        "Lower torque T: scale the FLUX by sqrt(T / DESIGN_TORQUE) (eq. 20, ripple-free) and convert it to current"
            .into(),
    );
    meta.push(
        "with the model i = F(phi) + R(x) phi (eq. 11a); the CURRENT table holds only for the design torque.".into(),
    );
    meta.push(
        "Negative torque: use the mirror image, sample (SAMPLES - k) mod SAMPLES (for motors with R a cosine series)."
            .into(),
    );
    if let Some((bits, _, _)) = fx {
        meta.push(format!("Fixed point Q{bits}: value = q * FULL_SCALE / 2^{bits}; current full scale {i_fs} A, flux full scale {f_fs} Wb."));
    }
    let mut out = String::new();
    match args.format.as_str() {
        "csv" => {
            writeln!(out, "position,flux_wb,current_a")?;
            for (k, (f, i)) in p.flux_wb.iter().zip(&current).enumerate() {
                writeln!(out, "{},{f},{i}", p.position(k))?;
            }
        }
        "c" => {
            writeln!(out, "/*")?;
            for m in &meta {
                writeln!(out, " * {m}")?;
            }
            writeln!(out, " */\n#ifndef VRD_PROFILE_H\n#define VRD_PROFILE_H\n\n#include <stdint.h>\n")?;
            writeln!(
                out,
                "#define VRD_SAMPLES {n}\n#define VRD_PHASES {}\n#define VRD_PHASE_SHIFT_SAMPLES {shift}",
                p.n_phases
            )?;
            writeln!(
                out,
                "#define VRD_STEP {:.17e} /* {pu} */\n#define VRD_DESIGN_TORQUE {:.17e} /* {tu} */",
                p.period, p.design_torque
            )?;
            writeln!(
                out,
                "#define VRD_SPATIAL_FREQUENCY {:.17e} /* 1/{pu} */\n#define VRD_RESISTANCE_OHM {:.17e}",
                motor.geometry().spatial_frequency(),
                motor.resistance_ohm()
            )?;
            if let Some(m) = sep {
                writeln!(out, "/* i = sign(phi) sum_r F[r-1] |phi|^r + (R0 + sum_m R[m-1] cos(m k x)) phi */")?;
                writeln!(
                    out,
                    "static const double vrd_iron_poly[{}] = {{{}}};",
                    m.iron().coeffs().len(),
                    list(m.iron().coeffs())
                )?;
                writeln!(
                    out,
                    "#define VRD_R0 {:.17e}\nstatic const double vrd_reluctance_cos[{}] = {{{}}};",
                    m.airgap().r0(),
                    m.airgap().cos().len(),
                    list(m.airgap().cos())
                )?;
            }
            match fx {
                Some((bits, ty, _)) => {
                    writeln!(out, "#define VRD_Q_BITS {bits}\n#define VRD_CURRENT_FULL_SCALE_A {i_fs:.17e}\n#define VRD_FLUX_FULL_SCALE_WB {f_fs:.17e}")?;
                    let qi: Vec<String> = current.iter().map(|v| quant(*v, i_fs, bits).to_string()).collect();
                    let qf: Vec<String> = p.flux_wb.iter().map(|v| quant(*v, f_fs, bits).to_string()).collect();
                    writeln!(out, "static const {ty} vrd_current_q[VRD_SAMPLES] = {{{}}};", qi.join(", "))?;
                    writeln!(out, "static const {ty} vrd_flux_q[VRD_SAMPLES] = {{{}}};", qf.join(", "))?;
                }
                None => {
                    writeln!(out, "static const float vrd_current_a[VRD_SAMPLES] = {{{}}};", listf(&current))?;
                    writeln!(out, "static const float vrd_flux_wb[VRD_SAMPLES] = {{{}}};", listf(&p.flux_wb))?;
                }
            }
            writeln!(out, "\n#endif /* VRD_PROFILE_H */")?;
        }
        "rust" => {
            for m in &meta {
                writeln!(out, "//! {m}")?;
            }
            writeln!(out, "\n/// Samples over one step.\npub const SAMPLES: usize = {n};\n/// Phases.\npub const PHASES: usize = {};\n/// Samples between adjacent phases.\npub const PHASE_SHIFT_SAMPLES: usize = {shift};", p.n_phases)?;
            writeln!(out, "/// One step ({pu}).\npub const STEP: f64 = {:?};\n/// Design torque ({tu}).\npub const DESIGN_TORQUE: f64 = {:?};", p.period, p.design_torque)?;
            if let Some(m) = sep {
                writeln!(
                    out,
                    "/// F_1..F_H (A at phi in Wb), eq. (12).\npub const IRON_POLY: [f64; {}] = [{}];",
                    m.iron().coeffs().len(),
                    listr(m.iron().coeffs())
                )?;
                writeln!(out, "/// R0 (A/Wb).\npub const R0: f64 = {:?};\n/// R_1..R_L (A/Wb), eq. (16).\npub const RELUCTANCE_COS: [f64; {}] = [{}];", m.airgap().r0(), m.airgap().cos().len(), listr(m.airgap().cos()))?;
            }
            match fx {
                Some((bits, _, ty)) => {
                    writeln!(out, "/// Fixed-point fraction bits.\npub const Q_BITS: u32 = {bits};\n/// Current full scale (A).\npub const CURRENT_FULL_SCALE_A: f64 = {i_fs:?};\n/// Flux full scale (Wb).\npub const FLUX_FULL_SCALE_WB: f64 = {f_fs:?};")?;
                    let qi: Vec<String> = current.iter().map(|v| quant(*v, i_fs, bits).to_string()).collect();
                    let qf: Vec<String> = p.flux_wb.iter().map(|v| quant(*v, f_fs, bits).to_string()).collect();
                    writeln!(
                        out,
                        "/// Current set points, fixed point.\npub const CURRENT_Q: [{ty}; SAMPLES] = [{}];",
                        qi.join(", ")
                    )?;
                    writeln!(
                        out,
                        "/// Flux set points, fixed point.\npub const FLUX_Q: [{ty}; SAMPLES] = [{}];",
                        qf.join(", ")
                    )?;
                }
                None => {
                    writeln!(
                        out,
                        "/// Current set points (A).\npub const CURRENT_A: [f32; SAMPLES] = [{}];",
                        listf(&current)
                    )?;
                    writeln!(
                        out,
                        "/// Flux set points (Wb).\npub const FLUX_WB: [f32; SAMPLES] = [{}];",
                        listf(&p.flux_wb)
                    )?;
                }
            }
        }
        other => return Err(anyhow!("--format {other}: expected c, rust or csv")),
    }
    Ok(out)
}

fn list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.17e}")).collect::<Vec<_>>().join(", ")
}
fn listr(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ")
}
fn listf(v: &[f64]) -> String {
    v.iter().map(|x| format!("{:.9e}", *x as f32)).collect::<Vec<_>>().join(", ")
}

pub fn run(a: &ExportArgs) -> Result<()> {
    let text = render(a)?;
    if let Some(f) = &a.out {
        crate::output::write_atomic(f, &[], text.as_bytes())?;
    }
    if a.json {
        let d = &a.design;
        let v = serde_json::json!({
            "inputs": {
                "motor": d.motor.display().to_string(), "strategy": d.strategy, "torque": d.torque,
                "speed": d.speed, "samples": d.samples, "bus_voltage_v": d.bus_voltage,
                "format": a.format, "fixed_point": a.fixed_point,
            },
            "written": a.out.as_ref().map(|f| f.display().to_string()),
            "text": if a.out.is_none() { Some(&text) } else { None },
        });
        println!("{v}");
    } else if a.out.is_none() {
        print!("{text}");
    }
    Ok(())
}

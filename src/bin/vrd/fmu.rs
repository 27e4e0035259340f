//! `vrd fmu`: an FMI 3.0 (or, with `--fmi-version 2`, FMI 2.0) co-simulation FMU of a drive file
//! (the closed loop) or a motor file (the plant alone). The binary is the library of `crates/vr-fmu`
//! (built on its own: it needs libclang), which answers to both versions; this command writes the
//! model description of the file (its phases, units, start values), copies the file and every file
//! it refers to into `resources/`, and zips the lot (docs/fmu.md).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context as _, Result};
use vr_drive::control::drive::{DriveFile, Load, LoadTorque, MotorSource, TorqueCommand};
use vr_drive::core::{MotionKind, PhaseGeometry};

#[allow(dead_code)]
mod vars {
    include!("../../../crates/vr-fmu/src/vars.rs");
}

/// Options of `vrd fmu`.
#[derive(clap::Args)]
pub struct FmuArgs {
    /// The drive file or motor file (RON).
    pub file: PathBuf,
    /// The FMU to write.
    #[arg(long)]
    pub out: PathBuf,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// The FMU library (libvr_fmu.so) to put inside; default: $VRD_FMU_LIB, else the newest build of
    /// crates/vr-fmu.
    #[arg(long)]
    pub lib: Option<PathBuf>,
    /// A motor FMU whose `speed` is an input the rotor turns at (otherwise an output of its dynamics).
    #[arg(long)]
    pub speed_input: bool,
    /// The FMI version: 3 (FMI 3.0) or 2 (FMI 2.0, for hosts that import only 2.0).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=3))]
    pub fmi_version: u8,
}

/// One variable of the model description.
struct Var {
    name: String,
    vr: u32,
    causality: &'static str,
    variability: &'static str,
    unit: &'static str,
    start: Option<f64>,
    description: String,
}

impl Var {
    fn new(
        name: impl Into<String>,
        vr: u32,
        causality: &'static str,
        unit: &'static str,
        start: Option<f64>,
        d: impl Into<String>,
    ) -> Self {
        let variability = if causality == "parameter" { "fixed" } else { "continuous" };
        Var { name: name.into(), vr, causality, variability, unit, start, description: d.into() }
    }
    /// A parameter the host may change during the simulation (from the next controller period on).
    fn tunable(mut self) -> Self {
        self.variability = "tunable";
        self
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Where the FMU library is.
fn find_lib(given: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = given {
        return if p.is_file() { Ok(p.to_path_buf()) } else { Err(anyhow!("--lib {}: no such file", p.display())) };
    }
    if let Some(p) = std::env::var_os("VRD_FMU_LIB") {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(anyhow!("VRD_FMU_LIB={}: no such file", p.display())) };
    }
    let name = "libvr_fmu.so";
    let mut candidates = Vec::new();
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        candidates.push(dir.join(name));
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for t in [root.join("target"), root.join("crates/vr-fmu/target")] {
        for p in ["debug", "release"] {
            candidates.push(t.join(p).join(name));
        }
    }
    candidates
        .into_iter()
        .filter_map(|p| std::fs::metadata(&p).and_then(|m| m.modified()).ok().map(|t| (t, p)))
        .max_by_key(|(t, _)| *t)
        .map(|(_, p)| p)
        .ok_or_else(|| {
            anyhow!(
                "the FMU library {name} is not built: build it with `cargo build --manifest-path crates/vr-fmu/Cargo.toml` \
                 (it needs libclang: docs/fmu.md), or give --lib"
            )
        })
}

/// The files a motor file (or an inline motor with tables relative to `base`) reads.
fn motor_tables(m: &vr_drive::core::file::MotorFile, base: &Path, files: &mut Vec<PathBuf>) -> Result<()> {
    let seen = std::cell::RefCell::new(Vec::new());
    m.clone()
        .into_motor_with(|f, kind| {
            let p = base.join(f);
            seen.borrow_mut().push(p.clone());
            vr_drive::tables::read_table(&p, kind)
        })
        .map_err(|e| anyhow!("{e}"))?;
    files.extend(seen.into_inner());
    Ok(())
}

fn motor_file_and_tables(path: &Path, files: &mut Vec<PathBuf>) -> Result<()> {
    let text = crate::read_text(path)?;
    let m = vr_drive::core::file::parse_motor_file(&text).map_err(|e| anyhow!("{}:{e}", path.display()))?;
    files.push(path.to_path_buf());
    motor_tables(&m, path.parent().unwrap_or(Path::new("")), files)
}

/// The deepest folder holding every path.
fn common_root(paths: &[PathBuf]) -> PathBuf {
    let mut root = paths[0].parent().map(Path::to_path_buf).unwrap_or_default();
    while !paths.iter().all(|p| p.starts_with(&root)) {
        if !root.pop() {
            break;
        }
    }
    root
}

pub fn run(a: &FmuArgs) -> Result<()> {
    let text = crate::read_text(&a.file)?;
    crate::output::register_input(&a.file);
    let is_drive = vr_drive::commands::info::is_drive_text(&text);
    let entry = a.file.canonicalize().with_context(|| format!("cannot read {}", a.file.display()))?;
    let base = entry.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut files = vec![entry.clone()];
    let mut vars = vec![Var::new("time", 0, "independent", "s", None, "time")];
    let n_phases;
    let kind;
    let experiment;
    let model_name;
    if is_drive {
        if a.speed_input {
            return Err(anyhow!("--speed-input: for a motor file; a drive file's load says whether the speed is held"));
        }
        let file: DriveFile = crate::simulate::load_drive_file(&a.file)?;
        // The files it reads: its motor (and that motor's tables), an estimate's or inline motor's tables.
        match &file.motor {
            MotorSource::File(f) => motor_file_and_tables(&base.join(f), &mut files)?,
            MotorSource::Inline(m) => motor_tables(m, &base, &mut files)?,
            MotorSource::Builtin(_) => {}
            MotorSource::Custom(name) => {
                return Err(anyhow!(
                    "{}: motor = Custom({name:?}): an FMU carries its motor's files, and a motor that code supplies \
                     has none (use a motor file)",
                    a.file.display()
                ))
            }
        }
        if let vr_drive::control::drive::EstimateFile::Motor(m) = &file.estimate {
            motor_tables(m, &base, &mut files)?;
        }
        let command = match &file.torque_command {
            TorqueCommand::Constant(c) => *c,
            _ => {
                return Err(anyhow!(
                "{}: torque_command: the FMU's input torque_command replaces a Constant command, and this one is not \
                     (a velocity or position loop, or a timed command, stays in `vrd simulate`)",
                a.file.display()
            ))
            }
        };
        let drive = crate::simulate::build(&a.file, file.clone())?;
        drive.validate().map_err(|e| anyhow!("{}: {e}", a.file.display()))?;
        let mk = drive.plant.geometry().kind();
        let (tu, su, pu) = units(mk);
        let iu = if mk == MotionKind::Rotating { "kg.m2" } else { "kg" };
        n_phases = drive.plant.n_phases();
        let period = drive.inner.sample_rate_hz().recip();
        experiment = (drive.duration_s, period);
        model_name = format!("{} + {} on {}", drive.feedforward.name(), drive.inner.name(), drive.plant.name());
        kind = "drive";
        vars.push(
            Var::new(
                "bus_voltage",
                vars::VR_BUS_VOLTAGE,
                "parameter",
                "V",
                Some(drive.inverter.bus_voltage_v),
                "inverter bus voltage, from the next controller period on",
            )
            .tunable(),
        );
        vars.push(Var::new(
            "initial_position",
            vars::VR_INITIAL_POSITION,
            "parameter",
            pu,
            Some(0.0),
            "rotor position at the start",
        ));
        vars.push(Var::new(
            "torque_command",
            vars::VR_TORQUE_COMMAND,
            "input",
            tu,
            Some(command),
            "torque command, taken at the next controller period",
        ));
        match drive.load {
            Load::ConstantSpeed { speed } => {
                vars.push(Var::new("speed", vars::VR_SPEED, "input", su, Some(speed), "speed the dynamometer holds"));
            }
            Load::Inertia { torque, extra_inertia } => {
                let t = match torque {
                    LoadTorque::Constant(t) => t,
                    _ => {
                        return Err(anyhow!(
                            "{}: load.torque: the FMU's input load_torque replaces a Constant load torque, and this one is not",
                            a.file.display()
                        ))
                    }
                };
                vars.push(Var::new(
                    "load_torque",
                    vars::VR_LOAD_TORQUE,
                    "input",
                    tu,
                    Some(t),
                    "load torque opposing motion",
                ));
                vars.push(Var::new("speed", vars::VR_SPEED, "output", su, None, "rotor speed"));
                vars.push(
                    Var::new(
                        "extra_inertia",
                        vars::VR_EXTRA_INERTIA,
                        "parameter",
                        iu,
                        Some(extra_inertia),
                        "load inertia added to the rotor's, from the next controller period on",
                    )
                    .tunable(),
                );
            }
        }
        push_outputs(&mut vars, n_phases, tu, pu, "output", "phase voltage averaged over the last communication step");
    } else {
        let m = crate::load_motor(&a.file)?;
        motor_file_and_tables(&entry, &mut files)?;
        files.remove(0); // the entry, listed twice
        let (tu, su, pu) = units(m.geometry().kind());
        n_phases = m.n_phases();
        model_name = format!("plant: {}", m.name());
        kind = "motor";
        experiment = (0.01, 1e-5);
        vars.push(Var::new(
            "initial_position",
            vars::VR_INITIAL_POSITION,
            "parameter",
            pu,
            Some(0.0),
            "rotor position at the start",
        ));
        vars.push(
            Var::new(
                "max_step",
                vars::VR_MAX_STEP,
                "parameter",
                "s",
                Some(1e-6),
                "the longest integration step (RK4 substeps of a communication step)",
            )
            .tunable(),
        );
        vars.push(Var::new("load_torque", vars::VR_LOAD_TORQUE, "input", tu, Some(0.0), "load torque opposing motion"));
        if a.speed_input {
            vars.push(Var::new("speed", vars::VR_SPEED, "input", su, Some(0.0), "the speed the rotor turns at"));
        } else {
            vars.push(Var::new("speed", vars::VR_SPEED, "output", su, None, "rotor speed"));
        }
        push_outputs(&mut vars, n_phases, tu, pu, "input", "phase voltage, held over a communication step");
    }
    if n_phases > vars::MAX_PHASES {
        return Err(anyhow!("{}: {n_phases} phases: an FMU has at most {}", a.file.display(), vars::MAX_PHASES));
    }
    let lib = find_lib(a.lib.as_deref())?;
    let so = std::fs::read(&lib).with_context(|| format!("cannot read {}", lib.display()))?;

    // resources/: the entry file and what it reads, under their common folder.
    let mut canon = Vec::new();
    for f in &files {
        let c = f.canonicalize().with_context(|| format!("cannot read {}", f.display()))?;
        if !canon.contains(&c) {
            canon.push(c);
        }
    }
    let root = common_root(&canon);
    let rel = |p: &Path| -> Result<String> {
        let r = p.strip_prefix(&root).map_err(|_| anyhow!("{}: outside {}", p.display(), root.display()))?;
        Ok(r.to_string_lossy().replace('\\', "/"))
    };
    let mut entries: Vec<(String, Vec<u8>)> = Vec::new();
    let (description, platform) = if a.fmi_version == 2 {
        (model_description_2(&model_name, &vars, experiment), "linux64")
    } else {
        (model_description(&model_name, &vars, experiment), "x86_64-linux")
    };
    entries.push(("modelDescription.xml".into(), description.into_bytes()));
    entries.push((format!("binaries/{platform}/{}.so", vars::MODEL_IDENTIFIER), so));
    let speed_flag = if a.speed_input { "speed_input" } else { "" };
    // The kind, the entry file, the speed flag, then the start values of the parameters and inputs
    // (the library answers them before initialization; `{}` of an f64 reads back exactly).
    let mut entry_text = format!("{kind}\n{}\n{speed_flag}\n", rel(&entry)?);
    for v in vars.iter().filter(|v| v.causality == "parameter" || v.causality == "input") {
        if let Some(s) = v.start {
            entry_text.push_str(&format!("start {} {s}\n", v.name));
        }
    }
    entries.push((format!("resources/{}", vars::ENTRY_FILE), entry_text.into_bytes()));
    for c in &canon {
        let bytes = std::fs::read(c).with_context(|| format!("cannot read {}", c.display()))?;
        entries.push((format!("resources/{}/{}", vars::FILES_DIR, rel(c)?), bytes));
    }
    let zip = zip_stored(&entries)?;
    crate::output::write_atomic(&a.out, &[&a.file], &zip)?;
    if a.json {
        let j = serde_json::json!({
            "fmu": a.out.display().to_string(),
            "kind": kind,
            "fmi_version": format!("{}.0", a.fmi_version),
            "model_identifier": vars::MODEL_IDENTIFIER,
            "phases": n_phases,
            "bytes": zip.len(),
            "library": lib.display().to_string(),
            "resources": canon.iter().filter_map(|c| rel(c).ok()).collect::<Vec<_>>(),
            "variables": vars.iter().map(|v| serde_json::json!({
                "name": v.name, "value_reference": v.vr, "causality": v.causality, "variability": v.variability,
                "unit": v.unit, "start": v.start,
            })).collect::<Vec<_>>(),
            "inputs": {"file": a.file.display().to_string(), "speed_input": a.speed_input, "fmi_version": a.fmi_version},
        });
        println!("{j}");
    } else {
        println!(
            "{}: FMI {}.0 co-simulation FMU of the {kind} \"{model_name}\", {n_phases} phases, {} bytes",
            a.out.display(),
            a.fmi_version,
            zip.len()
        );
    }
    Ok(())
}

fn units(k: MotionKind) -> (&'static str, &'static str, &'static str) {
    match k {
        MotionKind::Rotating => ("N.m", "rad/s", "rad"),
        _ => ("N", "m/s", "m"),
    }
}

fn push_outputs(vars: &mut Vec<Var>, n: usize, tu: &'static str, pu: &'static str, voltage: &'static str, vdesc: &str) {
    vars.push(Var::new("torque", vars::VR_TORQUE, "output", tu, None, "electromagnetic torque"));
    vars.push(Var::new("position", vars::VR_POSITION, "output", pu, None, "rotor position"));
    vars.push(Var::new(
        "magnetic_energy",
        vars::VR_MAGNETIC_ENERGY,
        "output",
        "J",
        None,
        "magnetic energy stored in the phases",
    ));
    for j in 0..n {
        vars.push(Var::new(
            format!("flux_{j}"),
            vars::vr_flux(j),
            "output",
            "Wb",
            None,
            format!("phase {j} flux linkage"),
        ));
    }
    for j in 0..n {
        vars.push(Var::new(
            format!("current_{j}"),
            vars::vr_current(j),
            "output",
            "A",
            None,
            format!("phase {j} current"),
        ));
    }
    for j in 0..n {
        let start = (voltage == "input").then_some(0.0);
        vars.push(Var::new(
            format!("voltage_{j}"),
            vars::vr_voltage(j),
            voltage,
            "V",
            start,
            format!("{vdesc} (phase {j})"),
        ));
    }
}

fn model_description(name: &str, vars: &[Var], (stop, step): (f64, f64)) -> String {
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    x.push_str(&format!(
        "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"{}\" instantiationToken=\"{}\" description=\"vr-drive: {}\" \
         generationTool=\"vrd {}\" variableNamingConvention=\"flat\">\n",
        xml_escape(name),
        vars::INSTANTIATION_TOKEN,
        xml_escape(name),
        env!("CARGO_PKG_VERSION")
    ));
    x.push_str(&format!(
        "  <CoSimulation modelIdentifier=\"{}\" canHandleVariableCommunicationStepSize=\"true\" canBeInstantiatedOnlyOncePerProcess=\"false\" canGetAndSetFMUState=\"false\" canSerializeFMUState=\"false\" providesIntermediateUpdate=\"false\" canReturnEarlyAfterIntermediateUpdate=\"false\" hasEventMode=\"false\"/>\n",
        vars::MODEL_IDENTIFIER
    ));
    unit_definitions_of(&mut x, vars.iter().map(|v| v.unit));
    x.push_str(&format!("  <DefaultExperiment startTime=\"0\" stopTime=\"{stop:e}\" stepSize=\"{step:e}\"/>\n"));
    x.push_str("  <ModelVariables>\n");
    for v in vars {
        let start = v.start.map_or(String::new(), |s| format!(" start=\"{s:e}\""));
        x.push_str(&format!(
            "    <Float64 name=\"{}\" valueReference=\"{}\" description=\"{}\" causality=\"{}\" variability=\"{}\" unit=\"{}\"{start}/>\n",
            v.name,
            v.vr,
            xml_escape(&v.description),
            v.causality,
            v.variability,
            v.unit
        ));
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    for v in vars.iter().filter(|v| v.causality == "output") {
        x.push_str(&format!("    <Output valueReference=\"{}\"/>\n", v.vr));
    }
    for v in vars.iter().filter(|v| v.causality == "output") {
        x.push_str(&format!("    <InitialUnknown valueReference=\"{}\"/>\n", v.vr));
    }
    x.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    x
}

/// The FMI 2.0 model description of the same variables (`ScalarVariable`s of type Real; the model
/// structure by 1-based index). `time` is not declared: 2.0 needs no independent variable.
fn model_description_2(name: &str, vars: &[Var], (stop, step): (f64, f64)) -> String {
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    x.push_str(&format!(
        "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"{}\" guid=\"{}\" description=\"vr-drive: {}\" \
         generationTool=\"vrd {}\" variableNamingConvention=\"flat\" numberOfEventIndicators=\"0\">\n",
        xml_escape(name),
        vars::INSTANTIATION_TOKEN,
        xml_escape(name),
        env!("CARGO_PKG_VERSION")
    ));
    x.push_str(&format!(
        "  <CoSimulation modelIdentifier=\"{}\" needsExecutionTool=\"false\" canHandleVariableCommunicationStepSize=\"true\" canInterpolateInputs=\"false\" maxOutputDerivativeOrder=\"0\" canRunAsynchronuously=\"false\" canBeInstantiatedOnlyOncePerProcess=\"false\" canNotUseMemoryManagementFunctions=\"true\" canGetAndSetFMUstate=\"false\" canSerializeFMUstate=\"false\" providesDirectionalDerivative=\"false\"/>\n",
        vars::MODEL_IDENTIFIER
    ));
    let vars: Vec<&Var> = vars.iter().filter(|v| v.causality != "independent").collect();
    unit_definitions_of(&mut x, vars.iter().map(|v| v.unit));
    // The categories of the library's log messages (crates/vr-fmu/src/fmi2.rs).
    x.push_str("  <LogCategories>\n    <Category name=\"logStatusError\"/>\n    <Category name=\"logAll\"/>\n  </LogCategories>\n");
    x.push_str(&format!("  <DefaultExperiment startTime=\"0\" stopTime=\"{stop:e}\" stepSize=\"{step:e}\"/>\n"));
    x.push_str("  <ModelVariables>\n");
    for v in &vars {
        let start = v.start.map_or(String::new(), |s| format!(" start=\"{s:e}\""));
        x.push_str(&format!(
            "    <ScalarVariable name=\"{}\" valueReference=\"{}\" description=\"{}\" causality=\"{}\" variability=\"{}\"><Real unit=\"{}\"{start}/></ScalarVariable>\n",
            v.name,
            v.vr,
            xml_escape(&v.description),
            v.causality,
            v.variability,
            v.unit
        ));
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
    let outputs: Vec<usize> =
        vars.iter().enumerate().filter(|(_, v)| v.causality == "output").map(|(k, _)| k + 1).collect();
    for k in &outputs {
        x.push_str(&format!("      <Unknown index=\"{k}\"/>\n"));
    }
    x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
    for k in &outputs {
        x.push_str(&format!("      <Unknown index=\"{k}\"/>\n"));
    }
    x.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
    x
}

/// `UnitDefinitions` of the units used, each with its SI base units.
fn unit_definitions_of<'a>(x: &mut String, used: impl Iterator<Item = &'a str>) {
    let used: Vec<&str> = used.collect();
    x.push_str("  <UnitDefinitions>\n");
    let units: [(&str, &str); 13] = [
        ("s", "s=\"1\""),
        ("V", "kg=\"1\" m=\"2\" s=\"-3\" A=\"-1\""),
        ("A", "A=\"1\""),
        ("Wb", "kg=\"1\" m=\"2\" s=\"-2\" A=\"-1\""),
        ("N.m", "kg=\"1\" m=\"2\" s=\"-2\""),
        ("N", "kg=\"1\" m=\"1\" s=\"-2\""),
        ("J", "kg=\"1\" m=\"2\" s=\"-2\""),
        ("rad", "rad=\"1\""),
        ("rad/s", "s=\"-1\" rad=\"1\""),
        ("m", "m=\"1\""),
        ("m/s", "m=\"1\" s=\"-1\""),
        ("kg.m2", "kg=\"1\" m=\"2\""),
        ("kg", "kg=\"1\""),
    ];
    for (u, b) in units {
        if used.contains(&u) {
            x.push_str(&format!("    <Unit name=\"{u}\"><BaseUnit {b}/></Unit>\n"));
        }
    }
    x.push_str("  </UnitDefinitions>\n");
}

/// CRC-32 (IEEE, reflected 0xEDB88320), as zip wants it.
fn crc32(data: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, t) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
        *t = c;
    }
    let mut c = !0u32;
    for &b in data {
        c = table[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// A zip archive of `entries`, stored (no compression: the tree stays lean; an FMU is a plain zip).
fn zip_stored(entries: &[(String, Vec<u8>)]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    let too_big = || anyhow!("an FMU larger than 4 GB: not supported");
    for (name, data) in entries {
        let offset = u32::try_from(out.len()).map_err(|_| too_big())?;
        let size = u32::try_from(data.len()).map_err(|_| too_big())?;
        let crc = crc32(data);
        let n = name.as_bytes();
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0u16.to_le_bytes()); // flags
            v.extend_from_slice(&0u16.to_le_bytes()); // stored
            v.extend_from_slice(&0u16.to_le_bytes()); // time
            v.extend_from_slice(&0x21u16.to_le_bytes()); // date 1980-01-01
            v.extend_from_slice(&crc.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&(n.len() as u16).to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra
        };
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend_from_slice(n);
        out.extend_from_slice(data);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&(0x0300u16 | 20).to_le_bytes()); // made by: Unix
        common(&mut central);
        central.extend_from_slice(&0u16.to_le_bytes()); // comment
        central.extend_from_slice(&0u16.to_le_bytes()); // disk
        central.extend_from_slice(&0u16.to_le_bytes()); // internal attributes
        central.extend_from_slice(&((0o100644u32) << 16).to_le_bytes()); // external: -rw-r--r--
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(n);
    }
    let cd_offset = u32::try_from(out.len()).map_err(|_| too_big())?;
    let cd_size = central.len() as u32;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&cd_size.to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn crc32_of_the_check_string() {
        // The CRC-32 check value of "123456789" (the catalogue's).
        assert_eq!(super::crc32(b"123456789"), 0xCBF4_3926);
    }
}

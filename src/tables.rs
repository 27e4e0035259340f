//! Reading table files as FEA tools and test benches write them: flux-linkage maps and torque
//! tables (docs/CONTRACT.md, "Flux-map motors"), and motor files that name them.
//!
//! Long format, one row per sample, a header naming the columns. Columns are found by name,
//! case-insensitive: position (a name containing `pos`), current (containing `current`, or starting
//! with `i`), flux linkage (containing `flux` or `psi`), torque (containing `torque`). The unit comes
//! from the name (`_deg`, `[deg]`, `(mm)`, ...): positions in `deg`, `rad`, `mm` or `m`, currents in
//! `A` (or `mA`), flux in `Wb` (or `mWb`), torque in `N·m`/`Nm`/`N` (or `mNm`). A position column
//! without a unit is taken as rad (rotating) or m (linear). Delimiters: comma, semicolon or tab.
//!
//! ```
//! let text = "Moving1.Position[deg],I_aa[A],FluxLinkage(A)[Wb]\n0,0,0\n0,1,0.05\n";
//! let t = vr_drive::tables::parse_table(text, "flux.csv", vr_drive::core::file::TableKind::Flux).unwrap();
//! assert_eq!(t.rows.len(), 2);
//! assert!((t.position_scale - std::f64::consts::PI / 180.0).abs() < 1e-15);
//! ```

use std::path::Path;

use vr_control::drive::{Drive, DriveFile, MotorSource};
use vr_control::profile::ProgressFn;

use vr_core::file::TableKind;
use vr_core::tabulated::{TableData, TableRow};
use vr_core::{CoreError, Magnetics, Motor, Result};

/// Largest table file read (bytes): a 3600 x 1000 table in long format is about 150 MB.
pub const MAX_TABLE_BYTES: u64 = 256 << 20;

fn err(file: &str, line: usize, reason: impl Into<String>) -> CoreError {
    CoreError::Table { file: file.to_string(), line, reason: reason.into() }
}

/// The unit written in a column name: the text of its last `[...]` or `(...)` group, or what follows
/// its last `_` or space; lower case.
fn unit_of(name: &str) -> String {
    let n = name.trim().to_lowercase();
    for (open, close) in [('[', ']'), ('(', ')')] {
        if let (Some(o), Some(c)) = (n.rfind(open), n.rfind(close)) {
            if o < c && c + 1 >= n.len() {
                return n[o + 1..c].trim().to_string();
            }
        }
    }
    match n.rfind(['_', ' ']) {
        Some(p) => n[p + 1..].to_string(),
        None => String::new(),
    }
}

/// Scale of a position unit to SI, if it is one.
fn position_unit(unit: &str) -> Option<f64> {
    match unit {
        "deg" | "degree" | "degrees" | "°" | "mech_deg" => Some(std::f64::consts::PI / 180.0),
        "rad" | "radian" | "radians" => Some(1.0),
        "mm" => Some(1e-3),
        "m" | "meter" | "metre" => Some(1.0),
        _ => None,
    }
}

/// Parse the text of a table file (`file` names it in messages).
pub fn parse_table(text: &str, file: &str, kind: TableKind) -> Result<TableData> {
    let first = text.lines().next().unwrap_or("");
    let delimiter = if first.contains(';') {
        b';'
    } else if first.contains('\t') && !first.contains(',') {
        b'\t'
    } else {
        b','
    };
    let mut rdr = csv::ReaderBuilder::new()
        .delimiter(delimiter)
        .trim(csv::Trim::All)
        .flexible(true)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let header = rdr.headers().map_err(|e| err(file, 1, e.to_string()))?.clone();
    let names: Vec<String> = header.iter().map(|h| h.trim_matches('"').to_string()).collect();
    let lower: Vec<String> = names.iter().map(|h| h.to_lowercase()).collect();
    let mut notes = Vec::new();
    let mut pick = |what: &str, test: &dyn Fn(&str) -> bool, exclude: &[Option<usize>]| -> Result<usize> {
        let found: Vec<usize> = (0..lower.len()).filter(|c| !exclude.contains(&Some(*c)) && test(&lower[*c])).collect();
        match found.as_slice() {
            [] => Err(err(
                file,
                1,
                format!(
                    "no {what} column in the header {:?}: name the columns e.g. position_deg,current_a,{}",
                    names,
                    if kind == TableKind::Flux { "flux_wb" } else { "torque_nm" }
                ),
            )),
            [c] => Ok(*c),
            [c, ..] => {
                notes.push(format!("{file}: several {what} columns; using \"{}\"", names[*c]));
                Ok(*c)
            }
        }
    };
    let value_col = match kind {
        TableKind::Flux => pick("flux-linkage", &|n| n.contains("flux") || n.contains("psi"), &[])?,
        TableKind::Torque => pick("torque", &|n| n.contains("torque"), &[])?,
    };
    let pos_col = pick("position", &|n| n.contains("pos"), &[Some(value_col)])?;
    let cur_col = pick("current", &|n| n.contains("current") || n.starts_with('i'), &[Some(value_col), Some(pos_col)])?;
    let position_scale = match unit_of(&names[pos_col]) {
        u if u.is_empty() || u == "position" || u == "pos" => 1.0,
        u => position_unit(&u).ok_or_else(|| {
            err(file, 1, format!("position column \"{}\": unit '{u}' is not one of deg, rad, mm, m", names[pos_col]))
        })?,
    };
    let current_scale = match unit_of(&names[cur_col]).as_str() {
        "ma" => 1e-3,
        "ka" => 1e3,
        _ => 1.0,
    };
    let value_scale = match (kind, unit_of(&names[value_col]).as_str()) {
        (TableKind::Flux, "mwb" | "mvs") => 1e-3,
        (TableKind::Torque, "mnm" | "mn·m" | "mn") => 1e-3,
        (TableKind::Torque, "knm" | "kn·m" | "kn") => 1e3,
        _ => 1.0,
    };
    let mut rows = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                return Err(err(file, line, e.to_string()));
            }
        }
        let line = record.position().map_or(0, |p| p.line() as usize);
        if record.iter().all(|f| f.is_empty()) {
            continue;
        }
        let get = |c: usize, what: &str| -> Result<f64> {
            let f = record.get(c).unwrap_or("");
            f.trim_matches('"')
                .parse::<f64>()
                .map_err(|_| err(file, line, format!("{what} '{f}' (column {}) is not a number", c + 1)))
        };
        rows.push(TableRow {
            position: get(pos_col, "position")? * position_scale,
            current_a: get(cur_col, "current")? * current_scale,
            value: get(value_col, if kind == TableKind::Flux { "flux linkage" } else { "torque" })? * value_scale,
            line,
        });
    }
    if rows.is_empty() {
        return Err(err(file, 2, "the table has a header but no rows"));
    }
    Ok(TableData { source: file.to_string(), rows, position_scale, notes })
}

/// Read a table file, with a size limit.
pub fn read_table(path: &Path, kind: TableKind) -> Result<TableData> {
    let name = path.display().to_string();
    let text = read_limited(path, MAX_TABLE_BYTES).map_err(|reason| err(&name, 0, reason))?;
    parse_table(&text, &name, kind)
}

/// Read a text file of at most `limit` bytes.
pub fn read_limited(path: &Path, limit: u64) -> std::result::Result<String, String> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    let mut s = String::new();
    f.take(limit + 1).read_to_string(&mut s).map_err(|e| format!("cannot read: {e}"))?;
    if s.len() as u64 > limit {
        return Err(format!("larger than {} MB: not a file this tool reads", limit >> 20));
    }
    Ok(s)
}

/// Parse and validate motor-file text; table files are read relative to `base`.
pub fn motor_from_text(text: &str, base: &Path) -> Result<Motor<Magnetics>> {
    vr_core::file::parse_motor_file(text)?.into_motor_with(|f, kind| read_table(&base.join(f), kind))
}

/// Load and validate a motor file (flux maps relative to its folder): `path` is anything that is a
/// path (`&str`, `&Path`, `&PathBuf`, ...). Its errors, like those of
/// [`load_drive`], are a [`CoreError`]: a table error names its file and line, a syntax error
/// `LINE:COLUMN`, a validation error the field.
pub fn load_motor(path: &(impl AsRef<Path> + ?Sized)) -> Result<Motor<Magnetics>> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let text = read_limited(path, 16 << 20).map_err(|reason| err(&name, 0, reason))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    motor_from_text(&text, &base)
}

/// Motors supplied by code, by name: what a drive file's `motor: Custom("name")` resolves to
/// ([`load_drive_with`]). A motor of any model type is registered (a `psi(i, x)` model of one's own,
/// a shipped one under another name); it becomes a `Motor<Magnetics>` ([`Magnetics::Custom`]), so the
/// drive, the stepping API and the figures are those of a shipped motor.
///
/// ```
/// use vr_drive::tables::MotorRegistry;
/// let mut motors = MotorRegistry::new();
/// motors.register("paper", vr_drive::rs1410::rs1410()).unwrap();
/// assert_eq!(motors.names().collect::<Vec<_>>(), ["paper"]);
/// let e = motors.register("paper", vr_drive::rs1410::rs1410()).unwrap_err().to_string();
/// assert!(e.contains("registered already"), "{e}");
/// ```
#[derive(Debug, Clone, Default)]
pub struct MotorRegistry {
    motors: std::collections::BTreeMap<String, Motor<Magnetics>>,
}

impl MotorRegistry {
    /// No motors.
    pub fn new() -> Self {
        Self::default()
    }
    /// Register `motor` under `name` (non-empty, not registered yet). The motor's checks of
    /// `Motor::new` run again on the wrapped model.
    pub fn register<M: vr_core::MagneticModel + Clone + Send + Sync + 'static>(
        &mut self,
        name: impl Into<String>,
        motor: Motor<M>,
    ) -> Result<&mut Self> {
        let name = name.into();
        if name.trim().is_empty() {
            return Err(CoreError::out_of_range("motor name", format!("{name:?}"), "a non-empty name"));
        }
        if self.motors.contains_key(&name) {
            return Err(CoreError::out_of_range(
                "motor name",
                format!("{name:?}"),
                "a name not registered already (each Custom(\"name\") names one motor)",
            ));
        }
        let motor = vr_core::CustomMagnetics::motor(motor)?;
        self.motors.insert(name, motor);
        Ok(self)
    }
    /// The motor registered under `name`.
    pub fn get(&self, name: &str) -> Option<&Motor<Magnetics>> {
        self.motors.get(name)
    }
    /// The registered names, in order.
    pub fn names(&self) -> impl Iterator<Item = &str> + '_ {
        self.motors.keys().map(String::as_str)
    }
    /// The motor `Custom(name)` names, or an error naming it and the registered ones.
    pub fn resolve(&self, name: &str) -> vr_control::Result<Motor<Magnetics>> {
        self.get(name).cloned().ok_or_else(|| {
            let known: Vec<String> = self.names().map(|n| format!("{n:?}")).collect();
            vr_control::ControlError::out_of_range(
                "motor",
                format!("Custom({name:?})"),
                format!(
                    "a motor registered by code: {} (register it with vr_drive::tables::MotorRegistry::register and \
                     load the drive file with vr_drive::tables::load_drive_with; vrd itself has no custom motors)",
                    if known.is_empty() {
                        "none is registered".to_string()
                    } else {
                        format!("registered are {}", known.join(", "))
                    }
                ),
            )
        })
    }
}

/// The motor of a drive file, resolved as the command line resolves it: a `File` relative to the
/// drive file's folder `base` (flux maps relative to the motor file), a `Builtin` by name
/// (`rs1410`, `linear-example`), an `Inline` motor (its tables relative to `base`). An error inside
/// a motor file names that file (and its line and column). A `Custom` motor is refused (none is
/// registered): see [`motor_resolver_with`].
pub fn motor_resolver(base: &Path) -> impl Fn(&MotorSource) -> vr_control::Result<Motor<Magnetics>> + '_ {
    static NONE: std::sync::OnceLock<MotorRegistry> = std::sync::OnceLock::new();
    motor_resolver_with(base, NONE.get_or_init(MotorRegistry::new))
}

/// [`motor_resolver`], with `Custom("name")` resolved in `registry`.
pub fn motor_resolver_with<'a>(
    base: &'a Path,
    registry: &'a MotorRegistry,
) -> impl Fn(&MotorSource) -> vr_control::Result<Motor<Magnetics>> + 'a {
    move |src| match src {
        MotorSource::Builtin(name) => {
            let text = match name.as_str() {
                "rs1410" => vr_rs1410::RS1410_RON,
                "linear-example" => vr_linear::LINEAR_EXAMPLE_RON,
                other => {
                    return Err(vr_control::ControlError::out_of_range(
                        "motor.Builtin",
                        other,
                        "rs1410 or linear-example",
                    ))
                }
            };
            Ok(motor_from_text(text, base)?)
        }
        MotorSource::File(f) => {
            let p = base.join(f);
            load_motor(&p).map_err(|e| {
                let m = e.to_string();
                vr_control::ControlError::InFile(match e {
                    // A table error names its own file already.
                    vr_core::CoreError::Table { .. } => m,
                    _ if m.starts_with(|c: char| c.is_ascii_digit()) => format!("{}:{m}", p.display()),
                    _ => format!("{}: {m}", p.display()),
                })
            })
        }
        MotorSource::Inline(m) => Ok(m.clone().into_motor_with(|f, kind| read_table(&base.join(f), kind))?),
        MotorSource::Custom(name) => registry.resolve(name),
    }
}

/// Read and parse a drive file (at most 16 MB); errors are [`CoreError::InFile`],
/// `FILE:LINE:COLUMN: ...`.
pub fn read_drive_file(path: &(impl AsRef<Path> + ?Sized)) -> Result<DriveFile> {
    let path = path.as_ref();
    let text = read_limited(path, 16 << 20).map_err(|e| CoreError::InFile(format!("{}: {e}", path.display())))?;
    vr_control::drive::parse_drive_file(&text).map_err(|e| CoreError::InFile(format!("{}:{e}", path.display())))
}

/// Build the drive of a parsed drive file read from `path` (motor files relative to it); errors are
/// [`CoreError::InFile`], naming the drive file (and the motor file when the error is there).
pub fn build_drive(path: &(impl AsRef<Path> + ?Sized), file: DriveFile) -> Result<Drive<Magnetics>> {
    build_drive_observed(path, file, &MotorRegistry::new(), None)
}

/// [`build_drive`] with `Custom` motors from `registry`, and `progress` told of each profile design
/// (see [`DriveFile::into_drive_observed`]).
pub fn build_drive_observed(
    path: &(impl AsRef<Path> + ?Sized),
    file: DriveFile,
    registry: &MotorRegistry,
    progress: Option<ProgressFn<'_>>,
) -> Result<Drive<Magnetics>> {
    let path = path.as_ref();
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    file.into_drive_observed(motor_resolver_with(&base, registry), progress).map_err(|e| {
        CoreError::InFile(match e {
            vr_control::ControlError::InFile(m) => format!("{m} (the motor of {})", path.display()),
            e => format!("{}: {e}", path.display()),
        })
    })
}

/// Load a drive file from disk and build it, as `vrd simulate` does. The error type is the one of
/// [`load_motor`], [`CoreError`] (a drive file's errors are [`CoreError::InFile`]).
///
/// ```
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron");
/// let drive = vr_drive::tables::load_drive(&path).unwrap();
/// assert_eq!(drive.plant.n_phases(), 3);
/// let e = vr_drive::tables::load_drive("no/such/drive.ron").err().unwrap();
/// assert!(matches!(e, vr_drive::core::CoreError::InFile(_)) && e.to_string().starts_with("no/such/drive.ron"));
/// ```
pub fn load_drive(path: &(impl AsRef<Path> + ?Sized)) -> Result<Drive<Magnetics>> {
    let path = path.as_ref();
    build_drive(path, read_drive_file(path)?)
}

/// [`load_drive`] with the drive file's `Custom("name")` motors taken from `registry`: a motor of
/// one's own, named by a drive file. The drive is the one a shipped motor gives (`Drive<Magnetics>`).
pub fn load_drive_with(path: &(impl AsRef<Path> + ?Sized), registry: &MotorRegistry) -> Result<Drive<Magnetics>> {
    load_drive_observed(path, registry, None)
}

/// [`load_drive_with`], `progress` told of each profile design as the drive's feedforward is designed
/// (a flux-map or custom motor: one per torque level, seconds each).
///
/// ```
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron");
/// let mut reports = Vec::new();
/// let registry = vr_drive::tables::MotorRegistry::new();
/// vr_drive::tables::load_drive_observed(&path, &registry, Some(&mut |p| reports.push((p.done, p.total)))).unwrap();
/// assert_eq!(reports, [(0, 1), (1, 1)]); // the separable RS-1410: one profile
/// ```
pub fn load_drive_observed(
    path: &(impl AsRef<Path> + ?Sized),
    registry: &MotorRegistry,
    progress: Option<ProgressFn<'_>>,
) -> Result<Drive<Magnetics>> {
    let path = path.as_ref();
    build_drive_observed(path, read_drive_file(path)?, registry, progress)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_and_units_are_found_by_name() {
        let t =
            parse_table("Moving1.Position[deg],I_aa[A],FluxLinkage(A)[Wb]\n10,0,0\n10,2,0.1\n", "f", TableKind::Flux)
                .unwrap();
        assert!((t.rows[1].position - 10f64.to_radians()).abs() < 1e-15);
        assert_eq!((t.rows[1].current_a, t.rows[1].value, t.rows[1].line), (2.0, 0.1, 3));
        let t = parse_table("flux_mwb;current_a;position_mm\n1.5;2;3\n", "f", TableKind::Flux).unwrap();
        assert_eq!(t.rows[0].value, 1.5e-3);
        assert!((t.rows[0].position - 3e-3).abs() < 1e-18);
        let t = parse_table("position_rad,current_a,flux_wb\n0.5,1,0.2\n", "f", TableKind::Flux).unwrap();
        assert_eq!(t.position_scale, 1.0);
        let t = parse_table("pos (deg),i (A),torque [Nm]\n1,2,3\n", "f", TableKind::Torque).unwrap();
        assert_eq!(t.rows[0].value, 3.0);
    }

    #[test]
    fn bad_files_name_the_line() {
        let e = parse_table("position_deg,current_a,flux_wb\n0,0,0\n0,1,x\n", "f.csv", TableKind::Flux).unwrap_err();
        assert!(e.to_string().starts_with("f.csv:3:"), "{e}");
        let e = parse_table("a,b,c\n0,0,0\n", "f.csv", TableKind::Flux).unwrap_err();
        assert!(e.to_string().contains("no flux-linkage column"), "{e}");
        let e = parse_table("position_furlong,current_a,flux_wb\n0,0,0\n", "f.csv", TableKind::Flux).unwrap_err();
        assert!(e.to_string().contains("furlong"), "{e}");
        // Millidegrees are not degrees: refused rather than read 1000 times too large.
        let e = parse_table("position_mdeg,current_a,flux_wb\n0,0,0\n", "f.csv", TableKind::Flux).unwrap_err();
        assert!(e.to_string().contains("mdeg"), "{e}");
    }
}

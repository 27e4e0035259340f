//! Designed profiles kept on disk across runs: [`DiskStore`], a
//! [`ProfileStore`] behind the process-wide cache of
//! [`vr_control::drive::design_cached`] (which drive files design through). `vrd simulate` and
//! `vrd map` use one when given `--profile-cache DIR` or the environment variable
//! `VRD_PROFILE_CACHE=DIR`.
//!
//! Each profile is one text file `DIR/<32 hex digits>.profile`, the hash of the design's inputs
//! (motor, strategy, design point, options, crate version), written to a temporary name and
//! renamed, so concurrent runs never read half a file. A design that found the bus too low (after
//! trying every candidate: as slow as a design) is kept as `DIR/<hash>.error`, so that a map made
//! again does not design its infeasible corner again. The store is keyed by the inputs, not by the
//! design code: clear the directory after changing that code. A file that does not parse is ignored
//! (designed again and rewritten).
//!
//! ```
//! use vr_drive::cache::DiskStore;
//! use vr_drive::control::drive::ProfileStore;
//! let dir = std::env::temp_dir().join(format!("vrd-cache-doc-{}", std::process::id()));
//! let store = DiskStore::new(&dir).unwrap();
//! let motor = vr_drive::rs1410::rs1410();
//! let p = vr_drive::control::design::min_copper(&motor, 100.0, 36).unwrap();
//! store.save("0123", &p);
//! assert_eq!(store.load("0123"), Some(p));
//! assert_eq!(store.load("4567"), None);
//! // The bus too low at a point: kept, its numbers exact; other errors are not.
//! let e = vr_drive::control::ControlError::BusTooLow { bus_voltage_v: 300.0, speed: 6.5, needed_v: 0.1 + 0.2 };
//! store.save_error("89ab", &e);
//! assert_eq!(store.load_error("89ab").map(|e| e.to_string()), Some(e.to_string()));
//! store.save_error("cdef", &vr_drive::control::ControlError::out_of_range("samples", 7, "a multiple of 3"));
//! assert!(store.load_error("cdef").is_none());
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use vr_control::drive::ProfileStore;
use vr_control::{ControlError, SampledProfile};

/// The first line of a stored profile.
const MAGIC: &str = "vr-drive profile cache 1";

/// Profiles as files in a directory.
#[derive(Debug, Clone)]
pub struct DiskStore {
    dir: PathBuf,
}

impl DiskStore {
    /// A store in `dir`, created if it is missing.
    pub fn new(dir: &(impl AsRef<Path> + ?Sized)) -> std::io::Result<DiskStore> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir)?;
        Ok(DiskStore { dir })
    }
    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.profile"))
    }
    fn error_path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.error"))
    }
    /// Write `text` to `path` through a temporary name (a concurrent reader never sees half of it).
    fn write(&self, key: &str, path: &Path, text: &str) {
        let tmp = self.dir.join(format!("{key}.{}.tmp", std::process::id()));
        if std::fs::write(&tmp, text).is_ok() && std::fs::rename(&tmp, path).is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
    }
}

/// The first line of a stored design error.
const ERROR_MAGIC: &str = "vr-drive design error 1";

fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

fn write_profile(key: &str, p: &SampledProfile) -> String {
    let mut t = String::new();
    // `{}` of an f64 is its shortest exact form: the profile reads back bit for bit.
    let _ = writeln!(
        t,
        "{MAGIC}\n{key}\n{}\n{}\n{}\n{}\n{}",
        one_line(&p.strategy),
        p.period,
        p.n_phases,
        p.design_torque,
        p.design_speed
    );
    let _ = writeln!(t, "{}", p.notes.len());
    for n in &p.notes {
        let _ = writeln!(t, "{}", one_line(n));
    }
    let _ = writeln!(t, "{}", p.flux_wb.len());
    for f in &p.flux_wb {
        let _ = writeln!(t, "{f}");
    }
    t
}

fn read_profile(key: &str, text: &str) -> Option<SampledProfile> {
    let mut l = text.lines();
    if l.next()? != MAGIC || l.next()? != key {
        return None;
    }
    let strategy = l.next()?.to_string();
    let period = l.next()?.parse().ok()?;
    let n_phases = l.next()?.parse().ok()?;
    let design_torque = l.next()?.parse().ok()?;
    let design_speed = l.next()?.parse().ok()?;
    let n_notes: usize = l.next()?.parse().ok()?;
    let notes = (0..n_notes).map(|_| l.next().map(str::to_string)).collect::<Option<Vec<_>>>()?;
    let n: usize = l.next()?.parse().ok()?;
    let flux_wb = (0..n).map(|_| l.next()?.parse().ok()).collect::<Option<Vec<f64>>>()?;
    Some(SampledProfile { strategy, period, n_phases, design_torque, design_speed, flux_wb, notes })
}

impl ProfileStore for DiskStore {
    fn load(&self, key: &str) -> Option<SampledProfile> {
        let text = std::fs::read_to_string(self.path(key)).ok()?;
        read_profile(key, &text)
    }
    fn save(&self, key: &str, profile: &SampledProfile) {
        self.write(key, &self.path(key), &write_profile(key, profile));
    }
    /// A stored [`ControlError::BusTooLow`] (`DIR/<key>.error`: its three numbers, exact).
    fn load_error(&self, key: &str) -> Option<ControlError> {
        let text = std::fs::read_to_string(self.error_path(key)).ok()?;
        let mut l = text.lines();
        if l.next()? != ERROR_MAGIC || l.next()? != key || l.next()? != "BusTooLow" {
            return None;
        }
        let mut num = || l.next()?.parse::<f64>().ok();
        Some(ControlError::BusTooLow { bus_voltage_v: num()?, speed: num()?, needed_v: num()? })
    }
    fn save_error(&self, key: &str, error: &ControlError) {
        if let ControlError::BusTooLow { bus_voltage_v, speed, needed_v } = error {
            let text = format!("{ERROR_MAGIC}\n{key}\nBusTooLow\n{bus_voltage_v}\n{speed}\n{needed_v}\n");
            self.write(key, &self.error_path(key), &text);
        }
    }
}

/// Back the design cache with a [`DiskStore`] in `dir` (or, without one, in `$VRD_PROFILE_CACHE`
/// when it is set); returns the directory used, if any.
pub fn use_disk_store(dir: Option<&Path>) -> std::io::Result<Option<PathBuf>> {
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => match std::env::var_os("VRD_PROFILE_CACHE") {
            Some(d) if !d.is_empty() => PathBuf::from(d),
            _ => return Ok(None),
        },
    };
    let store = DiskStore::new(&dir)?;
    vr_control::drive::set_profile_store(Some(Box::new(store)));
    Ok(Some(dir))
}

//! Designed profiles kept on disk across runs: [`DiskStore`], a
//! [`ProfileStore`] behind the process-wide cache of
//! [`vr_control::drive::design_cached`] (which drive files design through). `vrd simulate` and
//! `vrd map` use one when given `--profile-cache DIR` or the environment variable
//! `VRD_PROFILE_CACHE=DIR`.
//!
//! Each profile is one text file `DIR/<32 hex digits>.profile`, the hash of the design's inputs
//! (motor, strategy, design point, options, crate version), written to a temporary name and
//! renamed, so concurrent runs never read half a file. The store is keyed by the inputs, not by the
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
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use vr_control::drive::ProfileStore;
use vr_control::SampledProfile;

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
}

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
        let tmp = self.dir.join(format!("{key}.{}.tmp", std::process::id()));
        if std::fs::write(&tmp, write_profile(key, profile)).is_ok() && std::fs::rename(&tmp, self.path(key)).is_err() {
            let _ = std::fs::remove_file(&tmp);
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

//! Writing outputs safely: never over one of the command's own inputs, and never a truncated file
//! (written to a temporary beside the target, then renamed over it).

use std::io::Write;
use std::path::Path;

use anyhow::{anyhow, Context, Result};

/// True when `a` and `b` name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Every file this run has read (motor, drive, table and measurement files): no output may replace one.
static INPUTS: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Note a file this run reads.
pub fn register_input(path: &Path) {
    if let Ok(mut v) = INPUTS.lock() {
        v.push(path.to_path_buf());
    }
}

/// Refuse an output that would overwrite one of `inputs` or a file this run has read.
pub fn not_an_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let read: Vec<std::path::PathBuf> = INPUTS.lock().map(|v| v.clone()).unwrap_or_default();
    let all = inputs.iter().map(|p| p.to_path_buf()).chain(read);
    match all.into_iter().find(|i| same_file(out, i)) {
        Some(i) => {
            Err(anyhow!("{}: this output is also an input ({}); choose another name", out.display(), i.display()))
        }
        None => Ok(()),
    }
}

/// A CSV writer into memory, for [`finish_csv`].
pub fn csv_writer() -> csv::Writer<Vec<u8>> {
    csv::Writer::from_writer(Vec::new())
}

/// Write what `w` holds to `path`, whole or not at all.
pub fn finish_csv(w: csv::Writer<Vec<u8>>, path: &Path) -> Result<()> {
    let bytes = w.into_inner().map_err(|e| anyhow!("{}: {e}", path.display()))?;
    write_atomic(path, &[], &bytes)
}

/// Write `bytes` to `path` whole or not at all; `inputs` (and every file this run read) may not be
/// overwritten.
pub fn write_atomic(path: &Path, inputs: &[&Path], bytes: &[u8]) -> Result<()> {
    not_an_input(path, inputs)?;
    // A device or a pipe (/dev/stdout, /dev/null, a FIFO) is written as it is: never renamed over.
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
        return std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|mut f| f.write_all(bytes))
            .with_context(|| format!("cannot write {}", path.display()));
    }
    let name = path.file_name().ok_or_else(|| anyhow!("{}: not a file name", path.display()))?;
    let tmp = path.with_file_name(format!(".{}.vrd-tmp", name.to_string_lossy()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

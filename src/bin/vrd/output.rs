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

/// Refuse an output that would overwrite one of `inputs`.
pub fn not_an_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    match inputs.iter().find(|i| same_file(out, i)) {
        Some(i) => {
            Err(anyhow!("{}: this output is also an input ({}); choose another name", out.display(), i.display()))
        }
        None => Ok(()),
    }
}

/// Write `bytes` to `path` whole or not at all; `inputs` may not be overwritten.
pub fn write_atomic(path: &Path, inputs: &[&Path], bytes: &[u8]) -> Result<()> {
    not_an_input(path, inputs)?;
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

//! Output files written whole or not at all: into a temporary file beside the target
//! (mode 0600, as `tempfile` creates it), renamed over the target only once complete. An
//! error leaves an existing file as it was and no partial file behind.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::Context;

use crate::InputError;

/// Writes `path` through `write`, all or nothing. A path whose folder cannot take a new
/// file is bad input (exit 2); a failure while writing is not.
pub fn write_whole<T>(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<&File>) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let name = path
        .file_name()
        .ok_or_else(|| InputError(format!("{} is not a file name", path.display())))?;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let partial = tempfile::Builder::new()
        .prefix(&format!(".{}.", name.to_string_lossy()))
        .suffix(".partial")
        .tempfile_in(dir)
        .map_err(|e| InputError(format!("cannot write {}: {e}", path.display())))?;
    let value = {
        let mut out = BufWriter::new(partial.as_file());
        let value = write(&mut out)?;
        out.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        value
    };
    partial
        .as_file()
        .sync_all()
        .with_context(|| format!("writing {}", path.display()))?;
    partial
        .persist(path)
        .map_err(|e| InputError(format!("cannot write {}: {}", path.display(), e.error)))?;
    Ok(value)
}

/// [`write_whole`] of bytes.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_whole(path, |out| {
        out.write_all(bytes)
            .with_context(|| format!("writing {}", path.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_partial_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("precious.mcap");
        std::fs::write(&path, b"the old log").unwrap();
        let failed: anyhow::Result<()> = write_whole(&path, |out| {
            out.write_all(b"half a new log")?;
            anyhow::bail!("the input was not a log")
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"the old log");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "no partial file left: {names:?}");
    }

    #[test]
    fn a_complete_write_replaces_the_file_private_to_its_user() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.md");
        std::fs::write(&path, b"old").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_bytes(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let missing = dir.path().join("no/such/dir/x.md");
        let e = write_bytes(&missing, b"x").unwrap_err();
        assert!(e.downcast_ref::<InputError>().is_some(), "{e}");
    }
}

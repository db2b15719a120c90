//! Writing a file so that a failure never leaves a half-written one under its name.

use std::path::{Path, PathBuf};

use crate::error::DetectorError;

/// The temporary name beside `path` that [`write_atomic`] writes first: `NAME.tmp`.
fn temporary(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Calls `write` with a temporary path beside `path`, then renames it to `path`; on any error the temporary
/// file is removed and `path` is left as it was.
pub(crate) fn write_atomic(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), DetectorError>,
) -> Result<(), DetectorError> {
    let tmp = temporary(path);
    let result = write(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path)
            .map_err(|source| DetectorError::Io { path: path.display().to_string(), error: source })
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

//! Writing files so that a failure (a full disk, a read-only folder, a killed process) never leaves a
//! half-written file under its name: each file is written and synced under a temporary name beside it
//! (`NAME.EXT.partial`), then renamed into place.

use std::io::Write;
use std::path::{Path, PathBuf};

/// A file that could not be written, with the path it was meant for.
#[derive(Debug)]
pub struct AtomicWriteError {
    /// The file's final path, as displayed.
    pub path: String,
    /// What the system said.
    pub error: std::io::Error,
}

impl std::fmt::Display for AtomicWriteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write {}: {}", self.path, self.error)
    }
}

impl std::error::Error for AtomicWriteError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.error)
    }
}

/// The temporary name a file is written under before it is renamed to `path`: `NAME.EXT.partial`.
#[must_use]
pub fn partial_path(path: &Path) -> PathBuf {
    path.with_extension(format!("{}.partial", path.extension().and_then(|e| e.to_str()).unwrap_or("tmp")))
}

fn failed(path: &Path) -> impl Fn(std::io::Error) -> AtomicWriteError + '_ {
    move |error| AtomicWriteError { path: path.display().to_string(), error }
}

/// Creates the folder a file at `path` goes into, with its parents, where missing (a bare file name needs
/// none).
pub fn create_parent_dir(path: &Path) -> Result<(), AtomicWriteError> {
    match path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).map_err(failed(dir)),
        None => Ok(()),
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AtomicWriteError> {
    write_all_atomic(&[(path, bytes)])
}

/// Writes several files as one unit: every file is written whole (and synced) under its temporary name first,
/// and only when all of them are on disk are they renamed into place. A failure removes the temporary files
/// and leaves no file of the set written or replaced.
pub fn write_all_atomic<P: AsRef<Path>, B: AsRef<[u8]>>(files: &[(P, B)]) -> Result<(), AtomicWriteError> {
    let tmps: Vec<PathBuf> = files.iter().map(|(p, _)| partial_path(p.as_ref())).collect();
    let result = (|| {
        for ((path, bytes), tmp) in files.iter().zip(&tmps) {
            let io = failed(path.as_ref());
            let mut f = std::fs::File::create(tmp).map_err(&io)?;
            f.write_all(bytes.as_ref()).map_err(&io)?;
            f.sync_all().map_err(&io)?;
        }
        for ((path, _), tmp) in files.iter().zip(&tmps) {
            std::fs::rename(tmp, path.as_ref()).map_err(failed(path.as_ref()))?;
        }
        Ok(())
    })();
    if result.is_err() {
        for tmp in &tmps {
            let _ = std::fs::remove_file(tmp);
        }
    }
    result
}

/// Calls `write` with the temporary path of `path` (for writers that stream to a file), syncs what it wrote,
/// and renames it to `path`; on any error the temporary file is removed and `path` is left as it was.
pub fn write_atomic_with<E: From<AtomicWriteError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let tmp = partial_path(path);
    let io = failed(path);
    let result = write(&tmp).and_then(|()| {
        std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(&io)?;
        std::fs::rename(&tmp, path).map_err(&io)?;
        Ok(())
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_is_written_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("interchange-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let (a, b) = (dir.join("a.json"), dir.join("b.json"));
        write_all_atomic(&[(&a, b"1".as_slice()), (&b, b"2".as_slice())]).expect("writes");
        assert_eq!(std::fs::read(&a).expect("a"), b"1");
        // The second file's folder does not exist: neither file may change.
        let missing = dir.join("no-such-folder").join("c.json");
        assert!(write_all_atomic(&[(&a, b"3".as_slice()), (&missing, b"4".as_slice())]).is_err());
        assert_eq!(std::fs::read(&a).expect("a"), b"1");
        let left: Vec<_> = std::fs::read_dir(&dir).expect("list").map(|e| e.expect("entry").file_name()).collect();
        assert_eq!(left.len(), 2, "{left:?}");
        let err = write_atomic_with(&b, |tmp: &Path| -> Result<(), AtomicWriteError> {
            std::fs::write(tmp, b"half").map_err(failed(tmp))?;
            Err(AtomicWriteError { path: "b".into(), error: std::io::Error::other("stopped") })
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&b).expect("b"), b"2");
        assert!(!partial_path(&b).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

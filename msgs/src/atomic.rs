//! Files appear whole or not at all: everything magsim writes goes to a temporary
//! name beside the target and is renamed into place when complete, so a reader (or
//! a resumed dataset) never finds a half file under the requested name. The
//! temporary names are registered so an interrupt handler can remove them
//! ([`remove_partial_files`]).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Temporary files not yet renamed into place.
static PARTIAL: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Count `path` as unfinished until [`unregister`]: the interrupt handler removes it.
/// Writers register their temporaries themselves; a program registers an
/// intermediate file of its own (one it will delete when done) the same way.
pub fn register(path: &Path) {
    if let Ok(mut partial) = PARTIAL.lock() {
        partial.push(path.into());
    }
}

/// `path` is finished (renamed into place or deleted): no longer the handler's.
pub fn unregister(path: &Path) {
    if let Ok(mut partial) = PARTIAL.lock() {
        partial.retain(|p| p != path);
    }
}

/// Remove every unfinished file's temporary (for a SIGINT handler: the process is
/// about to exit, so no writer will touch them again).
pub fn remove_partial_files() {
    if let Ok(partial) = PARTIAL.lock() {
        for p in partial.iter() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// `dir/.name.partial-<pid>`: beside the target so the rename stays on one file system.
pub fn temporary_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Write `bytes` to `path` through a temporary file and a rename. The temporary file
/// is synced before the rename, so that after a crash the name holds either the old
/// file or the whole new one, never a renamed but still empty file (a resumed dataset
/// trusts its manifest).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temporary_path(path);
    register(&tmp);
    let write_synced = || -> std::io::Result<()> {
        use std::io::Write;
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()
    };
    let result = write_synced().and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    unregister(&tmp);
    result.map_err(|source| Error::Io {
        path: path.into(),
        source,
    })
}

/// The folder a file is in (`.` for a bare file name).
pub fn folder_of(file: &Path) -> PathBuf {
    match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Fail before any work if `out` cannot be written (its folder missing or
/// read-only, or the name taken by a folder), naming the file.
pub fn check_writable(out: &Path) -> Result<()> {
    let invalid = |what: String| Error::Invalid { path: None, what };
    let dir = folder_of(out);
    if !dir.is_dir() {
        return Err(invalid(format!(
            "cannot write {}: folder {} does not exist",
            out.display(),
            dir.display()
        )));
    }
    if out.is_dir() {
        return Err(invalid(format!(
            "cannot write {}: it is a folder",
            out.display()
        )));
    }
    let probe = temporary_path(out);
    std::fs::File::create(&probe).map_err(|source| Error::Io {
        path: out.into(),
        source,
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_rename_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("magsim-atomic-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("taken.txt").join("inside")).unwrap();
        assert!(write_atomic(&dir.join("taken.txt"), b"x").is_err());
        assert!(write_atomic(&dir.join("fine.txt"), b"y").is_ok());
        let mut left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(left, vec!["fine.txt".to_string(), "taken.txt".to_string()]);
    }
}

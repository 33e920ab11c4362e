//! Exporting: an object copied out of the store as the user's own file or folder, writable
//! (files 0644, executables and folders 0755), unlike [`Store::materialize`]'s read-only inputs.
//! The copy is made beside the destination and renamed into place once whole (and re-hashed,
//! as materializing does), so a failed export leaves the destination as it was.

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use super::atomic_file;
use super::digest::Digest;
use super::error::StoreError;
use super::layout::Store;

impl Store {
    /// Writes object `digest` at `dest`, a file or a whole folder. An existing `dest` is
    /// refused (`DestinationExists`) unless `replace`, which removes it only once the new copy
    /// is complete. The parent folder must exist.
    pub fn export(&self, digest: &Digest, dest: &Path, replace: bool) -> Result<(), StoreError> {
        let exists = fs::symlink_metadata(dest).is_ok();
        if exists && !replace {
            return Err(StoreError::DestinationExists {
                path: dest.to_path_buf(),
            });
        }
        let staging = staging_path(dest);
        atomic_file::remove_forcefully(&staging)?;
        let result = self
            .materialize(digest, &staging)
            .and_then(|()| make_writable(&staging))
            .and_then(|()| {
                if exists {
                    atomic_file::remove_forcefully(dest)?;
                }
                fs::rename(&staging, dest).map_err(|e| StoreError::io("rename", &staging, e))
            });
        if result.is_err() {
            let _ = atomic_file::remove_forcefully(&staging);
        }
        result
    }
}

/// `DIR/.NAME.export-PID`: a hidden sibling on the same file system, so the rename is atomic.
fn staging_path(dest: &Path) -> PathBuf {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dest.with_file_name(format!(".{name}.export-{}", std::process::id()))
}

/// Files 0644 (0755 if executable), folders 0755, depth first.
fn make_writable(path: &Path) -> Result<(), StoreError> {
    let metadata = fs::symlink_metadata(path).map_err(|e| StoreError::io("inspect", path, e))?;
    let mode = if metadata.is_dir() {
        fs::set_permissions(path, fs::Permissions::from_mode(0o755))
            .map_err(|e| StoreError::io("set permissions of", path, e))?;
        let entries = fs::read_dir(path).map_err(|e| StoreError::io("read", path, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| StoreError::io("read", path, e))?;
            make_writable(&entry.path())?;
        }
        return Ok(());
    } else if metadata.permissions().mode() & 0o111 != 0 {
        0o755
    } else {
        0o644
    };
    fs::set_permissions(path, fs::Permissions::from_mode(mode))
        .map_err(|e| StoreError::io("set permissions of", path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(path: &Path) -> u32 {
        fs::symlink_metadata(path).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn a_tree_is_exported_writable_and_replaced_only_when_asked() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("store")).unwrap();
        let source = dir.path().join("source");
        fs::create_dir_all(source.join("sub")).unwrap();
        fs::write(source.join("sub/a.json"), b"{}").unwrap();
        let digest = store.put_dir(&source).unwrap();
        let dest = dir.path().join("out");
        store.export(&digest, &dest, false).unwrap();
        assert_eq!(fs::read(dest.join("sub/a.json")).unwrap(), b"{}");
        assert_eq!(mode(&dest.join("sub/a.json")), 0o644);
        assert_eq!(mode(&dest.join("sub")), 0o755);
        let error = store.export(&digest, &dest, false).unwrap_err();
        assert!(matches!(error, StoreError::DestinationExists { .. }));
        // Replacing a file by the tree, leaving no staging copy behind.
        fs::remove_dir_all(&dest).unwrap();
        fs::write(&dest, b"old").unwrap();
        store.export(&digest, &dest, true).unwrap();
        assert!(dest.join("sub/a.json").is_file());
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(names.len(), 3, "store, source, out: {names:?}");
    }
}

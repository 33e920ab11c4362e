//! Atomic publication: every file the store makes visible (object, record, format marker) is
//! first written whole under `v1/tmp/`, fsynced, given its final permissions, renamed into place
//! (atomic on one filesystem) and its directory fsynced. A crash before the rename leaves only a
//! temp file, which no reader ever looks at and `gc` deletes; after the rename the file is whole.
//!
//! Temp names are `<kind>-<pid>-<counter>[.tmp]`: the pid tells `gc` which entries belong to its
//! own (live) process, the counter keeps threads apart, `create_new` keeps stale names apart.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::error::StoreError;

/// Permission bits of published objects and records: read-only for everyone.
pub(crate) const READ_ONLY_MODE: u32 = 0o444;
/// Permission bits of materialized executables and directories: read and traverse only.
pub(crate) const READ_EXECUTE_MODE: u32 = 0o555;

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh, unused name `<kind>-<pid>-<counter><suffix>` in `tmp_dir`; `create` makes it exist
/// (it fails with `AlreadyExists` on a name left by an earlier process with the same pid).
pub(crate) fn create_unique<T>(
    tmp_dir: &Path,
    kind: &str,
    suffix: &str,
    mut create: impl FnMut(&Path) -> io::Result<T>,
) -> Result<(PathBuf, T), StoreError> {
    let pid = std::process::id();
    loop {
        let counter = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = tmp_dir.join(format!("{kind}-{pid}-{counter}{suffix}"));
        match create(&path) {
            Ok(value) => return Ok((path, value)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(StoreError::io("create", &path, e)),
        }
    }
}

/// The pid encoded in a temp name made by `create_unique`, if it is one.
pub(crate) fn temp_owner_pid(name: &str) -> Option<u32> {
    let mut parts = name.split('-');
    let _kind = parts.next()?;
    parts.next()?.parse().ok()
}

/// A temp file under `v1/tmp/` that deletes itself on drop unless it was published, so that an
/// error (as opposed to a crash) leaves nothing behind.
pub(crate) struct TempFile {
    path: PathBuf,
    published: bool,
}

impl TempFile {
    /// Creates an empty temp file and returns it with a handle open for writing.
    pub(crate) fn create(tmp_dir: &Path, kind: &str) -> Result<(TempFile, File), StoreError> {
        let (path, file) = create_unique(tmp_dir, kind, ".tmp", |path| {
            OpenOptions::new().write(true).create_new(true).open(path)
        })?;
        Ok((
            TempFile {
                path,
                published: false,
            },
            file,
        ))
    }

    /// Takes charge of a name already made under `v1/tmp/` (a hard link to a user's file):
    /// dropping it unpublished removes that name only.
    pub(crate) fn adopt(path: PathBuf) -> TempFile {
        TempFile {
            path,
            published: false,
        }
    }

    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Makes the temp file `mode`, flushes it to disk, renames it to `destination` and flushes
    /// the destination directory, in that order: once `destination` is visible it is whole,
    /// read-only and durable. An existing `destination` is replaced (used only where the old and
    /// new contents are equal, as for an object two processes store at once).
    pub(crate) fn publish(mut self, destination: &Path, mode: u32) -> Result<(), StoreError> {
        let file = File::open(&self.path).map_err(|e| StoreError::io("open", &self.path, e))?;
        file.set_permissions(fs::Permissions::from_mode(mode))
            .map_err(|e| StoreError::io("set permissions of", &self.path, e))?;
        file.sync_all()
            .map_err(|e| StoreError::io("flush", &self.path, e))?;
        drop(file);
        fs::rename(&self.path, destination)
            .map_err(|e| StoreError::io("rename", destination, e))?;
        self.published = true;
        if let Some(parent) = destination.parent() {
            sync_dir(parent)?;
        }
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.published {
            // Best effort: a leftover is ignored by readers and collected by gc.
            let _ = fs::remove_file(&self.path);
        }
    }
}

/// Writes `bytes` to a fresh temp file and publishes it at `destination` with `mode`.
pub(crate) fn write_atomically(
    tmp_dir: &Path,
    kind: &str,
    destination: &Path,
    bytes: &[u8],
    mode: u32,
) -> Result<(), StoreError> {
    let (temp, mut file) = TempFile::create(tmp_dir, kind)?;
    file.write_all(bytes)
        .map_err(|e| StoreError::io("write", temp.path(), e))?;
    drop(file);
    temp.publish(destination, mode)
}

/// fsyncs a directory, so that a rename into it (or a new entry) survives a power cut.
pub(crate) fn sync_dir(path: &Path) -> Result<(), StoreError> {
    File::open(path)
        .and_then(|dir| dir.sync_all())
        .map_err(|e| StoreError::io("flush directory", path, e))
}

/// Creates `path` (and missing parents) and fsyncs the parent of each folder it created.
pub(crate) fn create_dir_durably(path: &Path) -> Result<(), StoreError> {
    if path.is_dir() {
        return Ok(());
    }
    // A relative path's last parent is "", the working directory: it exists.
    let parent = path.parent().map(|parent| {
        if parent.as_os_str().is_empty() {
            Path::new(".")
        } else {
            parent
        }
    });
    if let Some(parent) = parent {
        create_dir_durably(parent)?;
    }
    match fs::create_dir(path) {
        Ok(()) => {
            if let Some(parent) = parent {
                sync_dir(parent)?;
            }
            Ok(())
        }
        // Another thread or process made it first: that is what we wanted.
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists && path.is_dir() => Ok(()),
        Err(e) => Err(StoreError::io("create", path, e)),
    }
}

/// Removes a file or a whole directory tree, first restoring the owner's write bit on every
/// directory in it (materialized trees are read-only, which would make their entries
/// undeletable). Links are removed, never followed.
pub(crate) fn remove_forcefully(path: &Path) -> Result<(), StoreError> {
    let metadata = match fs::symlink_metadata(path) {
        Ok(metadata) => metadata,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(StoreError::io("inspect", path, e)),
    };
    if metadata.is_dir() {
        make_dirs_writable(path)?;
        fs::remove_dir_all(path).map_err(|e| StoreError::io("remove", path, e))
    } else {
        fs::remove_file(path).map_err(|e| StoreError::io("remove", path, e))
    }
}

fn make_dirs_writable(dir: &Path) -> Result<(), StoreError> {
    let metadata = fs::symlink_metadata(dir).map_err(|e| StoreError::io("inspect", dir, e))?;
    let mode = metadata.permissions().mode();
    if mode & 0o700 != 0o700 {
        fs::set_permissions(dir, fs::Permissions::from_mode(mode | 0o700))
            .map_err(|e| StoreError::io("set permissions of", dir, e))?;
    }
    for entry in fs::read_dir(dir).map_err(|e| StoreError::io("list", dir, e))? {
        let entry = entry.map_err(|e| StoreError::io("list", dir, e))?;
        let file_type = entry
            .file_type()
            .map_err(|e| StoreError::io("inspect", entry.path(), e))?;
        if file_type.is_dir() {
            make_dirs_writable(&entry.path())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_file_is_whole_and_read_only_and_temp_is_gone() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join("tmp");
        fs::create_dir(&tmp).unwrap();
        let destination = dir.path().join("out");
        write_atomically(&tmp, "test", &destination, b"hello", READ_ONLY_MODE).unwrap();
        assert_eq!(fs::read(&destination).unwrap(), b"hello");
        let mode = fs::metadata(&destination).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, READ_ONLY_MODE);
        assert_eq!(fs::read_dir(&tmp).unwrap().count(), 0);
    }

    #[test]
    fn unpublished_temp_removes_itself() {
        let dir = tempfile::tempdir().unwrap();
        let (temp, mut file) = TempFile::create(dir.path(), "test").unwrap();
        file.write_all(b"partial").unwrap();
        let path = temp.path().to_path_buf();
        assert!(path.exists());
        drop(temp);
        assert!(!path.exists());
    }

    #[test]
    fn temp_names_carry_the_pid() {
        let dir = tempfile::tempdir().unwrap();
        let (temp, _file) = TempFile::create(dir.path(), "object").unwrap();
        let name = temp
            .path()
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_string();
        assert_eq!(temp_owner_pid(&name), Some(std::process::id()));
        assert_eq!(temp_owner_pid("junk"), None);
    }

    #[test]
    fn forceful_removal_handles_read_only_trees() {
        let dir = tempfile::tempdir().unwrap();
        let top = dir.path().join("top");
        fs::create_dir_all(top.join("inner")).unwrap();
        fs::write(top.join("inner/file"), b"x").unwrap();
        fs::set_permissions(top.join("inner/file"), fs::Permissions::from_mode(0o444)).unwrap();
        fs::set_permissions(top.join("inner"), fs::Permissions::from_mode(0o555)).unwrap();
        fs::set_permissions(&top, fs::Permissions::from_mode(0o555)).unwrap();
        remove_forcefully(&top).unwrap();
        assert!(!top.exists());
        remove_forcefully(&top).unwrap();
    }
}

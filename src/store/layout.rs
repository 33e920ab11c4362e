//! `Store`: a handle on one store root. Opening creates the `v1/` layout (see the module doc for
//! the tree) or checks it, refusing a folder that belongs to something else or a newer format,
//! and takes a shared lock on `v1/store.lock` that the handle keeps until it is dropped: any
//! number of handles and processes may use the store together, while `gc` (which deletes) needs
//! the lock exclusively and so never runs under a live `run`.

use std::collections::BTreeSet;
use std::fs::{self, File, OpenOptions};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::atomic_file::{self, READ_ONLY_MODE};
use super::digest::Digest;
use super::error::StoreError;

/// The store format this build reads and writes; it is the `v<N>` folder name.
pub const FORMAT_VERSION: u32 = 1;

/// The exact contents of `v1/FORMAT`.
const FORMAT_MARKER: &str = "gra-repro store format 1\n";

/// The sub-folders of `v1/`.
const SUBDIRECTORIES: [&str; 6] = ["objects", "nodes", "runs", "locks", "labels", "tmp"];

/// A handle on a store root (for instance `artifacts/`).
pub struct Store {
    root: PathBuf,
    version_dir: PathBuf,
    /// Open for the handle's lifetime with a shared lock; `gc` converts it to exclusive.
    pub(crate) store_lock: File,
    /// Objects re-hashed by `verified_path` through this handle (each is hashed once).
    verified: Mutex<BTreeSet<Digest>>,
    /// The key that signs node records (`record_key.rs`).
    pub(crate) record_key: super::record_key::RecordKey,
    /// How `import_file` and `import_dir` bring files in by default (`ingest.rs`).
    pub(crate) ingest_mode: super::ingest::IngestMode,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("root", &self.root).finish()
    }
}

impl Store {
    /// Opens the store at `root`, creating the layout if it is absent. Blocks while another
    /// process runs `gc` on it.
    pub fn open(root: &Path) -> Result<Store, StoreError> {
        // Absolute, so that paths handed to the programs of `exec` nodes (which run in their
        // own folders) and to Slurm jobs name the same store.
        let root = &std::path::absolute(root).map_err(|e| StoreError::io("resolve", root, e))?;
        match fs::metadata(root) {
            Ok(metadata) if !metadata.is_dir() => {
                return Err(StoreError::NotADirectory {
                    path: root.to_path_buf(),
                });
            }
            Ok(_) => check_no_newer_format(root)?,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(StoreError::io("inspect", root, e)),
        }
        let version_dir = root.join(format!("v{FORMAT_VERSION}"));
        check_format_marker(&version_dir)?;
        for name in SUBDIRECTORIES {
            atomic_file::create_dir_durably(&version_dir.join(name))?;
        }
        let lock_path = version_dir.join("store.lock");
        let store_lock = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            // A store on a read-only mount can still be read (flock needs no write access).
            .or_else(|error| File::open(&lock_path).map_err(|_| error))
            .map_err(|e| StoreError::io("open", &lock_path, e))?;
        // No other handle has the store open (each holds the lock shared while it lives): what
        // is left in tmp/ was left by processes that died (killed mid-write); remove it.
        if store_lock.try_lock().is_ok() {
            clear_dead_temps(&version_dir.join("tmp"));
            let _ = store_lock.unlock();
        }
        store_lock
            .lock_shared()
            .map_err(|e| StoreError::io("lock", &lock_path, e))?;
        // Written under the shared lock, so that no other process's open clears its temp file.
        let marker = version_dir.join("FORMAT");
        if !marker.exists() {
            // Two processes creating one store at once both write identical bytes: harmless.
            atomic_file::write_atomically(
                &version_dir.join("tmp"),
                "format",
                &marker,
                FORMAT_MARKER.as_bytes(),
                READ_ONLY_MODE,
            )?;
        }
        let record_key = super::record_key::load_or_create(&version_dir, &version_dir.join("tmp"))?;
        Ok(Store {
            root: root.to_path_buf(),
            version_dir,
            store_lock,
            verified: Mutex::new(BTreeSet::new()),
            ingest_mode: super::ingest::IngestMode::default(),
            record_key,
        })
    }

    /// Why this handle cannot check node records, if it cannot (it may not read the store's
    /// record key): for a warning.
    pub fn unchecked_records_reason(&self) -> Option<&str> {
        match &self.record_key {
            super::record_key::RecordKey::Known(_) => None,
            super::record_key::RecordKey::Unreadable { reason } => Some(reason),
        }
    }

    pub(crate) fn is_verified(&self, digest: &Digest) -> bool {
        self.verified
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .contains(digest)
    }

    pub(crate) fn mark_verified(&self, digest: &Digest) {
        self.verified
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .insert(*digest);
    }

    /// The root this handle was opened on.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `<root>/v1`.
    pub fn version_dir(&self) -> &Path {
        &self.version_dir
    }

    pub(crate) fn objects_dir(&self) -> PathBuf {
        self.version_dir.join("objects")
    }

    pub(crate) fn nodes_dir(&self) -> PathBuf {
        self.version_dir.join("nodes")
    }

    pub(crate) fn runs_dir(&self) -> PathBuf {
        self.version_dir.join("runs")
    }

    pub(crate) fn locks_dir(&self) -> PathBuf {
        self.version_dir.join("locks")
    }

    pub(crate) fn tmp_dir(&self) -> PathBuf {
        self.version_dir.join("tmp")
    }

    pub(crate) fn store_lock_path(&self) -> PathBuf {
        self.version_dir.join("store.lock")
    }

    /// Where the object `digest` lives (whether or not it is there):
    /// `v1/objects/<first 2 hex>/<other 62 hex>`.
    pub fn object_path(&self, digest: &Digest) -> PathBuf {
        let hex = digest.to_hex();
        self.objects_dir().join(&hex[..2]).join(&hex[2..])
    }

    /// Where the record of node `key` lives: `v1/nodes/<key>.json`.
    pub fn record_path(&self, key: &Digest) -> PathBuf {
        self.nodes_dir().join(format!("{key}.json"))
    }
}

/// Refuses a root that holds a `v<N>/` folder with `N > FORMAT_VERSION`.
fn check_no_newer_format(root: &Path) -> Result<(), StoreError> {
    let entries = fs::read_dir(root).map_err(|e| StoreError::io("list", root, e))?;
    let mut newest = None;
    for entry in entries {
        let entry = entry.map_err(|e| StoreError::io("list", root, e))?;
        let name = entry.file_name();
        let Some(version) = name
            .to_str()
            .and_then(|name| name.strip_prefix('v'))
            .and_then(|digits| digits.parse::<u32>().ok())
        else {
            continue;
        };
        if version > FORMAT_VERSION && entry.path().is_dir() {
            newest = newest.max(Some(version));
        }
    }
    match newest {
        Some(version) => Err(StoreError::NewerFormat {
            root: root.to_path_buf(),
            version,
        }),
        None => Ok(()),
    }
}

/// Refuses a `v1/` folder whose `FORMAT` says something else, or that has no `FORMAT` but holds
/// entries a store does not make. A `v1/` with only (some of) the store's own folders and no
/// marker is a store another process is creating right now, and is accepted.
fn check_format_marker(version_dir: &Path) -> Result<(), StoreError> {
    let marker = version_dir.join("FORMAT");
    match fs::read(&marker) {
        Ok(bytes) if bytes == FORMAT_MARKER.as_bytes() => return Ok(()),
        Ok(bytes) => {
            return Err(StoreError::ForeignFormat {
                path: marker,
                found: String::from_utf8_lossy(&bytes).trim().to_string(),
            });
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(StoreError::io("read", &marker, e)),
    }
    let entries = match fs::read_dir(version_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(StoreError::io("list", version_dir, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| StoreError::io("list", version_dir, e))?;
        let name = entry.file_name();
        let ours = name
            .to_str()
            .is_some_and(|name| SUBDIRECTORIES.contains(&name) || name == "store.lock");
        if !ours {
            return Err(StoreError::ForeignFormat {
                path: version_dir.to_path_buf(),
                found: format!("no FORMAT file, and an entry {name:?}"),
            });
        }
    }
    Ok(())
}

/// Removes every entry of `tmp` (best effort: a read-only store keeps its leftovers).
fn clear_dead_temps(tmp: &Path) {
    if let Ok(entries) = fs::read_dir(tmp) {
        for entry in entries.flatten() {
            let _ = atomic_file::remove_forcefully(&entry.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_creates_the_layout_and_reopens_it() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("artifacts");
        let store = Store::open(&root).unwrap();
        for name in SUBDIRECTORIES {
            assert!(root.join("v1").join(name).is_dir(), "{name}");
        }
        assert_eq!(
            fs::read(root.join("v1/FORMAT")).unwrap(),
            FORMAT_MARKER.as_bytes()
        );
        assert_eq!(store.root(), root);
        drop(store);
        // A second open (and a second live handle) both work.
        let first = Store::open(&root).unwrap();
        let _second = Store::open(&root).unwrap();
        drop(first);
    }

    #[test]
    fn object_path_fans_out_on_the_first_two_hex_characters() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let digest = super::super::digest::hash_bytes(b"a");
        let hex = digest.to_hex();
        let expected = dir
            .path()
            .join("v1/objects")
            .join(&hex[..2])
            .join(&hex[2..]);
        assert_eq!(store.object_path(&digest), expected);
    }

    #[test]
    fn newer_format_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir(dir.path().join("v2")).unwrap();
        let error = Store::open(dir.path()).unwrap_err();
        assert!(
            matches!(error, StoreError::NewerFormat { version: 2, .. }),
            "{error}"
        );
        // A file named like a version folder is not a format.
        let other = tempfile::tempdir().unwrap();
        fs::write(other.path().join("v9"), b"").unwrap();
        Store::open(other.path()).unwrap();
    }

    #[test]
    fn foreign_folders_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir(dir.path().join("v1")).unwrap();
        fs::write(dir.path().join("v1/FORMAT"), b"something else 7\n").unwrap();
        let error = Store::open(dir.path()).unwrap_err();
        assert!(matches!(error, StoreError::ForeignFormat { .. }), "{error}");
        assert!(error.to_string().contains("something else 7"), "{error}");

        let dir = tempfile::tempdir().unwrap();
        fs::create_dir_all(dir.path().join("v1/photos")).unwrap();
        let error = Store::open(dir.path()).unwrap_err();
        assert!(error.to_string().contains("photos"), "{error}");
    }

    #[test]
    fn a_file_as_root_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("file");
        fs::write(&root, b"").unwrap();
        let error = Store::open(&root).unwrap_err();
        assert!(matches!(error, StoreError::NotADirectory { .. }), "{error}");
    }

    #[test]
    fn other_files_in_the_root_are_left_alone() {
        // artifacts/ also holds the committed lock.toml.
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("lock.toml"), b"x = 1\n").unwrap();
        Store::open(dir.path()).unwrap();
        assert_eq!(fs::read(dir.path().join("lock.toml")).unwrap(), b"x = 1\n");
    }
}

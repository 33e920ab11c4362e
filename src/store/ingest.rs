//! Ingest: how a file from outside the store (a `source`'s recording, a URDF, a folder of
//! them) becomes an object without doubling the disk it takes. Whatever the way, the object is
//! named by the blake3 of its bytes (hashed before, and hashed again once it is under `tmp/`,
//! so a file that changes meanwhile is refused), published by rename, and read-only (0444):
//!
//! 1. **reflink** (every mode but `copy`): `ioctl(FICLONE)` makes the temp file share the
//!    source's extents copy-on-write (XFS with `reflink=1`, Btrfs, bcachefs, OCFS2; not ext4).
//!    The object is still its own file: editing the original, even in place, never touches it.
//!    It costs metadata only (a few KB for a 282 MB file).
//! 2. **hard link** (`link` mode only, when reflink is impossible): the object becomes a second
//!    name of the user's file, made read-only (its write bits cleared, so a 0644 file becomes
//!    0444 and a 0600 one 0400; which makes the original read-only too, and is
//!    why an executable is never linked: clearing its executable bit would change its folder's
//!    digest). It needs the same file system and a file the user may link and chmod (kernel
//!    `protected_hardlinks`). It costs nothing, but the object is the user's inode: a program
//!    that makes the original writable again and writes it in place changes the object. Every
//!    read re-hashes (a damaged object is moved aside, never used) and `gra-repro store verify`
//!    reports it by its digest; `AuditReport::linked` counts the objects that share an inode.
//! 3. **copy**: the bytes are read and written anew (a plain read/write loop, not
//!    `copy_file_range`, so `copy` mode is a physical copy even where the kernel would clone).
//!
//! What failed on the way (the reason reflink or a hard link was not possible) is reported in
//! the `Ingest` summary, never an error: the node still gets the same digest and key.

use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;

use super::atomic_file::{self, READ_ONLY_MODE, TempFile};
use super::digest::{Digest, hash_file};
use super::error::StoreError;
use super::layout::Store;
use super::tree::{EntryKind, Tree, TreeEntry};

/// Which ways `Store::import_file` may take, cheapest first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IngestMode {
    /// Reflink where the file system can, else copy. The user's file is never touched.
    #[default]
    Auto,
    /// Always copy the bytes.
    Copy,
    /// Reflink, else a read-only hard link to the user's file, else copy.
    Link,
}

/// How one file reached the store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ingested {
    /// An object with these bytes was already there: nothing was written.
    Present,
    Reflink,
    Hardlink,
    Copy,
}

/// What an import did: how many files went each way, their bytes, and why a cheaper way was
/// not possible (the first reason of each kind, for the log).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Ingest {
    pub present: usize,
    pub reflink: usize,
    pub hardlink: usize,
    pub copy: usize,
    /// Bytes of the files that were new to the store.
    pub new_bytes: u64,
    /// Bytes written anew (by `copy`).
    pub copied_bytes: u64,
    pub reflink_unavailable: Option<String>,
    pub hardlink_unavailable: Option<String>,
}

impl Ingest {
    fn add(&mut self, way: Ingested, bytes: u64) {
        match way {
            Ingested::Present => self.present += 1,
            Ingested::Reflink => self.reflink += 1,
            Ingested::Hardlink => self.hardlink += 1,
            Ingested::Copy => self.copy += 1,
        }
        if way != Ingested::Present {
            self.new_bytes += bytes;
        }
        if way == Ingested::Copy {
            self.copied_bytes += bytes;
        }
    }

    /// One line for a log: `1 file by reflink (282.0 MB)`, `3 files: 2 by hard link, 1 copied
    /// (…)`, with why a cheaper way was not possible. Names no path.
    pub fn summary(&self) -> String {
        let total = self.present + self.reflink + self.hardlink + self.copy;
        let mut parts = Vec::new();
        for (count, what) in [
            (self.reflink, "by reflink"),
            (self.hardlink, "by read-only hard link"),
            (self.copy, "copied"),
            (self.present, "already in the store"),
        ] {
            if count > 0 {
                parts.push(format!("{count} {what}"));
            }
        }
        let files = if total == 1 { "file" } else { "files" };
        let mut line = format!(
            "{total} {files}: {} ({} new, {} copied)",
            parts.join(", "),
            megabytes(self.new_bytes),
            megabytes(self.copied_bytes)
        );
        if self.copy > 0 || self.hardlink > 0 {
            for reason in [&self.reflink_unavailable, &self.hardlink_unavailable]
                .into_iter()
                .flatten()
            {
                line.push_str("; ");
                line.push_str(reason);
            }
        }
        line
    }
}

fn megabytes(bytes: u64) -> String {
    format!("{:.1} MB", bytes as f64 / 1e6)
}

impl Store {
    /// The mode `import_file` and `import_dir` use when not told (`run --source-mode`).
    pub fn ingest_mode(&self) -> IngestMode {
        self.ingest_mode
    }

    pub fn set_ingest_mode(&mut self, mode: IngestMode) {
        self.ingest_mode = mode;
    }

    /// Stores the regular file at `path` from outside the store the cheapest way `mode` allows
    /// (see the module doc); the digest is the one `put_file` gives.
    pub fn import_file(
        &self,
        path: &Path,
        mode: IngestMode,
    ) -> Result<(Digest, Ingest), StoreError> {
        let mut report = Ingest::default();
        let digest = self.import_one(path, mode, &mut report)?;
        Ok((digest, report))
    }

    /// Stores the directory at `path` as `put_dir` does (same digest), each file imported the
    /// cheapest way `mode` allows.
    pub fn import_dir(
        &self,
        path: &Path,
        mode: IngestMode,
    ) -> Result<(Digest, Ingest), StoreError> {
        let metadata = fs::metadata(path).map_err(|e| StoreError::io("inspect", path, e))?;
        if !metadata.is_dir() {
            return Err(StoreError::UnsupportedFileType {
                path: path.to_path_buf(),
            });
        }
        let mut report = Ingest::default();
        let digest = self.import_tree(path, mode, &mut report)?;
        Ok((digest, report))
    }

    /// `tree.rs`'s walk (which is pinned with the key semantics, so it is not edited to be
    /// shared): the same entries, names, kinds, executable bits and refusals, bottom-up; a test
    /// holds the digests equal to `hash_dir`'s.
    fn import_tree(
        &self,
        path: &Path,
        mode: IngestMode,
        report: &mut Ingest,
    ) -> Result<Digest, StoreError> {
        let mut entries = Vec::new();
        for entry in fs::read_dir(path).map_err(|e| StoreError::io("list", path, e))? {
            let entry = entry.map_err(|e| StoreError::io("list", path, e))?;
            let entry_path = entry.path();
            let name = entry
                .file_name()
                .into_string()
                .map_err(|_| StoreError::NonUtf8Name {
                    path: entry_path.clone(),
                })?;
            let metadata = fs::symlink_metadata(&entry_path)
                .map_err(|e| StoreError::io("inspect", &entry_path, e))?;
            let file_type = metadata.file_type();
            let (kind, executable, digest) = if file_type.is_symlink() {
                return Err(StoreError::SymlinkRefused { path: entry_path });
            } else if file_type.is_dir() {
                let digest = self.import_tree(&entry_path, mode, report)?;
                (EntryKind::Tree, false, digest)
            } else if file_type.is_file() {
                let executable = metadata.permissions().mode() & 0o100 != 0;
                let digest = self.import_one(&entry_path, mode, report)?;
                (EntryKind::File, executable, digest)
            } else {
                return Err(StoreError::UnsupportedFileType { path: entry_path });
            };
            entries.push(TreeEntry {
                name,
                kind,
                executable,
                digest,
            });
        }
        entries.sort_by(|a, b| a.name.cmp(&b.name));
        self.put_bytes(&Tree { entries }.to_bytes())
    }

    fn import_one(
        &self,
        path: &Path,
        mode: IngestMode,
        report: &mut Ingest,
    ) -> Result<Digest, StoreError> {
        let metadata = fs::metadata(path).map_err(|e| StoreError::io("inspect", path, e))?;
        if !metadata.is_file() {
            return Err(StoreError::UnsupportedFileType {
                path: path.to_path_buf(),
            });
        }
        let digest = hash_file(path)?;
        if self.has(&digest) {
            report.add(Ingested::Present, metadata.len());
            return Ok(digest);
        }
        let destination = self.object_path(&digest);
        if let Some(parent) = destination.parent() {
            atomic_file::create_dir_durably(parent)?;
        }
        let mut way = Ingested::Copy;
        if mode != IngestMode::Copy {
            match self.reflink_into(path, &digest, &destination)? {
                Ok(()) => way = Ingested::Reflink,
                Err(why) => {
                    report.reflink_unavailable.get_or_insert(why);
                }
            }
        }
        if way == Ingested::Copy && mode == IngestMode::Link {
            match self.hard_link_into(path, &metadata, &digest, &destination)? {
                Ok(()) => way = Ingested::Hardlink,
                Err(why) => {
                    report.hardlink_unavailable.get_or_insert(why);
                }
            }
        }
        if way == Ingested::Copy {
            self.copy_into(path, &digest, &destination)?;
        }
        report.add(way, metadata.len());
        Ok(digest)
    }

    /// A reflink clone of `path` published as object `digest`: `Ok(Err(why))` where the file
    /// system cannot clone it (nothing is left behind), an error if the clone's bytes differ.
    fn reflink_into(
        &self,
        path: &Path,
        digest: &Digest,
        destination: &Path,
    ) -> Result<Result<(), String>, StoreError> {
        let source = File::open(path).map_err(|e| StoreError::io("open", path, e))?;
        let (temp, clone) = TempFile::create(&self.tmp_dir(), "object")?;
        if let Err(error) = reflink(&source, &clone) {
            return Ok(Err(format!(
                "no reflink: {} (a reflink needs the store and the file on one XFS (reflink=1), \
                 Btrfs or bcachefs file system)",
                clone_error(&error)
            )));
        }
        drop(clone);
        publish_checked(temp, path, digest, destination, READ_ONLY_MODE)?;
        Ok(Ok(()))
    }

    /// A second name for the user's file, made read-only, published as object `digest`:
    /// `Ok(Err(why))` where that is not possible (the user's file is left as it was).
    fn hard_link_into(
        &self,
        path: &Path,
        metadata: &fs::Metadata,
        digest: &Digest,
        destination: &Path,
    ) -> Result<Result<(), String>, StoreError> {
        let tmp_dir = self.tmp_dir();
        let store_device = fs::metadata(&tmp_dir)
            .map_err(|e| StoreError::io("inspect", &tmp_dir, e))?
            .dev();
        if metadata.dev() != store_device {
            return Ok(Err(
                "no hard link: the file is on another file system than the store (to link it, \
                 put the store on the file's file system with --store)"
                    .to_string(),
            ));
        }
        let original_mode = metadata.permissions().mode();
        if original_mode & 0o111 != 0 {
            return Ok(Err(
                "no hard link for an executable file (making it read-only would clear its \
                 executable bit)"
                    .to_string(),
            ));
        }
        let linked = atomic_file::create_unique(&tmp_dir, "object", ".tmp", |name| {
            fs::hard_link(path, name)
        });
        let temp = match linked {
            Ok((name, ())) => TempFile::adopt(name),
            Err(StoreError::Io { source, .. }) => {
                return Ok(Err(format!(
                    "no hard link: {source} (fs.protected_hardlinks allows linking only your \
                     own files)"
                )));
            }
            Err(other) => return Err(other),
        };
        // Read-only, and no more readable than it was (a 0600 file becomes 0400, not 0444).
        let read_only = original_mode & 0o444;
        let restore = || fs::set_permissions(path, fs::Permissions::from_mode(original_mode));
        if let Err(error) = fs::set_permissions(temp.path(), fs::Permissions::from_mode(read_only))
        {
            return Ok(Err(format!(
                "no hard link: cannot make the file read-only: {error}"
            )));
        }
        let result = publish_checked(temp, path, digest, destination, read_only);
        if result.is_err() {
            let _ = restore();
        }
        result.map(Ok)
    }

    /// A new copy of the bytes of `path`, published as object `digest`.
    fn copy_into(
        &self,
        path: &Path,
        digest: &Digest,
        destination: &Path,
    ) -> Result<(), StoreError> {
        let mut source = File::open(path).map_err(|e| StoreError::io("open", path, e))?;
        let (temp, mut file) = TempFile::create(&self.tmp_dir(), "object")?;
        let mut buffer = vec![0u8; 1 << 20];
        loop {
            let n = match source.read(&mut buffer) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(StoreError::io("read", path, e)),
            };
            file.write_all(&buffer[..n])
                .map_err(|e| StoreError::io("write", temp.path(), e))?;
        }
        drop(file);
        publish_checked(temp, path, digest, destination, READ_ONLY_MODE)
    }
}

/// Re-hashes the temp file and publishes it as the object with `mode` (read-only), or refuses
/// it (the temp name is removed; a hard-linked user file keeps its other name).
fn publish_checked(
    temp: TempFile,
    path: &Path,
    digest: &Digest,
    destination: &Path,
    mode: u32,
) -> Result<(), StoreError> {
    if hash_file(temp.path())? != *digest {
        return Err(StoreError::FileChangedWhileStoring {
            path: path.to_path_buf(),
        });
    }
    temp.publish(destination, mode)
}

/// `ioctl(dest, FICLONE, source)`: `dest` shares all of `source`'s extents.
fn reflink(source: &File, dest: &File) -> io::Result<()> {
    // SAFETY: both descriptors are open for the duration of the call (borrowed `File`s);
    // FICLONE takes the source descriptor as its integer argument and touches no memory.
    let result = unsafe { libc::ioctl(dest.as_raw_fd(), libc::FICLONE, source.as_raw_fd()) };
    if result == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// What a failed FICLONE means, in words.
fn clone_error(error: &io::Error) -> String {
    match error.raw_os_error() {
        Some(libc::EXDEV) => "the file is on another file system than the store".to_string(),
        Some(libc::EOPNOTSUPP) | Some(libc::ENOTTY) | Some(libc::EINVAL) => {
            "the store's file system cannot clone files".to_string()
        }
        _ => error.to_string(),
    }
}

#[cfg(test)]
#[path = "ingest_tests.rs"]
mod tests;

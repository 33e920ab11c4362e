//! Objects: immutable, read-only (0444) files under `v1/objects/`, each named by the blake3 of
//! its bytes. Putting is idempotent and safe from many threads and processes at once (each
//! writes its own temp file; renaming over an identical object changes nothing). Reading checks
//! the bytes against the name and moves a corrupted object aside, so that a re-run rebuilds it.

use std::fs;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

use super::atomic_file::{self, READ_ONLY_MODE, TempFile, create_unique};
use super::digest::{Digest, hash_bytes, hash_file};
use super::error::StoreError;
use super::layout::Store;

impl Store {
    /// Whether the object `digest` is in the store (its bytes are not re-checked).
    pub fn has(&self, digest: &Digest) -> bool {
        fs::symlink_metadata(self.object_path(digest)).is_ok_and(|metadata| metadata.is_file())
    }

    /// Stores what `write` writes and returns its digest: the bytes go once into a temporary
    /// object, hashed as they pass, so a large output is neither held whole in memory nor read
    /// back (an object already there is kept and the temporary one dropped).
    pub fn put_written(
        &self,
        write: impl FnOnce(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<Digest, StoreError> {
        let (temp, file) = TempFile::create(&self.tmp_dir(), "object")?;
        let mut sink = HashingWriter {
            file: io::BufWriter::with_capacity(1 << 20, file),
            hasher: blake3::Hasher::new(),
        };
        write(&mut sink)
            .and_then(|()| io::Write::flush(&mut sink.file))
            .map_err(|e| StoreError::io("write", temp.path(), e))?;
        let digest: Digest = sink.hasher.finalize().into();
        drop(sink.file);
        if self.has(&digest) {
            return Ok(digest);
        }
        let destination = self.object_path(&digest);
        self.create_fan_out_dir(&destination)?;
        temp.publish(&destination, READ_ONLY_MODE)?;
        Ok(digest)
    }

    /// Stores `bytes` and returns their digest.
    pub fn put_bytes(&self, bytes: &[u8]) -> Result<Digest, StoreError> {
        let digest = hash_bytes(bytes);
        if self.has(&digest) {
            return Ok(digest);
        }
        let destination = self.object_path(&digest);
        self.create_fan_out_dir(&destination)?;
        atomic_file::write_atomically(
            &self.tmp_dir(),
            "object",
            &destination,
            bytes,
            READ_ONLY_MODE,
        )?;
        Ok(digest)
    }

    /// Stores a copy of the regular file at `path` (its permission bits are not kept: objects
    /// are content only; a tree manifest records the executable bit). The file is hashed first
    /// (read, multi-threaded), so a file already in the store is never copied; a new
    /// one is copied to a temp file whose hash is checked again before it is published, so the
    /// object always matches its name even if the source changes meanwhile.
    pub fn put_file(&self, path: &Path) -> Result<Digest, StoreError> {
        let metadata = fs::metadata(path).map_err(|e| StoreError::io("inspect", path, e))?;
        if !metadata.is_file() {
            return Err(StoreError::UnsupportedFileType {
                path: path.to_path_buf(),
            });
        }
        let digest = hash_file(path)?;
        if self.has(&digest) {
            return Ok(digest);
        }
        let destination = self.object_path(&digest);
        self.create_fan_out_dir(&destination)?;
        let (temp, file) = TempFile::create(&self.tmp_dir(), "object")?;
        drop(file);
        // `fs::copy` uses copy_file_range (a reflink where the filesystem can) on Linux.
        fs::copy(path, temp.path()).map_err(|e| StoreError::io("copy", path, e))?;
        if hash_file(temp.path())? != digest {
            return Err(StoreError::FileChangedWhileStoring {
                path: path.to_path_buf(),
            });
        }
        temp.publish(&destination, READ_ONLY_MODE)?;
        Ok(digest)
    }

    /// The bytes of object `digest`, checked against the digest.
    pub fn read(&self, digest: &Digest) -> Result<Vec<u8>, StoreError> {
        let path = self.object_path(digest);
        let bytes = fs::read(&path).map_err(|e| self.missing_or_io(digest, &path, e))?;
        let actual = hash_bytes(&bytes);
        if actual != *digest {
            return Err(self.corrupt(digest, actual));
        }
        Ok(bytes)
    }

    /// Up to `length` bytes from the start of object `digest`, unchecked (used to sniff a
    /// tree manifest's header without reading a large file whole).
    pub(crate) fn read_prefix(
        &self,
        digest: &Digest,
        length: usize,
    ) -> Result<Vec<u8>, StoreError> {
        let path = self.object_path(digest);
        let file = fs::File::open(&path).map_err(|e| self.missing_or_io(digest, &path, e))?;
        let mut prefix = Vec::with_capacity(length);
        file.take(length as u64)
            .read_to_end(&mut prefix)
            .map_err(|e| StoreError::io("read", &path, e))?;
        Ok(prefix)
    }

    /// Re-hashes object `digest`: `Ok(true)` if its bytes match, `Ok(false)` if not (it is left
    /// in place; `read` and `materialize` move corrupted objects aside), an error if it is absent.
    pub fn verify_object(&self, digest: &Digest) -> Result<bool, StoreError> {
        let path = self.object_path(digest);
        if !self.has(digest) {
            return Err(StoreError::ObjectMissing {
                digest: *digest,
                path,
            });
        }
        Ok(hash_file(&path)? == *digest)
    }

    /// The error for a corrupted object, after moving it into `v1/tmp/` (where `gc` deletes it)
    /// so that `has` turns false and the next run rebuilds it.
    pub(crate) fn corrupt(&self, digest: &Digest, actual: Digest) -> StoreError {
        let path = self.object_path(digest);
        let moved_to = create_unique(&self.tmp_dir(), "corrupt", "", |aside| {
            // Renaming onto a fresh name: fails with AlreadyExists only if the name is taken.
            if aside.exists() {
                return Err(io::Error::from(io::ErrorKind::AlreadyExists));
            }
            fs::rename(&path, aside)
        })
        .ok()
        .map(|(aside, ())| aside);
        StoreError::CorruptObject {
            digest: *digest,
            path,
            actual,
            moved_to,
        }
    }

    pub(crate) fn missing_or_io(
        &self,
        digest: &Digest,
        path: &Path,
        error: io::Error,
    ) -> StoreError {
        if error.kind() == io::ErrorKind::NotFound {
            StoreError::ObjectMissing {
                digest: *digest,
                path: path.to_path_buf(),
            }
        } else {
            StoreError::io("read", path, error)
        }
    }

    fn create_fan_out_dir(&self, object_path: &Path) -> Result<(), StoreError> {
        let parent: PathBuf = object_path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| self.objects_dir());
        atomic_file::create_dir_durably(&parent)
    }

    /// Every object digest in the store, sorted (names that are not digests are skipped).
    pub fn object_digests(&self) -> Result<Vec<Digest>, StoreError> {
        let objects_dir = self.objects_dir();
        let mut digests = Vec::new();
        for fan_out in
            fs::read_dir(&objects_dir).map_err(|e| StoreError::io("list", &objects_dir, e))?
        {
            let fan_out = fan_out.map_err(|e| StoreError::io("list", &objects_dir, e))?;
            let prefix = fan_out.file_name();
            let Some(prefix) = prefix.to_str() else {
                continue;
            };
            if !fan_out.path().is_dir() {
                continue;
            }
            let fan_out_path = fan_out.path();
            for object in
                fs::read_dir(&fan_out_path).map_err(|e| StoreError::io("list", &fan_out_path, e))?
            {
                let object = object.map_err(|e| StoreError::io("list", &fan_out_path, e))?;
                let Some(rest) = object.file_name().to_str().map(str::to_string) else {
                    continue;
                };
                if let Ok(digest) = Digest::from_hex(&format!("{prefix}{rest}")) {
                    digests.push(digest);
                }
            }
        }
        digests.sort();
        Ok(digests)
    }
}

/// A file writer that hashes what it writes (for [`Store::put_written`]).
struct HashingWriter {
    file: io::BufWriter<fs::File>,
    hasher: blake3::Hasher,
}

impl io::Write for HashingWriter {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        let written = self.file.write(bytes)?;
        self.hasher.update(&bytes[..written]);
        Ok(written)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;

    use super::*;
    use crate::store::test_support::{child_role, run_children, seeded_bytes};

    #[test]
    fn written_objects_are_put_bytes_objects() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let bytes = seeded_bytes(3, 3 << 20);
        let written = store
            .put_written(|sink| {
                for chunk in bytes.chunks(70_001) {
                    sink.write_all(chunk)?;
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(written, hash_bytes(&bytes));
        assert_eq!(store.read(&written).unwrap(), bytes);
        // Again: the object is kept, the temporary one dropped.
        assert_eq!(
            store.put_written(|sink| sink.write_all(&bytes)).unwrap(),
            written
        );
        assert_eq!(store.put_bytes(&bytes).unwrap(), written);
        let failed = store.put_written(|_| Err(io::Error::other("disk full")));
        assert!(failed.unwrap_err().to_string().contains("disk full"));
    }

    #[test]
    fn bytes_round_trip_and_objects_are_read_only() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let digest = store.put_bytes(b"hello store").unwrap();
        assert_eq!(digest, Digest::from(blake3::hash(b"hello store")));
        assert!(store.has(&digest));
        assert_eq!(store.read(&digest).unwrap(), b"hello store");
        let mode = fs::metadata(store.object_path(&digest))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o444);
        assert!(store.verify_object(&digest).unwrap());
        assert!(!store.has(&hash_bytes(b"absent")));
        assert!(matches!(
            store.read(&hash_bytes(b"absent")),
            Err(StoreError::ObjectMissing { .. })
        ));
    }

    #[test]
    fn puts_are_idempotent_and_leave_no_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let first = store.put_bytes(b"same").unwrap();
        let second = store.put_bytes(b"same").unwrap();
        assert_eq!(first, second);
        let file = dir.path().join("input.bin");
        fs::write(&file, b"same").unwrap();
        assert_eq!(store.put_file(&file).unwrap(), first);
        assert_eq!(store.object_digests().unwrap(), vec![first]);
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
    }

    #[test]
    fn large_file_round_trips_through_the_parallel_path() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("store")).unwrap();
        let bytes = seeded_bytes(7, 5 * 1024 * 1024 + 3);
        let file = dir.path().join("big.bin");
        fs::write(&file, &bytes).unwrap();
        // Executable source bits do not reach the object.
        fs::set_permissions(&file, fs::Permissions::from_mode(0o755)).unwrap();
        let digest = store.put_file(&file).unwrap();
        assert_eq!(digest, Digest::from(blake3::hash(&bytes)));
        assert_eq!(store.read(&digest).unwrap(), bytes);
        let mode = fs::metadata(store.object_path(&digest))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o444);
    }

    #[test]
    fn put_file_refuses_a_directory() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("store")).unwrap();
        let error = store.put_file(dir.path()).unwrap_err();
        assert!(
            matches!(error, StoreError::UnsupportedFileType { .. }),
            "{error}"
        );
    }

    #[test]
    fn corrupted_object_is_detected_reported_and_moved_aside() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let digest = store.put_bytes(b"original bytes").unwrap();
        let path = store.object_path(&digest);
        // Simulate disk damage: the object's bytes change under its name.
        fs::set_permissions(&path, fs::Permissions::from_mode(0o644)).unwrap();
        fs::write(&path, b"damaged bytes!").unwrap();
        assert!(!store.verify_object(&digest).unwrap());
        let error = store.read(&digest).unwrap_err();
        let text = error.to_string();
        match &error {
            StoreError::CorruptObject {
                actual, moved_to, ..
            } => {
                assert_eq!(*actual, hash_bytes(b"damaged bytes!"));
                let moved_to = moved_to.as_ref().expect("moved aside");
                assert!(moved_to.starts_with(store.tmp_dir()));
                assert_eq!(fs::read(moved_to).unwrap(), b"damaged bytes!");
            }
            other => panic!("expected CorruptObject, got {other}"),
        }
        assert!(
            text.contains("corrupted") && text.contains("re-run"),
            "{text}"
        );
        assert!(text.contains("gra-repro gc"), "{text}");
        // The damaged copy no longer counts as present, and putting again repairs the store.
        assert!(!store.has(&digest));
        assert_eq!(store.put_bytes(b"original bytes").unwrap(), digest);
        assert_eq!(store.read(&digest).unwrap(), b"original bytes");
    }

    #[test]
    fn concurrent_puts_from_threads_all_succeed() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let big = seeded_bytes(1, 512 * 1024);
        let file = dir.path().join("shared.bin");
        fs::write(&file, &big).unwrap();
        let expected_big = Digest::from(blake3::hash(&big));
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..8)
                .map(|_| {
                    scope.spawn(|| {
                        let mut digests = Vec::new();
                        for i in 0..40u32 {
                            digests.push(store.put_bytes(&i.to_le_bytes()).unwrap());
                        }
                        digests.push(store.put_file(&file).unwrap());
                        digests
                    })
                })
                .collect();
            let results: Vec<Vec<Digest>> =
                handles.into_iter().map(|h| h.join().unwrap()).collect();
            for result in &results {
                assert_eq!(result, &results[0]);
            }
            assert_eq!(*results[0].last().unwrap(), expected_big);
        });
        assert_eq!(store.object_digests().unwrap().len(), 41);
        for digest in store.object_digests().unwrap() {
            assert!(store.verify_object(&digest).unwrap());
        }
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
    }

    /// The set of objects both processes (and the parent) store, in an order that differs per
    /// writer so that they collide on different objects at different times.
    fn shared_payloads() -> Vec<Vec<u8>> {
        (0..120u64)
            .map(|i| seeded_bytes(i, 1000 + (i as usize % 7) * 40_000))
            .collect()
    }

    fn put_all_in_order(store: &Store, payloads: &[Vec<u8>], rotation: usize) -> Vec<Digest> {
        let mut digests = vec![Digest([0; 32]); payloads.len()];
        for step in 0..payloads.len() {
            let index = (step + rotation) % payloads.len();
            digests[index] = store.put_bytes(&payloads[index]).unwrap();
        }
        digests
    }

    #[test]
    fn concurrent_puts_from_two_processes_all_succeed() {
        const TEST: &str = "store::objects::tests::concurrent_puts_from_two_processes_all_succeed";
        let payloads = shared_payloads();
        if let Some((role, root)) = child_role() {
            let store = Store::open(&root).unwrap();
            let rotation: usize = role.parse().unwrap();
            put_all_in_order(&store, &payloads, rotation);
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let children = run_children(TEST, dir.path(), &["0", "60"]);
        let own = put_all_in_order(&store, &payloads, 30);
        for (role, status) in children.wait() {
            assert!(status.success(), "writer {role} failed: {status}");
        }
        let expected: Vec<Digest> = payloads.iter().map(|p| hash_bytes(p)).collect();
        assert_eq!(own, expected);
        let mut sorted = expected.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(store.object_digests().unwrap(), sorted);
        for (digest, payload) in expected.iter().zip(&payloads) {
            assert_eq!(&store.read(digest).unwrap(), payload);
        }
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
    }
}

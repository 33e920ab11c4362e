//! Garbage collection. What is live: the records of the root keys and of every key the last
//! `keep_recent_runs` runs used; their outputs and logs; everything below a live tree; and any
//! root that is itself an object digest (a lock file may pin table cells by object). Everything
//! else under `v1/` goes: other records and objects, older run records, every temp file and
//! scratch directory (a crash's leftovers, corrupted objects moved aside), and unheld node lock
//! files. Files outside `v1/` (such as `artifacts/lock.toml`) are never touched.
//!
//! Deleting needs the store to itself: gc takes `v1/locks/gc.lock` (one gc at a time), converts
//! the handle's shared store lock to exclusive, and reports `StoreBusy` if another handle or
//! process has the store open. Callers must not use this same handle from other threads while
//! it collects (objects stored but not yet recorded would look dead). Temp entries of this
//! very process are left alone, since this handle's caller may still be using them.

use std::collections::BTreeSet;
use std::fs::{self, TryLockError};
use std::path::Path;

use serde::Serialize;

use super::atomic_file::{remove_forcefully, temp_owner_pid};
use super::digest::Digest;
use super::error::StoreError;
use super::layout::Store;

/// What a `gc` removed (or, in a dry run, would remove) and kept.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GcReport {
    pub dry_run: bool,
    pub objects_kept: usize,
    pub objects_removed: usize,
    /// Bytes of the removed objects.
    pub bytes_removed: u64,
    pub records_kept: usize,
    pub records_removed: usize,
    pub runs_kept: usize,
    pub runs_removed: usize,
    /// Run records among the recent ones that did not parse (removed, counted in
    /// `runs_removed` too).
    pub runs_damaged: usize,
    /// Temp files and scratch directories removed.
    pub temp_removed: usize,
    pub locks_removed: usize,
}

impl Store {
    /// Removes what nothing live references (see the module doc); with `dry_run`, only counts.
    pub fn gc(
        &self,
        roots: &[Digest],
        keep_recent_runs: usize,
        dry_run: bool,
    ) -> Result<GcReport, StoreError> {
        // Held for the whole collection: only one gc at a time, so that while a failed
        // conversion below has dropped this handle's shared lock, no other gc can slip in.
        let _gc_lock = if dry_run {
            None
        } else {
            Some(self.take_gc_lock()?)
        };
        if !dry_run {
            match self.store_lock.try_lock() {
                Ok(()) => {}
                Err(error) => {
                    // A failed conversion may have dropped the shared lock: take it back.
                    let lock_path = self.store_lock_path();
                    self.store_lock
                        .lock_shared()
                        .map_err(|e| StoreError::io("lock", &lock_path, e))?;
                    return Err(match error {
                        TryLockError::WouldBlock => StoreError::StoreBusy {
                            root: self.root().to_path_buf(),
                        },
                        TryLockError::Error(e) => StoreError::io("lock", &lock_path, e),
                    });
                }
            }
        }
        let result = self.collect(roots, keep_recent_runs, dry_run);
        if !dry_run {
            let lock_path = self.store_lock_path();
            self.store_lock
                .lock_shared()
                .map_err(|e| StoreError::io("lock", &lock_path, e))?;
        }
        result
    }

    fn take_gc_lock(&self) -> Result<fs::File, StoreError> {
        let path = self.locks_dir().join("gc.lock");
        let file = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| StoreError::io("open", &path, e))?;
        match file.try_lock() {
            Ok(()) => Ok(file),
            Err(TryLockError::WouldBlock) => Err(StoreError::StoreBusy {
                root: self.root().to_path_buf(),
            }),
            Err(TryLockError::Error(e)) => Err(StoreError::io("lock", &path, e)),
        }
    }

    fn collect(
        &self,
        roots: &[Digest],
        keep_recent_runs: usize,
        dry_run: bool,
    ) -> Result<GcReport, StoreError> {
        let mut report = GcReport {
            dry_run,
            ..GcReport::default()
        };
        let remove = |path: &Path| {
            if dry_run {
                Ok(())
            } else {
                remove_forcefully(path)
            }
        };

        // Runs: keep the newest `keep_recent_runs`; their keys are live.
        let sequences = self.run_sequences()?;
        let first_kept = sequences.len().saturating_sub(keep_recent_runs);
        let mut live_keys: BTreeSet<Digest> = roots.iter().copied().collect();
        let mut damaged_runs = BTreeSet::new();
        for (path, run) in self.recent_runs_checked(keep_recent_runs)? {
            match run {
                Ok(run) => live_keys.extend(run.keys),
                // A run record that does not parse keeps nothing alive and is removed (as
                // `store verify --repair` would move it aside): gc never fails on one.
                Err(StoreError::CorruptRecord { .. }) => {
                    damaged_runs.insert(path);
                }
                Err(error) => return Err(error),
            }
        }
        for path in &damaged_runs {
            remove(path)?;
            report.runs_removed += 1;
            report.runs_damaged += 1;
        }
        for (_, path) in &sequences[..first_kept] {
            remove(path)?;
            report.runs_removed += 1;
        }
        report.runs_kept = sequences.len() - first_kept - damaged_runs.len();

        // Objects reachable from live records, and roots that are objects themselves.
        let mut live_objects = BTreeSet::new();
        for key in &live_keys {
            // An unreadable record is never a cache hit: it is dropped below like a dead one.
            if let Ok(Some(record)) = self.get_record(key) {
                for digest in record.outputs.values().chain(record.log.iter()) {
                    self.mark(digest, &mut live_objects)?;
                }
            }
            self.mark(key, &mut live_objects)?;
        }

        for key in self.record_keys()? {
            let readable = matches!(self.get_record(&key), Ok(Some(_)));
            if live_keys.contains(&key) && readable {
                report.records_kept += 1;
            } else {
                remove(&self.record_path(&key))?;
                report.records_removed += 1;
            }
        }

        for digest in self.object_digests()? {
            if live_objects.contains(&digest) {
                report.objects_kept += 1;
                continue;
            }
            let path = self.object_path(&digest);
            report.bytes_removed += fs::symlink_metadata(&path).map_or(0, |m| m.len());
            remove(&path)?;
            report.objects_removed += 1;
        }
        if !dry_run {
            self.remove_empty_fan_out_dirs()?;
        }

        let own_pid = std::process::id();
        let tmp_dir = self.tmp_dir();
        for entry in fs::read_dir(&tmp_dir).map_err(|e| StoreError::io("list", &tmp_dir, e))? {
            let entry = entry.map_err(|e| StoreError::io("list", &tmp_dir, e))?;
            let owner = entry.file_name().to_str().and_then(temp_owner_pid);
            if owner == Some(own_pid) {
                continue;
            }
            remove(&entry.path())?;
            report.temp_removed += 1;
        }

        report.locks_removed = self.remove_unheld_locks(dry_run)?;
        Ok(report)
    }

    /// Marks `digest` live, and everything below it if it is a tree. Absent objects are skipped.
    fn mark(&self, digest: &Digest, live: &mut BTreeSet<Digest>) -> Result<(), StoreError> {
        if !self.has(digest) || !live.insert(*digest) {
            return Ok(());
        }
        // A damaged manifest keeps only itself alive; its children are then unreachable anyway.
        if matches!(self.is_tree(digest), Ok(true))
            && let Ok(tree) = self.read_tree(digest)
        {
            for entry in &tree.entries {
                self.mark(&entry.digest, live)?;
            }
        }
        Ok(())
    }

    fn remove_empty_fan_out_dirs(&self) -> Result<(), StoreError> {
        let objects_dir = self.objects_dir();
        for entry in
            fs::read_dir(&objects_dir).map_err(|e| StoreError::io("list", &objects_dir, e))?
        {
            let entry = entry.map_err(|e| StoreError::io("list", &objects_dir, e))?;
            let path = entry.path();
            let empty = fs::read_dir(&path).is_ok_and(|mut entries| entries.next().is_none());
            if empty {
                // Another process may be creating an object in it right now; it re-creates the
                // folder if this removal wins (create_dir_durably), so a failure here is fine.
                let _ = fs::remove_dir(&path);
            }
        }
        Ok(())
    }

    /// Removes node lock files nobody holds (locking each first, so a holder is never robbed).
    fn remove_unheld_locks(&self, dry_run: bool) -> Result<usize, StoreError> {
        let locks_dir = self.locks_dir();
        let mut removed = 0;
        for entry in fs::read_dir(&locks_dir).map_err(|e| StoreError::io("list", &locks_dir, e))? {
            let entry = entry.map_err(|e| StoreError::io("list", &locks_dir, e))?;
            let is_node_lock = entry
                .file_name()
                .to_str()
                .and_then(|name| name.strip_suffix(".lock"))
                .is_some_and(|hex| Digest::from_hex(hex).is_ok());
            if !is_node_lock {
                continue;
            }
            let Ok(file) = fs::File::open(entry.path()) else {
                continue;
            };
            if file.try_lock().is_ok() {
                if !dry_run {
                    fs::remove_file(entry.path())
                        .map_err(|e| StoreError::io("remove", entry.path(), e))?;
                }
                removed += 1;
            }
        }
        Ok(removed)
    }
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;
    use std::time::Duration;

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::store::digest::hash_bytes;
    use crate::store::node_record::tests::sample_record;
    use crate::store::run_record::RunRecord;
    use crate::store::test_support::{child_role, seeded_bytes, spawn_child};

    /// A temp name as another (dead) process would have left it.
    fn foreign_temp(store: &Store, name: &str) -> std::path::PathBuf {
        store.tmp_dir().join(name)
    }

    #[test]
    fn gc_keeps_roots_and_recent_runs_and_removes_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let shared = store.put_bytes(b"shared output").unwrap();
        let output_a = store.put_bytes(b"output a").unwrap();
        let log_a = store.put_bytes(b"log a").unwrap();
        let source = dir.path().join("tree");
        fs::create_dir_all(source.join("sub")).unwrap();
        fs::write(source.join("f1"), b"tree file one").unwrap();
        fs::write(source.join("sub/f2"), b"tree file two").unwrap();
        let tree_b = store.put_dir(&source).unwrap();
        let output_c = store.put_bytes(b"output c").unwrap();
        let output_d = store.put_bytes(b"output d").unwrap();
        let loose = store.put_bytes(b"loose").unwrap();
        let pinned = store.put_bytes(b"pinned by the lock file").unwrap();

        let [key_a, key_b, key_c, key_d] = [b"a", b"b", b"c", b"d"].map(|k| hash_bytes(k));
        for (key, outputs, log) in [
            (
                key_a,
                vec![("out", output_a), ("shared", shared)],
                Some(log_a),
            ),
            (key_b, vec![("tree", tree_b)], None),
            (key_c, vec![("out", output_c), ("shared", shared)], None),
            (key_d, vec![("out", output_d)], None),
        ] {
            store
                .put_record(&sample_record(key, &outputs, log))
                .unwrap();
        }
        let run = |id: &str, keys: Vec<Digest>| RunRecord {
            id: id.into(),
            target: "tables/t.toml".into(),
            keys,
        };
        store.record_run(&run("old", vec![key_c])).unwrap();
        store.record_run(&run("new", vec![key_b])).unwrap();

        // Leftovers of a crashed process, one of them read-only.
        fs::write(foreign_temp(&store, "object-4000000-7.tmp"), b"half an obj").unwrap();
        let scratch = foreign_temp(&store, "scratch-4000000-8");
        fs::create_dir_all(scratch.join("in")).unwrap();
        fs::write(scratch.join("in/x"), b"x").unwrap();
        fs::set_permissions(scratch.join("in"), fs::Permissions::from_mode(0o555)).unwrap();
        // An unheld lock file and a held one.
        drop(store.lock_node(&key_d).unwrap());
        let held = store.lock_node(&key_a).unwrap();

        let all_objects = store.object_digests().unwrap();
        let dry = store.gc(&[key_a, pinned], 1, true).unwrap();
        assert_eq!(
            store.object_digests().unwrap(),
            all_objects,
            "dry run removed objects"
        );
        assert_eq!(store.record_keys().unwrap().len(), 4);

        let report = store.gc(&[key_a, pinned], 1, false).unwrap();
        assert_eq!(
            report,
            GcReport {
                dry_run: false,
                ..dry.clone()
            }
        );
        // Kept: a (root) and b (recent run) with outputs, log, the tree and its children; pinned.
        let tree = store.read_tree(&tree_b).unwrap();
        let sub = store.read_tree(&tree.entries[1].digest).unwrap();
        let mut expected = vec![
            shared,
            output_a,
            log_a,
            tree_b,
            tree.entries[0].digest,
            tree.entries[1].digest,
            sub.entries[0].digest,
            pinned,
        ];
        expected.sort();
        assert_eq!(store.object_digests().unwrap(), expected);
        assert_eq!(store.record_keys().unwrap(), {
            let mut keys = vec![key_a, key_b];
            keys.sort();
            keys
        });
        assert!(!store.has(&output_c) && !store.has(&output_d) && !store.has(&loose));
        assert_eq!(
            store.recent_runs(10).unwrap(),
            vec![run("new", vec![key_b])]
        );
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
        assert!(held.path().exists());
        assert!(!store.lock_path(&key_d).exists());
        assert_eq!(
            (
                report.objects_removed,
                report.records_removed,
                report.runs_removed
            ),
            (3, 2, 1)
        );
        assert_eq!(report.bytes_removed, (8 + 8 + 5) as u64);
        assert_eq!((report.temp_removed, report.locks_removed), (2, 1));
        reads_back_and_has_nothing_left_to_collect(&store, dir.path(), tree_b, &[key_a, pinned]);
    }

    /// After a gc: the tree `tree_b` still reads back, and a second gc with `roots` removes
    /// nothing.
    fn reads_back_and_has_nothing_left_to_collect(
        store: &Store,
        dir: &std::path::Path,
        tree_b: Digest,
        roots: &[Digest],
    ) {
        let materialized = dir.join("out");
        store.materialize(&tree_b, &materialized).unwrap();
        assert_eq!(
            fs::read(materialized.join("sub/f2")).unwrap(),
            b"tree file two"
        );
        remove_forcefully(&materialized).unwrap();
        let again = store.gc(roots, 1, false).unwrap();
        assert_eq!((again.objects_removed, again.records_removed), (0, 0));
    }

    #[test]
    fn gc_refuses_while_another_handle_is_open_and_keeps_its_own_lock() {
        let dir = tempfile::tempdir().unwrap();
        let first = Store::open(dir.path()).unwrap();
        let second = Store::open(dir.path()).unwrap();
        let error = first.gc(&[], 0, false).unwrap_err();
        assert!(matches!(error, StoreError::StoreBusy { .. }), "{error}");
        // A dry run needs no exclusive lock.
        first.gc(&[], 0, true).unwrap();
        drop(second);
        // The failed attempt must have kept `first`'s shared lock: a third handle is refused.
        let third = Store::open(dir.path()).unwrap();
        assert!(matches!(
            third.gc(&[], 0, false),
            Err(StoreError::StoreBusy { .. })
        ));
        drop(first);
        third.gc(&[], 0, false).unwrap();
        // And after a successful gc the shared lock is back as well.
        let fourth = Store::open(dir.path()).unwrap();
        assert!(matches!(
            fourth.gc(&[], 0, false),
            Err(StoreError::StoreBusy { .. })
        ));
    }

    #[test]
    fn gc_refuses_while_another_gc_runs() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let other_gc = store.take_gc_lock().unwrap();
        assert!(matches!(
            store.gc(&[], 0, false),
            Err(StoreError::StoreBusy { .. })
        ));
        drop(other_gc);
        store.gc(&[], 0, false).unwrap();
    }

    const CRASH_TEST: &str = "store::gc::tests::crash_at_any_point_leaves_no_half_object";

    /// The child's endless work: file and byte objects, then the node record naming them.
    fn write_until_killed(root: &Path) {
        let store = Store::open(root).unwrap();
        let scratch = store.scratch_dir().unwrap();
        // Bounded, so that a parent that fails before killing it does not fill the disk.
        for i in 0..300u64 {
            let bytes = seeded_bytes(i, 150_000 + (i as usize % 5) * 50_000);
            let output = store.put_bytes(&bytes).unwrap();
            let file = scratch.path().join("input.bin");
            fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
            let from_file = store.put_file(&file).unwrap();
            let key = hash_bytes(&i.to_le_bytes());
            store
                .put_record(&sample_record(
                    key,
                    &[("out", output), ("half", from_file)],
                    None,
                ))
                .unwrap();
            if i == 0 {
                fs::write(root.join("started"), b"").unwrap();
            }
        }
    }

    #[test]
    fn crash_at_any_point_leaves_no_half_object() {
        if let Some((_, root)) = child_role() {
            write_until_killed(&root);
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("store");
        fs::create_dir_all(&root).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for round in 0..4 {
            let mut child = spawn_child(CRASH_TEST, &root, "writer");
            let started = root.join("started");
            let mut waited_ms = 0;
            while !started.exists() {
                assert!(
                    waited_ms < 60_000,
                    "round {round}: the writer never started"
                );
                std::thread::sleep(Duration::from_millis(5));
                waited_ms += 5;
            }
            std::thread::sleep(Duration::from_millis(rng.random_range(1..60)));
            child.kill().unwrap();
            child.wait().unwrap();
            fs::remove_file(&started).unwrap();
        }

        let store = Store::open(&root).unwrap();
        // A torn temp object as a crash mid-write leaves it: half the bytes, never renamed.
        let whole = seeded_bytes(999, 300_000);
        fs::write(
            store.tmp_dir().join("object-4000001-1.tmp"),
            &whole[..150_000],
        )
        .unwrap();
        assert!(!store.has(&hash_bytes(&whole)));
        assert!(!store.has(&hash_bytes(&whole[..150_000])));

        // Every visible object is whole, and every record's outputs exist.
        let objects = store.object_digests().unwrap();
        assert!(!objects.is_empty());
        for digest in &objects {
            assert!(
                store.verify_object(digest).unwrap(),
                "half object {digest} visible"
            );
        }
        let keys = store.record_keys().unwrap();
        assert!(!keys.is_empty());
        for key in &keys {
            let record = store.get_record(key).unwrap().expect("listed record reads");
            assert!(
                store.record_is_complete(&record).unwrap(),
                "record {key} before outputs"
            );
        }
        // gc deletes the leftovers (the writers' temp files and scratch dirs) and keeps the
        // rooted records with their outputs.
        let leftovers = fs::read_dir(store.tmp_dir()).unwrap().count();
        let report = store.gc(&keys, 0, false).unwrap();
        assert_eq!(report.temp_removed, leftovers);
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
        assert_eq!(report.records_kept, keys.len());
        for key in &keys {
            let record = store.get_record(key).unwrap().unwrap();
            assert!(store.record_is_complete(&record).unwrap());
        }
        // The store keeps working after the crashes.
        let digest = store.put_bytes(&whole).unwrap();
        assert_eq!(store.read(&digest).unwrap(), whole);
    }
}

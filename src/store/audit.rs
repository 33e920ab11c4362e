//! `Store::audit`: every object re-hashed (and every tree manifest parsed), every node record
//! read (its signature checked, see `record_key.rs`) and checked against its outputs, every
//! run record parsed — what `gra-repro store verify` reports, like `nix store verify`. With
//! `repair`, everything it reports is moved aside into `v1/tmp/` (objects, damaged manifests,
//! the records that name them or do not verify, run records that do not parse), so the next
//! run rebuilds it and `gc` finds nothing it cannot read.

use std::fs;
use std::os::unix::fs::MetadataExt;

use serde::Serialize;

use super::digest::hash_file;
use super::error::StoreError;
use super::layout::Store;
use super::lookup::Lookup;
use super::run_record::read_run;
use super::tree::{TREE_HEADER, Tree};

/// What an audit found. `problems` is empty for a healthy store.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AuditReport {
    pub objects: usize,
    pub bytes: u64,
    pub records: usize,
    pub runs: usize,
    /// One line per problem, in the order found (objects, records, runs).
    pub problems: Vec<String>,
    /// Objects and records moved aside (with `repair`).
    pub quarantined: usize,
    /// Objects that share their inode with a file outside the store (`run --source-mode
    /// link`): a program writing that file in place changes them, which this audit reports.
    pub linked: usize,
}

impl Store {
    /// Moves the file at `path` aside into `v1/tmp/` under a fresh `<kind>-…` name (a file
    /// another process moved first is no error).
    fn move_aside(&self, path: &std::path::Path, kind: &str) -> Result<(), StoreError> {
        super::atomic_file::create_unique(&self.tmp_dir(), kind, ".json", |aside| {
            if aside.exists() {
                return Err(std::io::Error::from(std::io::ErrorKind::AlreadyExists));
            }
            match fs::rename(path, aside) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
                other => other,
            }
        })?;
        Ok(())
    }

    /// Checks the whole store; with `repair`, moves aside what is damaged.
    pub fn audit(&self, repair: bool) -> Result<AuditReport, StoreError> {
        let mut report = AuditReport::default();
        for digest in self.object_digests()? {
            report.objects += 1;
            let path = self.object_path(&digest);
            let metadata = fs::symlink_metadata(&path).ok();
            report.bytes += metadata.as_ref().map_or(0, |m| m.len());
            let linked = metadata.is_some_and(|m| m.nlink() > 1);
            report.linked += usize::from(linked);
            let actual = hash_file(&path)?;
            if actual != digest {
                report.problems.push(if linked {
                    format!(
                        "object {digest}: its bytes hash to {actual}; it is a hard link to a \
                         file outside the store (run --source-mode link), which was written in \
                         place: re-run to store the file as it is now, or restore it"
                    )
                } else {
                    format!("object {digest}: its bytes hash to {actual}")
                });
                if repair {
                    let _moved = self.corrupt(&digest, actual);
                    report.quarantined += 1;
                }
                continue;
            }
            if self.read_prefix(&digest, TREE_HEADER.len())? == TREE_HEADER
                && let Err(reason) = Tree::from_bytes(&fs::read(&path).unwrap_or_default())
            {
                report.problems.push(format!(
                    "object {digest} starts as a tree manifest but {reason}"
                ));
                if repair {
                    let _moved = self.corrupt(&digest, actual);
                    report.quarantined += 1;
                }
            }
        }
        for key in self.record_keys()? {
            report.records += 1;
            let problem = match self.get_record(&key) {
                Err(error) => Some(error.to_string()),
                Ok(None) => None,
                Ok(Some(record)) => self.record_problem(&record, false, repair)?,
            };
            if let Some(problem) = problem {
                report.problems.push(format!("record {key}: {problem}"));
                if repair
                    && matches!(
                        self.lookup_record(&key, None, false)?,
                        Lookup::Quarantined { .. }
                    )
                {
                    report.quarantined += 1;
                }
            }
        }
        for (_, path) in self.run_sequences()? {
            report.runs += 1;
            match read_run(&path) {
                Ok(_) => {}
                Err(StoreError::CorruptRecord { reason, .. }) => {
                    report
                        .problems
                        .push(format!("run record {}: {reason}", path.display()));
                    if repair {
                        self.move_aside(&path, "damaged-run")?;
                        report.quarantined += 1;
                    }
                }
                Err(error) => return Err(error),
            }
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::digest::hash_bytes;
    use crate::store::node_record::tests::sample_record;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_healthy_store_has_no_problems_and_damage_is_found_and_repaired() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let output = store.put_bytes(b"table markdown").unwrap();
        let key = hash_bytes(b"node");
        store
            .put_record(&sample_record(key, &[("markdown", output)], None))
            .unwrap();
        let clean = store.audit(false).unwrap();
        assert_eq!(
            (clean.objects, clean.records, clean.problems.len()),
            (1, 1, 0)
        );

        let path = store.object_path(&output);
        fs::set_permissions(&path, fs::Permissions::from_mode(0o644)).unwrap();
        fs::write(&path, b"table markdowm").unwrap();
        let found = store.audit(false).unwrap();
        assert_eq!(found.problems.len(), 1, "{:?}", found.problems);
        assert!(found.problems[0].starts_with(&format!("object {output}")));
        assert!(store.has(&output), "a report-only audit moves nothing");

        let repaired = store.audit(true).unwrap();
        // The object, then the record that named it.
        assert_eq!(repaired.problems.len(), 2, "{:?}", repaired.problems);
        assert_eq!(repaired.quarantined, 2);
        assert!(!store.has(&output));
        assert_eq!(store.get_record(&key).unwrap(), None);
        assert!(store.audit(false).unwrap().problems.is_empty());
    }
}

//! `Store::audit`: every object re-hashed (and every tree manifest parsed), every node record
//! read and checked against its outputs, every run record parsed — what `gra-repro store
//! verify` reports, like `nix store verify`. With `repair`, what is damaged is moved aside into
//! `v1/tmp/` (objects, then the records that name them), so the next run rebuilds it.

use std::fs;

use serde::Serialize;

use super::digest::hash_file;
use super::error::StoreError;
use super::layout::Store;
use super::lookup::Lookup;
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
}

impl Store {
    /// Checks the whole store; with `repair`, moves aside what is damaged.
    pub fn audit(&self, repair: bool) -> Result<AuditReport, StoreError> {
        let mut report = AuditReport::default();
        for digest in self.object_digests()? {
            report.objects += 1;
            let path = self.object_path(&digest);
            report.bytes += fs::symlink_metadata(&path).map_or(0, |m| m.len());
            let actual = hash_file(&path)?;
            if actual != digest {
                report
                    .problems
                    .push(format!("object {digest}: its bytes hash to {actual}"));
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
                if repair && matches!(self.lookup_record(&key, false)?, Lookup::Quarantined { .. })
                {
                    report.quarantined += 1;
                }
            }
        }
        for (_, path) in self.run_sequences()? {
            report.runs += 1;
            let parsed = fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|bytes| {
                    serde_json::from_slice::<serde_json::Value>(&bytes).map_err(|e| e.to_string())
                });
            if let Err(reason) = parsed {
                report
                    .problems
                    .push(format!("run record {}: {reason}", path.display()));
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

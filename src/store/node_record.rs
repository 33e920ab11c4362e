//! Node records: `v1/nodes/<key>.json`, one per computed node, saying what was computed (op,
//! versions, params, input digests) and what came out (output digests, log). A record is the
//! proof that a node is done, so it is published atomically and only once every output it names
//! (and everything below a tree output) is in the store. Canonical JSON: keys sorted, pretty.

use std::collections::BTreeMap;
use std::fs;
use std::io;

use serde::{Deserialize, Serialize};

use super::atomic_file::{self, READ_ONLY_MODE};
use super::canonical_json::to_canonical_json;
use super::digest::Digest;
use super::error::StoreError;
use super::layout::Store;
use super::lookup::Tally;

/// What one node computed from what. The engine fills it; the store only checks and keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeRecord {
    /// The node key (blake3 over op, versions, params and input digests).
    pub key: Digest,
    pub op: String,
    pub op_version: u32,
    pub code_fingerprint: String,
    pub params: serde_json::Value,
    /// Input name → digest of the object it was given.
    pub inputs: BTreeMap<String, Digest>,
    /// Output name → digest of the object it produced.
    pub outputs: BTreeMap<String, Digest>,
    /// The digest of the node's log, if it kept one.
    pub log: Option<Digest>,
    /// Output name (and `log`) → the bytes of its object and every object below it, filled by
    /// `put_record`: a cache hit checks them (records written before this field have none).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub output_bytes: BTreeMap<String, u64>,
    /// The op's determinism class (bitwise, or metric-stable with tolerances), as the engine
    /// describes it.
    pub determinism: serde_json::Value,
    /// Wall-clock seconds the node took (informational: never part of a key).
    pub wall_time_s: f64,
    pub tool_version: String,
    pub platform: String,
}

impl Store {
    /// The record of node `key`, or `None` if the node has not been computed.
    pub fn get_record(&self, key: &Digest) -> Result<Option<NodeRecord>, StoreError> {
        let path = self.record_path(key);
        let bytes = match fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(StoreError::io("read", &path, e)),
        };
        let record: NodeRecord =
            serde_json::from_slice(&bytes).map_err(|e| StoreError::CorruptRecord {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        if record.key != *key {
            return Err(StoreError::CorruptRecord {
                path,
                reason: format!("it describes node {}", record.key),
            });
        }
        Ok(Some(record))
    }

    /// Publishes `record` atomically, after checking that every output and the log are in the
    /// store (trees with all their children). Re-publishing a node replaces its record (a re-run
    /// of a metric-stable node may record other digests).
    pub fn put_record(&self, record: &NodeRecord) -> Result<(), StoreError> {
        let path = self.record_path(&record.key);
        let mut record = record.clone();
        record.output_bytes.clear();
        let named = record
            .outputs
            .iter()
            .map(|(name, digest)| (name.as_str(), digest))
            .chain(record.log.iter().map(|digest| ("log", digest)));
        let mut sizes = BTreeMap::new();
        for (name, digest) in named {
            match self.tally(digest, false)? {
                Tally::Complete { bytes } => {
                    sizes.insert(name.to_string(), bytes);
                }
                Tally::Missing(_) | Tally::Damaged(_) => {
                    return Err(StoreError::RecordOutputMissing {
                        key: record.key,
                        output: name.to_string(),
                        digest: *digest,
                    });
                }
            }
        }
        record.output_bytes = sizes;
        if !record.wall_time_s.is_finite() {
            return Err(StoreError::Encode {
                path,
                reason: format!("wall_time_s is {}", record.wall_time_s),
            });
        }
        let bytes = to_canonical_json(&record).map_err(|e| StoreError::Encode {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        atomic_file::write_atomically(&self.tmp_dir(), "record", &path, &bytes, READ_ONLY_MODE)
    }

    /// Whether every output and the log of `record` are still in the store: a record whose
    /// outputs were lost (a corrupted object moved aside) is not a cache hit.
    pub fn record_is_complete(&self, record: &NodeRecord) -> Result<bool, StoreError> {
        Ok(self.record_problem(record, false, false)?.is_none())
    }

    /// The keys of every record in the store, sorted.
    pub fn record_keys(&self) -> Result<Vec<Digest>, StoreError> {
        let nodes_dir = self.nodes_dir();
        let mut keys = Vec::new();
        for entry in fs::read_dir(&nodes_dir).map_err(|e| StoreError::io("list", &nodes_dir, e))? {
            let entry = entry.map_err(|e| StoreError::io("list", &nodes_dir, e))?;
            let name = entry.file_name();
            let key = name
                .to_str()
                .and_then(|name| name.strip_suffix(".json"))
                .and_then(|hex| Digest::from_hex(hex).ok());
            if let Some(key) = key {
                keys.push(key);
            }
        }
        keys.sort();
        Ok(keys)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::os::unix::fs::PermissionsExt;

    use super::*;
    use crate::store::digest::hash_bytes;

    /// A record for `key` with the given outputs (fields that the store does not interpret are
    /// filled with fixed example values).
    pub(crate) fn sample_record(
        key: Digest,
        outputs: &[(&str, Digest)],
        log: Option<Digest>,
    ) -> NodeRecord {
        NodeRecord {
            key,
            op: "exec".into(),
            op_version: 2,
            code_fingerprint: "fingerprint".into(),
            params: serde_json::json!({"zeta": [1, 2], "alpha": {"b": true, "a": null}}),
            inputs: BTreeMap::from([("src".to_string(), hash_bytes(b"input"))]),
            outputs: outputs
                .iter()
                .map(|(name, digest)| (name.to_string(), *digest))
                .collect(),
            log,
            output_bytes: BTreeMap::new(),
            determinism: serde_json::json!("bitwise"),
            wall_time_s: 0.25,
            tool_version: "0.1.0".into(),
            platform: "x86_64-linux".into(),
        }
    }

    #[test]
    fn record_round_trips_as_canonical_read_only_json() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let output = store.put_bytes(b"out").unwrap();
        let log = store.put_bytes(b"log line\n").unwrap();
        let key = hash_bytes(b"node key");
        let record = sample_record(key, &[("result", output)], Some(log));
        assert_eq!(store.get_record(&key).unwrap(), None);
        store.put_record(&record).unwrap();
        // The store adds the size of each output and the log.
        let mut stored = record.clone();
        stored.output_bytes = BTreeMap::from([("log".to_string(), 9), ("result".to_string(), 3)]);
        assert_eq!(store.get_record(&key).unwrap(), Some(stored));
        assert!(store.record_is_complete(&record).unwrap());
        assert_eq!(store.record_keys().unwrap(), vec![key]);

        let path = store.record_path(&key);
        let text = fs::read_to_string(&path).unwrap();
        // Sorted keys at every depth, pretty-printed.
        let top_keys: Vec<&str> = text
            .lines()
            .filter(|line| line.starts_with("  \"") && !line.starts_with("   "))
            .map(|line| line.trim().split('"').nth(1).unwrap())
            .collect();
        let mut sorted = top_keys.clone();
        sorted.sort();
        assert_eq!(top_keys, sorted);
        assert_eq!(top_keys.len(), 13);
        assert!(text.find("\"alpha\"").unwrap() < text.find("\"zeta\"").unwrap());
        assert!(text.find("\"a\": null").unwrap() < text.find("\"b\": true").unwrap());
        assert_eq!(
            fs::metadata(&path).unwrap().permissions().mode() & 0o777,
            0o444
        );
        // Writing the same record again gives the same bytes.
        store.put_record(&record).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), text);
    }

    #[test]
    fn record_is_refused_before_its_outputs_exist() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let key = hash_bytes(b"k");
        let stored = store.put_bytes(b"present").unwrap();
        let record = sample_record(
            key,
            &[("a", stored), ("b", hash_bytes(b"not stored"))],
            None,
        );
        let error = store.put_record(&record).unwrap_err();
        match &error {
            StoreError::RecordOutputMissing { output, .. } => assert_eq!(output, "b"),
            other => panic!("expected RecordOutputMissing, got {other}"),
        }
        assert!(!store.record_path(&key).exists());
        let missing_log = sample_record(key, &[("a", stored)], Some(hash_bytes(b"no log")));
        assert!(store.put_record(&missing_log).is_err());
        assert_eq!(store.get_record(&key).unwrap(), None);
    }

    #[test]
    fn non_finite_wall_time_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let mut record = sample_record(hash_bytes(b"k"), &[], None);
        record.wall_time_s = f64::NAN;
        assert!(matches!(
            store.put_record(&record),
            Err(StoreError::Encode { .. })
        ));
    }

    #[test]
    fn damaged_or_misplaced_records_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let key = hash_bytes(b"k");
        fs::write(store.record_path(&key), b"{ not json").unwrap();
        let error = store.get_record(&key).unwrap_err();
        assert!(matches!(error, StoreError::CorruptRecord { .. }), "{error}");
        assert!(error.to_string().contains(&key.to_hex()), "{error}");

        let other = hash_bytes(b"other");
        let bytes = to_canonical_json(&sample_record(other, &[], None)).unwrap();
        fs::remove_file(store.record_path(&key)).unwrap();
        fs::write(store.record_path(&key), bytes).unwrap();
        let error = store.get_record(&key).unwrap_err();
        assert!(
            error
                .to_string()
                .contains(&format!("describes node {other}")),
            "{error}"
        );
    }
}

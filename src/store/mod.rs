//! The content-addressed store: immutable objects named by their blake3 digest, directories as
//! tree manifests, one record per computed node, the list of recent runs, node locks, and
//! scratch space. It knows nothing of recipes, ops or the CLI: it stores bytes and records that
//! the engine hands it, and guarantees what the engine relies on:
//!
//! - an object's bytes always hash to its name, and objects never change (read-only, 0444),
//!   except an object that `import_file` hard-linked to a user's file (`ingest.rs`, `run
//!   --source-mode link`), which a write to that file in place changes: reads re-hash and
//!   `audit` names it, so it is never used unnoticed;
//! - a crash at any point leaves no half object that looks whole: everything is written under
//!   `tmp/`, fsynced, renamed into place and its directory fsynced; a leftover temp file is
//!   ignored by readers and deleted by `gc`;
//! - a node record is published only after every object it names is in the store;
//! - two processes may write the same object at once (both succeed: renaming over an identical
//!   object is harmless), and a node lock keeps two runs from computing one node twice;
//! - `gc` runs only when no other handle has the store open.
//!
//! Layout (the format version is the folder name, so a future format never reads these bytes):
//!
//! ```text
//! artifacts/                      store root (--store DIR or GRA_REPRO_STORE); other files here,
//! │                               such as the committed lock.toml, are not the store's
//! └── v1/                         store format 1 (a root with a v2/ or later is refused)
//!     ├── FORMAT                  "gra-repro store format 1": marks the folder as a store
//!     ├── record.key              32 random bytes (0600) that sign every node record
//!     ├── store.lock              shared-locked by every open handle, exclusively by gc
//!     ├── objects/                immutable, read-only (0444) objects named by blake3
//!     │   └── ab/                 first 2 hex digits of the digest
//!     │       └── cdef…           the other 62: file bytes, or a tree manifest
//!     ├── nodes/
//!     │   └── <key>.json          node record: op, versions, params, input and output
//!     │                           digests, log, timing, platform (canonical JSON, 0444)
//!     ├── runs/
//!     │   └── 000000000042.json   run 42: its id, target and the node keys it used
//!     ├── locks/
//!     │   ├── <key>.lock          held (flock) while a process computes node <key>
//!     │   ├── runs.lock           held while a run number is handed out
//!     │   └── gc.lock             held by the one gc running
//!     └── tmp/                    temp files (<kind>-<pid>-<n>.tmp), scratch directories
//!                                 and corrupted objects moved aside; all garbage after a crash
//! ```
//!
//! A tree manifest is the header `gra-repro-tree-v1\n` and a compact JSON array of entries
//! sorted by name, `{"name","kind":"file"|"tree","executable","digest"}` (see `tree.rs`).

mod atomic_file;
mod audit;
mod canonical_json;
mod digest;
mod error;
mod export;
mod gc;
mod ingest;
mod job_files;
mod label_index;
mod layout;
mod lookup;
mod materialize;
mod node_lock;
mod node_record;
mod objects;
mod record_key;
mod run_record;
mod scratch_dir;
#[cfg(test)]
mod test_support;
mod tree;

pub use audit::AuditReport;
pub use canonical_json::to_canonical_json;
pub use digest::{Digest, hash_bytes, hash_file};
pub use error::StoreError;
pub use gc::GcReport;
pub use ingest::{Ingest, IngestMode, Ingested};
pub use layout::{FORMAT_VERSION, Store};
pub use lookup::Lookup;
pub use node_lock::NodeLock;
pub use node_record::{NodeRecord, RecordIdentity};
pub use run_record::RunRecord;
pub use scratch_dir::ScratchDir;
pub use tree::{EntryKind, TREE_HEADER, Tree, TreeEntry, hash_dir};

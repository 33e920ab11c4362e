//! What an op sees while it runs: its parameters, its inputs as read-only store objects, a
//! private work folder, and the means to publish outputs, write its log and report progress.

use super::canonical::canonical_pretty;
use super::op_error::OpError;
use crate::store::{Digest, Store};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Progress of a running node: `done` of `total` units (steps, episodes, trials), and a note.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub done: u64,
    pub total: u64,
    pub message: String,
}

/// The context of one node run.
pub struct RunContext<'a> {
    /// The op's typed parameters, serialized (defaults filled in).
    pub params: &'a serde_json::Value,
    /// Run data outside the key.
    pub local: &'a serde_json::Value,
    /// The node's label, for messages.
    pub label: &'a str,
    /// How many threads the op may use.
    pub threads: usize,
    store: &'a Store,
    inputs: BTreeMap<String, Digest>,
    input_sources: &'a BTreeMap<String, PathBuf>,
    work_dir: PathBuf,
    declared_outputs: &'a [String],
    outputs: BTreeMap<String, Digest>,
    log: String,
    progress: &'a (dyn Fn(Progress) + Sync),
    cores: Option<&'a super::cores::CorePool>,
}

impl<'a> RunContext<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        params: &'a serde_json::Value,
        local: &'a serde_json::Value,
        label: &'a str,
        threads: usize,
        store: &'a Store,
        inputs: BTreeMap<String, Digest>,
        input_sources: &'a BTreeMap<String, PathBuf>,
        work_dir: PathBuf,
        declared_outputs: &'a [String],
        progress: &'a (dyn Fn(Progress) + Sync),
        cores: Option<&'a super::cores::CorePool>,
    ) -> Self {
        Self {
            params,
            local,
            label,
            threads,
            store,
            inputs,
            input_sources,
            work_dir,
            declared_outputs,
            outputs: BTreeMap::new(),
            log: String::new(),
            progress,
            cores,
        }
    }

    /// A lease on the cores the executor has idle, beyond the node's `threads`: renewed before
    /// each step of work that can use more threads (see `engine::cores`).
    pub fn core_lease(&self) -> super::cores::CoreLease<'a> {
        super::cores::CoreLease::new(self.cores, self.threads)
    }

    /// The names of the connected inputs.
    pub fn input_names(&self) -> impl Iterator<Item = &str> {
        self.inputs.keys().map(String::as_str)
    }

    /// The file or folder the user's `source` node reads for input `name`, when one feeds it
    /// (for messages that name the user's file instead of its copy in the work folder): relative
    /// to the working directory when it lies below it, as a user types it, else absolute.
    /// Only messages carry it, never an artifact.
    pub fn input_source_path(&self, name: &str) -> Option<PathBuf> {
        Some(super::paths::user_path(self.input_sources.get(name)?))
    }

    pub fn has_input(&self, name: &str) -> bool {
        self.inputs.contains_key(name)
    }

    /// The digest of an input.
    pub fn input_digest(&self, name: &str) -> Result<Digest, OpError> {
        self.inputs
            .get(name)
            .copied()
            .ok_or_else(|| OpError::new(format!("input `{name}` is not connected")))
    }

    /// The read-only store path of a file input, re-hashed once per process before it is handed
    /// out (a damaged object is moved aside, and the error says to run again to rebuild it).
    pub fn input_path(&self, name: &str) -> Result<PathBuf, OpError> {
        Ok(self.store.verified_path(&self.input_digest(name)?)?)
    }

    /// The bytes of a file input.
    pub fn input_bytes(&self, name: &str) -> Result<Vec<u8>, OpError> {
        Ok(self.store.read(&self.input_digest(name)?)?)
    }

    /// A JSON input, parsed.
    pub fn input_json<T: DeserializeOwned>(&self, name: &str) -> Result<T, OpError> {
        let bytes = self.input_bytes(name)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| OpError::new(format!("input `{name}` is not the JSON expected: {e}")))
    }

    /// Copies an input (a file or a whole tree) to `dest`, read-only.
    pub fn materialize_input(&self, name: &str, dest: &Path) -> Result<(), OpError> {
        Ok(self.store.materialize(&self.input_digest(name)?, dest)?)
    }

    /// Whether an input is a directory tree.
    pub fn input_is_tree(&self, name: &str) -> Result<bool, OpError> {
        Ok(self.store.is_tree(&self.input_digest(name)?)?)
    }

    /// A private folder for temporary files and outputs, removed after the run.
    pub fn work_dir(&self) -> &Path {
        &self.work_dir
    }

    fn check_output(&self, name: &str) -> Result<(), OpError> {
        if self.declared_outputs.iter().any(|o| o == name) {
            Ok(())
        } else {
            Err(OpError::new(format!(
                "the op wrote an undeclared output `{name}` (declared: {})",
                self.declared_outputs.join(", ")
            )))
        }
    }

    /// Publishes bytes as an output.
    pub fn put_output_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<Digest, OpError> {
        self.check_output(name)?;
        let digest = self.store.put_bytes(bytes)?;
        self.outputs.insert(name.to_string(), digest);
        Ok(digest)
    }

    /// Publishes the bytes `write` writes, streamed into the store (a large output, a training
    /// dataset, is not held in memory a second time as one buffer).
    pub fn put_output_written(
        &mut self,
        name: &str,
        write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
    ) -> Result<Digest, OpError> {
        self.check_output(name)?;
        let digest = self.store.put_written(write)?;
        self.outputs.insert(name.to_string(), digest);
        Ok(digest)
    }

    /// Publishes a value as canonical, pretty JSON (sorted keys, trailing newline).
    pub fn put_output_json<T: Serialize>(
        &mut self,
        name: &str,
        value: &T,
    ) -> Result<Digest, OpError> {
        let value = serde_json::to_value(value)
            .map_err(|e| OpError::new(format!("output `{name}` does not serialize: {e}")))?;
        self.put_output_bytes(name, canonical_pretty(&value).as_bytes())
    }

    /// Publishes a file as an output: one the op wrote in its work folder is copied into the
    /// store; any other (a `source`'s) is imported by the store's ingest mode (reflink, hard
    /// link or copy; `import_output`).
    pub fn put_output_file(&mut self, name: &str, path: &Path) -> Result<Digest, OpError> {
        self.check_output(name)?;
        let digest = if path.starts_with(&self.work_dir) {
            self.store.put_file(path)?
        } else {
            self.import_output(name, path, false)?
        };
        self.outputs.insert(name.to_string(), digest);
        Ok(digest)
    }

    /// Publishes a directory as a tree output (from outside the work folder: imported, as in
    /// `put_output_file`).
    pub fn put_output_dir(&mut self, name: &str, path: &Path) -> Result<Digest, OpError> {
        self.check_output(name)?;
        let digest = if path.starts_with(&self.work_dir) {
            self.store.put_dir(path)?
        } else {
            self.import_output(name, path, true)?
        };
        self.outputs.insert(name.to_string(), digest);
        Ok(digest)
    }

    /// Publishes a file or folder from outside the node's work folder (a `source`'s: the
    /// user's file) as an output, each file by reflink, hard link or copy as the store's ingest
    /// mode (`run --source-mode`) allows, and logs how: `stored out: 1 file: 1 by reflink (…)`.
    /// Same digest as `put_bytes` of the bytes, whatever the way.
    fn import_output(&mut self, name: &str, path: &Path, dir: bool) -> Result<Digest, OpError> {
        let mode = self.store.ingest_mode();
        let (digest, ingest) = if dir {
            self.store.import_dir(path, mode)?
        } else {
            self.store.import_file(path, mode)?
        };
        self.log(format!("stored {name}: {}", ingest.summary()));
        Ok(digest)
    }

    /// Appends a line to the node's log (kept with its record).
    pub fn log(&mut self, line: impl AsRef<str>) {
        self.log.push_str(line.as_ref());
        if !self.log.ends_with('\n') {
            self.log.push('\n');
        }
    }

    /// Reports progress to the display.
    pub fn progress(&self, done: u64, total: u64, message: impl Into<String>) {
        (self.progress)(Progress {
            done,
            total,
            message: message.into(),
        });
    }

    pub(crate) fn finish(self) -> (BTreeMap<String, Digest>, String) {
        (self.outputs, self.log)
    }
}

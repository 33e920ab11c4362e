//! One node of the graph: its op, parameters (those that enter the key, computed once as
//! canonical JSON, and those it runs with), inputs, outputs and labels, and what stays
//! outside its id and key (run data, the user's source paths, resources).

use super::op::{Determinism, Op, OutputFile, Prepared};
use super::resources::Resources;
use crate::store::Digest;
use std::collections::BTreeMap;

/// One node of the graph.
#[derive(Clone, Debug)]
pub struct GraphNode {
    pub id: Digest,
    pub op: &'static str,
    pub op_version: u32,
    pub fingerprint: &'static str,
    /// The parameters that enter the key.
    pub params: serde_json::Value,
    /// The typed parameters the op runs with.
    pub run_params: serde_json::Value,
    /// Run data outside the key (e.g. a source's absolute path).
    pub local: serde_json::Value,
    /// Input name → (producing node, its output name).
    pub inputs: BTreeMap<String, (usize, String)>,
    /// Input name → the file or folder a `source` node reads for it (absolute), so an op's
    /// messages can name the user's file rather than its materialized copy. Outside the id
    /// and the key, like `local`.
    pub input_sources: BTreeMap<String, std::path::PathBuf>,
    /// Top-level field → the folder of the file that wrote it (what `prepare` read relative
    /// paths against), so a cluster job can prepare the node again. Outside the id and the key.
    pub field_dirs: BTreeMap<String, std::path::PathBuf>,
    pub outputs: Vec<String>,
    /// What each output is on disk (its name when exported).
    pub output_files: BTreeMap<String, OutputFile>,
    pub determinism: Determinism,
    /// Every place this node stands for, e.g. `tables/main.toml › GRA › cube_pad › stage2`.
    pub labels: Vec<String>,
    /// How many items (episodes, demos) each output will hold, where the op says.
    pub output_items: BTreeMap<String, usize>,
    /// What the node asks of the machine that runs it (the op's defaults, the recipe's
    /// overrides; the first label's where identical nodes merge). Outside the id and the key.
    pub resources: Resources,
    /// The canonical JSON of `params`, computed once: every id and key hashes it.
    params_canonical: String,
}

impl GraphNode {
    /// A node of `op` as `prepare` made it, with its inputs and its first label; the id is
    /// set when the graph inserts it.
    pub fn new(
        op: &dyn Op,
        prepared: Prepared,
        inputs: BTreeMap<String, (usize, String)>,
        label: String,
    ) -> Self {
        Self {
            id: Digest([0; 32]),
            params_canonical: super::canonical::canonical_json(&prepared.key_params),
            op: op.name(),
            op_version: op.version(),
            fingerprint: op.fingerprint(),
            params: prepared.key_params,
            run_params: prepared.run_params,
            local: prepared.local,
            inputs,
            input_sources: BTreeMap::new(),
            field_dirs: BTreeMap::new(),
            outputs: prepared.signature.outputs,
            output_files: prepared.signature.files,
            determinism: prepared.determinism,
            output_items: prepared.output_items,
            resources: prepared.resources,
            labels: vec![label],
        }
    }

    /// The canonical JSON text of the key parameters.
    pub fn params_canonical(&self) -> &str {
        &self.params_canonical
    }

    /// The first label: the name to show.
    pub fn label(&self) -> &str {
        &self.labels[0]
    }
}

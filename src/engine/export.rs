//! `export`: what the provenance file beside an exported output says — the node and output it
//! came from, the object's digest, the node's key, op, parameters and input digests as its
//! record holds them, the recipe as the user named it, the gra-repro versions that built and
//! exported it, and the project's commit where one is known. No clock, path or host enters it:
//! exporting the same output twice gives the same file.

use super::graph::GraphNode;
use super::op::OutputFile;
use crate::store::{Digest, NodeRecord};

/// The format tag of provenance files.
pub const PROVENANCE_FORMAT: &str = "gra-repro-export/1";

/// The project's version control state when exporting: `git rev-parse HEAD` and whether the
/// tracked files differ from it.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Commit {
    pub id: String,
    pub modified: bool,
}

/// Where an export came from, as the user named it.
pub struct ExportSource<'a> {
    /// The recipe or table file, as given on the command line.
    pub recipe: &'a str,
    /// The node, as given (`teleop`, `GRA/cube_pad`, `table`).
    pub node: &'a str,
    pub output: &'a str,
}

/// The provenance document of output `source.output` of `node`, built under `record`.
pub fn provenance_document(
    source: &ExportSource<'_>,
    node: &GraphNode,
    file: &OutputFile,
    digest: &Digest,
    record: &NodeRecord,
    commit: Option<&Commit>,
) -> serde_json::Value {
    serde_json::json!({
        "format": PROVENANCE_FORMAT,
        "recipe": source.recipe,
        "node": source.node,
        "label": node.label(),
        "output": source.output,
        "file": file.export_name(source.output),
        "file_kind": file,
        "digest": digest.to_string(),
        "key": record.key.to_string(),
        "op": record.op,
        "op_version": record.op_version,
        "code_fingerprint": record.code_fingerprint,
        "params": record.params,
        "inputs": record
            .inputs
            .iter()
            .map(|(name, digest)| (name.clone(), serde_json::Value::String(digest.to_string())))
            .collect::<serde_json::Map<_, _>>(),
        "built_with": format!("gra-repro {}", record.tool_version),
        "exported_with": format!("gra-repro {}", env!("CARGO_PKG_VERSION")),
        "commit": commit,
    })
}

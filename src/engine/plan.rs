//! What a run would do: which nodes are cached, which must run, and why — the parameter,
//! input digest or op code that changed since the node was last built under the same label.

use super::graph::Graph;
use super::json_diff::changes;
use super::key::node_key;
use super::schedule::NodeStatus;
use crate::store::{Digest, NodeRecord, Store, StoreError};
use std::collections::BTreeMap;

/// The plan of one node.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanEntry {
    pub index: usize,
    pub cached: bool,
    /// Known when every input is built.
    pub key: Option<Digest>,
    /// Why it must run (empty when cached).
    pub reasons: Vec<String>,
    /// Outputs of a cached node.
    pub outputs: BTreeMap<String, Digest>,
}

/// Plans every node of the graph against the store.
pub fn plan(graph: &Graph, store: &Store) -> Result<Vec<PlanEntry>, StoreError> {
    let mut entries: Vec<PlanEntry> = Vec::with_capacity(graph.nodes.len());
    for (index, node) in graph.nodes.iter().enumerate() {
        let mut inputs = BTreeMap::new();
        let mut waits_for = Vec::new();
        for (name, (producer, output)) in &node.inputs {
            let producer_entry = &entries[*producer];
            match producer_entry.outputs.get(output) {
                Some(digest) if producer_entry.cached => {
                    inputs.insert(name.clone(), *digest);
                }
                _ => waits_for.push(format!(
                    "input `{name}` comes from `{}`, which must run first",
                    graph.nodes[*producer].label()
                )),
            }
        }
        let previous = previous_record(store, node.labels.iter().map(String::as_str))?;
        if !waits_for.is_empty() {
            let mut reasons = waits_for;
            if let Some(previous) = &previous {
                reasons.extend(own_changes(node, previous, None));
            }
            entries.push(PlanEntry {
                index,
                cached: false,
                key: None,
                reasons,
                outputs: BTreeMap::new(),
            });
            continue;
        }
        let key = node_key(node, &inputs);
        // A record that `run` would not serve (unreadable, or an output missing or resized)
        // plans as a rebuild, with what is wrong, as `run` will treat it.
        let damaged = match store.get_record(&key) {
            Ok(Some(record)) => match record
                .identity_problem(&super::execute::record_identity(node, &inputs))
                .map(|problem| format!("its record is of another node: {problem}"))
                .map_or_else(
                    || store.record_problem(&record, false, false),
                    |p| Ok(Some(p)),
                )? {
                None => {
                    entries.push(PlanEntry {
                        index,
                        cached: true,
                        key: Some(key),
                        reasons: Vec::new(),
                        outputs: record.outputs,
                    });
                    continue;
                }
                Some(problem) => Some(format!("its cached result is damaged ({problem})")),
            },
            Ok(None) => None,
            Err(StoreError::CorruptRecord { reason, .. }) => {
                Some(format!("its record is unreadable ({reason})"))
            }
            Err(error) => return Err(error),
        };
        let reasons = match (&previous, damaged) {
            (_, Some(damaged)) => vec![damaged],
            (None, None) => vec!["never built".to_string()],
            (Some(previous), None) => {
                let mut reasons = own_changes(node, previous, Some(&inputs));
                if reasons.is_empty() {
                    reasons.push("its last build is no longer in the store".to_string());
                }
                reasons
            }
        };
        entries.push(PlanEntry {
            index,
            cached: false,
            key: Some(key),
            reasons,
            outputs: BTreeMap::new(),
        });
    }
    Ok(entries)
}

/// The record last built under any of these labels.
fn previous_record<'a>(
    store: &Store,
    labels: impl Iterator<Item = &'a str>,
) -> Result<Option<NodeRecord>, StoreError> {
    for label in labels {
        let Some(key) = store.get_label(label)? else {
            continue;
        };
        match store.get_record(&key) {
            Ok(Some(record)) => return Ok(Some(record)),
            // An unreadable previous record only means nothing to compare with.
            Ok(None) | Err(StoreError::CorruptRecord { .. }) => {}
            Err(error) => return Err(error),
        }
    }
    Ok(None)
}

fn own_changes(
    node: &super::graph::GraphNode,
    previous: &NodeRecord,
    inputs: Option<&BTreeMap<String, Digest>>,
) -> Vec<String> {
    let mut reasons = Vec::new();
    if previous.op != node.op {
        reasons.push(format!("op `{}` → `{}`", previous.op, node.op));
        return reasons;
    }
    if previous.op_version != node.op_version {
        reasons.push(format!(
            "op version {} → {}",
            previous.op_version, node.op_version
        ));
    }
    if previous.code_fingerprint != node.fingerprint {
        reasons.push("the op's code changed".to_string());
    }
    for change in changes(&previous.params, &node.params) {
        reasons.push(format!("param {change}"));
    }
    if let Some(inputs) = inputs {
        for (name, digest) in inputs {
            match previous.inputs.get(name) {
                Some(old) if old == digest => {}
                Some(old) => reasons.push(format!(
                    "input `{name}` changed ({} → {})",
                    old.short(),
                    digest.short()
                )),
                None => reasons.push(format!("input `{name}` is new")),
            }
        }
        for name in previous.inputs.keys() {
            if !inputs.contains_key(name) {
                reasons.push(format!("input `{name}` was removed"));
            }
        }
    }
    reasons
}

/// Writes the label index after a run: each built or cached node's labels → its key.
pub fn remember_labels(
    graph: &Graph,
    results: &[super::schedule::NodeResult],
    store: &Store,
) -> Result<(), StoreError> {
    let entries: Vec<(&str, Digest)> = graph
        .nodes
        .iter()
        .zip(results)
        .filter_map(|(node, result)| match (result.key, &result.status) {
            (Some(key), NodeStatus::Cached | NodeStatus::Executed { .. }) => Some((node, key)),
            _ => None,
        })
        .flat_map(|(node, key)| node.labels.iter().map(move |label| (label.as_str(), key)))
        .collect();
    // Each label is a file read (and, if it changed, written): spread over the cores.
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = entries.len().div_ceil(threads).max(64);
    std::thread::scope(|scope| {
        let handles: Vec<_> = entries
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .try_for_each(|(label, key)| store.put_label(label, key))
                })
            })
            .collect();
        handles
            .into_iter()
            .try_for_each(|handle| handle.join().expect("a label writer panicked"))
    })
}

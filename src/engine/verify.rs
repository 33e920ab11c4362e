//! `verify`: rebuild a target from an empty scratch store and compare, node by node in
//! dependency order, with what the current store holds and with the lock: bitwise where the
//! op promises it, within tolerance for metric-stable ops. The first divergent node is the one
//! to look at: everything after it may differ only because it did.

use super::execute::{ExecuteOptions, Execution, NodeStatus, execute};
use super::lock::{Lock, LockedCell, LockedTolerance, values_agree};
use super::op::Determinism;
use super::registry::Registry;
use super::target::{Target, TargetKind};
use crate::store::{Digest, Store};
use std::collections::BTreeMap;

/// A difference found by `verify`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Divergence {
    /// The node's label.
    pub node: String,
    pub op: String,
    /// `output: current → rebuilt` for each differing output.
    pub outputs: Vec<String>,
}

/// A lock cell that the rebuild does not reproduce.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LockMismatch {
    pub table: String,
    pub row: String,
    pub column: String,
    pub locked: serde_json::Value,
    pub rebuilt: serde_json::Value,
}

/// The outcome of verifying one target.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct VerifyReport {
    pub rebuilt: usize,
    /// Nodes compared with the current store.
    pub compared: usize,
    /// Nodes the current store has no build of.
    pub not_in_store: usize,
    /// Divergent nodes in dependency order; the first is the one to look at.
    pub divergences: Vec<Divergence>,
    pub lock_checked: usize,
    pub lock_mismatches: Vec<LockMismatch>,
    /// Cells the lock does not pin.
    pub lock_missing: Vec<String>,
    /// Nodes that failed to rebuild.
    pub failures: Vec<String>,
}

impl VerifyReport {
    pub fn ok(&self) -> bool {
        self.divergences.is_empty() && self.lock_mismatches.is_empty() && self.failures.is_empty()
    }
}

/// Rebuilds `target` into `scratch` and compares.
pub fn verify(
    target: &Target,
    registry: &Registry,
    store: &Store,
    scratch: &Store,
    lock: Option<&Lock>,
    table_name: &str,
    options: &ExecuteOptions<'_>,
) -> (VerifyReport, Execution) {
    let graph = &target.graph;
    let execution = execute(graph, None, registry, scratch, options);
    let mut report = VerifyReport::default();
    for (index, result) in execution.results.iter().enumerate() {
        let node = &graph.nodes[index];
        match &result.status {
            NodeStatus::Failed { error } => {
                report.failures.push(format!("{}: {error}", node.label()));
                continue;
            }
            NodeStatus::Skipped { .. }
            | NodeStatus::NotRequested
            | NodeStatus::Submitted { .. } => {
                continue;
            }
            NodeStatus::Cached | NodeStatus::Executed { .. } => report.rebuilt += 1,
        }
        // A node whose key differs from every stored one has different inputs or parameters
        // (an upstream divergence, already reported, or another scale): nothing to compare.
        let current = match result.key.map(|key| store.get_record(&key)) {
            None | Some(Ok(None)) => {
                report.not_in_store += 1;
                continue;
            }
            Some(Err(error)) => {
                report.failures.push(format!(
                    "{}: the store's record of this node is unreadable: {error}",
                    node.label()
                ));
                continue;
            }
            Some(Ok(Some(record))) => record.outputs,
        };
        report.compared += 1;
        let differing =
            compare_outputs(node.determinism, &current, &result.outputs, store, scratch);
        if !differing.is_empty() {
            report.divergences.push(Divergence {
                node: node.label().to_string(),
                op: node.op.to_string(),
                outputs: differing,
            });
        }
    }
    if let (Some(lock), TargetKind::Table { spec, cells, .. }) = (lock, &target.kind) {
        for (r, row) in cells.iter().enumerate() {
            for (c, (index, output)) in row
                .iter()
                .enumerate()
                .filter_map(|(c, cell)| Some((c, cell.as_ref()?)))
            {
                let row_label = &spec.rows[r].label;
                let column = &spec.column_labels[c];
                let Some(digest) = execution.results[*index].outputs.get(output) else {
                    continue;
                };
                let rebuilt: serde_json::Value = scratch
                    .read(digest)
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok())
                    .unwrap_or(serde_json::Value::Null);
                match lock
                    .cell
                    .iter()
                    .find(|l| l.table == table_name && &l.row == row_label && &l.column == column)
                {
                    None => report.lock_missing.push(format!("{row_label} / {column}")),
                    Some(locked) => {
                        report.lock_checked += 1;
                        let agrees = match locked.tolerance {
                            None => locked.digest == digest.to_string(),
                            Some(t) => values_agree(&locked.values, &rebuilt, Some(t)),
                        };
                        if !agrees {
                            report.lock_mismatches.push(LockMismatch {
                                table: table_name.to_string(),
                                row: row_label.clone(),
                                column: column.clone(),
                                locked: locked.values.clone(),
                                rebuilt,
                            });
                        }
                    }
                }
            }
        }
    }
    (report, execution)
}

/// The lock cells of a table, from a build.
pub fn lock_cells(
    target: &Target,
    execution: &Execution,
    store: &Store,
    table_name: &str,
) -> Vec<LockedCell> {
    let TargetKind::Table { spec, cells, .. } = &target.kind else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (r, row) in cells.iter().enumerate() {
        for (c, (index, output)) in row
            .iter()
            .enumerate()
            .filter_map(|(c, cell)| Some((c, cell.as_ref()?)))
        {
            let Some(digest) = execution.results[*index].outputs.get(output) else {
                continue;
            };
            let values = store
                .read(digest)
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok())
                .unwrap_or(serde_json::Value::Null);
            out.push(LockedCell {
                table: table_name.to_string(),
                row: spec.rows[r].label.clone(),
                column: spec.column_labels[c].clone(),
                digest: digest.to_string(),
                values,
                tolerance: LockedTolerance::of(target.graph.nodes[*index].determinism),
            });
        }
    }
    out
}

fn compare_outputs(
    determinism: Determinism,
    current: &BTreeMap<String, Digest>,
    rebuilt: &BTreeMap<String, Digest>,
    store: &Store,
    scratch: &Store,
) -> Vec<String> {
    let mut differing = Vec::new();
    for (name, new) in rebuilt {
        let Some(old) = current.get(name) else {
            differing.push(format!("{name}: (absent) → {}", new.short()));
            continue;
        };
        if old == new {
            continue;
        }
        match determinism {
            Determinism::Bitwise => {
                differing.push(format!("{name}: {} → {}", old.short(), new.short()))
            }
            Determinism::MetricStable { abs, rel } => {
                let parse = |s: &Store, d: &Digest| -> Option<serde_json::Value> {
                    serde_json::from_slice(&s.read(d).ok()?).ok()
                };
                if let (Some(a), Some(b)) = (parse(store, old), parse(scratch, new))
                    && !values_agree(&a, &b, Some(LockedTolerance { abs, rel }))
                {
                    differing.push(format!("{name}: {a} → {b} (beyond abs {abs}, rel {rel})"));
                }
                // Binary outputs of metric-stable ops (weights) may differ bitwise by design.
            }
        }
    }
    differing
}

//! Which nodes of a graph may run: the results so far, each node's consumers and how many of
//! its producers it still waits for, and the ready nodes in the order they run: the highest
//! priority first (the longest expected path to a sink, `engine::cost`), ties in graph order.
//! Shared by the local executor (`execute`) and the Slurm executor (`slurm`), with what became
//! of each node (`NodeResult`, `NodeStatus`, re-exported by `execute`).

use super::graph::{Graph, GraphNode};
use crate::store::{Digest, NodeRecord};
use std::collections::BTreeMap;

/// What became of a node.
#[derive(Clone, Debug, PartialEq)]
pub enum NodeStatus {
    /// Taken from the store.
    Cached,
    /// Computed in this run.
    Executed { wall_time_s: f64 },
    /// The op failed.
    Failed { error: String },
    /// Not run because an input failed.
    Skipped { because_of: usize },
    /// Handed to a cluster as job `job`, not finished when the run returned (`--detach`).
    Submitted { job: u64 },
    /// Not needed for what was asked.
    NotRequested,
}

/// The result of one node.
#[derive(Clone, Debug)]
pub struct NodeResult {
    pub status: NodeStatus,
    pub key: Option<Digest>,
    pub outputs: BTreeMap<String, Digest>,
    /// The cluster job that ran the node, if one did.
    pub job: Option<u64>,
}

impl NodeResult {
    pub(crate) fn pending() -> Self {
        Self {
            status: NodeStatus::NotRequested,
            key: None,
            outputs: BTreeMap::new(),
            job: None,
        }
    }

    /// The node of `key` taken from the store.
    pub(crate) fn cached(key: Digest, record: NodeRecord) -> Self {
        Self {
            status: NodeStatus::Cached,
            key: Some(key),
            outputs: record.outputs,
            job: None,
        }
    }

    /// A node failed before its key was known (its cluster job ended early).
    pub(crate) fn failed_unkeyed(error: String) -> Self {
        Self {
            status: NodeStatus::Failed { error },
            key: None,
            outputs: BTreeMap::new(),
            job: None,
        }
    }

    /// The node of `key` failed with `error`.
    pub(crate) fn failed(key: Digest, error: String) -> Self {
        Self {
            status: NodeStatus::Failed { error },
            key: Some(key),
            outputs: BTreeMap::new(),
            job: None,
        }
    }
}

/// Which nodes may run: the results so far, each node's consumers and how many of its
/// producers it still waits for, and the ready nodes (the next to run last, so it pops first).
pub(crate) struct Schedule {
    pub(crate) needed: Vec<bool>,
    pub(crate) results: Vec<NodeResult>,
    pub(crate) waiting: Vec<usize>,
    pub(crate) consumers: Vec<Vec<usize>>,
    pub(crate) ready: Vec<usize>,
    priority: Vec<f64>,
}

impl Schedule {
    /// Nothing run yet: the needed nodes without inputs are ready; `costs` are each node's
    /// expected seconds (`engine::cost::expected_costs`), which order them.
    pub(crate) fn new(graph: &Graph, wanted: Option<&[usize]>, costs: &[f64]) -> Self {
        let count = graph.nodes.len();
        let mut needed = vec![wanted.is_none(); count];
        if let Some(wanted) = wanted {
            for &w in wanted {
                for a in graph.ancestors(w) {
                    needed[a] = true;
                }
            }
        }
        let mut waiting = vec![0; count];
        let mut consumers: Vec<Vec<usize>> = vec![Vec::new(); count];
        for (i, node) in graph.nodes.iter().enumerate() {
            let mut producers: Vec<usize> = node.inputs.values().map(|(p, _)| *p).collect();
            producers.sort();
            producers.dedup();
            waiting[i] = producers.len();
            for p in producers {
                consumers[p].push(i);
            }
        }
        let priority = super::cost::priorities(costs, &consumers);
        let mut schedule = Schedule {
            needed,
            results: (0..count).map(|_| NodeResult::pending()).collect(),
            waiting,
            consumers,
            ready: Vec::new(),
            priority,
        };
        for i in 0..count {
            if schedule.needed[i] && schedule.waiting[i] == 0 {
                schedule.make_ready(i);
            }
        }
        schedule
    }

    /// Puts `node` in the ready list at its place: ascending priority, then descending index,
    /// so the highest priority (the lowest index among equals) pops first.
    fn make_ready(&mut self, node: usize) {
        let key = |i: usize| (self.priority[i], std::cmp::Reverse(i));
        let position = self.ready.partition_point(|&r| {
            let (pr, ir) = key(r);
            let (pn, in_) = key(node);
            pr.total_cmp(&pn).then(ir.cmp(&in_)).is_lt()
        });
        self.ready.insert(position, node);
    }

    /// The digests of a ready node's inputs, from its producers' outputs.
    pub(crate) fn inputs_of(&self, node: &GraphNode) -> BTreeMap<String, Digest> {
        node.inputs
            .iter()
            .map(|(name, (producer, output))| {
                (name.clone(), self.results[*producer].outputs[output])
            })
            .collect()
    }

    /// Records a node's result: a failure skips its dependents, anything else may make its
    /// consumers ready.
    pub(crate) fn finish(&mut self, index: usize, result: NodeResult) {
        let failed = matches!(result.status, NodeStatus::Failed { .. });
        self.results[index] = result;
        if failed {
            self.skip_dependents(index);
        } else {
            self.release(index);
        }
    }

    fn release(&mut self, index: usize) {
        for k in 0..self.consumers[index].len() {
            let c = self.consumers[index][k];
            self.waiting[c] -= 1;
            if self.waiting[c] == 0
                && self.needed[c]
                && matches!(self.results[c].status, NodeStatus::NotRequested)
            {
                self.make_ready(c);
            }
        }
    }

    pub(crate) fn skip_dependents(&mut self, index: usize) {
        let mut stack = self.consumers[index].clone();
        while let Some(c) = stack.pop() {
            if self.needed[c] && matches!(self.results[c].status, NodeStatus::NotRequested) {
                self.results[c].status = NodeStatus::Skipped { because_of: index };
                stack.extend(self.consumers[c].iter().copied());
            }
        }
    }
}

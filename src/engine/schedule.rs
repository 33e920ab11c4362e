//! Which nodes of a graph may run: the results so far, each node's consumers and how many of
//! its producers it still waits for. Shared by the local executor (`execute`) and the Slurm
//! executor (`slurm`).

use super::execute::{NodeResult, NodeStatus};
use super::graph::{Graph, GraphNode};
use crate::store::Digest;
use std::collections::BTreeMap;

/// Which nodes may run: the results so far, each node's consumers and how many of its
/// producers it still waits for, and the ready nodes (the lowest index last, so it pops first).
pub(crate) struct Schedule {
    pub(crate) needed: Vec<bool>,
    pub(crate) results: Vec<NodeResult>,
    pub(crate) waiting: Vec<usize>,
    pub(crate) consumers: Vec<Vec<usize>>,
    pub(crate) ready: Vec<usize>,
}

impl Schedule {
    /// Nothing run yet: the needed nodes without inputs are ready.
    pub(crate) fn new(graph: &Graph, wanted: Option<&[usize]>) -> Self {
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
        let ready: Vec<usize> = (0..count)
            .filter(|&i| needed[i] && waiting[i] == 0)
            .rev()
            .collect();
        Schedule {
            needed,
            results: (0..count).map(|_| NodeResult::pending()).collect(),
            waiting,
            consumers,
            ready,
        }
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
        for &c in &self.consumers[index] {
            self.waiting[c] -= 1;
            if self.waiting[c] == 0
                && self.needed[c]
                && matches!(self.results[c].status, NodeStatus::NotRequested)
            {
                // Keep the graph's order among ready nodes: lowest index runs first.
                let position = self.ready.partition_point(|&r| r > c);
                self.ready.insert(position, c);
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

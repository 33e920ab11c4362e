//! Running a graph: ready nodes in parallel (`--jobs`), cache hits taken from the store (only
//! records whose outputs are all there, at their recorded sizes; see `store::Lookup`), one
//! process per node key at a time across runs (the store's node lock), a failing node stopping
//! only its dependents, everything finished staying cached.

use super::cores::{CorePool, NodeCores};
use super::graph::{Graph, GraphNode};
use super::key::node_key;
use super::op::OpError;
use super::progress::Display;
use super::registry::Registry;
use super::run_context::{Progress, RunContext};
use super::schedule::Schedule;
pub use super::schedule::{NodeResult, NodeStatus};
use crate::store::{Digest, Lookup, NodeRecord, RecordIdentity, Store, StoreError};
use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::Instant;

/// The results of a run, indexed like the graph.
#[derive(Clone, Debug)]
pub struct Execution {
    pub results: Vec<NodeResult>,
    /// Cluster jobs this run submitted (0 for the local executor).
    pub submitted: usize,
    /// A signal ended the run early (the cluster executor cancelled its jobs).
    pub interrupted: bool,
}

impl Execution {
    pub fn count(&self, predicate: impl Fn(&NodeStatus) -> bool) -> usize {
        self.results.iter().filter(|r| predicate(&r.status)).count()
    }
    pub fn executed(&self) -> usize {
        self.count(|s| matches!(s, NodeStatus::Executed { .. }))
    }
    pub fn cached(&self) -> usize {
        self.count(|s| matches!(s, NodeStatus::Cached))
    }
    pub fn failed(&self) -> usize {
        self.count(|s| matches!(s, NodeStatus::Failed { .. }))
    }
    pub fn still_queued(&self) -> usize {
        self.count(|s| matches!(s, NodeStatus::Submitted { .. }))
    }
    pub fn skipped(&self) -> usize {
        self.count(|s| matches!(s, NodeStatus::Skipped { .. }))
    }
}

/// How to run.
pub struct ExecuteOptions<'a> {
    pub jobs: usize,
    pub display: &'a Display,
    /// Re-hash every object a cache hit names (otherwise presence and size are checked).
    pub paranoid: bool,
}

/// Runs the nodes `wanted` needs (all when `None`), in dependency order.
pub fn execute(
    graph: &Graph,
    wanted: Option<&[usize]>,
    registry: &Registry,
    store: &Store,
    options: &ExecuteOptions<'_>,
) -> Execution {
    let costs = super::cost::expected_costs(graph, store);
    let mut schedule = Schedule::new(graph, wanted, &costs);
    let jobs = options.jobs.max(1);
    let threads_per_node = threads_per_node(jobs);
    let cores = CorePool::of_machine();
    let cores = &cores;

    std::thread::scope(|scope| {
        let (sender, receiver) = mpsc::channel::<(usize, NodeResult)>();
        let mut running = 0usize;
        loop {
            while running < jobs {
                let Some(index) = schedule.ready.pop() else {
                    break;
                };
                let node = &graph.nodes[index];
                let inputs = schedule.inputs_of(node);
                let key = node_key(node, &inputs);
                // A cache hit needs no thread.
                if let Some(result) = settled_by_store(store, key, node, &inputs, options) {
                    schedule.finish(index, result);
                    continue;
                }
                running += 1;
                let sender = sender.clone();
                cores.hold(threads_per_node);
                scope.spawn(move || {
                    let result = run_node(
                        node,
                        key,
                        inputs,
                        registry,
                        store,
                        options,
                        NodeCores {
                            threads: threads_per_node,
                            pool: Some(cores),
                        },
                    );
                    cores.release(threads_per_node);
                    let _ = sender.send((index, result));
                });
            }
            if running == 0 {
                break;
            }
            let (index, result) = receiver.recv().expect("a worker is running");
            running -= 1;
            schedule.finish(index, result);
        }
    });
    Execution {
        results: schedule.results,
        submitted: 0,
        interrupted: false,
    }
}

/// The threads one node may use when `jobs` nodes run at once: the machine's cores shared
/// evenly, at least one.
pub fn threads_per_node(jobs: usize) -> usize {
    1.max(std::thread::available_parallelism().map_or(1, |n| n.get()) / jobs.max(1))
}

/// The result of node `key` when the store settles it without running the op: a cache hit,
/// or the error of a store that cannot be read.
pub(crate) fn settled_by_store(
    store: &Store,
    key: Digest,
    node: &GraphNode,
    inputs: &BTreeMap<String, Digest>,
    options: &ExecuteOptions<'_>,
) -> Option<NodeResult> {
    match cached_record(store, &key, node, inputs, options) {
        Ok(Some(record)) => Some(NodeResult::cached(key, record)),
        Ok(None) => None,
        Err(error) => Some(NodeResult::failed(key, error.to_string())),
    }
}

/// The record of `key` if it can serve as a cache hit. One that cannot (unreadable, naming
/// another node, an output missing or resized, or re-hashed differently under `paranoid`) has
/// been moved aside by the store; the node is rebuilt, with a warning.
fn cached_record(
    store: &Store,
    key: &Digest,
    node: &GraphNode,
    inputs: &BTreeMap<String, Digest>,
    options: &ExecuteOptions<'_>,
) -> Result<Option<NodeRecord>, StoreError> {
    match store.lookup_record(key, Some(&record_identity(node, inputs)), options.paranoid)? {
        Lookup::Hit(record) => Ok(Some(*record)),
        Lookup::Miss => Ok(None),
        Lookup::Quarantined { reason } => {
            options.display.warn(&format!(
                "warning: {}: its cached result cannot be used ({reason}); it was moved aside \
                 and the node is rebuilt",
                node.label()
            ));
            Ok(None)
        }
    }
}

/// Computes a node under its store lock (taking the result another run just built, if one
/// did), checks that every declared output was produced and stores its record.
pub(crate) fn run_node(
    node: &GraphNode,
    key: Digest,
    inputs: BTreeMap<String, Digest>,
    registry: &Registry,
    store: &Store,
    options: &ExecuteOptions<'_>,
    cores: NodeCores<'_>,
) -> NodeResult {
    // Another run may be computing this very node: wait for it, then take its result.
    let _lock = match store.lock_node(&key) {
        Ok(lock) => lock,
        Err(error) => return NodeResult::failed(key, error.to_string()),
    };
    if let Some(result) = settled_by_store(store, key, node, &inputs, options) {
        return result;
    }
    let scratch = match store.scratch_dir() {
        Ok(scratch) => scratch,
        Err(error) => return NodeResult::failed(key, error.to_string()),
    };
    let run = run_op(
        node,
        &inputs,
        registry,
        store,
        options,
        cores,
        scratch.path(),
    );
    if let Err(error) = run.outcome {
        return NodeResult::failed(key, failure_message(&error, &run.log));
    }
    if let Some(message) = missing_outputs(node, &run.outputs) {
        return NodeResult::failed(key, message);
    }
    let wall_time_s = run.wall_time_s;
    if let Err(error) = store_record(node, key, inputs, &run, store) {
        return NodeResult::failed(key, error.to_string());
    }
    options.display.line(&format!(
        "    built {} ({})",
        node.label(),
        format_duration(wall_time_s)
    ));
    NodeResult {
        status: NodeStatus::Executed { wall_time_s },
        key: Some(key),
        outputs: run.outputs,
        job: None,
    }
}

/// What an op's run left: its outcome (a panic as an error), the outputs it stored, its log
/// and how long it took.
struct OpRun {
    outcome: Result<(), OpError>,
    outputs: BTreeMap<String, Digest>,
    log: String,
    wall_time_s: f64,
}

/// Runs the node's op in `work_dir`, showing its progress bar meanwhile.
fn run_op(
    node: &GraphNode,
    inputs: &BTreeMap<String, Digest>,
    registry: &Registry,
    store: &Store,
    options: &ExecuteOptions<'_>,
    cores: NodeCores<'_>,
    work_dir: &std::path::Path,
) -> OpRun {
    let op = registry
        .get(node.op)
        .expect("graph nodes come from the registry");
    let bar = options.display.start(node.label(), node.op);
    let started = Instant::now();
    let update = |p: Progress| bar.update(&p);
    let mut context = RunContext::new(
        &node.run_params,
        &node.local,
        node.label(),
        cores.threads,
        store,
        inputs.clone(),
        &node.input_sources,
        work_dir.to_path_buf(),
        &node.outputs,
        &update,
        cores.pool,
    );
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| op.run(&mut context)))
        .unwrap_or_else(|panic| {
            let text = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(OpError::new(format!("the op panicked: {text}")))
        });
    let (outputs, log) = context.finish();
    bar.finish();
    OpRun {
        outcome,
        outputs,
        log,
        wall_time_s: started.elapsed().as_secs_f64(),
    }
}

/// The op's error, followed by the last 20 lines of its log when it wrote one.
fn failure_message(error: &OpError, log: &str) -> String {
    let mut message = error.to_string();
    if !log.is_empty() {
        let tail: Vec<&str> = log.lines().rev().take(20).collect();
        message.push_str("\n\nlast lines of the node's log:\n");
        for line in tail.into_iter().rev() {
            message.push_str("  ");
            message.push_str(line);
            message.push('\n');
        }
    }
    message
}

/// The error naming the declared outputs the op did not produce, if it missed any.
fn missing_outputs(node: &GraphNode, outputs: &BTreeMap<String, Digest>) -> Option<String> {
    let missing: Vec<&str> = node
        .outputs
        .iter()
        .filter(|o| !outputs.contains_key(*o))
        .map(String::as_str)
        .collect();
    (!missing.is_empty()).then(|| {
        format!(
            "the op finished without producing its declared output(s) {}; nothing was cached",
            missing
                .iter()
                .map(|m| format!("`{m}`"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    })
}

/// What the record of `node` with these input digests must say of itself.
pub(crate) fn record_identity<'a>(
    node: &'a GraphNode,
    inputs: &'a BTreeMap<String, Digest>,
) -> RecordIdentity<'a> {
    RecordIdentity {
        op: node.op,
        op_version: node.op_version,
        code_fingerprint: node.fingerprint,
        params: &node.params,
        inputs,
    }
}

/// Stores the run's log and then the node's record, the last thing a node writes.
fn store_record(
    node: &GraphNode,
    key: Digest,
    inputs: BTreeMap<String, Digest>,
    run: &OpRun,
    store: &Store,
) -> Result<(), StoreError> {
    let log_digest = if run.log.is_empty() {
        None
    } else {
        Some(store.put_bytes(run.log.as_bytes())?)
    };
    let record = NodeRecord {
        key,
        op: node.op.to_string(),
        op_version: node.op_version,
        code_fingerprint: node.fingerprint.to_string(),
        params: node.params.clone(),
        inputs,
        outputs: run.outputs.clone(),
        log: log_digest,
        // Filled by the store when it publishes the record.
        output_bytes: BTreeMap::new(),
        determinism: serde_json::to_value(node.determinism).expect("serializes"),
        wall_time_s: run.wall_time_s,
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        platform: format!("{}-{}", std::env::consts::ARCH, std::env::consts::OS),
        mac: None,
    };
    store.put_record(&record)
}

/// `0.42 s`, `12.3 s`, `2 min 05 s`.
pub fn format_duration(seconds: f64) -> String {
    if seconds < 10.0 {
        format!("{seconds:.2} s")
    } else if seconds < 120.0 {
        format!("{seconds:.1} s")
    } else {
        let whole = seconds.round() as u64;
        format!("{} min {:02} s", whole / 60, whole % 60)
    }
}

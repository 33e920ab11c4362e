//! `gra-repro run FILE`: build a table or a recipe and print it.
//!
//! `--json` prints one object: `{"executed": N, "cached": N, "failed": N, "skipped": N,
//! "submitted": N, "queued": N, "table": {…} | null, "nodes": [{"label", "op", "status", "key",
//! "job", "outputs"}]}`; the integer fields are stable for scripts (`submitted`: Slurm jobs this run
//! submitted; `queued`: nodes whose jobs had not ended when a `--detach` run returned; a node's
//! `status` is `cached`, `executed`, `failed`, `skipped`, `submitted` or `not_requested`; `job`
//! the Slurm job id that ran it, or null). A table whose printed output the store cannot give back
//! (damaged, deleted) fails with exit 1; the read moved the object aside, so the next run
//! rebuilds it. `--paranoid` re-hashes every object a cache hit names. `--source-mode` (or
//! `[store] source_mode` of the project file) says how `source` files enter the store; each
//! source node's log (`show`) says how they did.

use super::common::{
    CommandResult, Failure, display, json_text, load, open_store, print_data, store_failure,
};
use super::executor::{Executor, ExecutorArgs, SourceMode, choose};
use super::{Cli, ResolveArgs};
use crate::engine::execute::{ExecuteOptions, Execution, NodeStatus, execute, format_duration};
use crate::engine::plan::remember_labels;
use crate::engine::slurm::{SlurmOptions, execute_slurm};
use crate::engine::target::{Target, TargetKind};
use crate::store::{RunRecord, Store};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

pub fn run(
    cli: &Cli,
    file: &Path,
    resolve: &ResolveArgs,
    executor: &ExecutorArgs,
    json: bool,
    paranoid: bool,
    source_mode: Option<SourceMode>,
) -> CommandResult {
    let registry = crate::ops::registry();
    let executor = choose(file, executor)?;
    let ingest_mode = super::executor::source_mode(file, source_mode)?;
    let target = load(&registry, file, resolve)?;
    let mut store = open_store(cli, Some(file))?;
    store.set_ingest_mode(ingest_mode);
    let display = display(cli, json);
    let started = Instant::now();
    let options = ExecuteOptions {
        jobs: cli.jobs,
        display: &display,
        paranoid,
    };
    let execution = match &executor {
        Executor::Local => execute(&target.graph, None, &registry, &store, &options),
        Executor::Slurm { settings, detach } => execute_slurm(
            &target.graph,
            None,
            &registry,
            &store,
            &options,
            &SlurmOptions {
                settings,
                detach: *detach,
            },
        )
        .map_err(|e| Failure::Failed(format!("error: the Slurm executor: {e}")))?,
    };
    // A run served wholly from the cache only reads; on a read-only store it is not recorded.
    let only_read = execution.executed() == 0 && execution.failed() == 0;
    // The labels and the run record are written while the result is rendered (both only
    // read and write the store's metadata); the result is printed once they are in.
    let (bookkeeping, rendered) = std::thread::scope(|scope| {
        let bookkeeping = scope.spawn(|| {
            remember_labels(&target.graph, &execution.results, &store).and_then(|()| {
                store.record_run(&RunRecord {
                    id: run_id(),
                    target: crate::recipe::sources::display_path(file),
                    keys: execution.results.iter().filter_map(|r| r.key).collect(),
                })
            })
        });
        let rendered = if json {
            json_report(&target, &execution, &store).map(|report| json_text(&report))
        } else {
            render_result(&target, &execution, &store)
        };
        (
            bookkeeping.join().expect("the run's bookkeeping panicked"),
            rendered,
        )
    });
    match bookkeeping {
        Err(error) if only_read && error.is_read_only() => {
            eprintln!("warning: the store is read-only, so this run is not recorded ({error})")
        }
        other => other.map_err(store_failure)?,
    }
    let elapsed = started.elapsed().as_secs_f64();
    let failures = failure_report(&target, &execution);
    print_data(&rendered?);
    if !cli.quiet && !json {
        eprintln!(
            "executed {}, cached {}, failed {}, skipped {} in {}",
            execution.executed(),
            execution.cached(),
            execution.failed(),
            execution.skipped(),
            format_duration(elapsed)
        );
        if matches!(executor, Executor::Slurm { .. }) {
            eprintln!("submitted {} Slurm job(s)", execution.submitted);
        }
        if execution.still_queued() > 0 {
            eprintln!(
                "{} node(s) still queued in Slurm; `gra-repro run {} --executor slurm` collects \
                 them",
                execution.still_queued(),
                crate::recipe::sources::display_path(file)
            );
        }
    }
    if execution.interrupted {
        return Err(Failure::Interrupted(
            "interrupted: the Slurm jobs this run submitted were cancelled".into(),
        ));
    }
    // The process ends after this command: freeing a large graph and its results node by
    // node would only delay the exit (a tenth of a cached 1,000-node run).
    std::mem::forget(target);
    std::mem::forget(execution);
    match failures {
        Some(message) => Err(Failure::Failed(message)),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// A run id for the store's list of recent runs (metadata, never part of an artifact).
fn run_id() -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    format!(
        "{}-{:09}-{}",
        now.as_secs(),
        now.subsec_nanos(),
        std::process::id()
    )
}

fn status_name(status: &NodeStatus) -> &'static str {
    match status {
        NodeStatus::Cached => "cached",
        NodeStatus::Executed { .. } => "executed",
        NodeStatus::Failed { .. } => "failed",
        NodeStatus::Skipped { .. } => "skipped",
        NodeStatus::NotRequested => "not_requested",
        NodeStatus::Submitted { .. } => "submitted",
    }
}

fn failure_report(target: &Target, execution: &Execution) -> Option<String> {
    let mut message = String::new();
    for (index, result) in execution.results.iter().enumerate() {
        if let NodeStatus::Failed { error } = &result.status {
            let label = target.graph.nodes[index].label();
            message.push_str(&format!("error: node `{label}` failed: {error}\n"));
            let dependents: Vec<&str> = execution
                .results
                .iter()
                .enumerate()
                .filter(|(_, r)| r.status == NodeStatus::Skipped { because_of: index })
                .map(|(i, _)| target.graph.nodes[i].label())
                .collect();
            if !dependents.is_empty() {
                message.push_str(&format!(
                    "  not run because of it: {}\n",
                    dependents.join(", ")
                ));
            }
        }
    }
    (!message.is_empty()).then_some(message)
}

/// The text of output `output` of node `index`: `None` when the node produced nothing (it
/// failed, and the failure is reported), an error when the store cannot give back what it
/// recorded (a damaged object is moved aside by the read, so the next run rebuilds it).
fn read_text(
    store: &Store,
    execution: &Execution,
    index: usize,
    output: &str,
) -> Result<Option<String>, Failure> {
    let Some(digest) = execution.results[index].outputs.get(output) else {
        return Ok(None);
    };
    let bytes = store
        .read(digest)
        .map_err(|e| Failure::Failed(format!("error: cannot print the table's `{output}`: {e}")))?;
    String::from_utf8(bytes).map(Some).map_err(|_| {
        Failure::Failed(format!(
            "error: the table's `{output}` (object {digest}) is not UTF-8 text"
        ))
    })
}

/// What `run` prints: the table's Markdown, or each sink's outputs (small JSON ones inline).
fn render_result(target: &Target, execution: &Execution, store: &Store) -> Result<String, Failure> {
    use std::fmt::Write;
    let mut text = String::new();
    match &target.kind {
        TargetKind::Table { report, .. } => {
            if let Some(markdown) = read_text(store, execution, *report, "markdown")? {
                text = markdown;
            }
            // A table drawn as a figure: where its images lie.
            for (name, digest) in &execution.results[*report].outputs {
                if name == "png" || name == "svg" {
                    let path = crate::recipe::sources::display_path(&store.object_path(digest));
                    let _ = writeln!(text, "figure {name}: {path}");
                }
            }
        }
        TargetKind::Recipe { .. } => {
            for index in target.graph.sinks() {
                let node = &target.graph.nodes[index];
                let result = &execution.results[index];
                if result.outputs.is_empty() {
                    continue;
                }
                let _ = writeln!(text, "{}", node.label());
                for (name, digest) in &result.outputs {
                    let path = crate::recipe::sources::display_path(&store.object_path(digest));
                    let _ = writeln!(text, "  {name}: {} {path}", digest.short());
                    if let Some(json) = small_json(store, digest)? {
                        for line in json.lines() {
                            let _ = writeln!(text, "    {line}");
                        }
                    }
                }
            }
        }
    }
    Ok(text)
}

/// The text of an output that is a small JSON document, to show inline; a damaged object is
/// an error (the read moves it aside).
fn small_json(store: &Store, digest: &crate::store::Digest) -> Result<Option<String>, Failure> {
    let small = std::fs::metadata(store.object_path(digest)).is_ok_and(|m| m.len() <= 2048);
    if !small {
        return Ok(None);
    }
    let bytes = store
        .read(digest)
        .map_err(|e| Failure::Failed(format!("error: cannot print output {digest}: {e}")))?;
    let value: Option<serde_json::Value> = serde_json::from_slice(&bytes).ok();
    Ok(value.and_then(|v| serde_json::to_string_pretty(&v).ok()))
}

fn json_report(
    target: &Target,
    execution: &Execution,
    store: &Store,
) -> Result<serde_json::Value, Failure> {
    let table = match &target.kind {
        TargetKind::Table { report, .. } => match read_text(store, execution, *report, "json")? {
            Some(text) => serde_json::from_str(&text).map_err(|e| {
                Failure::Failed(format!(
                    "error: the table's `json` output does not parse: {e}"
                ))
            })?,
            None => serde_json::Value::Null,
        },
        TargetKind::Recipe { .. } => serde_json::Value::Null,
    };
    let nodes: Vec<serde_json::Value> = target
        .graph
        .nodes
        .iter()
        .zip(&execution.results)
        .map(|(node, result)| {
            serde_json::json!({
                "label": node.label(),
                "op": node.op,
                "status": status_name(&result.status),
                "key": result.key.map(|k| k.to_string()),
                "job": result.job,
                "outputs": result.outputs.iter().map(|(k, v)| (k.clone(), serde_json::Value::String(v.to_string()))).collect::<serde_json::Map<_, _>>(),
            })
        })
        .collect();
    Ok(serde_json::json!({
        "executed": execution.executed(),
        "cached": execution.cached(),
        "failed": execution.failed(),
        "skipped": execution.skipped(),
        "submitted": execution.submitted,
        "queued": execution.still_queued(),
        "table": table,
        "nodes": nodes,
    }))
}

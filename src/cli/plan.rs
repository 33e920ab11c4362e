//! `gra-repro plan FILE`: what would run, what is cached, and for each node that must run,
//! why, and for an `exec` node the command it would run (its argv as written, with `{in.…}`,
//! `{out.…}` and `{work}` still to be filled in, shell-quoted) and the resources it asks for
//! (`engine::resources`: what a cluster executor requests, or `local`). `--json`: `{"run": N,
//! "cached": N, "nodes": [{"label", "op", "cached", "key", "reasons", "resources": {"cpus",
//! "mem_gb", "gpus", "time", "local"}}]}`, `time` as Slurm writes it, an `exec` node's entry
//! with its `"argv"` too.

use super::common::{CommandResult, load, open_store, print_json, store_failure};
use super::{Cli, ResolveArgs};
use crate::engine::graph::GraphNode;
use crate::engine::plan::plan as plan_graph;
use crate::engine::resources::Resources;
use std::path::Path;
use std::process::ExitCode;

pub fn plan(cli: &Cli, file: &Path, resolve: &ResolveArgs, json: bool) -> CommandResult {
    let registry = crate::ops::registry();
    let target = load(&registry, file, resolve)?;
    let store = open_store(cli, Some(file))?;
    let entries = plan_graph(&target.graph, &store).map_err(store_failure)?;
    let to_run = entries.iter().filter(|e| !e.cached).count();
    let cached = entries.len() - to_run;
    if json {
        let nodes: Vec<serde_json::Value> = entries
            .iter()
            .map(|e| {
                let node = &target.graph.nodes[e.index];
                let mut entry = serde_json::json!({
                    "label": node.label(),
                    "op": node.op,
                    "cached": e.cached,
                    "key": e.key.map(|k| k.to_string()),
                    "reasons": e.reasons,
                    "resources": {
                        "cpus": node.resources.cpus,
                        "mem_gb": node.resources.mem_gb,
                        "gpus": node.resources.gpus,
                        "time": node.resources.slurm_time(),
                        "local": node.resources.local,
                    },
                });
                if let Some(argv) = exec_argv(node) {
                    entry["argv"] = serde_json::json!(argv);
                }
                entry
            })
            .collect();
        print_json(&serde_json::json!({ "run": to_run, "cached": cached, "nodes": nodes }));
        return Ok(ExitCode::SUCCESS);
    }
    println!("{to_run} to run, {cached} cached");
    for entry in &entries {
        let node = &target.graph.nodes[entry.index];
        if entry.cached {
            println!("  cached  {}  [{}]", node.label(), node.op);
        } else {
            println!("  run     {}  [{}]", node.label(), node.op);
            for reason in &entry.reasons {
                println!("            {reason}");
            }
            if let Some(argv) = exec_argv(node) {
                // A script argument's own lines are indented with the rest; a shell reads
                // them the same.
                println!(
                    "            $ {}",
                    shell_words(&argv).replace('\n', "\n              ")
                );
                println!("            resources: {}", describe(&node.resources));
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `local`, or what a cluster executor requests: `8 cpus, 64 GiB, 1 GPU, 0-12:00:00`.
fn describe(resources: &Resources) -> String {
    if resources.local {
        return "local".to_string();
    }
    let gpus = match resources.gpus {
        0 => String::new(),
        1 => ", 1 GPU".to_string(),
        n => format!(", {n} GPUs"),
    };
    let cpus = if resources.cpus == 1 { "cpu" } else { "cpus" };
    format!(
        "{} {cpus}, {} GiB{gpus}, {}",
        resources.cpus,
        resources.mem_gb,
        resources.slurm_time()
    )
}

/// The argv of an `exec` node, as its recipe wrote it.
fn exec_argv(node: &GraphNode) -> Option<Vec<String>> {
    if node.op != "exec" {
        return None;
    }
    let argv = node.run_params.get("argv")?.as_array()?;
    argv.iter()
        .map(|a| a.as_str().map(str::to_string))
        .collect()
}

/// The words joined as a POSIX shell reads them back: a word of only safe characters as it
/// is, any other in single quotes (a `'` inside written `'\''`).
fn shell_words(words: &[String]) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "_-./:=@%+,{}".contains(c);
    words
        .iter()
        .map(|word| {
            if !word.is_empty() && word.chars().all(safe) {
                word.clone()
            } else {
                format!("'{}'", word.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::shell_words;

    #[test]
    fn words_are_quoted_only_where_a_shell_needs_it() {
        let words: Vec<String> = ["cp", "--", "{in.text}", "a b", "it's", ""]
            .iter()
            .map(|w| w.to_string())
            .collect();
        assert_eq!(shell_words(&words), "cp -- {in.text} 'a b' 'it'\\''s' ''");
    }
}

//! `gra-repro gc`: remove from the store what no table of the project (at any scale), no
//! lock cell and none of the recent runs references.

use super::common::{CommandResult, Failure, open_store, print_json, store_failure};
use super::{Cli, ResolveArgs};
use crate::engine::lock::Lock;
use crate::engine::plan::plan;
use crate::recipe::project::{find_project_root, scale_names};
use std::process::ExitCode;

pub fn gc(cli: &Cli, dry_run: bool, keep_runs: usize, json: bool) -> CommandResult {
    let store = open_store(cli, None)?;
    let mut roots = Vec::new();
    // The project whose tables are the roots: the one holding the store (the default store is
    // its `artifacts/`), else the one of the working folder. Without one, nothing is a root.
    let project = find_project_root(store.root())
        .or_else(|| find_project_root(std::path::Path::new(".")))
        .ok_or_else(|| {
            Failure::Usage(format!(
                "error: no project (a folder with `recipes/scales/`) holds the store at {} \
                 or the working folder, so gc cannot tell what is in use\n\nhint: run gc from \
                 the project whose tables use this store",
                crate::recipe::sources::display_path(store.root())
            ))
        })?;
    {
        let root = project;
        let registry = crate::ops::registry();
        let tables = crate::recipe::project::project_tables(&root);
        for table in &tables {
            for scale in scale_names(&root) {
                let resolve = ResolveArgs {
                    scale: Some(scale),
                    sets: Vec::new(),
                };
                let Ok(target) = super::common::load(&registry, table, &resolve) else {
                    continue;
                };
                let entries = plan(&target.graph, &store).map_err(store_failure)?;
                roots.extend(entries.iter().filter(|e| e.cached).filter_map(|e| e.key));
            }
        }
        if let Ok(Some(lock)) = Lock::read(&root.join("artifacts").join("lock.toml")) {
            for cell in &lock.cell {
                if let Ok(digest) = cell.digest.parse() {
                    roots.push(digest);
                }
            }
        }
    }
    roots.sort();
    roots.dedup();
    let report = store
        .gc(&roots, keep_runs, dry_run)
        .map_err(|e| Failure::Failed(format!("error: {e}")))?;
    if json {
        print_json(&serde_json::to_value(&report).expect("serializes"));
    } else {
        let verb = if dry_run { "would remove" } else { "removed" };
        println!(
            "{verb} {} objects ({} bytes), {} records, {} runs, {} temp entries; kept {} objects and {} records",
            report.objects_removed,
            report.bytes_removed,
            report.records_removed,
            report.runs_removed,
            report.temp_removed,
            report.objects_kept,
            report.records_kept
        );
    }
    Ok(ExitCode::SUCCESS)
}

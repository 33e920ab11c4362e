//! `gra-repro verify FILE…`: rebuild each from an empty scratch store and compare with the
//! store and the lock. `--update-lock` rewrites the lock's cells of these tables.

use super::common::{CommandResult, Failure, display, load, open_store, print_json, store_root};
use super::{Cli, ResolveArgs};
use crate::engine::execute::ExecuteOptions;
use crate::engine::lock::{LOCK_FORMAT, Lock};
use crate::engine::verify::{lock_cells, verify as verify_target};
use crate::recipe::project::find_project_root;
use crate::store::Store;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn verify(
    cli: &Cli,
    files: &[PathBuf],
    resolve: &ResolveArgs,
    update_lock: bool,
    lock_path: Option<&Path>,
    jobs: usize,
    json: bool,
) -> CommandResult {
    let registry = crate::ops::registry();
    let first = files.first().map(PathBuf::as_path);
    let lock_path = lock_path.map(Path::to_path_buf).unwrap_or_else(|| {
        first
            .and_then(find_project_root)
            .unwrap_or_else(|| PathBuf::from("."))
            .join("artifacts")
            .join("lock.toml")
    });
    let lock = Lock::read(&lock_path).map_err(|e| Failure::Usage(format!("error: {e}")))?;
    // Verify at the lock's scale unless told otherwise.
    let mut resolve = resolve.clone();
    if resolve.scale.is_none() {
        resolve.scale = lock.as_ref().map(|l| l.scale.clone());
    }
    let store = open_store(cli, first)?;
    let scratch_root = store_root(cli, first).join(".verify");
    let _ = std::fs::remove_dir_all(&scratch_root);
    let display = display(cli, json);
    let mut new_lock = lock.clone().unwrap_or(Lock {
        format: LOCK_FORMAT,
        scale: resolve.scale.clone().unwrap_or_else(|| "tiny".to_string()),
        cell: Vec::new(),
    });
    if let Some(scale) = &resolve.scale {
        new_lock.scale = scale.clone();
    }
    let mut reports = Vec::new();
    let mut all_ok = true;
    for file in files {
        let target = load(&registry, file, &resolve)?;
        let scratch = Store::open(&scratch_root.join(format!("{}", reports.len())))
            .map_err(|e| Failure::Failed(format!("error: {e}")))?;
        let table_name = crate::recipe::sources::display_path(file);
        let (report, execution) = verify_target(
            &target,
            &registry,
            &store,
            &scratch,
            if update_lock { None } else { lock.as_ref() },
            &table_name,
            &ExecuteOptions {
                jobs,
                display: &display,
                paranoid: false,
            },
        );
        if update_lock && report.failures.is_empty() {
            new_lock.cell.retain(|c| c.table != table_name);
            new_lock
                .cell
                .extend(lock_cells(&target, &execution, &scratch, &table_name));
        }
        all_ok &= report.ok();
        if !json {
            print_report(&table_name, &report, lock.is_some() && !update_lock);
        }
        reports
            .push(serde_json::json!({ "file": table_name, "ok": report.ok(), "report": report }));
    }
    let _ = std::fs::remove_dir_all(&scratch_root);
    if update_lock && all_ok {
        new_lock
            .write(&lock_path)
            .map_err(|e| Failure::Failed(format!("error: {e}")))?;
        if !json {
            println!(
                "wrote {} ({} cells)",
                crate::recipe::sources::display_path(&lock_path),
                new_lock.cell.len()
            );
        }
    }
    if json {
        print_json(&serde_json::json!({ "ok": all_ok, "files": reports }));
    }
    if all_ok {
        Ok(ExitCode::SUCCESS)
    } else {
        Err(Failure::Failed(
            "error: verification failed: the rebuild does not reproduce the artifacts".to_string(),
        ))
    }
}

fn print_report(name: &str, report: &crate::engine::verify::VerifyReport, with_lock: bool) {
    let verdict = if report.ok() { "ok" } else { "FAILED" };
    println!(
        "{name}: {verdict} — rebuilt {} nodes, compared {} with the store ({} not in it)",
        report.rebuilt, report.compared, report.not_in_store
    );
    for failure in &report.failures {
        println!("  failed to rebuild: {failure}");
    }
    if let Some(first) = report.divergences.first() {
        println!("  first divergent node: {}  [{}]", first.node, first.op);
        for output in &first.outputs {
            println!("      {output}");
        }
        if report.divergences.len() > 1 {
            println!(
                "  and {} more divergent nodes after it",
                report.divergences.len() - 1
            );
        }
    }
    if with_lock {
        println!(
            "  lock: {} cells checked, {} differ, {} not pinned",
            report.lock_checked,
            report.lock_mismatches.len(),
            report.lock_missing.len()
        );
        for mismatch in &report.lock_mismatches {
            println!(
                "      {} / {}: locked {} → rebuilt {}",
                mismatch.row, mismatch.column, mismatch.locked, mismatch.rebuilt
            );
        }
    }
}

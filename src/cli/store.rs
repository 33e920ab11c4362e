//! `gra-repro store verify [--repair]`: re-hash every object, check every record and run
//! (`Store::audit`). Exit 0 for a healthy store, 1 when anything is damaged (with `--repair`,
//! after moving it aside so that the next run rebuilds it). `--json` prints the report:
//! `{"objects", "bytes", "records", "runs", "problems": [..], "quarantined", "linked"}`
//! (`linked`: objects that are hard links to files outside the store, `run --source-mode link`).

use super::Cli;
use super::common::{CommandResult, Failure, open_store, print_json, store_failure};
use std::process::ExitCode;

#[derive(Debug, clap::Subcommand)]
pub enum StoreCommand {
    /// Re-hash every object and check every record and run.
    Verify {
        /// Move damaged objects and the records naming them aside (the next run rebuilds).
        #[arg(long)]
        repair: bool,
        #[arg(long)]
        json: bool,
    },
}

pub fn store(cli: &Cli, command: &StoreCommand) -> CommandResult {
    let StoreCommand::Verify { repair, json } = command;
    let store = open_store(cli, None)?;
    let report = store.audit(*repair).map_err(store_failure)?;
    if *json {
        print_json(&serde_json::to_value(&report).expect("the report serializes"));
    } else {
        for problem in &report.problems {
            println!("{problem}");
        }
        println!(
            "checked {} objects ({} bytes{}), {} records, {} runs: {} problems{}",
            report.objects,
            report.bytes,
            if report.linked > 0 {
                format!("; {} hard-linked to files outside the store", report.linked)
            } else {
                String::new()
            },
            report.records,
            report.runs,
            report.problems.len(),
            if *repair {
                format!(
                    ", {} moved aside (the next run rebuilds them)",
                    report.quarantined
                )
            } else {
                String::new()
            }
        );
    }
    if report.problems.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        Err(Failure::Failed(format!(
            "error: the store has {} problems{}",
            report.problems.len(),
            if *repair {
                ""
            } else {
                "\n\nhint: `gra-repro store verify --repair` moves the damage aside; the next run rebuilds it"
            }
        )))
    }
}

//! What the commands share: opening the store, loading a target with its diagnostics, the
//! exit statuses and printing failures.

use super::{Cli, ResolveArgs};
use crate::engine::progress::{Display, ProgressMode};
use crate::engine::registry::Registry;
use crate::engine::target::{Target, TargetKind, TargetOptions, load_target};
use crate::recipe::project::find_project_root;
use crate::recipe::suggestion::did_you_mean;
use crate::store::Store;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit status of bad input.
pub const EXIT_USAGE: u8 = 2;
/// Exit status of a failed node or check.
pub const EXIT_FAILED: u8 = 1;

/// A command that could not do its work.
pub enum Failure {
    /// Bad input: the message is complete (a rendered diagnostic or a plain error).
    Usage(String),
    /// The work ran and something failed.
    Failed(String),
    /// A signal ended the work early (exit 130, as a shell reports SIGINT).
    Interrupted(String),
}

impl Failure {
    pub fn report(self) -> ExitCode {
        match self {
            Failure::Usage(message) => {
                eprint!("{}", with_newline(&message));
                ExitCode::from(EXIT_USAGE)
            }
            Failure::Failed(message) => {
                eprint!("{}", with_newline(&message));
                ExitCode::from(EXIT_FAILED)
            }
            Failure::Interrupted(message) => {
                eprint!("{}", with_newline(&message));
                ExitCode::from(130)
            }
        }
    }
}

fn with_newline(message: &str) -> String {
    if message.ends_with('\n') {
        message.to_string()
    } else {
        format!("{message}\n")
    }
}

pub type CommandResult = Result<ExitCode, Failure>;

/// The store: `--store`/`GRA_REPRO_STORE`, else `artifacts/` of the file's project, else of
/// the working directory.
pub fn open_store(cli: &Cli, near: Option<&Path>) -> Result<Store, Failure> {
    let root = store_root(cli, near);
    Store::open(&root).map_err(|e| Failure::Usage(format!("error: {e}")))
}

pub fn store_root(cli: &Cli, near: Option<&Path>) -> PathBuf {
    if let Some(store) = &cli.store {
        return store.clone();
    }
    let start = near
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    match find_project_root(&start) {
        Some(root) => root.join("artifacts"),
        None => PathBuf::from("artifacts"),
    }
}

/// Loads a target; a diagnostic becomes a usage failure.
pub fn load(registry: &Registry, file: &Path, resolve: &ResolveArgs) -> Result<Target, Failure> {
    let options = TargetOptions {
        scale: resolve.scale.clone(),
        sets: resolve.sets.clone(),
    };
    load_target(registry, file, &options).map_err(|boxed| Failure::Usage(boxed.0.to_string()))
}

pub fn target_options(resolve: &ResolveArgs) -> TargetOptions {
    TargetOptions {
        scale: resolve.scale.clone(),
        sets: resolve.sets.clone(),
    }
}

pub fn display(cli: &Cli, json: bool) -> Display {
    Display::new(if cli.quiet || json {
        ProgressMode::Quiet
    } else {
        ProgressMode::Auto
    })
}

/// Prints a JSON value on stdout.
pub fn print_json(value: &serde_json::Value) {
    println!(
        "{}",
        serde_json::to_string_pretty(value).expect("JSON values serialize")
    );
}

/// A store error as a failure.
pub fn store_failure(error: crate::store::StoreError) -> Failure {
    Failure::Failed(format!("error: {error}"))
}

/// Writes data to stdout; a closed pipe (`… | head`) ends the command quietly instead of
/// panicking.
pub fn print_data(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if out
        .write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .is_err()
    {
        std::process::exit(0);
    }
}

/// A JSON value as `print_json` writes it, for `print_data`.
pub fn json_text(value: &impl serde::Serialize) -> String {
    let mut text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    text.push('\n');
    text
}

/// The node a command names in a loaded file: `NODE` of a recipe, `ROW/COLUMN` (or `ROW` of a
/// one-column table) or `table` of a table; a wrong name is a usage error with a did-you-mean.
pub fn node_index(target: &Target, file: &str, rest: &str) -> Result<usize, Failure> {
    let index = match &target.kind {
        TargetKind::Recipe { nodes, .. } => *nodes.get(rest).ok_or_else(|| {
            Failure::Usage(format!(
                "error: `{file}` has no node `{rest}`; its nodes: {}{}",
                nodes
                    .keys()
                    .map(String::as_str)
                    .collect::<Vec<_>>()
                    .join(", "),
                hint(did_you_mean(rest, nodes.keys().map(String::as_str)))
            ))
        })?,
        TargetKind::Table {
            spec,
            cells,
            report,
        } => {
            if rest == "table" {
                *report
            } else {
                let (row, column) = rest.split_once('/').unwrap_or((rest, ""));
                let r = spec
                    .rows
                    .iter()
                    .position(|x| x.label == row)
                    .ok_or_else(|| {
                        Failure::Usage(format!(
                            "error: `{file}` has no row `{row}`; its rows: {} (and `table`, the table itself){}",
                            spec.rows.iter().map(|x| x.label.as_str()).collect::<Vec<_>>().join(", "),
                            hint(did_you_mean(
                                row,
                                spec.rows.iter().map(|x| x.label.as_str())
                            ))
                        ))
                    })?;
                let c = if column.is_empty() && spec.column_labels.len() == 1 {
                    0
                } else {
                    spec.column_labels.iter().position(|x| x == column).ok_or_else(|| {
                        Failure::Usage(format!(
                            "error: `{file}` has no column `{column}`; write `{file}:ROW/COLUMN`{}",
                            hint(did_you_mean(column, spec.column_labels.iter().map(String::as_str)))
                        ))
                    })?
                };
                match &cells[r][c] {
                    Some((index, _)) => *index,
                    None => {
                        return Err(Failure::Usage(format!(
                            "error: row `{row}` of `{file}` lists column `{column}` as absent: no node fills it"
                        )));
                    }
                }
            }
        }
    };
    Ok(index)
}

/// `\n\nhint: …` for a suggestion, or nothing.
pub fn hint(suggestion: Option<String>) -> String {
    suggestion
        .map(|s| format!("\n\nhint: {s}"))
        .unwrap_or_default()
}

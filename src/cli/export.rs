//! `gra-repro export FILE NODE.OUTPUT --to DIR [--force]`: copies one output of a built node
//! out of the store under its real name (`DIR/episodes/episode-0000.mcap`,
//! `DIR/dataset.gradset`, `DIR/cell.json`: the file kind each op declares for its outputs) and
//! writes `DIR/<name>.provenance.json` beside it. It exports what the store holds and builds
//! nothing: a node that is not built is an error naming the `run` command that builds it.
//! An existing file is never replaced without `--force`.

use super::common::{CommandResult, Failure, hint, load, node_index, open_store, store_failure};
use super::{Cli, ResolveArgs};
use crate::engine::export::{Commit, ExportSource, provenance_document};
use crate::engine::plan::plan;
use crate::recipe::suggestion::did_you_mean;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn export(
    cli: &Cli,
    file: &Path,
    node_output: &str,
    resolve: &ResolveArgs,
    to: &Path,
    force: bool,
) -> CommandResult {
    let file_name = crate::recipe::sources::display_path(file);
    let Some((node_name, output)) = node_output.rsplit_once('.') else {
        return Err(Failure::Usage(format!(
            "error: `{node_output}` names no output: write NODE.OUTPUT, e.g. `teleop.episodes`"
        )));
    };
    let registry = crate::ops::registry();
    let target = load(&registry, file, resolve)?;
    let index = node_index(&target, &file_name, node_name)?;
    let node = &target.graph.nodes[index];
    if !node.outputs.iter().any(|o| o == output) {
        return Err(Failure::Usage(format!(
            "error: node `{node_name}` of `{file_name}` ({}) has no output `{output}`; its outputs: {}{}",
            node.op,
            node.outputs.join(", "),
            hint(did_you_mean(
                output,
                node.outputs.iter().map(String::as_str)
            ))
        )));
    }
    let kind = node.output_files.get(output).ok_or_else(|| {
        Failure::Failed(format!(
            "error: op `{}` declares no file kind for its output `{output}` (a bug: every op \
             declares one in its signature)",
            node.op
        ))
    })?;
    let store = open_store(cli, Some(file))?;
    let entries = plan(&target.graph, &store).map_err(store_failure)?;
    let entry = &entries[index];
    let (Some(key), Some(digest), true) = (entry.key, entry.outputs.get(output), entry.cached)
    else {
        return Err(Failure::Failed(format!(
            "error: node `{node_name}` of `{file_name}` is not built in the store `{}`{}",
            crate::recipe::sources::display_path(store.root()),
            hint(Some(format!(
                "build it first with `gra-repro run {file_name}{}`, then export again",
                resolve_flags(resolve)
            )))
        )));
    };
    let record = store
        .get_record(&key)
        .map_err(store_failure)?
        .ok_or_else(|| Failure::Failed(format!("error: the record of node {key} vanished")))?;

    let name = kind.export_name(output);
    // `--to DIR` is the only folder export writes: a name is one file name, whatever wrote it.
    if let Some(problem) = crate::recipe::names::name_problem(&name) {
        return Err(Failure::Usage(format!(
            "error: output `{output}` of node `{node_name}` would be exported as `{name}`, which \
             {problem}: export writes only inside `{}`",
            to.display()
        )));
    }
    let dest = to.join(&name);
    let provenance_path = to.join(format!("{name}.provenance.json"));
    if !force {
        for path in [&dest, &provenance_path] {
            if std::fs::symlink_metadata(path).is_ok() {
                return Err(Failure::Usage(format!(
                    "error: `{}` already exists{}",
                    path.display(),
                    hint(Some(
                        "pass --force to replace it, or export into another folder".into()
                    ))
                )));
            }
        }
    }
    if std::fs::metadata(to).is_ok_and(|m| !m.is_dir()) {
        return Err(Failure::Usage(format!(
            "error: `--to {}` is a file: export writes into a folder{}",
            to.display(),
            hint(Some(format!(
                "give a folder (e.g. `--to {}.d`), or a path that does not exist yet",
                to.display()
            )))
        )));
    }
    std::fs::create_dir_all(to).map_err(|e| {
        Failure::Usage(format!(
            "error: cannot create the folder `{}`: it {}",
            to.display(),
            crate::user_files::io_reason(&e)
        ))
    })?;
    let source = ExportSource {
        recipe: &file_name,
        node: node_name,
        output,
    };
    let commit = project_commit(file);
    let document = provenance_document(&source, node, kind, digest, &record, commit.as_ref());
    store.export(digest, &dest, force).map_err(store_failure)?;
    write_provenance(&provenance_path, &document)?;
    super::common::print_data(&format!(
        "{}\n{}\n",
        dest.display(),
        provenance_path.display()
    ));
    Ok(ExitCode::SUCCESS)
}

/// ` --scale S --set A=B …` as the user typed them, for the hint's `run` command.
fn resolve_flags(resolve: &ResolveArgs) -> String {
    let mut flags = String::new();
    if let Some(scale) = &resolve.scale {
        flags.push_str(&format!(" --scale {scale}"));
    }
    for set in &resolve.sets {
        flags.push_str(&format!(" --set {set}"));
    }
    flags
}

/// The commit of the git checkout holding `file`, and whether its tracked files are modified;
/// `None` outside a checkout or without git.
fn project_commit(file: &Path) -> Option<Commit> {
    let dir: PathBuf = file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let git = |args: &[&str]| {
        let out = std::process::Command::new("git")
            .arg("-C")
            .arg(&dir)
            .args(args)
            .stderr(std::process::Stdio::null())
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    let id = git(&["rev-parse", "HEAD"])?;
    let modified = !git(&["status", "--porcelain", "--untracked-files=no"])?.is_empty();
    Some(Commit { id, modified })
}

/// The provenance file, written whole or not at all (temporary sibling, then rename).
fn write_provenance(path: &Path, document: &serde_json::Value) -> Result<(), Failure> {
    let mut text = serde_json::to_string_pretty(document).expect("JSON values serialize");
    text.push('\n');
    let staging = path.with_extension(format!("json.export-{}", std::process::id()));
    std::fs::write(&staging, text)
        .and_then(|()| std::fs::rename(&staging, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&staging);
            Failure::Failed(format!("error: cannot write `{}`: {e}", path.display()))
        })
}

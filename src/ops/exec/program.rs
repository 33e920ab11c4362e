//! How `exec` runs its program: the work folder with the inputs materialised read-only, the
//! command with its cleared environment, its confinement (the supervisor of `ops::supervisor`,
//! the Landlock rules of `ops::sandbox`), the expansion of `{in.NAME}`, `{out.NAME}` and
//! `{work}` in argv, and the declared outputs stored.

use super::DEFAULT_PATH;
use super::params::{ExecParams, SandboxMode};
use super::wait::wait_with_timeout;
use crate::engine::op::OpError;
use crate::engine::run_context::RunContext;
use crate::ops::{sandbox, supervisor};
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Runs the node's program and stores its outputs; a failing exit, with a hint where the
/// sandbox may have refused it, fails the node.
pub(super) fn run(params: &ExecParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
    let folders = work_folders(params, context)?;
    let argv: Vec<String> = params
        .argv
        .iter()
        .map(|arg| expand(arg, &folders.inputs, &folders.outputs, &folders.work))
        .collect::<Result<_, _>>()?;
    let mut command = program_command(params, context, &argv, &folders)?;
    confine(params, context, &folders.work, &mut command)?;
    context.log(format!("$ {}", argv.join(" ")));
    let child = command.spawn().map_err(|e| {
        OpError::new(format!("cannot start `{}`: {e}", argv[0]))
            .with_hint("argv[0] must be a program on PATH or a path to one")
    })?;
    // The supervisor leads its own process group (the program has its own session).
    let _tracked = i32::try_from(child.id())
        .ok()
        .map(crate::engine::process_groups::register);
    let output = wait_with_timeout(child, params.timeout_s)?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !stdout.is_empty() {
        context.log(format!("--- stdout\n{stdout}"));
    }
    if !stderr.is_empty() {
        context.log(format!("--- stderr\n{stderr}"));
    }
    if !output.status.success() {
        let mut error = OpError::new(format!("`{}` exited with {}", argv[0], output.status));
        if params.sandbox == SandboxMode::Landlock
            && (stderr.contains("Permission denied") || stdout.contains("Permission denied"))
        {
            error = error.with_hint(
                "it ran in the exec sandbox, which lets a program write only its work \
                 folder and read the system's folders, its inputs, its `tool` and the \
                 node's `read` paths: a `Permission denied` is the sandbox refusing \
                 anything else",
            );
        }
        return Err(error);
    }
    store_outputs(context, &folders.outputs)
}

/// The node's private folder: the inputs materialised under `inputs/`, the outputs' paths
/// under `outputs/` (their parent folders made), and `run/`, where the program starts.
struct WorkFolders<'p> {
    work: PathBuf,
    inputs: BTreeMap<String, PathBuf>,
    outputs: BTreeMap<&'p String, PathBuf>,
    run: PathBuf,
}

/// Makes the work folder's layout and materialises the inputs read-only in it.
fn work_folders<'p>(
    params: &'p ExecParams,
    context: &mut RunContext<'_>,
) -> Result<WorkFolders<'p>, OpError> {
    let work = context.work_dir().to_path_buf();
    let inputs_dir = work.join("inputs");
    let outputs_dir = work.join("outputs");
    let run_dir = work.join("run");
    for dir in [&inputs_dir, &outputs_dir, &run_dir] {
        std::fs::create_dir_all(dir)?;
    }
    let mut input_paths = BTreeMap::new();
    let names: Vec<String> = context.input_names().map(str::to_string).collect();
    for name in names {
        let dest = inputs_dir.join(&name);
        context.materialize_input(&name, &dest)?;
        input_paths.insert(name, dest);
    }
    let output_paths: BTreeMap<&String, PathBuf> = params
        .outputs
        .iter()
        .map(|(name, path)| (name, outputs_dir.join(path)))
        .collect();
    for path in output_paths.values() {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
    }
    Ok(WorkFolders {
        work,
        inputs: input_paths,
        outputs: output_paths,
        run: run_dir,
    })
}

/// The program's command: started in `run/` with a cleared environment (the default PATH,
/// the allowed variables passed through, the `env` values, `TMPDIR` in the work folder),
/// stdin closed, stdout and stderr piped, leading its own process group.
fn program_command(
    params: &ExecParams,
    context: &RunContext<'_>,
    argv: &[String],
    folders: &WorkFolders<'_>,
) -> Result<Command, OpError> {
    let mut command = Command::new(&argv[0]);
    command
        .args(&argv[1..])
        .current_dir(&folders.run)
        .env_clear()
        .env("PATH", DEFAULT_PATH)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        // The supervisor's own process group, out of the terminal's foreground group (a Ctrl-C
        // reaches gra-repro, whose handler ends the programs).
        .process_group(0);
    if let Some(allowed) = context.local["env_allowed"].as_object() {
        for (name, value) in allowed {
            command.env(name, value.as_str().unwrap_or_default());
        }
    }
    for (name, value) in &params.env {
        command.env(name, value);
    }
    let tmp = folders.work.join("tmp");
    std::fs::create_dir_all(&tmp)?;
    command.env("TMPDIR", &tmp);
    Ok(command)
}

/// Makes the program run under its supervisor in its own session (`ops::supervisor`) and,
/// unless `sandbox = "none"`, in the Landlock sandbox of `work` (its rules built here, before
/// the fork); makes gra-repro non-dumpable first.
fn confine(
    params: &ExecParams,
    context: &mut RunContext<'_>,
    work: &Path,
    command: &mut Command,
) -> Result<(), OpError> {
    protect_caller();
    let mut ruleset = None;
    if params.sandbox == SandboxMode::Landlock {
        let read: Vec<PathBuf> = context.local["read_paths"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|p| p.as_str().map(PathBuf::from))
            .collect();
        let built = sandbox::ruleset(work, &read, params.network).map_err(|e| {
            OpError::new(format!(
                "cannot enforce the exec sandbox on this kernel: {e}"
            ))
            .with_hint(
                "the sandbox needs Landlock (ABI 3, Linux 6.2 or later, enabled in the \
                     kernel's LSM list); to run this program with your full rights, set \
                     `sandbox = \"none\"` on the node",
            )
        })?;
        ruleset = Some(built);
        context.log(format!(
            "sandbox: {}",
            sandbox::describe(sandbox::kernel_abi(), params.network)
        ));
    }
    // SAFETY: getpid(2) only.
    let parent = unsafe { libc::getpid() };
    // SAFETY: the closure runs between fork and exec and makes only system calls:
    // `supervisor::split` forks the program and supervises it (never returning in the
    // supervisor), and in the program the two of `sandbox::enforce`, whose rules were built
    // (and allocated) before the fork.
    unsafe {
        command.pre_exec(move || {
            supervisor::split(parent)?;
            match ruleset.take() {
                Some(ruleset) => sandbox::enforce(ruleset),
                None => Ok(()),
            }
        });
    }
    Ok(())
}

/// Makes gra-repro non-dumpable (once): its `/proc/PID/environ`, memory and descriptors are
/// then unreadable to processes of the same user (`proc(5)`, `PR_SET_DUMPABLE`), programs
/// run with `sandbox = "none"` included. (In the sandbox, Landlock denies them whatever the
/// user, root included.) The supervisors, forked from gra-repro, inherit it.
fn protect_caller() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: prctl(PR_SET_DUMPABLE, 0) changes a flag of this process only.
        unsafe {
            libc::prctl(libc::PR_SET_DUMPABLE, 0);
        }
    });
}

/// Stores each declared output the program left (a folder or a file); one left as a
/// symbolic link fails the node.
fn store_outputs(
    context: &mut RunContext<'_>,
    outputs: &BTreeMap<&String, PathBuf>,
) -> Result<(), OpError> {
    for (name, path) in outputs {
        if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
            return Err(OpError::new(format!(
                "output `{name}` ({}) is a symbolic link; an output must be the file or \
                 folder itself",
                path.display()
            )));
        }
        if path.is_dir() {
            context.put_output_dir(name, path)?;
        } else if path.is_file() {
            context.put_output_file(name, path)?;
        }
    }
    Ok(())
}

fn expand(
    arg: &str,
    inputs: &BTreeMap<String, PathBuf>,
    outputs: &BTreeMap<&String, PathBuf>,
    work: &Path,
) -> Result<String, OpError> {
    let mut out = String::new();
    let mut rest = arg;
    while let Some(start) = rest.find('{') {
        out.push_str(&rest[..start]);
        let Some(end) = rest[start..].find('}') else {
            out.push_str(&rest[start..]);
            return Ok(out);
        };
        let name = &rest[start + 1..start + end];
        let replacement = if name == "work" {
            Some(work.to_path_buf())
        } else if let Some(input) = name.strip_prefix("in.") {
            Some(inputs.get(input).cloned().ok_or_else(|| {
                OpError::new(format!(
                    "argv refers to `{{in.{input}}}`, but no input `{input}` is connected"
                ))
            })?)
        } else if let Some(output) = name.strip_prefix("out.") {
            Some(
                outputs
                    .iter()
                    .find(|(n, _)| n.as_str() == output)
                    .map(|(_, p)| p.clone())
                    .ok_or_else(|| {
                        OpError::new(format!("argv refers to `{{out.{output}}}`, but no output `{output}` is declared"))
                    })?,
            )
        } else {
            None
        };
        match replacement {
            Some(path) => out.push_str(&path.to_string_lossy()),
            None => out.push_str(&rest[start..start + end + 1]),
        }
        rest = &rest[start + end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

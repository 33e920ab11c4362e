//! `exec`: runs a local program from an argv array, never through a shell.
//!
//! Inputs are materialised read-only under `inputs/NAME` of a private folder; the program runs
//! there with a cleared environment (plus the `env` values and the `env_allow` names passed
//! through) and must leave each declared output at its path under `outputs/`. The argv, the
//! `env` values, the allowed names with the digests of their values (records are readable by
//! anyone who can read the store, so the values themselves are not kept), the sandbox mode,
//! `network`, and the digest of a declared `tool` file or container `image` enter the key. A
//! program that exits 0 but leaves a declared output missing, or leaves a symbolic link as an
//! output, fails the node, and nothing is cached.
//!
//! The program runs in the Landlock sandbox of `ops::sandbox` (writes only below its work
//! folder, no terminal, no TCP or abstract UNIX socket unless `network = true`, no signal to
//! a process outside it; `sandbox = "none"` opts out), with `TMPDIR` in its work folder and
//! stdin from `/dev/null`. Whatever the sandbox, it runs in its own session (no controlling
//! terminal: it can neither open `/dev/tty` nor push keystrokes into the user's terminal)
//! under the supervisor of `ops::supervisor`, which ends every process the program started
//! when the program exits, at `timeout_s`, on SIGINT or SIGTERM to gra-repro
//! (`engine::process_groups`) and when gra-repro dies, even by SIGKILL; so a background job
//! can neither outlive it nor hold its pipes open. gra-repro makes itself non-dumpable before
//! the first program starts, so that no program can read its `/proc/PID/environ` (the
//! caller's secrets) or memory. The log keeps the last `LOG_TAIL_BYTES` of stdout and of
//! stderr.
//!
//! In argv, `{in.NAME}` is the path of input NAME, `{out.NAME}` the path an output must be
//! written to, `{work}` the private folder.

use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The bytes of each of stdout and stderr kept in the node's log: the tail.
pub const LOG_TAIL_BYTES: usize = 1 << 20;

/// The PATH a program sees unless `PATH` is in `env_allow`.
pub const DEFAULT_PATH: &str = "/usr/local/bin:/usr/bin:/bin";

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExecParams {
    /// The program and its arguments.
    pub argv: Vec<String>,
    /// Output name → path under `outputs/` where the program writes it (file or folder).
    pub outputs: BTreeMap<String, String>,
    /// Environment values set for the program.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Names of variables passed through from the caller's environment; their values enter
    /// the key.
    #[serde(default)]
    pub env_allow: Vec<String>,
    /// A file (the program itself, a script, a model) whose content digest enters the key;
    /// relative to the recipe.
    #[serde(default)]
    pub tool: Option<String>,
    /// A container image digest (`sha256:…`) the program runs in, recorded in the key.
    #[serde(default)]
    pub image: Option<String>,
    /// Seconds before the program is killed (default: no limit).
    #[serde(default)]
    pub timeout_s: Option<f64>,
    /// `bitwise` (default) or metric-stable tolerances `{ abs = …, rel = … }`.
    #[serde(default)]
    pub tolerance: Option<Tolerance>,
    /// `"landlock"` (default): the program may write only its work folder and read the
    /// system's folders, its inputs, its `tool` and `read` (see `ops::sandbox`); `"none"` runs
    /// it with the user's full rights (the opt-out where Landlock is missing).
    #[serde(default)]
    pub sandbox: SandboxMode,
    /// Files or folders the program may also read in the sandbox (a virtual environment, a
    /// model cache), relative to the recipe.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub read: Vec<String>,
    /// Whether the sandboxed program may use the network: TCP, UDP and UNIX sockets outside
    /// its work folder (default `false`: Landlock refuses them where the kernel can, ABI 4 and
    /// later). Enters the key. Without the sandbox (`sandbox = "none"`) nothing is refused.
    #[serde(default)]
    pub network: bool,
}

/// Whether an exec program runs in the Landlock sandbox.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SandboxMode {
    #[default]
    Landlock,
    None,
}

/// Tolerances of a metric-stable program.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    pub abs: f64,
    pub rel: f64,
}

pub struct Exec;

/// The fingerprint of every exec node: fixed (see [`Exec::fingerprint`]).
pub const EXEC_FINGERPRINT: &str = "exec: keyed by argv, inputs, environment and VERSION";

impl TypedOp for Exec {
    type Params = ExecParams;
    const NAME: &'static str = "exec";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "runs a local program (argv, no shell) with inputs read-only and declared outputs";

    /// Not gra-repro's code: an exec node's outputs are its program's, so its key is the
    /// argv, the inputs, the environment's digests and [`Self::VERSION`] (the meaning of
    /// those parameters), and an edit to this file or the sandbox moves no exec key.
    fn fingerprint() -> &'static str {
        EXEC_FINGERPRINT
    }

    /// One core and 2 GiB; on a cluster the wall time covers `timeout_s` and a minute to
    /// store the outputs.
    fn resources(params: &ExecParams) -> Resources {
        let mut resources = Resources::default();
        if let Some(limit) = params.timeout_s {
            resources.time_s = (limit.ceil() as u64).saturating_add(60);
        }
        resources
    }

    fn signature(params: &ExecParams) -> Signature {
        let mut signature = Signature {
            any_inputs: true,
            ..Signature::new(&[], &[])
        };
        for (output, path) in &params.outputs {
            signature.outputs.push(output.clone());
            // Exported under the name the program wrote it as (`result.json`).
            let name = std::path::Path::new(path)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| output.clone());
            signature = signature.named(output, name);
        }
        signature
    }

    fn determinism(params: &ExecParams) -> Determinism {
        match params.tolerance {
            Some(t) => Determinism::MetricStable {
                abs: t.abs,
                rel: t.rel,
            },
            None => Determinism::Bitwise,
        }
    }

    fn check(
        params: &ExecParams,
        context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.argv.is_empty() {
            return Err(ParamsError::at("argv", "`argv` is empty").with_hint(
                "give the program and its arguments, e.g. argv = [\"python3\", \"train.py\"]",
            ));
        }
        if params.outputs.is_empty() {
            return Err(ParamsError::at(
                "outputs",
                "an `exec` node must declare at least one output",
            )
            .with_hint("e.g. outputs = { result = \"result.json\" }, written to {out.result}"));
        }
        for (name, path) in &params.outputs {
            if let Some(problem) = crate::recipe::names::name_problem(name) {
                return Err(ParamsError::at_path(
                    &["outputs", name],
                    format!("the output name `{name}` {problem}: an output name is one file name"),
                )
                .with_hint(
                    "the name is what `export` writes the output as when its path has no file \
                     name; e.g. outputs = { result = \"result.json\" }",
                ));
            }
            let relative = Path::new(path);
            if path.is_empty()
                || relative.is_absolute()
                || relative
                    .components()
                    .any(|c| matches!(c, std::path::Component::ParentDir))
            {
                return Err(ParamsError::at(
                    "outputs",
                    format!(
                        "output `{name}` has path `{path}`, which is not a relative path inside the work folder"
                    ),
                ));
            }
        }
        let mut allowed = BTreeMap::new();
        for name in &params.env_allow {
            if let Ok(value) = std::env::var(name) {
                allowed.insert(name.clone(), value);
            }
        }
        let tool_digest = match &params.tool {
            None => None,
            Some(tool) => {
                let base = context.field_dirs.get("tool").cloned().unwrap_or_default();
                let path = base.join(tool);
                let digest = crate::store::hash_file(&path).map_err(|e| {
                    ParamsError::at("tool", format!("cannot read the tool `{tool}`: {e}"))
                })?;
                Some(digest.to_string())
            }
        };
        let read_base = context.field_dirs.get("read").cloned().unwrap_or_default();
        let mut read_paths = Vec::new();
        for read in &params.read {
            let path = std::path::absolute(read_base.join(read))
                .map_err(|e| ParamsError::at("read", format!("`{read}`: {e}")))?;
            read_paths.push(path.to_string_lossy().to_string());
        }
        if let Some(tool) = &params.tool {
            let base = context.field_dirs.get("tool").cloned().unwrap_or_default();
            if let Ok(path) = std::path::absolute(base.join(tool)) {
                read_paths.push(path.to_string_lossy().to_string());
            }
        }
        Ok(serde_json::json!({
            "env_allowed": allowed,
            "tool_digest": tool_digest,
            "read_paths": read_paths,
        }))
    }

    fn key_params(params: &ExecParams, local: &serde_json::Value) -> serde_json::Value {
        let mut key = serde_json::to_value(params).expect("serializes");
        // The passed-through values enter the key as digests: records are world-readable.
        let digests: serde_json::Map<String, serde_json::Value> = local["env_allowed"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(name, value)| {
                let value = value.as_str().unwrap_or_default();
                let digest = crate::store::hash_bytes(value.as_bytes()).to_string();
                (name.clone(), serde_json::Value::String(digest))
            })
            .collect();
        key["env_allow"] = serde_json::Value::Object(digests);
        key["tool"] = local["tool_digest"].clone();
        key
    }

    fn run(params: &ExecParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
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
        let built = super::sandbox::ruleset(work, &read, params.network).map_err(|e| {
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
            super::sandbox::describe(super::sandbox::kernel_abi(), params.network)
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
            super::supervisor::split(parent)?;
            match ruleset.take() {
                Some(ruleset) => super::sandbox::enforce(ruleset),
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

/// Reads a pipe to its end, keeping only the last `LOG_TAIL_BYTES`; returns the kept bytes and
/// how many were dropped before them.
fn read_tail(mut pipe: impl std::io::Read) -> (Vec<u8>, u64) {
    let mut kept = Vec::new();
    let mut dropped = 0u64;
    let mut chunk = vec![0u8; 64 << 10];
    loop {
        match pipe.read(&mut chunk) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                kept.extend_from_slice(&chunk[..n]);
                if kept.len() > 2 * LOG_TAIL_BYTES {
                    let cut = kept.len() - LOG_TAIL_BYTES;
                    kept.drain(..cut);
                    dropped += cut as u64;
                }
            }
        }
    }
    if kept.len() > LOG_TAIL_BYTES {
        let cut = kept.len() - LOG_TAIL_BYTES;
        kept.drain(..cut);
        dropped += cut as u64;
    }
    (kept, dropped)
}

/// Ends the program's whole tree: SIGTERM to its supervisor, which kills every descendant
/// and then exits.
fn end_tree(child: &std::process::Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) of one process; no memory is involved.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
}

fn wait_with_timeout(
    mut child: std::process::Child,
    timeout_s: Option<f64>,
) -> Result<std::process::Output, OpError> {
    let stdout = child.stdout.take().expect("piped");
    let stderr = child.stderr.take().expect("piped");
    let out_reader = std::thread::spawn(move || read_tail(stdout));
    let err_reader = std::thread::spawn(move || read_tail(stderr));
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if let Some(limit) = timeout_s
            && started.elapsed().as_secs_f64() > limit
        {
            end_tree(&child);
            let _ = child.wait();
            let _ = (out_reader.join(), err_reader.join());
            return Err(OpError::new(format!(
                "the program ran past its timeout of {limit} s (it and every process it \
                 started were killed)"
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    // What the program left running (a background job holding the pipes open) ended with it:
    // the supervisor exits only once the program's whole tree is gone.
    let with_note = |(mut kept, dropped): (Vec<u8>, u64)| {
        if dropped > 0 {
            let mut note = format!("[… {dropped} earlier bytes not kept]\n").into_bytes();
            note.append(&mut kept);
            kept = note;
        }
        kept
    };
    Ok(std::process::Output {
        status,
        stdout: with_note(out_reader.join().unwrap_or_default()),
        stderr: with_note(err_reader.join().unwrap_or_default()),
    })
}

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

mod params;
mod program;
mod wait;

pub use params::{ExecParams, SandboxMode, Tolerance};

use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use params::{check_argv_and_outputs, key_of, local_facts};

/// The bytes of each of stdout and stderr kept in the node's log: the tail.
pub const LOG_TAIL_BYTES: usize = 1 << 20;

/// The PATH a program sees unless `PATH` is in `env_allow`.
pub const DEFAULT_PATH: &str = "/usr/local/bin:/usr/bin:/bin";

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
        check_argv_and_outputs(params)?;
        local_facts(params, context)
    }

    fn key_params(params: &ExecParams, local: &serde_json::Value) -> serde_json::Value {
        key_of(params, local)
    }

    fn run(params: &ExecParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        program::run(params, context)
    }
}

//! The parameters of `exec`, their plan-time checks and what of them enters the key.

use crate::engine::op::{ParamsError, PrepareContext};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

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

/// `argv` and the declared outputs: a program, at least one output, each named by one file
/// name and written to a relative path inside the work folder.
pub(super) fn check_argv_and_outputs(params: &ExecParams) -> Result<(), ParamsError> {
    if params.argv.is_empty() {
        return Err(ParamsError::at("argv", "`argv` is empty").with_hint(
            "give the program and its arguments, e.g. argv = [\"python3\", \"train.py\"]",
        ));
    }
    if params.outputs.is_empty() {
        return Err(
            ParamsError::at("outputs", "an `exec` node must declare at least one output")
                .with_hint("e.g. outputs = { result = \"result.json\" }, written to {out.result}"),
        );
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
    Ok(())
}

/// The node's run data outside the key: the allowed variables' values, the `tool`'s digest
/// and the absolute paths the sandbox lets the program read.
pub(super) fn local_facts(
    params: &ExecParams,
    context: &PrepareContext,
) -> Result<serde_json::Value, ParamsError> {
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

/// The key parameters: the parameters with the passed-through values as digests and the
/// `tool` as its content digest.
pub(super) fn key_of(params: &ExecParams, local: &serde_json::Value) -> serde_json::Value {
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

//! The one interface between the engine and every op: a name, a version, typed parameters,
//! named inputs and outputs, a determinism class and `run`.
//!
//! Ops are written against [`TypedOp`] (a `Params` struct with serde and schemars); the engine
//! sees them as `dyn` [`Op`] through a blanket adapter.

pub use super::op_error::OpError;
use super::paths::{lexically_normal, user_path};
use super::resources::Resources;
use super::run_context::RunContext;
use crate::recipe::value::PathStep;
use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// How reproducible an op's outputs are.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "class", rename_all = "snake_case")]
pub enum Determinism {
    /// The same inputs give the same bytes.
    Bitwise,
    /// Floating-point work whose bytes may differ across CPU kernels: numbers in JSON outputs
    /// agree within `|a − b| ≤ abs + rel·|b|`; binary outputs are not compared.
    MetricStable { abs: f64, rel: f64 },
}

/// What an output is on disk, so that `export` can give it its real name (store objects have
/// none): every output of every op declares one (a test holds every op of the project to it).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", content = "name", rename_all = "snake_case")]
pub enum OutputFile {
    /// One file, exported as `<output>.<extension>` (`dataset.gradset`, `cell.json`).
    Extension(&'static str),
    /// A folder whose files carry their own names (`episode-0000.mcap`, `model.safetensors`),
    /// exported as the folder `<output>/`.
    Tree,
    /// A file or folder named by the node's parameters (a `source`'s file, an `exec`
    /// program's declared path), exported under that name.
    Named(String),
}

impl OutputFile {
    /// The name the output is exported under.
    pub fn export_name(&self, output: &str) -> String {
        match self {
            OutputFile::Extension(extension) => format!("{output}.{extension}"),
            OutputFile::Tree => output.to_string(),
            OutputFile::Named(name) => name.clone(),
        }
    }
}

/// The inputs and outputs a node of an op has, given its parameters.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Signature {
    /// Inputs that must be connected.
    pub required: Vec<String>,
    /// Inputs that may be connected.
    pub optional: Vec<String>,
    /// Whether any other input name is accepted too (e.g. `exec`, `report.table`).
    pub any_inputs: bool,
    /// The outputs the node produces.
    pub outputs: Vec<String>,
    /// What each output is on disk.
    pub files: BTreeMap<String, OutputFile>,
}

impl Signature {
    /// Required inputs and outputs from static names.
    pub fn new(required: &[&str], outputs: &[&str]) -> Self {
        Self {
            required: required.iter().map(|s| s.to_string()).collect(),
            optional: Vec::new(),
            any_inputs: false,
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            files: BTreeMap::new(),
        }
    }

    /// Declares outputs that are single files, with their extensions (no dot).
    pub fn files(mut self, files: &[(&str, &'static str)]) -> Self {
        for (output, extension) in files {
            self.files
                .insert(output.to_string(), OutputFile::Extension(extension));
        }
        self
    }

    /// Declares outputs that are folders of named files.
    pub fn trees(mut self, trees: &[&str]) -> Self {
        for output in trees {
            self.files.insert(output.to_string(), OutputFile::Tree);
        }
        self
    }

    /// Declares an output named by the parameters.
    pub fn named(mut self, output: &str, name: impl Into<String>) -> Self {
        self.files
            .insert(output.to_string(), OutputFile::Named(name.into()));
        self
    }

    /// The outputs that declare no file kind (an op's mistake, held by a test).
    pub fn undeclared_files(&self) -> Vec<&str> {
        self.outputs
            .iter()
            .filter(|o| !self.files.contains_key(*o))
            .map(String::as_str)
            .collect()
    }

    pub fn with_optional(mut self, optional: &[&str]) -> Self {
        self.optional = optional.iter().map(|s| s.to_string()).collect();
        self
    }

    pub fn accepts(&self, input: &str) -> bool {
        self.any_inputs
            || self.required.iter().any(|r| r == input)
            || self.optional.iter().any(|o| o == input)
    }
}

/// Where each parameter field was written, for ops that read files relative to a recipe.
#[derive(Clone, Debug, Default)]
pub struct PrepareContext {
    /// Top-level field → the folder of the file that wrote it.
    pub field_dirs: BTreeMap<String, PathBuf>,
}

/// A node as the engine needs it after checking its parameters.
#[derive(Clone, Debug)]
pub struct Prepared {
    pub signature: Signature,
    /// The parameters that enter the key (typed, defaults filled in).
    pub key_params: serde_json::Value,
    /// The typed parameters (defaults filled in), as the op's `run` reads them.
    pub run_params: serde_json::Value,
    /// Data the run needs that must not enter the key, e.g. a source's absolute path.
    pub local: serde_json::Value,
    pub determinism: Determinism,
    /// How many items (episodes, demos) an output will hold, where the parameters say.
    pub output_items: BTreeMap<String, usize>,
    /// What the node asks of the machine that runs it, before the recipe's overrides.
    pub resources: Resources,
}

/// A parameter problem, placed at a path inside the node's fields.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamsError {
    pub path: Vec<PathStep>,
    pub message: String,
    pub hint: Option<String>,
}

impl ParamsError {
    pub fn at(field: &str, message: impl Into<String>) -> Self {
        Self {
            path: vec![PathStep::Key(field.to_string())],
            message: message.into(),
            hint: None,
        }
    }

    /// A problem at a nested field, e.g. `["train", "steps"]`.
    pub fn at_path(fields: &[&str], message: impl Into<String>) -> Self {
        Self {
            path: fields
                .iter()
                .map(|f| PathStep::Key(f.to_string()))
                .collect(),
            message: message.into(),
            hint: None,
        }
    }

    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }
}

/// What a node knows at plan time of the node that feeds one of its inputs, for checks that
/// span nodes (an episode count against the recording's, a joint vector against the URDF).
#[derive(Clone, Copy, Debug)]
pub struct Producer<'a> {
    pub op: &'static str,
    /// The node's label, for messages.
    pub label: &'a str,
    /// How many items (episodes, demos) the output this input takes will hold, if its op says.
    pub items: Option<usize>,
    /// Its run data outside the key (a `source`'s absolute path).
    pub local: &'a serde_json::Value,
}

impl Producer<'_> {
    /// A `source` node's file or folder as the user names it (see [`user_path`]).
    pub fn source_path(&self) -> Option<std::path::PathBuf> {
        let path = self.local["path"]
            .as_str()
            .filter(|_| self.op == "source")?;
        Some(user_path(&lexically_normal(std::path::Path::new(path))))
    }
}

/// The engine's view of an op.
pub trait Op: Send + Sync + 'static {
    fn name(&self) -> &'static str;
    fn version(&self) -> u32;
    /// One line for `gra-repro ops`.
    fn summary(&self) -> &'static str;
    /// The fingerprint of the op's code (see `build.rs`).
    fn fingerprint(&self) -> &'static str;
    fn params_schema(&self) -> schemars::Schema;
    /// Checks the parameters and says what the node looks like.
    fn prepare(
        &self,
        params: &serde_json::Value,
        context: &PrepareContext,
    ) -> Result<Prepared, ParamsError>;
    /// Checks against the nodes that feed this one, once they are known (plan time).
    fn check_inputs(
        &self,
        run_params: &serde_json::Value,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError>;
    fn run(&self, context: &mut RunContext<'_>) -> Result<(), OpError>;
}

/// An op written with typed parameters.
pub trait TypedOp: Send + Sync + 'static {
    type Params: DeserializeOwned + Serialize + JsonSchema;
    const NAME: &'static str;
    const VERSION: u32;
    const SUMMARY: &'static str;
    /// `code_fingerprint!()` in the op's file.
    fn fingerprint() -> &'static str;
    fn signature(params: &Self::Params) -> Signature;
    fn determinism(_params: &Self::Params) -> Determinism {
        Determinism::Bitwise
    }
    /// Extra checks beyond the types, and data for the run that stays out of the key.
    fn check(
        _params: &Self::Params,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        Ok(serde_json::Value::Null)
    }
    /// The parameters that enter the key; all of them by default.
    fn key_params(params: &Self::Params, _local: &serde_json::Value) -> serde_json::Value {
        serde_json::to_value(params).expect("parameters serialize")
    }
    /// How many items (episodes, demos) each output will hold, where the parameters fix it:
    /// what consumers check their own counts against at plan time.
    fn output_items(_params: &Self::Params) -> BTreeMap<String, usize> {
        BTreeMap::new()
    }
    /// What a node of this op asks of the machine that runs it (cores, memory, GPUs, time,
    /// whether it runs in the coordinating process); a recipe overrides it per node. Never
    /// part of a key.
    fn resources(_params: &Self::Params) -> Resources {
        Resources::default()
    }
    /// Whether [`TypedOp::check_inputs`] checks anything (the others skip re-reading their
    /// parameters at plan time).
    const CHECKS_INPUTS: bool = false;
    /// Checks that span nodes, at plan time, given the producer of each connected input (so
    /// that `n_real` above the recorded episodes fails `plan`, not a run an hour in).
    fn check_inputs(
        _params: &Self::Params,
        _inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        Ok(())
    }
    fn run(params: &Self::Params, context: &mut RunContext<'_>) -> Result<(), OpError>;
}

/// Adapts a [`TypedOp`] to [`Op`].
pub struct Typed<T>(pub std::marker::PhantomData<T>);

impl<T: TypedOp> Typed<T> {
    pub fn boxed() -> Box<dyn Op> {
        Box::new(Typed::<T>(std::marker::PhantomData))
    }
}

impl<T: TypedOp> Op for Typed<T> {
    fn name(&self) -> &'static str {
        T::NAME
    }
    fn version(&self) -> u32 {
        T::VERSION
    }
    fn summary(&self) -> &'static str {
        T::SUMMARY
    }
    fn fingerprint(&self) -> &'static str {
        T::fingerprint()
    }
    fn params_schema(&self) -> schemars::Schema {
        schemars::schema_for!(T::Params)
    }
    fn prepare(
        &self,
        params: &serde_json::Value,
        context: &PrepareContext,
    ) -> Result<Prepared, ParamsError> {
        let typed: T::Params =
            serde_path_to_error::deserialize(params.clone()).map_err(|e| ParamsError {
                path: crate::recipe::value::path_steps(e.path()),
                message: e.inner().to_string(),
                hint: None,
            })?;
        let local = T::check(&typed, context)?;
        Ok(Prepared {
            signature: T::signature(&typed),
            key_params: T::key_params(&typed, &local),
            run_params: serde_json::to_value(&typed).expect("parameters serialize"),
            local,
            determinism: T::determinism(&typed),
            output_items: T::output_items(&typed),
            resources: T::resources(&typed),
        })
    }
    fn check_inputs(
        &self,
        run_params: &serde_json::Value,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        if !T::CHECKS_INPUTS {
            return Ok(());
        }
        let typed: T::Params =
            serde_json::from_value(run_params.clone()).map_err(|e| ParamsError {
                path: Vec::new(),
                message: format!("the checked parameters no longer parse: {e}"),
                hint: None,
            })?;
        T::check_inputs(&typed, inputs)
    }
    fn run(&self, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let typed: T::Params = serde_json::from_value(context.params.clone())
            .map_err(|e| OpError::new(format!("parameters no longer parse: {e}")))?;
        T::run(&typed, context)
    }
}

/// The fingerprint of the op defined in the calling file.
#[macro_export]
macro_rules! code_fingerprint {
    () => {
        $crate::engine::fingerprint::of(file!())
    };
}

//! `source`: a file or folder brought into the store by its content. The key holds the
//! content digest, never the path or modification time, so moving a URDF changes nothing and
//! editing one byte of it rebuilds what depends on it.
//!
//! A source is closed: its digest covers everything a consumer may read through it. A folder
//! with a symbolic link inside is refused (the store's tree walk), and so is a rosbag2 folder
//! whose `metadata.yaml` lists a file outside it (`episode::rosbag2_folder`), both at plan time;
//! an empty `path` (which would name the recipe's own folder) is refused too.

use crate::engine::op::{OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::recipe::compose::missing_file_hint;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SourceParams {
    /// A file or folder, relative to the recipe file that writes it.
    pub path: String,
}

pub struct Source;

impl TypedOp for Source {
    type Params = SourceParams;
    const NAME: &'static str = "source";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "a file or folder imported by content digest (output `out`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &SourceParams) -> Resources {
        Resources::local()
    }

    fn signature(params: &SourceParams) -> Signature {
        // Exported under the file's or folder's own name (`fr3.urdf`).
        let name = std::path::Path::new(&params.path)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".to_string());
        Signature::new(&[], &["out"]).named("out", name)
    }

    fn check(
        params: &SourceParams,
        context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.path.trim().is_empty() {
            return Err(ParamsError::at("path", "`path` is empty")
                .with_hint("name the file or folder, relative to the recipe file that writes it"));
        }
        let base = context.field_dirs.get("path").cloned().unwrap_or_default();
        let path: PathBuf = base.join(&params.path);
        let metadata = std::fs::metadata(&path).map_err(|error| {
            let mut e = ParamsError::at("path", format!("cannot read `{}`: {error}", params.path));
            e.hint = missing_file_hint(&path)
                .or_else(|| Some("paths are relative to the recipe file that writes them".into()));
            e
        })?;
        let (kind, digest) = if metadata.is_dir() {
            ("dir", crate::store::hash_dir(&path))
        } else if metadata.is_file() {
            ("file", crate::store::hash_file(&path))
        } else {
            return Err(ParamsError::at(
                "path",
                format!(
                    "`{}` is neither a regular file nor a folder (a device, a pipe or a socket)",
                    params.path
                ),
            ));
        };
        let digest = digest.map_err(|e| ParamsError::at("path", e.to_string()))?;
        if kind == "dir" {
            crate::episode::recording::rosbag2_folder::outside_reference(&path)
                .map_err(|e| ParamsError::at("path", e.to_string()))?;
        }
        Ok(serde_json::json!({
            "path": std::path::absolute(&path).unwrap_or(path).to_string_lossy(),
            "kind": kind,
            "digest": digest.to_string(),
        }))
    }

    fn key_params(_params: &SourceParams, local: &serde_json::Value) -> serde_json::Value {
        serde_json::json!({ "kind": local["kind"], "digest": local["digest"] })
    }

    fn run(_params: &SourceParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let path = PathBuf::from(context.local["path"].as_str().unwrap_or_default());
        let expected = context.local["digest"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let digest = if context.local["kind"] == "dir" {
            context.put_output_dir("out", &path)?
        } else {
            context.put_output_file("out", &path)?
        };
        if digest.to_string() != expected {
            return Err(OpError::new(format!(
                "`{}` changed while the run was starting",
                path.display()
            ))
            .with_hint("run again once the file is no longer being written"));
        }
        Ok(())
    }
}

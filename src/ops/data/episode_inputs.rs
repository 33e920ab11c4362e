//! What every op that reads recordings shares (`data.real_dataset`, `data.lerobot_export`,
//! `data.rlds_export`): the optional inputs `mapping` (a reader mapping file, checked at plan
//! time when a `source` node feeds it) and `robot` (the URDF for joint names and FK), the
//! node's `task` and `instruction` over the mapping's, the one reader with progress counts
//! (episodes, frames), and a read error that names the user's files with the fix.

use crate::artifact_formats::FormatError;
use crate::artifact_formats::episode_tree::{episode_files, read_recordings_with};
use crate::artifact_formats::sources::robot_from_bytes;
use crate::engine::op::{OpError, ParamsError, Producer};
use crate::engine::run_context::RunContext;
use crate::episode::{Episode, EpisodeMapping, ReadOptions, ReadSetup};
use crate::robot::Robot;
use std::collections::BTreeMap;
use std::path::Path;

/// The plan-time checks of an op that reads the recordings of input `episodes`: `n_real` (at
/// least 1, and at most the recorded episodes when a `source` feeds them), the robot of a
/// `source` node, and a mapping file (see [`check_source_mapping`]).
pub fn check_episode_inputs(
    n_real: Option<usize>,
    inputs: &BTreeMap<String, Producer<'_>>,
) -> Result<(), ParamsError> {
    if n_real == Some(0) {
        return Err(
            ParamsError::at("n_real", "must be at least 1").with_hint("use null for every episode")
        );
    }
    crate::ops::plan_checks::at_most_recorded(n_real, "n_real", "episodes", inputs)?;
    if let Some(robot) = crate::ops::plan_checks::source_robot("robot", inputs) {
        robot?;
    }
    check_source_mapping(inputs)
}

/// The mapping of input `mapping` when a `source` node feeds it from a file, parsed at plan
/// time so a bad mapping fails `plan` at the node.
pub fn check_source_mapping(inputs: &BTreeMap<String, Producer<'_>>) -> Result<(), ParamsError> {
    let Some(producer) = inputs.get("mapping") else {
        return Ok(());
    };
    if producer.op != "source" || producer.local["kind"] != "file" {
        return Ok(());
    }
    let Some(path) = producer.local["path"].as_str() else {
        return Ok(());
    };
    let shown = producer.source_path().unwrap_or_else(|| path.into());
    let text = std::fs::read_to_string(path).map_err(|e| ParamsError {
        path: Vec::new(),
        message: format!("input `mapping` (`{}`): {e}", shown.display()),
        hint: None,
    })?;
    EpisodeMapping::from_toml(&text, &shown)
        .map(|_| ())
        .map_err(|e| {
            let (message, hint) = match e.split_once("\n\nhint: ") {
                Some((m, h)) => (m.to_string(), Some(h.to_string())),
                None => (e, None),
            };
            ParamsError {
                path: Vec::new(),
                message: format!("input `mapping`: {message}"),
                hint,
            }
        })
}

/// The inputs `mapping` and `robot`, with the node's `task` and `instruction` over the
/// mapping's (without a mapping file, over gra-repro's layout for `camera`).
pub fn recording_inputs(
    context: &RunContext<'_>,
    camera: &str,
    task: Option<&String>,
    instruction: Option<&String>,
) -> Result<(Option<EpisodeMapping>, Option<Robot>), OpError> {
    let mut mapping = match context.has_input("mapping") {
        true => {
            let name = context
                .input_source_path("mapping")
                .map_or("mapping".to_string(), |p| p.display().to_string());
            let text = String::from_utf8(context.input_bytes("mapping")?)
                .map_err(|_| OpError::new(format!("`{name}`: is not UTF-8 text")))?;
            Some(EpisodeMapping::from_toml(&text, Path::new(&name)).map_err(OpError::new)?)
        }
        false => None,
    };
    if mapping.is_none() && (task.is_some() || instruction.is_some()) {
        mapping = Some(EpisodeMapping::gra_layout(camera));
    }
    if let Some(mapping) = &mut mapping {
        if task.is_some() {
            mapping.episode.task = task.cloned();
        }
        if instruction.is_some() {
            mapping.episode.instruction = instruction.cloned();
        }
    }
    let robot = match context.has_input("robot") {
        true => Some(robot_from_bytes(&context.input_bytes("robot")?, "robot")?.1),
        false => None,
    };
    Ok((mapping, robot))
}

/// Reads the input `episodes` (the first `n_real`) through the one reader, counting episodes
/// and frames in the node's progress; errors name the user's files.
pub fn read_input_episodes(
    context: &mut RunContext<'_>,
    read: &ReadOptions,
    setup: &ReadSetup<'_>,
    n_real: Option<usize>,
) -> Result<Vec<Episode>, OpError> {
    let dir = context.work_dir().join("episodes");
    context.materialize_input("episodes", &dir)?;
    let user_path = context.input_source_path("episodes");
    let total = episode_files(&dir).map_or(0, |f| n_real.unwrap_or(f.len()).min(f.len()));
    let mut frames = 0;
    context.progress(0, total as u64, "episodes read");
    let mut on_read = |done: usize, episode_frames: usize| {
        frames += episode_frames;
        context.progress(
            done as u64,
            total as u64,
            format!("episodes read ({frames} frames)"),
        );
    };
    read_recordings_with(&dir, read, setup, n_real, &mut on_read)
        .map_err(|e| read_error(e, &dir, user_path.as_deref(), read))
}

/// A read error naming the user's files (a `source` node's folder) or the input, with the
/// hint that fits where the episodes come from.
fn read_error(
    error: FormatError,
    dir: &Path,
    user_path: Option<&Path>,
    read: &ReadOptions,
) -> OpError {
    let too_few = error.detail.contains("were asked for");
    // A folder error that carries its own fix (subfolders holding the recordings) keeps it.
    let (mut error, own_hint) = match error.detail.split_once("\n\nhint: ") {
        Some((detail, hint)) => {
            let hint = hint.to_string();
            (FormatError::new(&error.path, detail), Some(hint))
        }
        None => (error, None),
    };
    match user_path {
        Some(user) => {
            error = error.within(dir, &user.display().to_string());
            let hint = if let Some(hint) = own_hint {
                hint
            } else if too_few {
                "lower `n_real`, or add recordings to the folder".to_string()
            } else {
                format!(
                    "check the recordings with `gra-repro episode check {} --mapping \
                     <MAPPING> --robot <URDF> --camera <CAMERA>{}`, which reports the same \
                     problems, one line per recording",
                    user.display(),
                    if read.control_hz != 10.0 {
                        format!(" --control-hz {}", read.control_hz)
                    } else {
                        String::new()
                    }
                )
            };
            OpError::new(error.to_string()).with_hint(hint)
        }
        None => {
            let error = OpError::new(error.within(dir, "episodes").to_string());
            if let Some(hint) = own_hint {
                error.with_hint(hint)
            } else if too_few {
                error.with_hint("record more episodes in the teleop node, or lower `n_real`")
            } else {
                error
            }
        }
    }
}

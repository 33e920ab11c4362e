//! `data.syn_dataset`: generated videos (a video tree) and the waypoints the geometric path
//! derived from their SOURCE demos (a waypoint tree, matched by id) → the synthetic training
//! dataset (`docs/formats.md` §3). Optional `pseudo_actions` (an action tree: IDM labels or
//! retargeted deltas, for the DreamGen- and MimicDreamer-style baselines) are chunked and
//! normalized, with the real data's statistics when `stats` is connected.
//!
//! One clock: every video and waypoint path must run at `control_hz` (the paper's 10 Hz by
//! default), since y^s counts K frames and y^r K control steps; another rate is an error
//! naming the video and the fix. `waypoint_source = "rendered"` (a mechanism variant beyond
//! the paper) takes y^s from the TCP each generated frame shows (`shown_tcp_m`, projected
//! through input `camera`) instead of the derived path; input `waypoints` is then not used.

use crate::artifact_formats::action_tree::read_action_tree;
use crate::artifact_formats::sources::camera_from_bytes;
use crate::artifact_formats::video_tree::{VideoMeta, read_video_tree};
use crate::artifact_formats::waypoint_tree::read_waypoint_tree;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::{ActionStats, SynDatasetParams, SynVideo, build_syn_dataset};
use crate::geometry::{CONTROL_HZ, ImagePath, on_control_clock, project_path};
use nalgebra::Point3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Where the synthetic waypoint targets y^s come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WaypointSource {
    /// The paper's: the EE path `geometry.derive_waypoints` replayed from the source human
    /// video (input `waypoints`).
    #[default]
    Derived,
    /// Beyond the paper: the TCP the generated frame itself shows (the video tree's
    /// `shown_tcp_m`, projected through input `camera`), i.e. labels exactly on the content.
    Rendered,
}

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Rows: model input size, horizon K, chunking of pseudo-actions, normalization (keys
    /// `image_width`, `image_height`, `horizon`, `chunk`, `normalization`).
    #[serde(flatten)]
    pub rows: SynDatasetParams,
    /// The control clock, Hz (default 10, the paper's; recipes pass `paper.control_hz`): the
    /// rate every video and waypoint path must have, so that K frames of y^s span the time of
    /// K control steps of y^r.
    #[serde(default = "default_control_hz")]
    pub control_hz: f64,
    /// `derived` (default, the paper's) or `rendered` (y^s from the frames' own TCP).
    #[serde(default)]
    pub waypoint_source: WaypointSource,
}

fn default_control_hz() -> f64 {
    CONTROL_HZ
}

pub struct SynDataset;

/// The error for a video or path of `id` at `rate_hz` off the control clock.
fn off_clock(what: &str, id: &str, rate_hz: f64, params: &Params) -> OpError {
    let k = params.rows.horizon;
    OpError::new(format!(
        "{what} `{id}` runs at {rate_hz} frames per second, not at the control clock \
         (`control_hz` = {} Hz): its y^s would span {k} frames of {:.3} s where y^r spans {k} \
         control steps of {:.3} s",
        params.control_hz,
        1.0 / rate_hz,
        1.0 / params.control_hz
    ))
    .with_hint(
        "make the source demos at the control rate (`world.human_demos` with `fps = \
         \"${paper.control_hz}\"`, or resample imported videos and their hand tracks to it); \
         set `control_hz` only if the robot is really commanded at another rate",
    )
}

/// The EE path of one video: the derived path of the same id, or the frames' own TCP.
fn video_path(
    meta: &VideoMeta,
    frames: usize,
    waypoints: &mut BTreeMap<String, crate::artifact_formats::waypoint_tree::WaypointRecord>,
    camera: Option<&crate::camera::Camera>,
    params: &Params,
) -> Result<ImagePath, OpError> {
    if let Some(camera) = camera {
        let shown: Vec<Point3<f64>> = meta.shown_tcp_m.iter().map(|p| Point3::from(*p)).collect();
        return Ok(project_path(&shown, camera));
    }
    let record = waypoints.remove(&meta.id).ok_or_else(|| {
        OpError::new(format!(
            "video `{}` has no waypoint record of the same id",
            meta.id
        ))
        .with_hint("connect the waypoints derived from the demos the videos were generated from")
    })?;
    if !on_control_clock(record.fps, params.control_hz) {
        return Err(off_clock("waypoint path", &meta.id, record.fps, params));
    }
    if record.ee_normalized.len() != frames {
        return Err(OpError::new(format!(
            "video `{}` has {frames} frames but its waypoint record {}",
            meta.id,
            record.ee_normalized.len()
        )));
    }
    Ok(record.ee_normalized)
}

impl TypedOp for SynDataset {
    type Params = Params;
    const NAME: &'static str = "data.syn_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "generated videos + derived waypoints (+ pseudo-actions) → training dataset (`dataset`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(params: &Params) -> Signature {
        let inputs: &[&str] = match params.waypoint_source {
            WaypointSource::Derived => &["videos", "waypoints"],
            WaypointSource::Rendered => &["videos", "camera"],
        };
        Signature::new(inputs, &["dataset"])
            .files(&[("dataset", "gradset")])
            .with_optional(&["pseudo_actions", "stats"])
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if !(params.control_hz.is_finite() && (1.0..=1000.0).contains(&params.control_hz)) {
            return Err(ParamsError::at("control_hz", "must be in [1, 1000] Hz"));
        }
        // The clock this dataset's rows are on, for `data.pseudo_label`'s plan-time check.
        Ok(serde_json::json!({ "control_hz": params.control_hz }))
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let work = context.work_dir().to_path_buf();
        context.materialize_input("videos", &work.join("videos"))?;
        let videos = read_video_tree(&work.join("videos"))
            .map_err(|e| e.within(&work.join("videos"), "videos"))?;
        let camera = match params.waypoint_source {
            WaypointSource::Rendered => Some(camera_from_bytes(
                &context.input_bytes("camera")?,
                "camera",
            )?),
            WaypointSource::Derived => None,
        };
        let mut waypoints = BTreeMap::new();
        if params.waypoint_source == WaypointSource::Derived {
            context.materialize_input("waypoints", &work.join("waypoints"))?;
            waypoints = read_waypoint_tree(&work.join("waypoints"))
                .map_err(|e| e.within(&work.join("waypoints"), "waypoints"))?
                .into_iter()
                .map(|r| (r.id.clone(), r))
                .collect();
        }
        let mut actions: Option<BTreeMap<String, Vec<[f64; 7]>>> = None;
        if context.has_input("pseudo_actions") {
            context.materialize_input("pseudo_actions", &work.join("actions"))?;
            let records = read_action_tree(&work.join("actions"))
                .map_err(|e| e.within(&work.join("actions"), "pseudo_actions"))?;
            actions = Some(records.into_iter().map(|r| (r.id, r.actions)).collect());
        }
        let stats = if context.has_input("stats") {
            let text = String::from_utf8_lossy(&context.input_bytes("stats")?).into_owned();
            Some(ActionStats::from_json(&text)?)
        } else {
            None
        };
        let mut syn = Vec::with_capacity(videos.len());
        for (meta, frames) in videos {
            if !on_control_clock(meta.fps, params.control_hz) {
                return Err(off_clock("video", &meta.id, meta.fps, params));
            }
            let ee_normalized =
                video_path(&meta, frames.len(), &mut waypoints, camera.as_ref(), params)?;
            let pseudo_actions = match &mut actions {
                Some(map) => Some(map.remove(&meta.id).ok_or_else(|| {
                    OpError::new(format!(
                        "video `{}` has no pseudo-actions of the same id",
                        meta.id
                    ))
                    .with_hint(
                        "connect the actions derived from the demos the videos were generated from",
                    )
                })?),
                None => None,
            };
            syn.push(SynVideo {
                video_id: meta.id,
                instruction: meta.instruction,
                frames,
                ee_normalized,
                pseudo_actions,
            });
        }
        let dataset = build_syn_dataset(&syn, &params.rows, stats.as_ref())?;
        context.log(format!("{} rows from {} videos", dataset.len(), syn.len()));
        context.put_output_written("dataset", |mut sink| dataset.write_to(&mut sink))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rows_keys_sit_beside_the_clock_and_typos_are_refused() {
        let params: Params =
            toml::from_str("image_width = 8\nhorizon = 4\ncontrol_hz = 10.0").unwrap();
        assert_eq!((params.rows.image_width, params.rows.horizon), (8, 4));
        assert_eq!(
            params.rows.image_height,
            SynDatasetParams::default().image_height
        );
        assert_eq!(params.waypoint_source, WaypointSource::Derived);
        let rendered: Params = toml::from_str("waypoint_source = \"rendered\"").unwrap();
        assert_eq!(rendered.waypoint_source, WaypointSource::Rendered);
        assert_eq!(rendered.control_hz, 10.0);
        for typo in ["image_widht = 8", "control_rate = 10.0"] {
            let error = toml::from_str::<Params>(typo).unwrap_err().to_string();
            assert!(error.contains("unknown field"), "{typo}: {error}");
        }
    }
}

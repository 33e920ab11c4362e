//! `data.syn_dataset`: generated videos (a video tree) and the waypoints the geometric path
//! derived from their SOURCE demos (a waypoint tree, matched by id) → the synthetic training
//! dataset (`docs/formats.md` §3). Optional `pseudo_actions` (an action tree: IDM labels or
//! retargeted deltas, for the DreamGen- and MimicDreamer-style baselines) are chunked and
//! normalized, with the real data's statistics when `stats` is connected.

use crate::artifact_formats::action_tree::read_action_tree;
use crate::artifact_formats::video_tree::read_video_tree;
use crate::artifact_formats::waypoint_tree::read_waypoint_tree;
use crate::engine::op::{OpError, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::{ActionStats, SynDatasetParams, SynVideo, build_syn_dataset};
use std::collections::BTreeMap;

pub struct SynDataset;

impl TypedOp for SynDataset {
    type Params = SynDatasetParams;
    const NAME: &'static str = "data.syn_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "generated videos + derived waypoints (+ pseudo-actions) → training dataset (`dataset`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &SynDatasetParams) -> Signature {
        Signature::new(&["videos", "waypoints"], &["dataset"])
            .files(&[("dataset", "gradset")])
            .with_optional(&["pseudo_actions", "stats"])
    }

    fn run(params: &SynDatasetParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let work = context.work_dir().to_path_buf();
        context.materialize_input("videos", &work.join("videos"))?;
        context.materialize_input("waypoints", &work.join("waypoints"))?;
        let videos = read_video_tree(&work.join("videos"))
            .map_err(|e| e.within(&work.join("videos"), "videos"))?;
        let mut waypoints: BTreeMap<String, _> = read_waypoint_tree(&work.join("waypoints"))
            .map_err(|e| e.within(&work.join("waypoints"), "waypoints"))?
            .into_iter()
            .map(|r| (r.id.clone(), r))
            .collect();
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
            let missing = |what: &str| {
                OpError::new(format!("video `{}` has no {what} of the same id", meta.id))
                    .with_hint("connect the waypoints/actions derived from the demos the videos were generated from")
            };
            let record = waypoints
                .remove(&meta.id)
                .ok_or_else(|| missing("waypoint record"))?;
            if record.ee_normalized.len() != frames.len() {
                return Err(OpError::new(format!(
                    "video `{}` has {} frames but its waypoint record {}",
                    meta.id,
                    frames.len(),
                    record.ee_normalized.len()
                )));
            }
            let pseudo_actions = match &mut actions {
                Some(map) => Some(
                    map.remove(&meta.id)
                        .ok_or_else(|| missing("pseudo-actions"))?,
                ),
                None => None,
            };
            syn.push(SynVideo {
                video_id: meta.id,
                instruction: meta.instruction,
                frames,
                ee_normalized: record.ee_normalized,
                pseudo_actions,
            });
        }
        let dataset = build_syn_dataset(&syn, params, stats.as_ref())?;
        context.log(format!("{} rows from {} videos", dataset.len(), syn.len()));
        context.put_output_bytes("dataset", &dataset.to_bytes())?;
        Ok(())
    }
}

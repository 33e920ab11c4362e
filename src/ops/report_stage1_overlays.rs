//! `report.stage1_overlays`: Fig. B2 for one task: the Stage 1 model's h_2D waypoints on
//! held-out generated frames against their geometric ground truth (red truth, blue
//! prediction), `episodes` held-out episodes (rows, the first by id) × `steps` equi-spaced
//! frames of each (columns). Inputs: `model` (a Stage 1 model), `dataset` (the held-out
//! synthetic dataset) and `videos` (the held-out generated videos, drawn on at their native
//! resolution). Outputs `png` (the contact sheet) and `panels` (which episode and frame each
//! panel shows, with its truth and prediction, canonical JSON).

use crate::artifact_formats::video_tree::read_video_tree;
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{read_dataset, read_model};
use crate::policy::row_image;
use crate::report::overlay_sheet::{OverlayPanel, equispaced, overlay_sheet};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stage1OverlaysParams {
    /// Held-out episodes shown, one per row. Default 3 (Fig. B2).
    #[serde(default = "default_episodes")]
    pub episodes: usize,
    /// Equi-spaced frames per episode, one per column. Default 5 (Fig. B2).
    #[serde(default = "default_steps")]
    pub steps: usize,
    /// Whole-number enlargement of each frame before drawing. Default 4.
    #[serde(default = "default_enlarge")]
    pub enlarge: u32,
}

fn default_episodes() -> usize {
    3
}
fn default_steps() -> usize {
    5
}
fn default_enlarge() -> u32 {
    4
}

pub struct Stage1Overlays;

/// Pairs of a flat [u1, v1, u2, v2, …].
fn points(flat: &[f32]) -> Vec<[f64; 2]> {
    flat.chunks_exact(2)
        .map(|p| [f64::from(p[0]), f64::from(p[1])])
        .collect()
}

impl TypedOp for Stage1Overlays {
    type Params = Stage1OverlaysParams;
    const NAME: &'static str = "report.stage1_overlays";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "Fig. B2: held-out episodes × time steps, waypoints truth red / prediction blue (PNG)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &Stage1OverlaysParams) -> Resources {
        Resources::local()
    }

    fn signature(_params: &Stage1OverlaysParams) -> Signature {
        Signature::new(&["model", "dataset", "videos"], &["png", "panels"])
            .files(&[("png", "png"), ("panels", "json")])
    }

    fn determinism(_params: &Stage1OverlaysParams) -> Determinism {
        // Inference drawn as pixels: bitwise on one machine; across CPUs a prediction may move
        // by float noise (the `panels` numbers are compared within 1e-3), and so a dot by a pixel.
        Determinism::MetricStable {
            abs: 1e-3,
            rel: 1e-3,
        }
    }

    fn check(
        params: &Stage1OverlaysParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        for (name, value) in [("episodes", params.episodes), ("steps", params.steps)] {
            if value == 0 {
                return Err(ParamsError::at(name, "must be at least 1"));
            }
        }
        if !(1..=16).contains(&params.enlarge) {
            return Err(ParamsError::at("enlarge", "must be between 1 and 16"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Stage1OverlaysParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (model, _) = read_model(ctx, "model")?;
        let data = read_dataset(ctx, "dataset")?;
        if model.config().aux_output_dim != 2 * data.info.horizon {
            return Err(OpError::new(format!(
                "input `model`: h_2D predicts {} values, the dataset's K = {} waypoints need {}",
                model.config().aux_output_dim,
                data.info.horizon,
                2 * data.info.horizon
            ))
            .with_hint("connect a Stage 1 model trained with aux_target = \"waypoints\""));
        }
        let work = ctx.work_dir().join("videos");
        ctx.materialize_input("videos", &work)?;
        let videos = read_video_tree(&work).map_err(|e| e.within(&work, "videos"))?;
        let (w, h) = (
            model.config().image_width_px,
            model.config().image_height_px,
        );
        let mut panels = Vec::new();
        let mut shown = Vec::new();
        let episode_count = data.info.episode_ids.len().min(params.episodes);
        for (episode, id) in data.info.episode_ids.iter().enumerate().take(episode_count) {
            let (_, frames) = videos
                .iter()
                .find(|(meta, _)| &meta.id == id)
                .ok_or_else(|| {
                    OpError::new(format!("input `videos` has no video `{id}` of the dataset"))
                        .with_hint("connect the videos the held-out dataset was built from")
                })?;
            let rows: Vec<usize> = (0..data.len())
                .filter(|&i| data.episode_index[i] as usize == episode)
                .collect();
            for pick in equispaced(rows.len(), params.steps) {
                let row = rows[pick];
                let step = data.step_index[row] as usize;
                let frame = frames.get(step).ok_or_else(|| {
                    OpError::new(format!(
                        "video `{id}` has no frame {step} (dataset row {row})"
                    ))
                })?;
                let image = row_image(&data, row, w, h);
                let prediction = model.predict_aux(&[&image])?.remove(0);
                let panel = OverlayPanel {
                    frame: frame.clone(),
                    truth: points(data.sample_waypoints(row)),
                    prediction: points(&prediction),
                };
                shown.push(serde_json::json!({
                    "episode": id, "frame": step, "truth": panel.truth, "prediction": panel.prediction,
                }));
                panels.push(panel);
            }
        }
        if panels.is_empty() {
            return Err(OpError::new("input `dataset` has no frames to draw"));
        }
        let sheet = overlay_sheet(&panels, params.steps, params.enlarge)
            .map_err(|e| OpError::new(e.to_string()))?;
        let png = sheet
            .to_png()
            .map_err(|e| OpError::new(format!("cannot encode the PNG: {e}")))?;
        ctx.put_output_bytes("png", &png)?;
        ctx.put_output_json("panels", &serde_json::json!({ "panels": shown }))?;
        Ok(())
    }
}

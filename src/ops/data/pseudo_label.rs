//! `data.pseudo_label`: the DreamGen-style pseudo-actions: the IDM labels every consecutive
//! pair of generated frames of `syn`, and each frame with a label after it becomes a row with
//! the normalized chunk of `chunk_length` labels from there, padded past the end of the video
//! as the real datasets are (`tail`; in the units of the IDM's real training data, whose
//! statistics the output records). Output: a synthetic dataset with
//! actions (docs/formats.md §3), for train.bc's `syn` input.
//!
//! One clock: the IDM learnt actions between consecutive real frames, one control step apart,
//! so the frames it labels must be one control step apart too. `control_hz` is that clock;
//! when `syn` comes from `data.syn_dataset`, `plan` checks that node's `control_hz` (the rate
//! it holds its videos to) against it. A `syn` from another op is not checked.

use crate::engine::op::{
    Determinism, OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp,
};
use crate::engine::run_context::RunContext;
use crate::episode::TailRule;
use crate::geometry::{CONTROL_HZ, on_control_clock};
use crate::ops::idm_tree::read_idm;
use crate::ops::model_tree::read_dataset;
use crate::policy::pseudo_label;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PseudoLabelParams {
    /// Actions per chunk L. Default 24 (the paper's, the policy's `action_chunk_len`).
    #[serde(default = "default_chunk")]
    pub chunk_length: usize,
    /// Chunks past the end of a video: `pad_neutral` (default, as `data.real_dataset`) or
    /// `drop` (OFT's rule: only frames that start a whole chunk).
    #[serde(default = "default_tail")]
    pub tail: TailRule,
    /// The clock of the IDM's frame pairs, Hz: the control rate of the real episodes it was
    /// trained on (default 10, the paper's; recipes pass `paper.control_hz`).
    #[serde(default = "default_control_hz")]
    pub control_hz: f64,
}

fn default_control_hz() -> f64 {
    CONTROL_HZ
}

fn default_tail() -> TailRule {
    TailRule::PadNeutral
}

fn default_chunk() -> usize {
    24
}

pub struct PseudoLabel;

impl TypedOp for PseudoLabel {
    type Params = PseudoLabelParams;
    const NAME: &'static str = "data.pseudo_label";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "IDM pseudo-actions on generated frames → a synthetic dataset with chunks (`dataset`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &PseudoLabelParams) -> Signature {
        Signature::new(&["idm", "syn"], &["dataset"]).files(&[("dataset", "gradset")])
    }

    fn determinism(_params: &PseudoLabelParams) -> Determinism {
        // Float inference: bitwise on one machine, not promised across CPU kernels.
        Determinism::MetricStable {
            abs: 1e-4,
            rel: 1e-3,
        }
    }

    fn check(
        params: &PseudoLabelParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.chunk_length == 0 {
            return Err(ParamsError::at("chunk_length", "must be at least 1"));
        }
        if !(params.control_hz.is_finite() && (1.0..=1000.0).contains(&params.control_hz)) {
            return Err(ParamsError::at("control_hz", "must be in [1, 1000] Hz"));
        }
        Ok(serde_json::Value::Null)
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &PseudoLabelParams,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        let Some(producer) = inputs.get("syn").filter(|p| p.op == "data.syn_dataset") else {
            return Ok(());
        };
        let Some(syn_hz) = producer.local["control_hz"].as_f64() else {
            return Ok(());
        };
        if on_control_clock(syn_hz, params.control_hz) {
            return Ok(());
        }
        Err(ParamsError::at(
            "control_hz",
            format!(
                "the IDM labels frame pairs one step of {} Hz apart, but input `syn` (`{}`) \
                 holds its videos to a {syn_hz} Hz clock",
                params.control_hz, producer.label
            ),
        )
        .with_hint(
            "give both nodes the robot's control rate (`control_hz = \"${paper.control_hz}\"`) \
             and make the source demos at that rate",
        ))
    }

    fn run(params: &PseudoLabelParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (idm, stats) = read_idm(ctx, "idm")?;
        let syn = read_dataset(ctx, "syn")?;
        let labelled = pseudo_label(
            &syn,
            &idm,
            params.chunk_length,
            params.tail,
            stats.as_ref(),
            &mut |done, total| ctx.progress(done as u64, total as u64, "videos labelled"),
        )?;
        ctx.log(format!(
            "{} of {} frames labelled",
            labelled.len(),
            syn.len()
        ));
        ctx.put_output_written("dataset", |mut sink| labelled.write_to(&mut sink))?;
        Ok(())
    }
}

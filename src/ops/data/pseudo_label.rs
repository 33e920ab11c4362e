//! `data.pseudo_label`: the DreamGen-style pseudo-actions: the IDM labels every consecutive
//! pair of generated frames of `syn`, and each frame with a label after it becomes a row with
//! the normalized chunk of `chunk_length` labels from there, padded past the end of the video
//! as the real datasets are (`tail`; in the units of the IDM's real training data, whose
//! statistics the output records). Output: a synthetic dataset with
//! actions (docs/formats.md §3), for train.bc's `syn` input.

use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::TailRule;
use crate::ops::model_tree::{read_dataset, read_idm};
use crate::policy::pseudo_label;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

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
        Ok(serde_json::Value::Null)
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
        ctx.put_output_bytes("dataset", &labelled.to_bytes())?;
        Ok(())
    }
}

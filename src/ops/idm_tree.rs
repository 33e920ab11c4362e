//! The inverse-dynamics model's artifact as a store tree: `idm.safetensors`, `action_stats.json`
//! and `training.json` (docs/formats.md §12), written by `train.idm` and read by
//! `data.pseudo_label`.

use super::model_tree::{
    STATS_FILE, TRAINING_FILE, materialize, new_tree_dir, read_tree_stats, write_json,
};
use crate::engine::op::OpError;
use crate::engine::run_context::RunContext;
use crate::episode::ActionStats;
use crate::policy::IdmModel;

pub const IDM_FILE: &str = "idm.safetensors";

/// Writes an IDM tree.
pub fn put_idm(
    ctx: &mut RunContext<'_>,
    output: &str,
    idm: &IdmModel,
    stats: &ActionStats,
    training: &serde_json::Value,
) -> Result<(), OpError> {
    let dir = new_tree_dir(ctx, output)?;
    std::fs::write(dir.join(IDM_FILE), idm.to_safetensors()?)
        .map_err(|e| OpError::new(format!("cannot write the IDM checkpoint: {e}")))?;
    write_json(&dir.join(STATS_FILE), stats)?;
    write_json(&dir.join(TRAINING_FILE), training)?;
    ctx.put_output_dir(output, &dir)?;
    Ok(())
}

/// An IDM tree input.
pub fn read_idm(
    ctx: &RunContext<'_>,
    input: &str,
) -> Result<(IdmModel, Option<ActionStats>), OpError> {
    let dir = materialize(ctx, input)?;
    let bytes = std::fs::read(dir.join(IDM_FILE)).map_err(|e| {
        OpError::new(format!("input `{input}` has no {IDM_FILE}: {e}"))
            .with_hint("connect the `idm` output of train.idm")
    })?;
    let idm = IdmModel::from_safetensors(&bytes)
        .map_err(|e| OpError::new(format!("input `{input}`: {e}")))?;
    Ok((idm, read_tree_stats(&dir, input)?))
}

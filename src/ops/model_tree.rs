//! The policy model artifact as a store tree (docs/formats.md §12) and the input/progress glue the
//! training, evaluation and diagnostic ops share: reading dataset and statistics inputs, writing
//! and reading model trees, turning the policy's per-step progress into `ctx.progress`, and the
//! loss summary every training op publishes as its `losses` output.
//!
//! A model tree holds `model.safetensors` (the checkpoint: weights plus the configuration and
//! vocabulary in its metadata, the authoritative copy), `config.json` and `vocab.json` (readable
//! copies), `action_stats.json` when the statistics of the actions it predicts are known, and
//! `training.json` (what produced it). The IDM's tree is `idm_tree.rs`'s (apart, so that the ops
//! that read a policy model do not reach the IDM's code).

use crate::engine::op::OpError;
use crate::engine::run_context::RunContext;
use crate::episode::{ActionStats, TrainingDataset};
use crate::policy::{PolicyModel, Progress, TrainReport};
use std::path::{Path, PathBuf};

pub const MODEL_FILE: &str = "model.safetensors";
pub const STATS_FILE: &str = "action_stats.json";
pub const TRAINING_FILE: &str = "training.json";

/// A dataset input (`TrainingDataset` file), memory-mapped from the store.
pub fn read_dataset(ctx: &RunContext<'_>, input: &str) -> Result<TrainingDataset, OpError> {
    let path = ctx.input_path(input)?;
    TrainingDataset::load(&path).map_err(|e| {
        OpError::new(format!("input `{input}`: {e}"))
            .with_hint("connect a `dataset` output of data.real_dataset or data.syn_dataset")
    })
}

/// An `ActionStats` JSON input.
pub fn read_stats(ctx: &RunContext<'_>, input: &str) -> Result<ActionStats, OpError> {
    ctx.input_json::<ActionStats>(input)
        .map_err(|e| e.with_hint("connect the `stats` output of data.real_dataset"))
}

/// The statistics to un-normalize with: the `stats` input if connected, else the fallback.
pub fn stats_or(
    ctx: &RunContext<'_>,
    fallback: Option<ActionStats>,
    what: &str,
) -> Result<ActionStats, OpError> {
    if ctx.has_input("stats") {
        return read_stats(ctx, "stats");
    }
    fallback.ok_or_else(|| {
        OpError::new(format!("no action statistics for {what}"))
            .with_hint("connect `stats` (the `stats` output of data.real_dataset)")
    })
}

pub(super) fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), OpError> {
    let value = serde_json::to_value(value).map_err(|e| OpError::new(e.to_string()))?;
    let text = crate::engine::canonical::canonical_pretty(&value);
    std::fs::write(path, text)
        .map_err(|e| OpError::new(format!("cannot write {}: {e}", path.display())))
}

pub(super) fn new_tree_dir(ctx: &RunContext<'_>, output: &str) -> Result<PathBuf, OpError> {
    let dir = ctx.work_dir().join(format!("out-{output}"));
    std::fs::create_dir_all(&dir)
        .map_err(|e| OpError::new(format!("cannot create {}: {e}", dir.display())))?;
    Ok(dir)
}

/// Writes `model` (and its statistics) as the tree output `output`.
pub fn put_model(
    ctx: &mut RunContext<'_>,
    output: &str,
    model: &PolicyModel,
    stats: Option<&ActionStats>,
    training: &serde_json::Value,
) -> Result<(), OpError> {
    let dir = new_tree_dir(ctx, output)?;
    let bytes = model.to_safetensors()?;
    std::fs::write(dir.join(MODEL_FILE), bytes)
        .map_err(|e| OpError::new(format!("cannot write the checkpoint: {e}")))?;
    write_json(&dir.join("config.json"), model.config())?;
    write_json(&dir.join("vocab.json"), &model.tokenizer().words())?;
    if let Some(stats) = stats {
        write_json(&dir.join(STATS_FILE), stats)?;
    }
    write_json(&dir.join(TRAINING_FILE), training)?;
    ctx.put_output_dir(output, &dir)?;
    Ok(())
}

pub(super) fn materialize(ctx: &RunContext<'_>, input: &str) -> Result<PathBuf, OpError> {
    if !ctx.input_is_tree(input)? {
        return Err(
            OpError::new(format!("input `{input}` is a file, not a model tree"))
                .with_hint("connect the `model` output of a train.* node"),
        );
    }
    let dir = ctx.work_dir().join(format!("in-{input}"));
    ctx.materialize_input(input, &dir)?;
    Ok(dir)
}

pub(super) fn read_tree_stats(dir: &Path, input: &str) -> Result<Option<ActionStats>, OpError> {
    let path = dir.join(STATS_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| OpError::new(format!("input `{input}`: {e}")))?;
    ActionStats::from_json(&text)
        .map(Some)
        .map_err(|e| OpError::new(format!("input `{input}`/{STATS_FILE}: {e}")))
}

/// A model tree input: the model and its statistics, if it has them.
pub fn read_model(
    ctx: &RunContext<'_>,
    input: &str,
) -> Result<(PolicyModel, Option<ActionStats>), OpError> {
    let dir = materialize(ctx, input)?;
    let bytes = std::fs::read(dir.join(MODEL_FILE)).map_err(|e| {
        OpError::new(format!("input `{input}` has no {MODEL_FILE}: {e}"))
            .with_hint("connect the `model` output of a train.* node")
    })?;
    let model = PolicyModel::from_safetensors(&bytes)
        .map_err(|e| OpError::new(format!("input `{input}`: {e}")))?;
    Ok((model, read_tree_stats(&dir, input)?))
}

/// Forwards the training loop's per-step progress (step, loss terms) to the display.
pub fn forward_progress<'a>(ctx: &'a RunContext<'_>) -> impl FnMut(&Progress<'_>) + 'a {
    move |p: &Progress<'_>| {
        let terms: Vec<String> = p
            .losses
            .iter()
            .map(|(name, value)| format!("{name} {value:.4}"))
            .collect();
        ctx.progress(p.step as u64, p.total_steps as u64, terms.join(", "));
    }
}

/// Mean of each loss term over the first and the last tenth of the run (at least one step):
/// the numbers `verify` compares within tolerance, and the evidence that a loss fell.
pub fn loss_summary(procedure: &str, report: &TrainReport) -> serde_json::Value {
    let mut terms = serde_json::Map::new();
    for (name, values) in &report.losses {
        let window = (values.len() / 10).max(1);
        terms.insert(
            name.clone(),
            serde_json::json!({
                "first": report.window_mean(name, window, true),
                "last": report.window_mean(name, window, false),
            }),
        );
    }
    let steps = report.losses.values().map(Vec::len).max().unwrap_or(0);
    serde_json::json!({ "procedure": procedure, "steps": steps, "terms": terms })
}

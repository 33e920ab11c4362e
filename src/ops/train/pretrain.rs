//! `train.pretrain`: creates a policy of the given size and pre-trains its vision backbone by
//! masked-patch reconstruction on the frames of one or more datasets (no task labels are read):
//! the stand-in for the off-the-shelf SigLIP. The vocabulary covers the instructions of the
//! world's tasks, of the datasets and of `instructions`, so later stages can read them.

use super::{TRAINING_DETERMINISM, located};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{forward_progress, loss_summary, put_model, read_dataset};
use crate::policy::{
    DEFAULT_MASK_RATIO, ModelConfig, PretrainConfig, Tokenizer, TrainConfig, pretrain, row_image,
};
use crate::world::task::Task;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The image inputs, in the order their frames are concatenated.
const IMAGE_INPUTS: [&str; 4] = ["images", "images_2", "images_3", "images_4"];

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PretrainParams {
    /// The policy's sizes (defaults: the `mini` model, 32×32 input).
    #[serde(default)]
    pub model: ModelConfig,
    /// The schedule: `steps` (default 300), `batch_size` (16 frames), `seed` (0: batch order,
    /// masks and augmentation), `optimizer` (AdamW, lr 5e-4, wd 0.01, cosine), `augment`.
    #[serde(default)]
    pub train: TrainConfig,
    /// Seed of the initial weights of every part of the model. Default 0.
    #[serde(default)]
    pub init_seed: u64,
    /// Fraction of patches masked per image. Default 0.5.
    #[serde(default = "default_mask_ratio")]
    pub mask_ratio: f64,
    /// Instructions to add to the vocabulary beyond the tasks' and the datasets'.
    #[serde(default)]
    pub instructions: Vec<String>,
}

fn default_mask_ratio() -> f64 {
    DEFAULT_MASK_RATIO
}

impl PretrainParams {
    fn config(&self) -> PretrainConfig {
        PretrainConfig {
            train: self.train.clone(),
            mask_ratio: self.mask_ratio,
            init_seed: self.init_seed,
        }
    }
}

pub struct Pretrain;

impl TypedOp for Pretrain {
    type Params = PretrainParams;
    const NAME: &'static str = "train.pretrain";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "creates a policy and pre-trains φ_v by masked-patch reconstruction (output `model`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &PretrainParams) -> Resources {
        Resources::training()
    }

    fn signature(_params: &PretrainParams) -> Signature {
        Signature::new(&["images"], &["model", "losses"])
            .with_optional(&IMAGE_INPUTS[1..])
            .trees(&["model"])
            .files(&[("losses", "json")])
    }

    fn determinism(_params: &PretrainParams) -> Determinism {
        TRAINING_DETERMINISM
    }

    fn check(
        params: &PretrainParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params
            .model
            .validate()
            .map_err(|e| ParamsError::at("model", e.to_string()))?;
        params.config().validate(&params.model).map_err(located)?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &PretrainParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (width, height) = (params.model.image_width_px, params.model.image_height_px);
        let mut images = Vec::new();
        let mut instructions: Vec<String> = Task::ALL
            .iter()
            .map(|t| t.instruction().to_string())
            .collect();
        instructions.extend(params.instructions.iter().cloned());
        for input in IMAGE_INPUTS.iter().filter(|i| ctx.has_input(i)) {
            let dataset = read_dataset(ctx, input)?;
            instructions.extend(dataset.info.instructions.iter().cloned());
            images.extend((0..dataset.len()).map(|i| row_image(&dataset, i, width, height)));
        }
        let tokenizer = Tokenizer::from_instructions(
            instructions.iter().map(String::as_str),
            params.model.max_vocabulary,
        )?;
        ctx.log(format!(
            "{} frames, vocabulary of {} words",
            images.len(),
            tokenizer.words().len()
        ));
        let config = params.config();
        let (model, report) = {
            let mut progress = forward_progress(ctx);
            pretrain(
                params.model.clone(),
                tokenizer,
                &images,
                &config,
                &mut progress,
            )?
        };
        let summary = loss_summary(Self::NAME, &report);
        put_model(ctx, "model", &model, None, &summary)?;
        ctx.put_output_json("losses", &summary)?;
        Ok(())
    }
}

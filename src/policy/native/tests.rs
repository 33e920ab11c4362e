//! The native passes held to the candle model (the reference, with candle's autograd): the same
//! batch, draws and trainable set give the same losses and gradients to rounding (f32 sums in
//! other orders: a relative 2e-4 of each tensor's largest gradient); and the native bytes do not
//! depend on the instruction set or the number of threads.

use candle_core::DType;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::isa::Isa;
use super::trainer::{Objective, Step};
use crate::policy::error::Result;
use crate::policy::losses::{l1, squared_l2};
use crate::policy::mode::Mode;
use crate::policy::model::groups;
use crate::policy::regressor::matrix;
use crate::policy::test_data::{INSTRUCTIONS, dataset};
use crate::policy::{
    AugmentConfig, ModelConfig, PolicyModel, Tokenizer, TrainConfig, TrainingSample,
};

fn model(proprio_dim: usize, lm_depth: usize) -> PolicyModel {
    let config = ModelConfig {
        image_width_px: 32,
        image_height_px: 32,
        patch_size_px: 8,
        vision_width: 32,
        // Two 16-wide heads in φ_v (the specialised attention kernels), four 8-wide in the LM.
        vision_heads: 2,
        lm_width: 32,
        lm_depth,
        action_head_hidden: 48,
        aux_hidden: [24, 16, 8],
        lora_rank: 4,
        lora_alpha: 8.0,
        proprio_dim,
        ..ModelConfig::default()
    };
    let tokenizer = Tokenizer::from_instructions(INSTRUCTIONS, config.max_vocabulary).unwrap();
    let mut model = PolicyModel::new(config, tokenizer, 3).unwrap();
    // LoRA B starts at zero; give every adapter a value so its path carries a signal.
    let names: Vec<String> = model
        .store()
        .names()
        .filter(|n| n.ends_with(".lora_b"))
        .map(str::to_string)
        .collect();
    for (i, name) in names.iter().enumerate() {
        let (shape, _) = model.store().values_f32(name).unwrap();
        let count: usize = shape.iter().product();
        let values = (0..count)
            .map(|j| (((i * 31 + j * 17) % 23) as f32 - 11.0) * 0.01)
            .collect();
        model.store_mut().set_values_f32(name, values).unwrap();
    }
    model
}

fn stage2_trainable(name: &str) -> bool {
    groups::is_vision_lora(name)
        || groups::is_projector(name)
        || groups::is_lm_lora(name)
        || groups::is_action_queries(name)
        || groups::is_action_head(name)
        || groups::is_proprio(name)
        || groups::is_aux_head(name)
}

fn stage1_trainable(name: &str) -> bool {
    groups::is_vision_lora(name) || groups::is_projector(name) || groups::is_aux_head(name)
}

fn samples(count: usize) -> Vec<TrainingSample> {
    dataset(count, 11).samples
}

/// Native gradients and losses of `batch` for `model` (its trainable set), with `threads`.
fn native(
    model: &PolicyModel,
    objective: Objective,
    batch: &[&TrainingSample],
    isa: Isa,
    threads: usize,
) -> (Vec<(&'static str, f64)>, Vec<f32>, super::tensors::Tensors) {
    let mut step = Step::new(model, objective, 16, isa).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let losses = step
        .compute(model, batch, &AugmentConfig::none(), &mut rng, threads)
        .unwrap();
    (losses, step.gradients().to_vec(), step.tensors.clone())
}

fn check_against_candle(model: &PolicyModel, objective: Objective, batch: &[&TrainingSample]) {
    let config = TrainConfig {
        augment: AugmentConfig::none(),
        ..TrainConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (loss, terms) = match objective {
        Objective::Waypoints => {
            let loss = waypoint_loss(model, batch, &config, &mut rng).unwrap();
            (loss.clone(), vec![("aux_l2", loss)])
        }
        Objective::Actions { anchor_weight } => {
            action_loss(model, batch, anchor_weight, &config, &mut rng).unwrap()
        }
    };
    let candle_grads = loss.backward().unwrap();
    let (losses, gradients, tensors) = native(model, objective, batch, Isa::detected(), 1);
    let scalar =
        |t: &candle_core::Tensor| t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
    assert!(
        (losses[0].1 - scalar(&loss)).abs() <= 1e-5 * scalar(&loss).abs().max(1e-3),
        "loss {} vs {}",
        losses[0].1,
        scalar(&loss)
    );
    for (name, term) in &terms {
        let ours = losses.iter().find(|(n, _)| n == name).unwrap().1;
        assert!(
            (ours - scalar(term)).abs() <= 1e-5 * scalar(term).abs().max(1e-3),
            "{name}"
        );
    }
    let mut checked = 0;
    for (name, var) in model.store().trainable_vars() {
        let reference: Vec<f32> = match candle_grads.get(var.as_tensor()) {
            Some(g) => g
                .to_dtype(DType::F32)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap(),
            None => vec![0.0; var.elem_count()],
        };
        let slot = tensors.slot(&name).unwrap();
        let ours = &gradients[slot.range()];
        let largest = reference.iter().fold(0f32, |m, v| m.max(v.abs()));
        for (j, (&a, &b)) in ours.iter().zip(&reference).enumerate() {
            assert!(
                (a - b).abs() <= 2e-4 * largest + 1e-7,
                "{name}[{j}]: native {a} vs candle {b} (largest {largest})"
            );
        }
        checked += 1;
    }
    assert!(checked > 10, "only {checked} tensors compared");
}

#[test]
fn stage2_gradients_match_candle_with_and_without_the_robot_state() {
    let data = samples(11);
    let batch: Vec<&TrainingSample> = data.iter().collect();
    for (proprio_dim, lm_depth) in [(0, 1), (4, 1), (0, 2)] {
        let mut model = model(proprio_dim, lm_depth);
        model.store_mut().set_trainable(stage2_trainable);
        for anchor_weight in [0.0, 0.5] {
            check_against_candle(&model, Objective::Actions { anchor_weight }, &batch);
        }
    }
}

#[test]
fn stage1_gradients_match_candle() {
    let data = samples(9);
    let batch: Vec<&TrainingSample> = data.iter().collect();
    let mut model = model(0, 1);
    model.store_mut().set_trainable(stage1_trainable);
    check_against_candle(&model, Objective::Waypoints, &batch);
}

#[test]
fn the_bytes_do_not_depend_on_threads_or_instruction_set() {
    let data = samples(16);
    let batch: Vec<&TrainingSample> = data.iter().collect();
    let mut model = model(4, 1);
    model.store_mut().set_trainable(stage2_trainable);
    let objective = Objective::Actions { anchor_weight: 0.5 };
    let (_, reference, _) = native(&model, objective, &batch, Isa::Portable, 1);
    for isa in Isa::available() {
        for threads in [1, 2] {
            let (_, gradients, _) = native(&model, objective, &batch, isa, threads);
            let same = gradients
                .iter()
                .zip(&reference)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{isa:?} with {threads} threads");
        }
    }
}

#[test]
fn inference_matches_candle() {
    let data = samples(5);
    let images: Vec<_> = data.iter().map(|s| &s.image).collect();
    let instructions: Vec<&str> = data.iter().map(|s| s.instruction.as_str()).collect();
    for proprio_dim in [0, 4] {
        let model = model(proprio_dim, 1);
        let proprio: Vec<Option<&[f32]>> = if proprio_dim > 0 {
            data.iter().map(|s| s.proprio.as_deref()).collect()
        } else {
            Vec::new()
        };
        let close = |ours: &[f32], reference: &[f32], what: &str| {
            assert_eq!(ours.len(), reference.len(), "{what}");
            for (j, (a, b)) in ours.iter().zip(reference).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "{what}[{j}]: {a} vs {b}"
                );
            }
        };
        let chunks: Vec<f32> = model
            .predict_batch(&images, &instructions, &proprio)
            .unwrap()
            .into_iter()
            .flatten()
            .flatten()
            .collect();
        close(
            &chunks,
            &model
                .reference_chunks(&images, &instructions, &proprio)
                .unwrap(),
            "chunks",
        );
        let aux: Vec<f32> = model.predict_aux(&images).unwrap().concat();
        close(&aux, &model.reference_aux(&images).unwrap().concat(), "aux");
        for source in [
            crate::policy::FeatureSource::Backbone,
            crate::policy::FeatureSource::Projected,
        ] {
            let ours = model.features(&images, source).unwrap().concat();
            close(
                &ours,
                &model.reference_features(&images, source).unwrap().concat(),
                "features",
            );
        }
    }
}

/// The candle reference of Stage 1's loss: L_2D^s (h_2D's loss) of a batch, with augmentation and dropout drawn from `rng`.
fn waypoint_loss(
    model: &PolicyModel,
    batch: &[&TrainingSample],
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Result<candle_core::Tensor> {
    let images: Vec<_> = batch.iter().map(|s| &s.image).collect();
    let instructions: Vec<&str> = batch.iter().map(|s| s.instruction.as_str()).collect();
    let inputs = model.input_batch(&images, &instructions, &[], Some((&config.augment, rng)))?;
    let projected = model.project(&model.backbone(&inputs.patches)?)?;
    let prediction = model.aux_head(&projected, &mut Mode::Train(rng))?;
    let target = aux_targets(model, batch)?;
    squared_l2(&prediction, &target)
}

/// The candle reference of the action loss: L_act (+ λ·L_2D^r) of a batch.
fn action_loss(
    model: &PolicyModel,
    batch: &[&TrainingSample],
    anchor_weight: f64,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Result<crate::policy::train_loop::StepLoss> {
    let images: Vec<_> = batch.iter().map(|s| &s.image).collect();
    let instructions: Vec<&str> = batch.iter().map(|s| s.instruction.as_str()).collect();
    let proprio: Vec<Option<&[f32]>> = batch.iter().map(|s| s.proprio.as_deref()).collect();
    let inputs = model.input_batch(
        &images,
        &instructions,
        &proprio,
        Some((&config.augment, rng)),
    )?;
    let projected = model.project(&model.backbone(&inputs.patches)?)?;
    let chunks = model.action_head(&projected, &inputs)?;
    let width = model.config().action_chunk_values();
    let rows: Vec<&[f32]> = batch
        .iter()
        .map(|s| s.action_chunk.as_deref().unwrap_or(&[]))
        .collect();
    let action = l1(&chunks, &matrix(&rows, width, model.store().dtype())?)?;
    if anchor_weight > 0.0 {
        let prediction = model.aux_head(&projected, &mut Mode::Train(rng))?;
        let anchor = squared_l2(&prediction, &aux_targets(model, batch)?)?;
        let total = (&action + (&anchor * anchor_weight)?)?;
        Ok((total, vec![("action_l1", action), ("anchor_l2", anchor)]))
    } else {
        Ok((action.clone(), vec![("action_l1", action)]))
    }
}

fn aux_targets(model: &PolicyModel, batch: &[&TrainingSample]) -> Result<candle_core::Tensor> {
    let rows: Vec<&[f32]> = batch
        .iter()
        .map(|s| s.aux_target.as_deref().unwrap_or(&[]))
        .collect();
    matrix(&rows, model.config().aux_output_dim, model.store().dtype())
}

//! Tests of the policy as a whole, on the synthetic scenes of `test_data`: every loss falls on
//! its own data, Stage 1 beats the mean predictor on held-out scenes, the IDM and the probes beat
//! their means on held-out data, finite-difference gradient checks of the heads and LoRA, and
//! bitwise-reproducible checkpoints. Run with `--release` (training in debug is ~60× slower).

use candle_core::{DType, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::test_data::{INSTRUCTIONS, dataset, idm_episodes};
use super::*;
use crate::policy::losses::{l1, squared_l2};
use crate::policy::mode::Mode;
use crate::policy::regressor::matrix;

fn tokenizer() -> Tokenizer {
    Tokenizer::from_instructions(INSTRUCTIONS, ModelConfig::default().max_vocabulary).unwrap()
}

fn fresh_model(seed: u64) -> PolicyModel {
    PolicyModel::new(ModelConfig::default(), tokenizer(), seed).unwrap()
}

/// A default model with OFT's robot-state input turned on (the paper's default has none).
fn model_with_state(seed: u64) -> PolicyModel {
    let config = ModelConfig {
        proprio_dim: 4,
        ..ModelConfig::default()
    };
    PolicyModel::new(config, tokenizer(), seed).unwrap()
}

fn train(steps: usize, seed: u64) -> TrainConfig {
    TrainConfig {
        steps,
        seed,
        optimizer: OptimizerConfig {
            lr: 1e-3,
            ..OptimizerConfig::default()
        },
        ..TrainConfig::default()
    }
}

/// Asserts that `term` fell: mean of the last 20 steps below `ratio` × mean of the first 20.
fn assert_falls(report: &TrainReport, term: &str, ratio: f64) {
    let first = report.window_mean(term, 20, true).unwrap();
    let last = report.window_mean(term, 20, false).unwrap();
    assert!(
        last < ratio * first,
        "{term}: first {first:.4}, last {last:.4}"
    );
}

fn mean_abs_error(predictions: &[Vec<f32>], targets: &[Vec<f32>]) -> f64 {
    let mut sum = 0.0;
    let mut count = 0usize;
    for (p, t) in predictions.iter().zip(targets) {
        for (a, b) in p.iter().zip(t) {
            sum += f64::from((a - b).abs());
            count += 1;
        }
    }
    sum / count as f64
}

fn column_mean(rows: &[Vec<f32>]) -> Vec<f32> {
    let mut mean = vec![0.0f32; rows[0].len()];
    for row in rows {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v / rows.len() as f32;
        }
    }
    mean
}

#[test]
fn pretraining_reconstruction_loss_falls() {
    let images: Vec<_> = dataset(96, 1)
        .samples
        .into_iter()
        .map(|s| s.image)
        .collect();
    let config = PretrainConfig {
        train: train(150, 1),
        ..PretrainConfig::default()
    };
    let (model, report) = pretrain(
        ModelConfig::default(),
        tokenizer(),
        &images,
        &config,
        &mut |_| {},
    )
    .unwrap();
    assert_falls(&report, "reconstruction_l1", 0.8);
    // The decoder and mask token are not part of the policy.
    assert!(model.store().names().all(|n| !n.starts_with("pretrain.")));
}

/// Stage 1 on synthetic scenes, then the diagnostics and the IDM on its frozen features.
#[test]
fn stage1_beats_the_mean_and_its_features_serve_probes_and_the_idm() {
    let train_data = dataset(256, 2);
    let held_out = dataset(64, 3);
    // About 1 K steps are needed: the mean-pooled input first settles on the mean waypoints
    // and only then picks up where the object is.
    let (model, report) = stage1(
        &fresh_model(0),
        &train_data,
        &train(1000, 2),
        &mut |_| {},
        &|_| 1,
    )
    .unwrap();
    assert_falls(&report, "aux_l2", 0.5);
    let images: Vec<_> = held_out.samples.iter().map(|s| &s.image).collect();
    let truth: Vec<Vec<f32>> = held_out
        .samples
        .iter()
        .map(|s| s.aux_target.clone().unwrap())
        .collect();
    let train_truth: Vec<Vec<f32>> = train_data
        .samples
        .iter()
        .map(|s| s.aux_target.clone().unwrap())
        .collect();
    let predicted = model.predict_aux(&images).unwrap();
    let ours = mean_abs_error(&predicted, &truth);
    let mean = mean_abs_error(&vec![column_mean(&train_truth); truth.len()], &truth);
    eprintln!(
        "stage 1 held-out MAE {:.2} px, mean predictor {:.2} px (32-px frames)",
        ours * 32.0,
        mean * 32.0
    );
    assert!(
        ours < 0.7 * mean,
        "held-out MAE {ours:.4} vs mean predictor {mean:.4}"
    );

    // Spatial readout: a frozen-feature probe of the object pixel on held-out frames.
    let all: Vec<_> = train_data
        .samples
        .iter()
        .take(192)
        .chain(&held_out.samples)
        .collect();
    let all_images: Vec<_> = all.iter().map(|s| &s.image).collect();
    let features = model
        .features(&all_images, FeatureSource::Projected)
        .unwrap();
    let pixels: Vec<Vec<f32>> = all
        .iter()
        .map(|s| s.ee_normalized.unwrap().to_vec())
        .collect();
    let (train_x, val_x) = features.split_at(192);
    let (train_y, val_y) = pixels.split_at(192);
    let probe_config = ProbeConfig {
        steps: 1000,
        ..ProbeConfig::default()
    };
    let probe = train_probe(train_x, train_y, val_x, val_y, &probe_config).unwrap();
    let mean = mean_abs_error(&vec![column_mean(train_y); val_y.len()], val_y);
    let within = fraction_within_px(&probe.predictions, val_y, 32.0, 32.0, 3.0);
    eprintln!(
        "probe L1 {:.4} ({:.2} σ), mean {mean:.4}, {:.0} % within 3 px",
        probe.l1,
        probe.sigma_normalized_l1,
        within * 100.0
    );
    assert!(
        probe.l1 < 0.8 * mean,
        "probe {:.4} vs mean {mean:.4}",
        probe.l1
    );

    // The IDM on the same frozen encoder: held-out episodes, pseudo-labels, checkpoint.
    let episodes = idm_episodes(20, 16, 9);
    let config = IdmConfig {
        epochs: 60,
        features: FeatureSource::Projected,
        ..IdmConfig::default()
    };
    let (idm, report) = train_idm(&model, &episodes, &config, &mut |_| {}).unwrap();
    assert_eq!(report.validation_episodes.len(), 4);
    assert_falls(&report.train, "loss", 0.9);
    eprintln!(
        "IDM held-out L1 {:.4}, mean {:.4}",
        report.validation_l1, report.validation_l1_of_mean
    );
    assert!(
        report.validation_l1 < 0.9 * report.validation_l1_of_mean,
        "IDM {:.4} vs mean {:.4}",
        report.validation_l1,
        report.validation_l1_of_mean
    );
    let labels = idm.pseudo_label(&episodes[0].frames).unwrap();
    assert_eq!(labels.len(), 15);
    let restored = IdmModel::from_safetensors(&idm.to_safetensors().unwrap()).unwrap();
    assert_eq!(restored.pseudo_label(&episodes[0].frames).unwrap(), labels);

    // Teacher-forced error of this (action-untrained) policy with identity bounds.
    let bounds = ActionBounds {
        q01: [-1.0; 7],
        q99: [1.0; 7],
    };
    let report = teacher_forced_error(&model, &held_out, &bounds, 1.0).unwrap();
    assert_eq!(report.frames, 64);
    assert!(report.first_step_position_mm > 0.0 && report.chunk_total_l1 > 0.0);
}

#[test]
fn stage2_losses_fall_and_the_policy_reads_the_instruction() {
    let data = dataset(256, 4);
    let config = Stage2Config {
        train: train(300, 4),
        anchor_weight: 0.5,
    };
    let (model, report) = stage2(&fresh_model(1), &data, &config, &mut |_| {}, &|_| 1).unwrap();
    assert_falls(&report, "action_l1", 0.6);
    assert_falls(&report, "anchor_l2", 0.6);
    // The gripper value (last dim) follows the verb of the instruction on an unseen frame.
    let unseen = &dataset(1, 99).samples[0];
    let (frame, state) = (&unseen.image, unseen.proprio.as_deref());
    let pick = model.predict(frame, INSTRUCTIONS[0], state).unwrap();
    let push = model.predict(frame, INSTRUCTIONS[1], state).unwrap();
    assert_eq!(pick.len(), 24);
    assert!(
        pick[0][6] > 0.5 && push[0][6] < -0.5,
        "{:?} / {:?}",
        pick[0],
        push[0]
    );
}

#[test]
fn bc_and_cotraining_losses_fall() {
    let real = dataset(128, 5);
    let mut synthetic = dataset(128, 6);
    // Pseudo-labels are noisy: the cotraining set gets a flipped sign on half its chunks.
    for (i, s) in synthetic.samples.iter_mut().enumerate() {
        s.aux_target = None;
        if i % 2 == 0 {
            for v in s.action_chunk.as_mut().unwrap().iter_mut() {
                *v = -*v;
            }
        }
    }
    let config = BcConfig {
        train: train(200, 5),
        synthetic_fraction: 0.25,
    };
    let (alone, report) = bc(&fresh_model(2), &real, None, &config, &mut |_| {}, &|_| 1).unwrap();
    assert_falls(&report, "action_l1", 0.7);
    assert!(!report.losses.contains_key("anchor_l2"));
    let (mixed, report) = bc(
        &fresh_model(2),
        &real,
        Some(&synthetic),
        &config,
        &mut |_| {},
        &|_| 1,
    )
    .unwrap();
    assert_falls(&report, "action_l1", 0.8);
    assert_ne!(
        alone.to_safetensors().unwrap(),
        mixed.to_safetensors().unwrap()
    );
    // Stage 2 needs aux targets when anchored; the error names the sample and field.
    let error = stage2(
        &fresh_model(2),
        &synthetic,
        &Stage2Config {
            train: TrainConfig::default(),
            anchor_weight: 0.5,
        },
        &mut |_| {},
        &|_| 1,
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("sample 0: field `aux_target`"), "{error}");
}

/// The xy moves of the first action of every chunk, and their mean absolute error against
/// `model`'s predictions.
fn first_move_error(model: &PolicyModel, data: &PolicyDataset) -> (f64, Vec<Vec<f32>>) {
    let mut predictions = Vec::new();
    let mut targets = Vec::new();
    for s in &data.samples {
        let chunk = model
            .predict(&s.image, &s.instruction, s.proprio.as_deref())
            .unwrap();
        predictions.push(chunk[0][..2].to_vec());
        targets.push(s.action_chunk.as_ref().unwrap()[..2].to_vec());
    }
    (mean_abs_error(&predictions, &targets), targets)
}

#[test]
fn the_action_head_reads_the_frame() {
    // Chunks that only the frame tells apart: one instruction, no robot state.
    let mut data = dataset(48, 21);
    for s in &mut data.samples {
        s.instruction = INSTRUCTIONS[0].to_string();
        s.proprio = None;
    }
    let config = BcConfig {
        train: train(300, 21),
        synthetic_fraction: 0.0,
    };
    let (model, _) = bc(&fresh_model(21), &data, None, &config, &mut |_| {}, &|_| 1).unwrap();
    let (error, targets) = first_move_error(&model, &data);
    let mean = column_mean(&targets);
    let baseline = mean_abs_error(&vec![mean; targets.len()], &targets);
    assert!(
        error < 0.5 * baseline,
        "first-move error {error:.4} against {baseline:.4} for the mean"
    );
}

#[test]
fn no_geometric_path_ablation_trains_h2d_on_another_width() {
    let mut data = dataset(128, 7);
    for s in &mut data.samples {
        // The retargeted delta actions of the first step (without the gripper, which the
        // frame alone does not determine) stand in for the waypoints.
        s.aux_target = Some(s.action_chunk.as_ref().unwrap()[..6].to_vec());
    }
    let mut model = fresh_model(3);
    model.reset_aux_head(6, 3).unwrap();
    let config = Stage2Config {
        train: train(600, 7),
        anchor_weight: 0.5,
    };
    let (trained, report) = stage2(&model, &data, &config, &mut |_| {}, &|_| 1).unwrap();
    assert_falls(&report, "anchor_l2", 0.85);
    let images = vec![&data.samples[0].image];
    assert_eq!(trained.predict_aux(&images).unwrap()[0].len(), 6);
}

#[test]
fn same_seed_gives_identical_checkpoint_bytes() {
    let data = dataset(64, 11);
    let config = Stage2Config {
        train: train(30, 11),
        anchor_weight: 0.5,
    };
    let run = |seed: u64| {
        let mut config = config.clone();
        config.train.seed = seed;
        let (model, _) = stage2(&fresh_model(5), &data, &config, &mut |_| {}, &|_| 1).unwrap();
        model.to_safetensors().unwrap()
    };
    let first = run(11);
    assert_eq!(first, run(11));
    assert_ne!(first, run(12));
    // Round trip: the loaded policy predicts exactly as the saved one.
    let loaded = PolicyModel::from_safetensors(&first).unwrap();
    assert_eq!(loaded.to_safetensors().unwrap(), first);
    let frame = &data.samples[0].image;
    let (trained, _) = stage2(&fresh_model(5), &data, &config, &mut |_| {}, &|_| 1).unwrap();
    assert_eq!(
        loaded.predict(frame, INSTRUCTIONS[0], None).unwrap(),
        trained.predict(frame, INSTRUCTIONS[0], None).unwrap()
    );
    // A checkpoint of another configuration is refused with the tensor named.
    let mut tampered = PolicyModel::from_safetensors(&first).unwrap();
    assert!(PolicyModel::from_safetensors(&first[..100]).is_err());
    tampered.store_mut().remove_prefix("aux_head.");
    let error = PolicyModel::from_safetensors(&tampered.to_safetensors().unwrap())
        .unwrap_err()
        .to_string();
    assert!(error.contains("aux_head.fc0.bias"), "{error}");
}

/// The Stage 2 loss of a fixed batch in f64, with a fixed dropout mask.
fn fixed_loss(model: &PolicyModel, samples: &[&TrainingSample]) -> Tensor {
    let images: Vec<_> = samples.iter().map(|s| &s.image).collect();
    let instructions: Vec<&str> = samples.iter().map(|s| s.instruction.as_str()).collect();
    let proprio: Vec<Option<&[f32]>> = samples.iter().map(|s| s.proprio.as_deref()).collect();
    let inputs = model
        .input_batch(&images, &instructions, &proprio, None)
        .unwrap();
    let projected = model
        .project(&model.backbone(&inputs.patches).unwrap())
        .unwrap();
    let chunks = model.action_head(&projected, &inputs).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let aux = model
        .aux_head(&projected, &mut Mode::Train(&mut rng))
        .unwrap();
    let actions: Vec<&[f32]> = samples
        .iter()
        .map(|s| s.action_chunk.as_deref().unwrap())
        .collect();
    let waypoints: Vec<&[f32]> = samples
        .iter()
        .map(|s| s.aux_target.as_deref().unwrap())
        .collect();
    let action = l1(&chunks, &matrix(&actions, 168, DType::F64).unwrap()).unwrap();
    let anchor = squared_l2(&aux, &matrix(&waypoints, 16, DType::F64).unwrap()).unwrap();
    (action + (anchor * 0.5).unwrap()).unwrap()
}

fn set_element(model: &PolicyModel, name: &str, index: usize, value: f64) {
    let var = model.store().var(name).unwrap();
    let mut values: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    values[index] = value;
    var.set(&Tensor::from_vec(values, var.shape(), var.device()).unwrap())
        .unwrap();
}

fn element(model: &PolicyModel, name: &str, index: usize) -> f64 {
    let var = model.store().var(name).unwrap();
    let values: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    values[index]
}

#[test]
fn gradients_of_heads_and_lora_match_finite_differences() {
    let config = ModelConfig {
        vision_width: 16,
        lm_width: 16,
        vision_heads: 2,
        lm_heads: 2,
        action_head_hidden: 32,
        aux_hidden: [32, 16, 8],
        lora_rank: 4,
        lora_alpha: 8.0,
        proprio_dim: 4,
        ..ModelConfig::default()
    };
    let mut model = PolicyModel::with_dtype(config, tokenizer(), 6, DType::F64).unwrap();
    // B = 0 at initialisation makes every A gradient zero; give the adapters values first.
    let lora_b: Vec<String> = model
        .store()
        .names()
        .filter(|n| n.ends_with(".lora_b"))
        .map(String::from)
        .collect();
    for (k, name) in lora_b.iter().enumerate() {
        let var = model.store().var(name).unwrap();
        let values: Vec<f64> = (0..var.elem_count())
            .map(|i| ((i + k) as f64 * 0.77).sin() * 0.1)
            .collect();
        var.set(&Tensor::from_vec(values, var.shape(), var.device()).unwrap())
            .unwrap();
    }
    model.store_mut().set_trainable(|_| true);
    let data = dataset(3, 14);
    let batch: Vec<&TrainingSample> = data.samples.iter().collect();
    // Both proprio paths (projected state, learned no-state token) are in the batch.
    assert!(batch.iter().any(|s| s.proprio.is_some()) && batch.iter().any(|s| s.proprio.is_none()));
    let grads = fixed_loss(&model, &batch).backward().unwrap();
    let checked = [
        "aux_head.fc0.weight",
        "aux_head.fc3.bias",
        "action_head.fc0.weight",
        "action_head.fc1.bias",
        "vision.block0.qkv.lora_a",
        "vision.block1.fc2.lora_b",
        "lm.block0.attention_out.lora_a",
        "lm.block0.qkv.lora_b",
        "lm.block0.fc1.lora_a",
        "projector.fc0.weight",
        "proprio.projector.fc0.weight",
        "proprio.projector.fc1.bias",
        "proprio.missing",
    ];
    let h = 1e-6;
    for name in checked {
        let var = model.store().var(name).unwrap().clone();
        let analytic: Vec<f64> = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no gradient for {name}"))
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let count = var.elem_count();
        for index in [0, count / 3, count / 2, count - 1] {
            let original = element(&model, name, index);
            set_element(&model, name, index, original + h);
            let plus = fixed_loss(&model, &batch).to_scalar::<f64>().unwrap();
            set_element(&model, name, index, original - h);
            let minus = fixed_loss(&model, &batch).to_scalar::<f64>().unwrap();
            set_element(&model, name, index, original);
            let numeric = (plus - minus) / (2.0 * h);
            assert!(
                (numeric - analytic[index]).abs() <= 1e-6 + 1e-4 * numeric.abs(),
                "{name}[{index}]: numeric {numeric:.8e}, analytic {:.8e}",
                analytic[index]
            );
        }
    }
}

#[test]
fn the_idm_split_keeps_every_run_of_an_episode_on_one_side() {
    // Six episodes, each cut into two runs of consecutive frames (as a dataset that skips
    // idle rows leaves them): the 80/20 split is over the six episodes, not the twelve runs.
    let config = ModelConfig {
        image_width_px: super::test_data::SIZE,
        image_height_px: super::test_data::SIZE,
        vision_width: 16,
        lm_width: 16,
        vision_heads: 2,
        lm_heads: 2,
        ..ModelConfig::default()
    };
    let model = PolicyModel::new(config, tokenizer(), 0).unwrap();
    let mut runs = Vec::new();
    for episode in idm_episodes(6, 8, 4) {
        runs.push(IdmEpisode {
            episode: episode.episode,
            frames: episode.frames[..4].to_vec(),
            actions: episode.actions[..3].to_vec(),
        });
        runs.push(IdmEpisode {
            episode: episode.episode,
            frames: episode.frames[4..].to_vec(),
            actions: episode.actions[4..].to_vec(),
        });
    }
    let idm_config = IdmConfig {
        epochs: 1,
        validation_fraction: 1.0 / 3.0,
        ..IdmConfig::default()
    };
    let (_, report) = train_idm(&model, &runs, &idm_config, &mut |_| {}).unwrap();
    assert_eq!(report.validation_episodes.len(), 2, "{report:?}");
    assert!(report.validation_episodes.iter().all(|&e| e < 6));
    // One episode cannot be split, however many runs it has.
    let one: Vec<IdmEpisode> = runs.iter().filter(|r| r.episode == 0).cloned().collect();
    assert!(train_idm(&model, &one, &idm_config, &mut |_| {}).is_err());
}

#[test]
fn the_first_action_training_normalizes_the_robot_state_and_the_checkpoint_keeps_it() {
    let data = dataset(64, 13);
    let states: Vec<&[f32]> = data
        .samples
        .iter()
        .filter_map(|s| s.proprio.as_deref())
        .collect();
    assert!(states.len() > 10 && states.len() < data.len());
    let config = BcConfig {
        train: train(5, 13),
        synthetic_fraction: 0.0,
    };
    assert!(model_with_state(7).config().proprio_bounds.is_none());
    let (model, _) = bc(
        &model_with_state(7),
        &data,
        None,
        &config,
        &mut |_| {},
        &|_| 1,
    )
    .unwrap();
    let bounds = model.config().proprio_bounds.clone().unwrap();
    // numpy's np.quantile(x, [0.01, 0.99]) of each value over the samples that have a state.
    for d in 0..4 {
        let mut column: Vec<f64> = states.iter().map(|s| f64::from(s[d])).collect();
        column.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let h = (column.len() - 1) as f64 * q;
            let (lo, frac) = (h.floor() as usize, h - h.floor());
            let hi = (lo + 1).min(column.len() - 1);
            (column[lo] + frac * (column[hi] - column[lo])) as f32
        };
        assert_eq!(
            (bounds.q01[d], bounds.q99[d]),
            (at(0.01), at(0.99)),
            "value {d}"
        );
    }
    // x spans the scene; the z and gripper values are constant and map to their offset, 0.
    assert!(bounds.q99[0] - bounds.q01[0] > 0.1, "{bounds:?}");
    let lo_hi = ProprioBounds {
        q01: bounds.q01.clone(),
        q99: bounds.q99.clone(),
    };
    let normalized = lo_hi.normalize(&bounds.q01);
    assert_eq!(normalized[0], -1.0);
    assert_eq!(&normalized[2..], &[0.0, 0.0]);
    assert!((lo_hi.normalize(&bounds.q99)[0] - 1.0).abs() < 1e-6);
    // The model reads a raw state as the same model without bounds reads the normalized one.
    let mut unscaled = model.deep_clone().unwrap();
    unscaled.set_proprio_bounds(None).unwrap();
    let (frame, state) = (&data.samples[0].image, states[0]);
    assert_eq!(
        model.predict(frame, INSTRUCTIONS[0], Some(state)).unwrap(),
        unscaled
            .predict(frame, INSTRUCTIONS[0], Some(&bounds.normalize(state)))
            .unwrap()
    );
    assert_ne!(
        model.predict(frame, INSTRUCTIONS[0], Some(state)).unwrap(),
        unscaled
            .predict(frame, INSTRUCTIONS[0], Some(state))
            .unwrap()
    );
    // The checkpoint keeps the bounds, and further training on other data does not move them.
    let loaded = PolicyModel::from_safetensors(&model.to_safetensors().unwrap()).unwrap();
    assert_eq!(loaded.config().proprio_bounds.as_ref(), Some(&bounds));
    let (again, _) = bc(
        &loaded,
        &dataset(64, 14),
        None,
        &config,
        &mut |_| {},
        &|_| 1,
    )
    .unwrap();
    assert_eq!(again.config().proprio_bounds.as_ref(), Some(&bounds));
    // Bounds of another width are refused with the field named.
    let error = unscaled
        .set_proprio_bounds(Some(ProprioBounds {
            q01: vec![0.0],
            q99: vec![1.0],
        }))
        .unwrap_err()
        .to_string();
    assert!(error.contains("proprio_bounds"), "{error}");
}

//! Training throughput of the mini policy against PyTorch on the same model and batch.
//!
//! Measures Stage 2 training steps (the full forward path: φ_v, projector, LM, both heads;
//! LoRA on φ_v and the LM; batch 16; augmentation off, as in the PyTorch script) with criterion,
//! then, in the same run, interleaves rounds of the same number of steps with gra-repro and with
//! `benches/policy_torch_baseline.py` (interpreter from `GRA_TORCH_PYTHON`, default `python3`)
//! at the same thread count (`RAYON_NUM_THREADS`, default 1) and prints the medians and ratio. When torch cannot be imported the comparison says so.
//!
//! Finally it times every procedure at the mini sizes and prints the estimated wall time of the
//! trainings behind the main table.
//!
//! Run: `RAYON_NUM_THREADS=1 cargo bench --bench policy` (PyTorch from PyPI, e.g.
//! `python3 -m venv /tmp/torchenv && /tmp/torchenv/bin/pip install torch`, then
//! `GRA_TORCH_PYTHON=/tmp/torchenv/bin/python`). Both sides run on the same number of threads:
//! the script calls `torch.set_num_threads` with it, and every fused kernel of gra-repro is
//! sequential, so one thread is the fair and the default setting.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use gra_repro::image::RgbImage;
use gra_repro::policy::{
    AugmentConfig, BcConfig, IdmConfig, IdmEpisode, ModelConfig, PolicyDataset, PolicyModel,
    PretrainConfig, Stage2Config, Tokenizer, TrainConfig, TrainingSample, bc, pretrain, stage1,
    stage2, train_idm,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const STEPS: usize = 20;

fn dataset(config: &ModelConfig) -> PolicyDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let samples = (0..64)
        .map(|_| {
            let (w, h) = (config.image_width_px, config.image_height_px);
            let data = (0..w * h * 3).map(|_| rng.random::<u8>()).collect();
            TrainingSample {
                image: RgbImage {
                    width: w,
                    height: h,
                    data,
                },
                instruction: "put the cup on the coaster".into(),
                action_chunk: Some(
                    (0..config.action_chunk_values())
                        .map(|_| rng.random_range(-1.0..1.0))
                        .collect(),
                ),
                aux_target: Some(
                    (0..config.aux_output_dim)
                        .map(|_| rng.random_range(0.0..1.0))
                        .collect(),
                ),
                ee_normalized: None,
                proprio: Some(
                    (0..config.proprio_dim)
                        .map(|_| rng.random_range(0.0..1.0))
                        .collect(),
                ),
            }
        })
        .collect();
    PolicyDataset::new(samples)
}

fn setup() -> (PolicyModel, PolicyDataset, Stage2Config) {
    let config = ModelConfig::default();
    let tokenizer =
        Tokenizer::from_instructions(["put the cup on the coaster"], config.max_vocabulary)
            .expect("vocabulary fits");
    let data = dataset(&config);
    let model = PolicyModel::new(config, tokenizer, 0).expect("valid config");
    let stage2_config = Stage2Config {
        train: TrainConfig {
            steps: STEPS,
            augment: AugmentConfig::none(),
            ..TrainConfig::default()
        },
        anchor_weight: 0.5,
    };
    (model, data, stage2_config)
}

fn bench_training(c: &mut Criterion) {
    let (model, data, config) = setup();
    let mut group = c.benchmark_group("policy");
    group.sample_size(10);
    group.bench_function("stage2_20_steps_batch16", |b| {
        b.iter(|| stage2(&model, &data, &config, &mut |_| {}).expect("training runs"))
    });
    group.finish();
}

/// One round of `STEPS` Stage 2 steps with gra-repro, in seconds.
fn gra_round(model: &PolicyModel, data: &PolicyDataset, config: &Stage2Config) -> f64 {
    let start = Instant::now();
    stage2(model, data, config, &mut |_| {}).expect("training runs");
    start.elapsed().as_secs_f64()
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Interleaves `ROUNDS` rounds of gra-repro and of the PyTorch script (kept running, one round
/// per line on its stdin) so both see the same machine load, and prints the medians and ratio.
fn compare() {
    const ROUNDS: usize = 7;
    let (model, data, config) = setup();
    let python = std::env::var("GRA_TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let model_json = serde_json::to_string(&ModelConfig::default()).expect("config serialises");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/policy_torch_baseline.py"
    );
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "1".into());
    let child = Command::new(&python)
        .args([
            script,
            "--config",
            &model_json,
            "--steps",
            &STEPS.to_string(),
        ])
        .args(["--threads", &threads, "--serve"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn();
    let mut child = match child {
        Ok(child) => child,
        Err(e) => {
            println!(
                "pytorch baseline unavailable: cannot run `{python}` (set GRA_TORCH_PYTHON): {e}"
            );
            return;
        }
    };
    let mut stdin = child.stdin.take().expect("piped stdin");
    let mut lines = BufReader::new(child.stdout.take().expect("piped stdout")).lines();
    if !matches!(lines.next(), Some(Ok(ref l)) if l == "ready") {
        println!(
            "pytorch baseline unavailable: `{python}` cannot import torch (set GRA_TORCH_PYTHON)"
        );
        return;
    }
    gra_round(&model, &data, &config);
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        ours.push(gra_round(&model, &data, &config));
        writeln!(stdin, "go").expect("baseline stdin");
        let line = lines.next().and_then(|l| l.ok()).unwrap_or_default();
        theirs.push(line.trim().parse::<f64>().unwrap_or(f64::NAN));
    }
    drop(stdin);
    let _ = child.wait();
    let (ours, theirs) = (STEPS as f64 / median(ours), STEPS as f64 / median(theirs));
    println!(
        "Stage 2 step, batch 16, {threads} thread(s), median of {ROUNDS} interleaved rounds of {STEPS} steps:"
    );
    println!("  gra-repro (candle + fused kernels): {ours:.1} steps/s");
    println!("  pytorch (same model, same trainable set): {theirs:.1} steps/s");
    println!("  ratio gra-repro / pytorch: {:.2}x", ours / theirs);
}

/// Seconds per step of `run`, timed over `steps` steps (after the same run once untimed).
fn seconds_per_step(steps: usize, mut run: impl FnMut(usize)) -> f64 {
    run(steps);
    let start = Instant::now();
    run(steps);
    start.elapsed().as_secs_f64() / steps as f64
}

/// Times every procedure of the main table at the mini sizes and extrapolates to the proposed
/// step counts: pretrain 1 K, Stage 1 1 K × 3 tasks, 15 policies × 1 K, 3 IDMs (30 epochs over
/// 25 episodes of 60 frames).
fn mini_table_estimate() {
    const STEPS: usize = 1000;
    let (model, data, config) = setup();
    let images: Vec<RgbImage> = data.samples.iter().map(|s| s.image.clone()).collect();
    let short = |steps: usize| TrainConfig {
        steps,
        ..TrainConfig::default()
    };
    let pretrain_s = seconds_per_step(30, |steps| {
        let config = PretrainConfig {
            train: short(steps),
            ..PretrainConfig::default()
        };
        pretrain(
            model.config().clone(),
            model.tokenizer().clone(),
            &images,
            &config,
            &mut |_| {},
        )
        .expect("pretraining runs");
    });
    let stage1_s = seconds_per_step(30, |steps| {
        stage1(&model, &data, &short(steps), &mut |_| {}).expect("stage 1 runs");
    });
    let stage2_s = seconds_per_step(30, |steps| {
        let mut config = config.clone();
        config.train = short(steps);
        stage2(&model, &data, &config, &mut |_| {}).expect("stage 2 runs");
    });
    let bc_s = seconds_per_step(30, |steps| {
        let config = BcConfig {
            train: short(steps),
            ..BcConfig::default()
        };
        bc(&model, &data, Some(&data), &config, &mut |_| {}).expect("bc runs");
    });
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let episodes: Vec<IdmEpisode> = (0..25)
        .map(|episode| IdmEpisode {
            episode,
            frames: (0..60)
                .map(|i| images[(i + rng.random_range(0..4)) % images.len()].clone())
                .collect(),
            actions: (0..59).map(|_| [rng.random_range(-1.0..1.0); 7]).collect(),
        })
        .collect();
    let start = Instant::now();
    train_idm(&model, &episodes, &IdmConfig::default(), &mut |_| {}).expect("idm trains");
    let idm_total_s = start.elapsed().as_secs_f64();
    let total = STEPS as f64 * (pretrain_s + 3.0 * stage1_s + 3.0 * stage2_s + 12.0 * bc_s)
        + 3.0 * idm_total_s;
    println!(
        "mini per-step seconds: pretrain {pretrain_s:.4}, stage1 {stage1_s:.4}, stage2 {stage2_s:.4}, \
         bc (cotrain) {bc_s:.4}; one IDM (25 episodes × 60 frames, 30 epochs) {idm_total_s:.1} s"
    );
    println!(
        "mini main table estimate (pretrain + 3 Stage 1 + 3 GRA Stage 2 + 12 BC policies at {STEPS} \
         steps, 3 IDMs), sequential on one thread: {total:.0} s"
    );
}

criterion_group!(benches, bench_training);

fn main() {
    benches();
    compare();
    mini_table_estimate();
    Criterion::default().configure_from_args().final_summary();
}

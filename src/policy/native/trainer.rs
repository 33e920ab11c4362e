//! The native training loop of Stage 1, Stage 2 and behaviour cloning: for each step, the
//! batch's inputs and random draws (`batch.rs`), the trainable layers folded and packed once, the
//! batch cut into shards of [`SHARD`] samples that run forward and backward independently (on as
//! many threads as the step may use), their gradients summed in shard order, the LoRA
//! gradients from the summed dW_eff, then AdamW (PyTorch's update) under the schedule.
//!
//! Losses, each averaged over the whole batch (so a shard's gradient is its part of the
//! batch's): L_act = mean |ŷ − y| over every chunk value (its gradient sign(ŷ − y), +1 at 0, as
//! candle's), L_2D = mean over samples of Σ_j (ŷ_j − y_j)². The total is L_act + λ·L_2D, or L_2D
//! alone in Stage 1. Loss values are summed in f64, shard by shard.
//!
//! Determinism: the shards, their order and every draw are fixed by the batch, so the bytes of
//! a trained model do not depend on the number of threads; the wall clock only feeds the
//! progress display.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::super::error::{PolicyError, Result};
use super::super::losses::{l1_terms, squared_l2_terms};
use super::super::model::PolicyModel;
use super::super::sample::TrainingSample;
use super::super::train_loop::{Progress, TrainConfig, TrainReport, check_loss, log_step};
use super::batch::{draw_dropout, fill_inputs};
use super::gemm::Gemm;
use super::isa::Isa;
use super::layers::DenseStep;
use super::network::{Gradients, Heads, Inputs, Network, Workspace};
use super::tensors::{Slot, Tensors};
use super::vector::{self, AdamStep};

/// Samples per shard: a batch of 16 is two shards, which two cores run at once.
pub const SHARD: usize = 8;

/// What a training minimises.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Objective {
    /// Stage 1: L_2D on h_2D's targets (term `aux_l2`).
    Waypoints,
    /// L_act (term `action_l1`) + λ·L_2D (term `anchor_l2`, when λ > 0).
    Actions { anchor_weight: f64 },
}

impl Objective {
    /// L_2D's weight in the total loss: 1 when it is the whole loss (Stage 1), λ =
    /// `anchor_weight` when it anchors L_act (Stage 2; 0 = no anchor).
    fn aux_weight(self) -> f64 {
        match self {
            Objective::Waypoints => 1.0,
            Objective::Actions { anchor_weight } => anchor_weight,
        }
    }

    fn heads(self) -> Heads {
        match self {
            Objective::Waypoints => Heads {
                action: false,
                aux: true,
            },
            Objective::Actions { anchor_weight } => Heads {
                action: true,
                aux: anchor_weight > 0.0,
            },
        }
    }
}

/// The losses of one shard: sums over its samples, before the batch means.
#[derive(Clone, Copy, Debug, Default)]
struct ShardLoss {
    action_abs: f64,
    aux_squares: f64,
}

/// One shard's buffers.
struct Shard {
    work: Workspace,
    gradients: Gradients,
    d_chunks: Vec<f32>,
    d_aux: Vec<f32>,
}

/// The state of a training between steps: the parameters, the network over them, the layers'
/// packed weights, one buffer set per shard and the batch's inputs.
pub struct Step {
    pub tensors: Tensors,
    network: Network,
    objective: Objective,
    trainable: Vec<Slot>,
    accumulated: Vec<Slot>,
    steps: Vec<DenseStep>,
    shards: Vec<Shard>,
    gemm: Gemm,
    inputs: Inputs,
    isa: Isa,
    prepared: bool,
}

/// A batch's loss terms, total first.
pub type Losses = Vec<(&'static str, f64)>;

impl Step {
    /// The step of `model`'s trainable tensors, for batches of up to `batch_size`, on `isa`.
    pub fn new(
        model: &PolicyModel,
        objective: Objective,
        batch_size: usize,
        isa: Isa,
    ) -> Result<Self> {
        let tensors = Tensors::from_store(model.store())?;
        let trainable = tensors.trainable_slots();
        if trainable.is_empty() {
            return Err(PolicyError::InvalidConfig {
                field: "trainable",
                message: "no tensor is trainable in this procedure".into(),
            });
        }
        let network = Network::new(model.config(), &tensors)?;
        let accumulated = network.accumulated_slots(&tensors);
        let shards = (0..batch_size.div_ceil(SHARD))
            .map(|_| Shard {
                work: Workspace::new(Gemm::new(isa)),
                gradients: Gradients::new(&network, &tensors),
                d_chunks: Vec::new(),
                d_aux: Vec::new(),
            })
            .collect();
        Ok(Self {
            tensors,
            network,
            objective,
            trainable,
            accumulated,
            steps: Vec::new(),
            shards,
            gemm: Gemm::new(isa),
            inputs: Inputs::default(),
            isa,
            prepared: false,
        })
    }

    /// The batch's gradients (left in the first shard's buffers, see [`Step::gradients`]) and
    /// loss terms, with augmentation and dropout drawn from `rng`, on `threads` threads.
    pub fn compute(
        &mut self,
        model: &PolicyModel,
        batch: &[&TrainingSample],
        augment: &super::super::augment::AugmentConfig,
        rng: &mut ChaCha8Rng,
        threads: usize,
    ) -> Result<Losses> {
        let objective = self.objective;
        let heads = objective.heads();
        let b = batch.len();
        if b == 0 || b > self.shards.len() * SHARD {
            return Err(PolicyError::InvalidConfig {
                field: "batch_size",
                message: format!(
                    "a batch of {b} samples for a step of at most {}",
                    self.shards.len() * SHARD
                ),
            });
        }
        self.prepare_batch(model, batch, augment, rng)?;
        let aux_weight = objective.aux_weight();
        let chunk_width = model.config().action_chunk_values();
        let aux_width = model.config().aux_output_dim;
        let ranges: Vec<std::ops::Range<usize>> = (0..b.div_ceil(SHARD))
            .map(|s| s * SHARD..((s + 1) * SHARD).min(b))
            .collect();
        let pass = ShardPass {
            network: &self.network,
            tensors: &self.tensors,
            steps: &self.steps,
            inputs: &self.inputs,
            accumulated: &self.accumulated,
            batch,
            heads,
            b,
            aux_weight,
            chunk_width,
            aux_width,
        };
        let losses = run_shards(&pass, &mut self.shards, &ranges, threads);
        self.reduce_gradients(ranges.len());
        let action = losses.iter().map(|l| l.action_abs).sum::<f64>() / (b * chunk_width) as f64;
        let aux = losses.iter().map(|l| l.aux_squares).sum::<f64>() / b as f64;
        Ok(match objective {
            Objective::Waypoints => vec![("loss", aux), ("aux_l2", aux)],
            Objective::Actions { anchor_weight } if anchor_weight > 0.0 => vec![
                ("loss", action + anchor_weight * aux),
                ("action_l1", action),
                ("anchor_l2", aux),
            ],
            Objective::Actions { .. } => vec![("loss", action), ("action_l1", action)],
        })
    }

    /// The batch's inputs and draws (augmentation, then dropout), and the layers folded and
    /// packed (all of them the first time, the trainable ones after).
    fn prepare_batch(
        &mut self,
        model: &PolicyModel,
        batch: &[&TrainingSample],
        augment: &super::super::augment::AugmentConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<()> {
        let objective = self.objective;
        let heads = objective.heads();
        let b = batch.len();
        let images: Vec<_> = batch.iter().map(|s| &s.image).collect();
        let instructions: Vec<&str> = batch.iter().map(|s| s.instruction.as_str()).collect();
        let proprio: Vec<Option<&[f32]>> = match objective {
            Objective::Waypoints => Vec::new(),
            Objective::Actions { .. } => batch.iter().map(|s| s.proprio.as_deref()).collect(),
        };
        fill_inputs(
            &mut self.inputs,
            model.config(),
            model.tokenizer(),
            &images,
            &instructions,
            &proprio,
            Some((augment, rng)),
        )?;
        if heads.aux {
            draw_dropout(&mut self.inputs, model.config(), b, rng);
        }
        self.network.prepare(
            &self.tensors,
            &mut self.steps,
            self.prepared,
            &mut self.gemm,
        );
        self.prepared = true;
        Ok(())
    }

    /// Sums the shards' gradients in shard order into the first shard's, then turns the
    /// adapters' dW_eff into their LoRA gradients.
    fn reduce_gradients(&mut self, shard_count: usize) {
        // Shard gradients summed in shard order into the first, then the adapters' gradients.
        let (first, rest) = self.shards.split_at_mut(1);
        for shard in rest.iter().take(shard_count - 1) {
            first[0]
                .gradients
                .add(&shard.gradients, &self.trainable, self.isa);
        }
        let gradients = &mut first[0].gradients;
        for (id, layer) in self.network.layers.iter().enumerate() {
            if layer.train_lora {
                self.steps[id].lora_gradients(
                    layer,
                    &self.tensors,
                    self.network.lora_scale(),
                    &gradients.effective[id],
                    &mut gradients.flat,
                    &mut self.gemm,
                );
                if layer.train_base {
                    vector::add(
                        self.isa,
                        &mut gradients.flat[layer.weight.range()],
                        &gradients.effective[id],
                    );
                }
            }
        }
    }

    /// The last batch's gradients, in the layout of [`Tensors::values`] (trainable slots).
    pub fn gradients(&self) -> &[f32] {
        &self.shards[0].gradients.flat
    }

    /// Matrix-product FLOPs done so far, over every shard.
    pub fn flops(&self) -> u64 {
        self.gemm.flops() + self.shards.iter().map(|s| s.work.gemm.flops()).sum::<u64>()
    }
}

/// What every shard of a step reads: the network, its tensors and packed layers, the batch's
/// inputs and targets, and the loss's weights.
struct ShardPass<'a> {
    network: &'a Network,
    tensors: &'a Tensors,
    steps: &'a [DenseStep],
    inputs: &'a Inputs,
    accumulated: &'a [Slot],
    batch: &'a [&'a TrainingSample],
    heads: Heads,
    b: usize,
    /// L_2D's weight in the total: 1 in Stage 1, λ (`anchor_weight`) in Stage 2.
    aux_weight: f64,
    chunk_width: usize,
    aux_width: usize,
}

impl ShardPass<'_> {
    /// One shard's forward pass, its loss terms' gradients and its backward pass.
    fn run(&self, shard: &mut Shard, samples: std::ops::Range<usize>) -> ShardLoss {
        shard.gradients.zero(self.accumulated);
        self.network.forward(
            self.tensors,
            self.steps,
            self.inputs,
            samples.clone(),
            self.heads,
            &mut shard.work,
        );
        let mut loss = ShardLoss::default();
        if self.heads.action {
            let scale = 1.0 / (self.b * self.chunk_width) as f32;
            shard.d_chunks.clear();
            for (i, row) in shard
                .work
                .chunks()
                .chunks_exact(self.chunk_width)
                .enumerate()
            {
                let target = self.batch[samples.start + i]
                    .action_chunk
                    .as_deref()
                    .unwrap_or(&[]);
                l1_terms(
                    row,
                    target,
                    scale,
                    &mut loss.action_abs,
                    &mut shard.d_chunks,
                );
            }
        }
        if self.heads.aux {
            let scale = (2.0 * self.aux_weight / self.b as f64) as f32;
            shard.d_aux.clear();
            for (i, row) in shard.work.aux().chunks_exact(self.aux_width).enumerate() {
                let target = self.batch[samples.start + i]
                    .aux_target
                    .as_deref()
                    .unwrap_or(&[]);
                squared_l2_terms(row, target, scale, &mut loss.aux_squares, &mut shard.d_aux);
            }
        }
        let d_chunks = self.heads.action.then_some(shard.d_chunks.as_slice());
        let d_aux = self.heads.aux.then_some(shard.d_aux.as_slice());
        self.network.backward(
            self.tensors,
            self.steps,
            self.inputs,
            d_chunks,
            d_aux,
            &mut shard.work,
            &mut shard.gradients,
        );
        loss
    }
}

/// Runs shard i of `ranges` in group i mod the thread count, group 0 on this thread; the
/// losses in shard order.
fn run_shards(
    pass: &ShardPass<'_>,
    shards: &mut [Shard],
    ranges: &[std::ops::Range<usize>],
    threads: usize,
) -> Vec<ShardLoss> {
    let parallel = threads.clamp(1, ranges.len());
    let mut losses = vec![ShardLoss::default(); ranges.len()];
    {
        // Shard i runs in group i mod `parallel`; group 0 on this thread.
        let mut groups: Vec<Vec<(usize, &mut Shard, std::ops::Range<usize>)>> =
            (0..parallel).map(|_| Vec::new()).collect();
        for (index, (shard, range)) in shards.iter_mut().zip(ranges.iter().cloned()).enumerate() {
            groups[index % parallel].push((index, shard, range));
        }
        let run_group = |group: Vec<(usize, &mut Shard, std::ops::Range<usize>)>| {
            group
                .into_iter()
                .map(|(index, shard, range)| (index, pass.run(shard, range)))
                .collect::<Vec<_>>()
        };
        let results = std::thread::scope(|scope| {
            let mut groups = groups.into_iter();
            let local = groups.next().unwrap_or_default();
            let handles: Vec<_> = groups
                .map(|group| scope.spawn(|| run_group(group)))
                .collect();
            let mut results = run_group(local);
            for handle in handles {
                results.extend(handle.join().expect("a shard thread panicked"));
            }
            results
        });
        for (index, loss) in results {
            losses[index] = loss;
        }
    }
    losses
}

/// Trains the tensors of `model` its store marks trainable, `config.steps` steps, each on the
/// samples `next_batch` returns; `threads` says before each step how many threads it may use.
pub fn train<'s>(
    model: &mut PolicyModel,
    objective: Objective,
    config: &TrainConfig,
    mut next_batch: impl FnMut() -> Vec<&'s TrainingSample>,
    progress: &mut dyn FnMut(&Progress<'_>),
    threads: &(dyn Fn(usize) -> usize + Sync),
) -> Result<TrainReport> {
    config.validate()?;
    let isa = Isa::detected();
    let mut step_state = Step::new(model, objective, config.batch_size, isa)?;
    let length = step_state.tensors.values.len();
    let (mut first_moment, mut second_moment) = (vec![0f32; length], vec![0f32; length]);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut report = TrainReport::default();
    let start = Instant::now();
    for step in 0..config.steps {
        let lr = config.optimizer.learning_rate(step, config.steps);
        let batch = next_batch();
        let shards = batch.len().div_ceil(SHARD);
        let values =
            step_state.compute(model, &batch, &config.augment, &mut rng, threads(shards))?;
        check_loss(&values, step)?;
        let Step {
            tensors,
            shards,
            trainable,
            ..
        } = &mut step_state;
        adamw_step(
            tensors,
            &shards[0].gradients.flat,
            &mut first_moment,
            &mut second_moment,
            trainable,
            config,
            lr,
            step,
            isa,
        );
        log_step(
            &mut report,
            progress,
            &values,
            lr,
            step,
            config.steps,
            start,
        );
    }
    step_state.tensors.write_back(model.store_mut())?;
    Ok(report)
}

/// One AdamW update of every trainable slot (PyTorch's `AdamW`, step t = `step` + 1).
#[allow(clippy::too_many_arguments)]
fn adamw_step(
    tensors: &mut Tensors,
    gradients: &[f32],
    first_moment: &mut [f32],
    second_moment: &mut [f32],
    trainable: &[Slot],
    config: &TrainConfig,
    lr: f64,
    step: usize,
    isa: Isa,
) {
    let c = &config.optimizer;
    let t = (step + 1) as i32;
    let k = AdamStep {
        decay: (1.0 - lr * c.weight_decay) as f32,
        beta1: c.beta1 as f32,
        beta2: c.beta2 as f32,
        step_size: (lr / (1.0 - c.beta1.powi(t))) as f32,
        bias2_sqrt: (1.0 - c.beta2.powi(t)).sqrt() as f32,
        eps: c.eps as f32,
    };
    for slot in trainable {
        let range = slot.range();
        vector::adamw(
            isa,
            &mut tensors.values[range.clone()],
            &gradients[range.clone()],
            &mut first_moment[range.clone()],
            &mut second_moment[range],
            k,
        );
    }
}

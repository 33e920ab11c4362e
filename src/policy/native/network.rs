//! The mini OpenVLA-OFT policy of `src/policy/model.rs` as one forward and one backward pass on
//! flat buffers, for one shard of a batch: φ_v (patch embedding, positions, pre-norm transformer
//! blocks with LoRA, final norm), the projector, the LM (instruction embedding, optional proprio
//! token, action queries, transformer blocks with LoRA), φ_a (with the skip to the projected
//! visual tokens and the state) and h_2D (with dropout). The tensors, their names and the
//! arithmetic are the candle model's; `tests.rs` holds the two paths equal to rounding, outputs
//! and gradients alike.
//!
//! What is computed is what is read: the last LM block computes its attention output, MLP and
//! norm only for the action-query rows (φ_a reads nothing else of the LM), and a backward pass
//! stops at the first layer with nothing trainable before it (the patch embedding is frozen in
//! every procedure that runs here).
//!
//! Shapes per shard of `b` samples: patches `(b·N, P·P·3)`, visual tokens `(b·N, vision_width)`,
//! projected `(b·N, lm_width)`, LM rows `(b·S, lm_width)` with S = N + T (+ 1) + Q, query rows
//! `(b·Q, lm_width)`, chunks `(b, L·7)`, h_2D's output `(b, aux_output_dim)`.

use super::super::config::ModelConfig;
use super::super::error::{PolicyError, Result};
use super::gemm::{Gemm, View, Write};
use super::layers::{Dense, DenseStep, Norm};
use super::tensors::{Slot, Tensors};
use super::vector;
use block::BlockActivations;
pub use buffers::{Gradients, Workspace};

mod aux_head;
mod block;
mod buffers;
mod dense;
mod lm;

/// Additive key mask of padded instruction tokens (the candle model's).
pub const MASKED: f32 = -1e9;

/// One transformer block: indices of its dense layers in [`Network::layers`] and its norms.
#[derive(Clone, Debug)]
struct Block {
    norm1: Norm,
    qkv: usize,
    out: usize,
    norm2: Norm,
    fc1: usize,
    fc2: usize,
    heads: usize,
}

/// The inputs of a batch (all shards), built by the caller.
#[derive(Clone, Debug, Default)]
pub struct Inputs {
    /// `(B·N, P·P·3)` in [-1, 1].
    pub patches: Vec<f32>,
    /// `(B, T)` token ids.
    pub token_ids: Vec<u32>,
    /// `(B, S)` additive key mask of the LM.
    pub key_mask: Vec<f32>,
    /// `(B, proprio_dim)` normalized states (zeros where absent) and `(B)` 1/0 presence.
    pub proprio: Option<(Vec<f32>, Vec<f32>)>,
    /// Per hidden layer of h_2D, `(B, width)` dropout factors (0 or 1/(1 − p)); empty: none.
    pub dropout: Vec<Vec<f32>>,
}

/// Which heads a pass computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Heads {
    pub action: bool,
    pub aux: bool,
}

/// The network's tensors by role, and the sizes.
#[derive(Clone, Debug)]
pub struct Network {
    config: ModelConfig,
    lora_scale: f32,
    pub(super) layers: Vec<Dense>,
    patch_embed: usize,
    positions: Slot,
    vision: Vec<Block>,
    vision_norm: Norm,
    projector: [usize; 2],
    token_embedding: Slot,
    queries: Slot,
    train_queries: bool,
    lm_positions: Slot,
    lm: Vec<Block>,
    lm_norm: Norm,
    action_head: Vec<usize>,
    aux_head: Vec<usize>,
    /// The learned no-state token, whether it trains, and the proprio projector's layers.
    proprio: Option<(Slot, bool, [usize; 2])>,
}

impl Network {
    /// The network of a model with `config` over `tensors`; fails when a tensor trains that this
    /// pass does not train (the patch embedding, positions, the token embedding, φ_v's or the
    /// LM's base weights).
    pub fn new(config: &ModelConfig, tensors: &Tensors) -> Result<Self> {
        let mut layers = Vec::new();
        let mut dense = |prefix: &str, split: Option<usize>| -> Result<usize> {
            let layer = Dense::of(tensors, prefix)?;
            layers.push(match split {
                Some(at) => layer.split_at(at),
                None => layer,
            });
            Ok(layers.len() - 1)
        };
        let mut block = |prefix: String, width: usize, heads: usize| -> Result<Block> {
            Ok(Block {
                norm1: Norm::of(tensors, &format!("{prefix}.norm1"))?,
                qkv: dense(&format!("{prefix}.qkv"), Some(width))?,
                out: dense(&format!("{prefix}.attention_out"), None)?,
                norm2: Norm::of(tensors, &format!("{prefix}.norm2"))?,
                fc1: dense(&format!("{prefix}.fc1"), None)?,
                fc2: dense(&format!("{prefix}.fc2"), None)?,
                heads,
            })
        };
        let vision = (0..config.vision_depth)
            .map(|i| {
                block(
                    format!("vision.block{i}"),
                    config.vision_width,
                    config.vision_heads,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let lm = (0..config.lm_depth)
            .map(|i| block(format!("lm.block{i}"), config.lm_width, config.lm_heads))
            .collect::<Result<Vec<_>>>()?;
        let mut dense = |prefix: &str| -> Result<usize> {
            let layer = Dense::of(tensors, prefix)?;
            // The heads run on one row per sample (see `Dense::narrow`).
            let head = ["action_head.", "aux_head.", "proprio."]
                .iter()
                .any(|p| prefix.starts_with(p));
            layers.push(if head { layer.narrow() } else { layer });
            Ok(layers.len() - 1)
        };
        let patch_embed = dense("vision.patch_embed")?;
        let projector = [dense("projector.fc0")?, dense("projector.fc1")?];
        let action_head = (0..2)
            .map(|i| dense(&format!("action_head.fc{i}")))
            .collect::<Result<Vec<_>>>()?;
        let aux_head = (0..4)
            .map(|i| dense(&format!("aux_head.fc{i}")))
            .collect::<Result<Vec<_>>>()?;
        let proprio = if config.proprio_dim > 0 {
            Some((
                tensors.slot("proprio.missing")?,
                tensors.is_trainable("proprio.missing"),
                [
                    dense("proprio.projector.fc0")?,
                    dense("proprio.projector.fc1")?,
                ],
            ))
        } else {
            None
        };
        let network = Self {
            config: config.clone(),
            lora_scale: config.lora_scale() as f32,
            patch_embed,
            positions: tensors.slot("vision.positions")?,
            vision,
            vision_norm: Norm::of(tensors, "vision.norm")?,
            projector,
            token_embedding: tensors.slot("lm.token_embedding")?,
            queries: tensors.slot("lm.action_queries")?,
            train_queries: tensors.is_trainable("lm.action_queries"),
            lm_positions: tensors.slot("lm.positions")?,
            lm,
            lm_norm: Norm::of(tensors, "lm.norm")?,
            action_head,
            aux_head,
            proprio,
            layers,
        };
        network.check_trainable(tensors)?;
        Ok(network)
    }

    fn check_trainable(&self, tensors: &Tensors) -> Result<()> {
        let blocks = self.vision.iter().chain(&self.lm);
        let base_trains = blocks
            .flat_map(|b| [b.qkv, b.out, b.fc1, b.fc2])
            .chain([self.patch_embed])
            .any(|i| self.layers[i].train_base);
        let unsupported = tensors.trainable().iter().find(|name| {
            matches!(
                name.as_str(),
                "vision.positions" | "lm.token_embedding" | "lm.positions"
            )
        });
        if let Some(name) = unsupported {
            return Err(PolicyError::InvalidConfig {
                field: "trainable",
                message: format!("the native step does not train `{name}`"),
            });
        }
        if base_trains
            || self
                .vision
                .iter()
                .chain(&self.lm)
                .any(|b| b.norm1.trains || b.norm2.trains)
        {
            return Err(PolicyError::InvalidConfig {
                field: "trainable",
                message: "the native step trains the transformer blocks through their LoRA \
                          adapters only (pre-training trains the base weights)"
                    .into(),
            });
        }
        Ok(())
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    pub fn lora_scale(&self) -> f32 {
        self.lora_scale
    }

    /// LM rows per sample.
    fn sequence(&self) -> usize {
        self.config.lm_sequence_len()
    }

    /// Folds and packs every layer (`only_trainable`: just the ones whose tensors move).
    pub fn prepare(
        &self,
        tensors: &Tensors,
        steps: &mut Vec<DenseStep>,
        only_trainable: bool,
        gemm: &mut Gemm,
    ) {
        steps.resize_with(self.layers.len(), DenseStep::default);
        for (layer, step) in self.layers.iter().zip(steps.iter_mut()) {
            if !only_trainable || layer.trains() {
                step.prepare(layer, tensors, self.lora_scale, gemm);
            }
        }
    }

    /// The forward pass of samples `samples` of `inputs` into `work`.
    pub fn forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        samples: std::ops::Range<usize>,
        heads: Heads,
        work: &mut Workspace,
    ) {
        let c = &self.config;
        let b = samples.len();
        let n = c.num_patches();
        work.samples = samples.clone();
        work.heads = heads;
        // φ_v.
        let patch_values = c.patch_values();
        let patches =
            &inputs.patches[samples.start * n * patch_values..samples.end * n * patch_values];
        let width = c.vision_width;
        let rows = b * n;
        let mut embedded = std::mem::take(&mut work.embedded);
        embedded.resize(rows * width, 0.0);
        let layer = &self.layers[self.patch_embed];
        steps[self.patch_embed].forward(
            layer,
            tensors,
            0,
            View::rows(patches, rows, patch_values),
            &mut embedded,
            width,
            &mut work.gemm,
        );
        let positions = tensors.get(&self.positions);
        for token in embedded.chunks_exact_mut(n * width) {
            vector::add(work.gemm.isa(), token, positions);
        }
        work.embedded = embedded;
        let zeros = vec![0f32; n];
        let masks: Vec<&[f32]> = vec![&zeros; b];
        work.vision
            .resize_with(self.vision.len(), BlockActivations::default);
        for (i, block) in self.vision.iter().enumerate() {
            let (before, after) = work.vision.split_at_mut(i);
            let input = if i == 0 {
                &work.embedded
            } else {
                &before[i - 1].output
            };
            after[0].forward(
                self,
                block,
                tensors,
                steps,
                input,
                b,
                n,
                n,
                &masks,
                &mut work.gemm,
            );
        }
        let last = work.vision.last().map_or(&work.embedded, |a| &a.output);
        work.vision_norm
            .forward(&self.vision_norm, tensors, last, rows, &work.gemm);
        // The projector.
        let lm_width = c.lm_width;
        let [p0, p1] = self.projector;
        work.projector_pre.resize(rows * lm_width, 0.0);
        steps[p0].forward(
            &self.layers[p0],
            tensors,
            0,
            View::rows(&work.vision_norm.output, rows, width),
            &mut work.projector_pre,
            lm_width,
            &mut work.gemm,
        );
        work.projector_post.resize(rows * lm_width, 0.0);
        vector::gelu(
            work.gemm.isa(),
            &work.projector_pre,
            &mut work.projector_post,
        );
        work.projected.resize(rows * lm_width, 0.0);
        steps[p1].forward(
            &self.layers[p1],
            tensors,
            0,
            View::rows(&work.projector_post, rows, lm_width),
            &mut work.projected,
            lm_width,
            &mut work.gemm,
        );
        if heads.aux {
            self.aux_forward(tensors, steps, inputs, work);
        }
        if heads.action {
            self.lm_forward(tensors, steps, inputs, work);
        }
    }

    /// The backward pass of the last forward in `work`, from the losses' gradients with respect
    /// to the chunks (`(b, L·7)`) and h_2D's output (`(b, aux_output_dim)`), into `gradients`.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        d_chunks: Option<&[f32]>,
        d_aux: Option<&[f32]>,
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let rows = b * n;
        let mut d_projected = std::mem::take(&mut work.d_projected);
        d_projected.clear();
        d_projected.resize(rows * width, 0.0);
        if let Some(d_chunks) = d_chunks {
            self.lm_backward(
                tensors,
                steps,
                inputs,
                d_chunks,
                &mut d_projected,
                work,
                gradients,
            );
        }
        if let Some(d_aux) = d_aux {
            self.aux_backward(
                tensors,
                steps,
                inputs,
                d_aux,
                &mut d_projected,
                work,
                gradients,
            );
        }
        let isa = work.gemm.isa();
        // The projector.
        let [p0, p1] = self.projector;
        let mut d_post = std::mem::take(&mut work.d_hidden);
        d_post.resize(rows * width, 0.0);
        self.dense_backward(
            tensors,
            steps,
            p1,
            View::rows(&work.projector_post, rows, width),
            &d_projected,
            0,
            Some((&mut d_post, width, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let mut d_pre = std::mem::take(&mut work.d_hidden2);
        d_pre.resize(rows * width, 0.0);
        vector::gelu_backward(isa, &work.projector_pre, &d_post, &mut d_pre, false);
        let vision_width = c.vision_width;
        let vision_trains = self.vision_trains();
        let mut d_normed = std::mem::take(&mut work.d_normed);
        d_normed.resize(rows * vision_width, 0.0);
        let target = vision_trains.then_some((&mut d_normed[..], vision_width, Write::Set));
        self.dense_backward(
            tensors,
            steps,
            p0,
            View::rows(&work.vision_norm.output, rows, vision_width),
            &d_pre,
            0,
            target,
            &mut work.gemm,
            gradients,
        );
        work.d_projected = d_projected;
        work.d_hidden = d_post;
        work.d_hidden2 = d_pre;
        if vision_trains {
            let mut d_stream = std::mem::take(&mut work.d_stream);
            d_stream.resize(rows * vision_width, 0.0);
            let mut scratch = std::mem::take(&mut work.scratch);
            work.vision_norm.backward(
                &self.vision_norm,
                tensors,
                &d_normed,
                &mut d_stream,
                false,
                &mut gradients.flat,
                &mut scratch,
                &work.gemm,
            );
            work.scratch = scratch;
            for i in (0..self.vision.len()).rev() {
                let mut acts = std::mem::take(&mut work.vision[i]);
                let needs_input = i > 0;
                self.block_backward(
                    &self.vision[i],
                    tensors,
                    steps,
                    &mut acts,
                    &d_stream,
                    b,
                    n,
                    n,
                    needs_input,
                    work,
                    gradients,
                );
                if needs_input {
                    std::mem::swap(&mut d_stream, &mut acts.d_input);
                }
                work.vision[i] = acts;
            }
            work.d_stream = d_stream;
        }
        work.d_normed = d_normed;
    }

    /// The trainable slots a pass adds its gradient into (everything but the weights of dense
    /// layers, which it writes whole), for [`Gradients::zero`].
    pub fn accumulated_slots(&self, tensors: &Tensors) -> Vec<Slot> {
        let written: Vec<&Slot> = self
            .layers
            .iter()
            .filter(|l| l.train_base)
            .map(|l| &l.weight)
            .collect();
        tensors
            .trainable_slots()
            .into_iter()
            .filter(|slot| !written.contains(&slot))
            .collect()
    }

    /// Whether anything in φ_v trains (its backward pass can stop at the projector otherwise).
    fn vision_trains(&self) -> bool {
        self.vision.iter().any(|b| {
            [b.qkv, b.out, b.fc1, b.fc2]
                .iter()
                .any(|&i| self.layers[i].trains())
        }) || self.vision_norm.trains
    }
}

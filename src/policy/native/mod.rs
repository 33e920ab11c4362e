//! The policy's forward and backward passes written out on flat f32 buffers, without candle's
//! autograd: the training step of Stage 1, Stage 2 and behaviour cloning, and inference. The
//! candle model (`src/policy/model.rs`) stays the reference, which the tests hold this path to.
//!
//! Why: at the mini policy's sizes (16–28 tokens of width 64, batch 16) a candle step spends
//! about half its time outside matrix products (elementwise kernels compiled for baseline
//! x86-64, a zero-filled gradient buffer and an add per graph node, allocation), and the
//! `gemm` crate's results depend on the CPU's cache sizes and instruction set. Here every buffer
//! is allocated once per training, the matrix products are one fixed chain of fused
//! multiply-adds per element (`gemm.rs`), the elementwise kernels are compiled for AVX2 + FMA
//! where the CPU has it and give the same bytes without it (`isa.rs`, `vector.rs`), the last LM
//! block computes only the rows φ_a reads, and a batch is cut into fixed shards whose gradients
//! are summed in shard order, so the result does not depend on how many threads ran them.
//!
//! Files: `isa.rs` (instruction-set choice), `math.rs` (f32 exp and erf), `gemm.rs` (matrix
//! products), `vector.rs` (elementwise and row kernels, AdamW), `attention.rs` (one sample's
//! multi-head attention, both passes), `tensors.rs` (the parameters as one flat buffer),
//! `layers.rs` (dense layers with folded LoRA, layer norms), `network.rs` (the model's two
//! passes over one shard; `network/` holds the LM and φ_a, h_2D, a transformer block, a dense
//! layer's backward and the shard's buffers), `trainer.rs` (batches, shards, threads, losses, the optimiser).

#[macro_use]
mod multiversion;

pub mod attention;
pub mod batch;
pub mod gemm;
pub mod inference;
pub mod isa;
pub mod layers;
pub mod math;
pub mod network;
pub mod tensors;
pub mod trainer;
pub mod vector;

#[cfg(test)]
mod tests;

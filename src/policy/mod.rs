//! The policy: a small OpenVLA-OFT-shaped vision-language-action model trained on CPU with
//! candle, and every training procedure of the GRA paper's protocol as a plain function.
//!
//! Start here: [`PolicyModel`] (architecture, inference), [`ModelConfig`] (all sizes; defaults =
//! the `mini` scale), the data interface [`TrainingSample`] / [`PolicyDataset`], the procedures
//! [`pretrain`], [`stage1`], [`stage2`], [`bc`], [`train_idm`] / [`IdmModel::pseudo_label`], and
//! the diagnostics [`train_probe`] and [`teacher_forced_error`]; the adapters from episode
//! datasets ([`policy_dataset`], [`idm_episodes`], [`pseudo_label`]) and the closed-loop
//! [`TrainedPolicy`].
//!
//! Architecture invariant: a plain library. No I/O (checkpoints are bytes), no clock reaching an
//! output, every random draw from an explicit seed; the same inputs give the same checkpoint
//! bytes on a given machine.

mod action_error;
mod augment;
mod checkpoint;
mod config;
mod dataset_adapter;
mod error;
mod finetune;
mod idm;
mod idm_training;
mod kernels;
mod linear;
mod losses;
mod mlp;
mod mode;
mod model;
pub mod native;
mod optimizer;
mod params;
mod pretrain;
mod probe;
mod regressor;
mod regressor_fit;
mod sample;
mod tokenizer;
mod train_loop;
mod trained_policy;
mod transformer;

#[cfg(test)]
mod test_data;
#[cfg(test)]
mod tests;

pub use action_error::{ActionBounds, ActionErrorReport, teacher_forced_error};
pub use augment::AugmentConfig;
pub use checkpoint::{FORMAT as CHECKPOINT_FORMAT, METADATA_KEY as CHECKPOINT_METADATA_KEY};
pub use config::{ModelConfig, ProprioBounds};
pub use dataset_adapter::{
    AuxTarget, SampleOptions, consecutive_runs, idm_episodes, policy_dataset, pseudo_label,
    renormalize_actions, row_ee_normalized, row_image,
};
pub use error::{PolicyError, Result};
pub use finetune::{
    BcConfig, DEFAULT_SYNTHETIC_FRACTION, Stage2Config, Threads, bc, stage1, stage2,
};
pub use idm::{IdmEpisode, IdmModel};
pub use idm_training::{IdmConfig, IdmReport, train_idm};
pub use model::{FeatureSource, InputBatch, PolicyModel};
pub use optimizer::OptimizerConfig;
pub use params::ParamStore;
pub use pretrain::{DEFAULT_MASK_RATIO, PretrainConfig, pretrain};
pub use probe::{ProbeConfig, ProbeResult, fraction_within_px, train_probe};
pub use sample::{BatchSampler, PolicyDataset, TargetKind, TrainingSample};
pub use tokenizer::Tokenizer;
pub use train_loop::{Progress, TrainConfig, TrainReport};
pub use trained_policy::TrainedPolicy;

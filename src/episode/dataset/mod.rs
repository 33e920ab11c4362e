//! The dataset side: episodes turned into what training reads, and LeRobot and RLDS datasets.
//!
//! - [`action_chunks`]: Δa per step, chunks of L actions with OFT's drop-tail rule or padding.
//! - [`action_normalization`]: OpenVLA-OFT's bounds_q99 statistics and normalization.
//! - [`proprio`]: the robot state of a row (TCP position, gripper opening).
//! - [`frame_resize`]: frames to the model resolution (area averaging).
//! - [`real_dataset`], [`syn_dataset`]: the rows of the real (y^r) and generated (y^s) datasets.
//! - [`training_dataset`]: the binary training-dataset file (pixels memory-mapped on load).
//! - [`dataset_split`]: episode-level train/validation splits.
//! - [`lerobot`]: LeRobot's v3.0 dataset format, written and read.
//! - [`rlds`]: RLDS episodes in TFDS's format (TFRecord shards), written.

pub mod action_chunks;
pub mod action_normalization;
pub mod dataset_split;
pub mod frame_resize;
pub mod lerobot;
pub mod proprio;
pub mod real_dataset;
pub mod rlds;
pub mod syn_dataset;
pub mod training_dataset;

pub use action_chunks::{ChunkParams, TailRule, episode_delta_actions};
pub use action_normalization::{ActionStats, GripperMode, NormalizationParams};
pub use dataset_split::{EpisodeSplit, split_episodes};
pub use real_dataset::{RealDatasetParams, build_real_dataset};
pub use syn_dataset::{SynDatasetParams, SynVideo, build_syn_dataset};
pub use training_dataset::{DatasetInfo, DatasetKind, RealDataset, SynDataset, TrainingDataset};

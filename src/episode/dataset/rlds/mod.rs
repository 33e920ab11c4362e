//! RLDS datasets in TFDS's on-disk format: episodes out as TFRecord shards of
//! `tf.train.Example`s with TFDS's `dataset_info.json` and `features.json`, so that
//! `tfds.builder_from_directory` (and `tfds.builder(name, data_dir=…)`, which OpenVLA-OFT's
//! RLDS loader calls) opens them without a builder class.
//!
//! ```text
//! DIR/<name>/<version>/
//! ├── dataset_info.json                     name, version, file format, the train split's
//! │                                         shard lengths and bytes
//! ├── features.json                         the FeaturesDict: steps (a Dataset) + episode_metadata
//! └── <name>-train.tfrecord-XXXXX-of-NNNNN  one record per episode
//! ```
//!
//! The layout follows what TFDS itself writes (tensorflow/datasets,
//! `tensorflow_datasets/core/`: `dataset_info.py` for `dataset_info.json`,
//! `features/feature.py` for `features.json`, `example_serializer.py` for the records, in which
//! nested names are joined with `/` and a `Dataset` feature's steps are stacked, and
//! `naming.py` for the shard names), checked against a dataset TFDS 4.9.9 wrote; the features
//! follow the RLDS episodes of OpenVLA-OFT's LIBERO data (`steps` with `observation/image`,
//! `observation/state`, `action`, `language_instruction`, `is_first`, `is_last`,
//! `is_terminal`, `reward`, `discount`), plus the joints and the waypoints y^r
//! (`docs/formats.md`, "RLDS datasets").
//!
//! - [`crc32c`]: CRC-32C and TFRecord's mask. [`tfrecord`]: record framing.
//! - [`example`]: the `tf.train.Example` protobuf encoding.
//! - [`features`]: the feature list and `features.json`.
//! - [`writer`]: episodes → the dataset folder.
//!
//! This module does file I/O on one dataset folder and nothing else (no engine, store or CLI).

pub mod crc32c;
pub mod error;
pub mod example;
pub mod features;
pub mod tfrecord;
pub mod writer;

pub use error::RldsError;
pub use writer::{
    OptionProblem, RldsOptions, RldsSummary, step_state, version_dir, write_rlds_dataset,
};

/// The one split gra-repro writes.
pub const SPLIT: &str = "train";
pub const DATASET_INFO_FILE: &str = "dataset_info.json";
pub const FEATURES_FILE: &str = "features.json";

/// `<name>-train.tfrecord-XXXXX-of-NNNNN` (TFDS's `{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}`).
pub fn shard_file_name(name: &str, index: usize, total: usize) -> String {
    format!("{name}-{SPLIT}.tfrecord-{index:05}-of-{total:05}")
}

#[cfg(test)]
mod tests;

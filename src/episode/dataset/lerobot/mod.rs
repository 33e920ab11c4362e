//! LeRobot datasets in LeRobot's current on-disk format (`codebase_version` "v3.0"): episodes
//! out as Parquet data files with LeRobot's metadata, and such a dataset back in as episodes.
//!
//! The layout follows LeRobot's own code (huggingface/lerobot, `src/lerobot/datasets/`:
//! `utils.py` for the path templates and `DatasetInfo`, `io_utils.py` for how the metadata
//! files are written and read, `dataset_metadata.py` for the per-episode rows,
//! `feature_utils.py` for the feature → Hugging Face `datasets` type mapping,
//! `compute_stats.py` for `meta/stats.json`):
//!
//! ```text
//! DIR/
//! ├── meta/
//! │   ├── info.json                      codebase_version, fps, counts, path templates, features
//! │   ├── stats.json                     per feature: min, max, mean, std, count
//! │   ├── tasks.parquet                  task (the instruction text, pandas index), task_index
//! │   ├── episodes/chunk-000/file-000.parquet   one row per episode (LeRobot's columns)
//! │   └── gra_repro.toml                 what LeRobot has no field for (see `extra`)
//! └── data/chunk-CCC/file-FFF.parquet    one row per frame, one row group per episode
//! ```
//!
//! Frames are the `image` dtype: an Arrow struct `{bytes: binary, path: string}` holding the
//! PNG (Hugging Face `datasets`' `Image` storage), so LeRobot reads them without videos.
//! Numbers the training rows are computed from (joint state, EE pose, actions) are `float64`,
//! so reading a dataset back gives the same episodes bit for bit; see `docs/formats.md`,
//! "LeRobot datasets", for the feature list.
//!
//! This module does file I/O on one dataset folder and nothing else (no engine, store or CLI).

pub mod error;
pub mod extra;
pub mod info;
pub mod mapping;
mod page_check;
mod parquet_files;
pub mod reader;
pub mod stats;
pub mod video;
pub mod writer;

pub use error::LeRobotError;
pub use extra::GraReproExtra;
pub use info::{Feature, Features, LeRobotInfo};
pub use mapping::{FeatureMapping, GripperMapping};
pub use reader::{
    LeRobotRead, MappedSetup, read_info, read_lerobot_dataset, read_mapped_lerobot_dataset,
};
pub use writer::{ExportOptions, ExportSummary, write_lerobot_dataset};

/// The LeRobot format this module writes and reads.
pub const CODEBASE_VERSION: &str = "v3.0";

/// File names inside a dataset (LeRobot's `utils.py` constants).
pub const INFO_PATH: &str = "meta/info.json";
pub const STATS_PATH: &str = "meta/stats.json";
pub const TASKS_PATH: &str = "meta/tasks.parquet";
pub const EPISODES_DIR: &str = "meta/episodes";
pub const EXTRA_PATH: &str = "meta/gra_repro.toml";
/// Templates of `info.json` (`data_path`, `video_path`), as LeRobot formats them.
pub const DATA_PATH_TEMPLATE: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const VIDEO_PATH_TEMPLATE: &str =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// Feature names of the datasets gra-repro writes (besides the image, whose name carries the
/// camera: [`image_feature`]).
pub const STATE: &str = "observation.state";
pub const EE_POSE: &str = "observation.ee_pose";
pub const WAYPOINTS: &str = "observation.waypoints";
pub const WAYPOINTS_VALID: &str = "observation.waypoints_valid";
pub const ACTION: &str = "action";
pub const TIMESTAMP: &str = "timestamp";
pub const FRAME_INDEX: &str = "frame_index";
pub const EPISODE_INDEX: &str = "episode_index";
pub const INDEX: &str = "index";
pub const TASK_INDEX: &str = "task_index";

/// `observation.images.<camera>`.
pub fn image_feature(camera: &str) -> String {
    format!("observation.images.{camera}")
}

/// `data/chunk-CCC/file-FFF.parquet` (also `meta/episodes/…` with another prefix).
pub fn chunk_file_path(prefix: &str, chunk_index: usize, file_index: usize) -> String {
    format!("{prefix}/chunk-{chunk_index:03}/file-{file_index:03}.parquet")
}

#[cfg(test)]
mod tests;

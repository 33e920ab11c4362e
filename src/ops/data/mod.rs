//! `data.*`: ops that build training data: the real and synthetic datasets, the HaMeR
//! importer, IDM pseudo-labels, LeRobot datasets out and in, and RLDS datasets out
//! (docs/formats.md).

pub mod episode_inputs;
pub mod import_hamer;
pub mod lerobot_dataset;
pub mod lerobot_export;
pub mod pseudo_label;
pub mod real_dataset;
pub mod rlds_export;
pub mod syn_dataset;

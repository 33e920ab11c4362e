//! The recording side: robot logs on disk, in and out.
//!
//! Reading (one streaming pass per file, bounded memory):
//! - [`rosbag2_folder`]: a rosbag2 folder's split files in `metadata.yaml`'s order.
//! - [`mcap_scan`]: the records of one MCAP file, read from disk a record at a time, chunks
//!   decompressed (bounded), CRCs checked; every failure a typed error with its place.
//! - [`cdr`], [`ros2_messages`]: the ROS 2 messages the layout uses, in CDR.
//! - [`mapping`], [`layout`]: which topic plays which role; gra-repro's own layout;
//!   [`mapping_template`]: a mapping skeleton filled from a recording's topics.
//! - [`gather`]: the pass over a recording's files into streams (frames located, not held).
//! - [`mcap_reader`]: the streams assembled into an [`crate::episode::Episode`] on the control
//!   clock, with [`joint_selection`], [`tf_tree`], [`calibration_file`],
//!   [`calibration_check`], [`resample`] and [`frame_codec`] (PNG, JPEG, raw frames).
//! - [`frame_pass`]: the second pass, the frames the control clock shows, decoded a batch at
//!   a time and kept, mapped (resized) or only checked ([`FrameUse`]).
//! - [`episode_check`]: that read as a report; [`mcap_info`]: what any MCAP file holds;
//!   [`folder`]: the recordings of a folder, the one rule every reader uses.
//!
//! Writing: [`mcap_writer`] with [`robot_frames`] (what viewers need to draw the robot).

pub mod calibration_check;
pub mod calibration_file;
pub mod cdr;
pub mod episode_check;
pub mod folder;
pub mod frame_codec;
pub mod frame_pass;
pub mod gather;
pub mod joint_selection;
pub mod layout;
pub mod mapping;
pub mod mapping_template;
pub mod mcap_info;
pub mod mcap_reader;
pub mod mcap_scan;
pub mod mcap_writer;
pub mod record_lengths;
pub mod resample;
pub mod robot_frames;
pub mod ros2_messages;
pub mod rosbag2_folder;
pub mod tf_tree;

pub use episode_check::{
    CheckReport, Problem, check_episode, check_episode_bytes, check_recording,
};
pub use frame_pass::FrameUse;
pub use mapping::EpisodeMapping;
pub use mcap_info::{McapInfo, mcap_info, mcap_info_bytes};
pub use mcap_reader::{
    GapPolicy, ReadOptions, ReadReport, ReadSetup, read_episode, read_episode_bytes, read_recording,
};
pub use mcap_writer::{
    ChunkCompression, EpisodeWriter, PngEffort, WriterOptions, episode_to_mcap_bytes, write_episode,
};
pub use resample::{Interpolation, ResampleRule};

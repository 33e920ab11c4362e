//! `check`: validates a recording (an MCAP file or a rosbag2 folder) the way the pipeline
//! reads it, through the same reader and the same mapping, and lists every problem in one
//! report, each with its topic and log time where it has one and the fix: missing or mistyped
//! topics (with "map it with …" when a topic of the right type has another name), joints
//! that are not in the joint states, missing extrinsics, a recorded calibration that
//! disagrees with the recipe's camera, NaNs, clocks running backwards, gaps, undecodable
//! frames. It demands nothing the pipeline does not need (no attachments, no metadata record
//! when the mapping supplies its facts). A file that is not readable MCAP at all (missing,
//! truncated, bad CRC) is an `Err`: nothing else can be checked.

use super::frame_pass::FrameUse;
use super::gather::Part;
use super::mcap_reader::{ReadOptions, ReadSetup, read_parts, read_recording};
use crate::episode::error::EpisodeError;
use std::fmt;
use std::path::{Path, PathBuf};

/// One thing wrong with the recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Problem {
    pub topic: Option<String>,
    pub log_time_ns: Option<u64>,
    pub message: String,
    /// What to do about it, where the reader knows.
    pub fix: Option<String>,
}

/// The verdict on one recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CheckReport {
    pub file: PathBuf,
    /// The image topic read.
    pub image_topic: String,
    /// Control steps of the episode (0 when it has problems).
    pub steps: usize,
    /// What the reader derived because the recording lacks it.
    pub derived: Vec<String>,
    pub problems: Vec<Problem>,
}

impl CheckReport {
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_ok() {
            return writeln!(
                f,
                "{}: valid episode ({} steps, image `{}`{})",
                self.file.display(),
                self.steps,
                self.image_topic,
                if self.derived.is_empty() {
                    String::new()
                } else {
                    format!("; derived: {}", self.derived.join(", "))
                }
            );
        }
        writeln!(
            f,
            "{}: {} problem(s)",
            self.file.display(),
            self.problems.len()
        )?;
        for p in &self.problems {
            let place = match (&p.topic, p.log_time_ns) {
                (Some(t), Some(ns)) if !p.message.contains(&ns.to_string()) => {
                    format!("{t} @ {ns} ns: ")
                }
                (Some(t), None) if !p.message.contains(t.as_str()) => format!("{t}: "),
                _ => String::new(),
            };
            writeln!(f, "  - {place}{}", p.message)?;
            if let Some(fix) = &p.fix {
                writeln!(f, "    fix: {fix}")?;
            }
        }
        Ok(())
    }
}

/// Checks the recording at `path` (an MCAP file or a rosbag2 folder). Every frame the
/// pipeline would use is decoded and checked, none is kept.
pub fn check_recording(
    path: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
) -> Result<CheckReport, EpisodeError> {
    let setup = ReadSetup {
        frames: FrameUse::CheckOnly,
        ..*setup
    };
    report_of(path, options, &setup, read_recording(path, options, &setup))
}

/// Checks an episode file of gra-repro's layout at `control_hz`.
pub fn check_episode(path: &Path, control_hz: f64) -> Result<CheckReport, EpisodeError> {
    let options = ReadOptions {
        control_hz,
        ..Default::default()
    };
    check_recording(path, &options, &ReadSetup::default())
}

/// Checks an episode held in memory (gra-repro's layout); `file` names it.
pub fn check_episode_bytes(
    bytes: &[u8],
    file: &Path,
    control_hz: f64,
) -> Result<CheckReport, EpisodeError> {
    let options = ReadOptions {
        control_hz,
        ..Default::default()
    };
    let setup = ReadSetup {
        frames: FrameUse::CheckOnly,
        ..Default::default()
    };
    let parts = [Part {
        file: file.to_path_buf(),
        bytes: Some(bytes),
    }];
    report_of(
        file,
        &options,
        &setup,
        read_parts(&parts, file, &options, &setup),
    )
}

fn report_of(
    path: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
    outcome: Result<(crate::episode::Episode, crate::episode::ReadReport), EpisodeError>,
) -> Result<CheckReport, EpisodeError> {
    let image_topic = match setup.mapping {
        Some(mapping) => mapping.topics.image.clone(),
        None => super::layout::image_topic(&options.camera),
    };
    let mut report = CheckReport {
        file: path.to_path_buf(),
        image_topic,
        steps: 0,
        derived: Vec::new(),
        problems: Vec::new(),
    };
    match outcome {
        Ok((episode, read)) => {
            report.steps = episode.steps.len();
            report.derived = read.derived;
        }
        Err(error) if error.is_unreadable() => return Err(error),
        Err(error) => report.problems = error.problems().into_iter().map(problem).collect(),
    }
    Ok(report)
}

/// A reader error as a problem, keeping its place and its fix.
pub fn problem(error: &EpisodeError) -> Problem {
    let place = error.place();
    let (message, fix) = error.message_and_fix();
    Problem {
        topic: place.topic,
        log_time_ns: place.log_time_ns,
        message,
        fix,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::recording::layout::*;
    use crate::episode::recording::mcap_writer::{
        EpisodeWriter, WriterOptions, episode_to_mcap_bytes,
    };
    use crate::episode::recording::ros2_messages::{Ros2Type, encode_float64};
    use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};

    #[test]
    fn a_written_episode_passes() {
        let mut episode = synthetic_episode(&SyntheticSpec::default());
        episode.urdf = Some("<robot name=\"fr3\"><link name=\"base\"/></robot>".into());
        let bytes =
            episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
        let report = check_episode_bytes(&bytes, Path::new("ok.mcap"), 10.0).unwrap();
        assert!(report.is_ok(), "{report}");
        assert_eq!(report.image_topic, image_topic(DEFAULT_CAMERA));
        assert!(report.derived.is_empty(), "{:?}", report.derived);
    }

    #[test]
    fn every_missing_or_wrong_piece_is_listed() {
        let episode = synthetic_episode(&SyntheticSpec::default());
        let mut w = EpisodeWriter::new(Path::new("bad.mcap"), &WriterOptions::default()).unwrap();
        w.write_camera(DEFAULT_CAMERA, 0, &episode.camera).unwrap();
        for s in &episode.steps {
            w.write_image(DEFAULT_CAMERA, s.time_ns, &s.image).unwrap();
            w.write_action(s.time_ns, &s.action).unwrap();
            // The pose published as a bare float: wrong schema on a layout topic.
            w.write_message(
                TOPIC_EE_POSE,
                Ros2Type::Float64,
                s.time_ns,
                &encode_float64(0.0),
            )
            .unwrap();
        }
        // No joint states, gripper, instruction; no URDF; metadata present.
        let bytes = w.finish(&episode.meta, 10.0, None).unwrap();
        let report = check_episode_bytes(&bytes, Path::new("bad.mcap"), 10.0).unwrap();
        let text = report.to_string();
        // Every problem at once; no attachment is demanded (the pipeline needs none).
        let expect = [
            "required topic `/robot/joint_states` is missing",
            "required topic `/robot/gripper_width` is missing",
            "required topic `/instruction` is missing",
            "topic `/robot/ee_pose` has schema `std_msgs/msg/Float64",
        ];
        for e in expect {
            assert!(text.contains(e), "`{e}` not in:\n{text}");
        }
        assert_eq!(report.problems.len(), expect.len(), "{text}");
    }

    #[test]
    fn a_nan_pose_is_reported_with_topic_and_time() {
        let mut episode = synthetic_episode(&SyntheticSpec::default());
        episode.urdf = Some("<robot name=\"fr3\"><link name=\"base\"/></robot>".into());
        episode.steps[2].ee_pose.translation.vector.x = f64::NAN;
        let bytes =
            episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
        let report = check_episode_bytes(&bytes, Path::new("nan.mcap"), 10.0).unwrap();
        assert_eq!(report.problems.len(), 1, "{report}");
        assert_eq!(report.problems[0].topic.as_deref(), Some(TOPIC_EE_POSE));
        assert_eq!(
            report.problems[0].log_time_ns,
            Some(1_700_000_000_200_000_000)
        );
    }
}

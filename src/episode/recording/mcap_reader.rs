//! Reads a recording into an [`Episode`] on the control clock, through a reader mapping
//! ([`EpisodeMapping`]: which topic plays which role; without one, the layout gra-repro writes).
//! A recording is one MCAP file or a rosbag2 folder (`metadata.yaml` + split files, read in
//! order as one episode). It accepts what real recorders produce: chunked or not, any
//! compression, with or without summary, messages out of log-time order (each stream is sorted
//! by log time), extra topics (ignored, listed in the report), raw or compressed images, joint
//! states with other joints in any order. What a bag lacks is derived: the EE pose by FK of the
//! arm joints, the gripper width from the finger joints, the actions from consecutive EE poses,
//! task and instruction from the mapping. The control clock starts at the first commanded
//! action (or, without actions, where the image and joint streams overlap) and ticks at
//! `control_hz`; every stream is resampled onto it by [`ResampleRule`], and ticks without a
//! sample within the maximum skew are gaps, reported and then either fatal or dropped
//! ([`GapPolicy`]).
//!
//! Validation is this read: every problem the pass and the assembly meet is collected, and a
//! recording with any is one error listing them all ([`EpisodeError::Invalid`]; a single
//! problem is returned as itself). `episode check` reports the same list.

use super::frame_pass::{FrameRequest, FrameUse, read_frames};
use super::gather::{Joints, Part, Recording, Sample, gather_recording, place, topic_types};
use super::joint_selection::{finger_width, franka_fingers, select_arm};
use super::layout::*;
use super::mapping::{EpisodeMapping, Role};
use super::resample::{GapRun, Pick, ResampleRule};
use super::robot_frames::finger_joint_names;
use super::rosbag2_folder::{is_rosbag2_folder, rosbag2_files};
use crate::camera::Camera;
use crate::episode::error::EpisodeError;
use crate::episode::{Episode, EpisodeStep};
use crate::image::RgbImage;
use crate::robot::{Robot, SerialChain};
use clock::{gap_error, joints_at, pose_at, scalar_at};
use nalgebra::Isometry3;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// How many control steps a recording may have per message of its densest stream: a control
/// rate up to 16 times the fastest topic's (a recording's joint states usually come faster
/// than its control rate).
pub const MAX_TICKS_PER_MESSAGE: usize = 16;

/// What to do with control ticks where a stream has a gap.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum GapPolicy {
    /// Every gap is a problem (`EpisodeError::Gap`).
    Fail,
    /// Ticks with a gap on any stream are left out of the episode (listed in the report).
    DropSteps,
}

/// How to read an episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReadOptions {
    /// The camera of gra-repro's layout to read (its topics are `/camera/<name>/…`) when no
    /// mapping names the topics. Default `third_person`.
    pub camera: String,
    /// Control rate, Hz. Default 10.
    pub control_hz: f64,
    pub resample: ResampleRule,
    /// Default `fail`.
    pub on_gap: GapPolicy,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            camera: DEFAULT_CAMERA.into(),
            control_hz: 10.0,
            resample: ResampleRule::default(),
            on_gap: GapPolicy::Fail,
        }
    }
}

/// What the recipe brings to a read beside the options: the mapping (default: gra-repro's
/// layout), the URDF for joint names and FK (default: the episode's `robot.urdf` attachment),
/// and the recipe's camera, which the recorded calibration must match.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReadSetup<'a> {
    pub mapping: Option<&'a EpisodeMapping>,
    pub robot: Option<&'a Robot>,
    pub camera: Option<&'a Camera>,
    /// What the steps hold of each frame (default: the recorded frame).
    pub frames: FrameUse<'a>,
}

/// What the reader found and did, beside the episode.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReadReport {
    /// Messages per mapped topic that was read.
    pub messages: BTreeMap<String, usize>,
    /// Topics present but not used (other cameras, extra sensors).
    pub ignored_topics: Vec<String>,
    /// Largest |tick − nearest sample| per resampled topic, ns.
    pub max_skew_ns: BTreeMap<String, u64>,
    /// Gap runs (tick indices on the full control clock).
    pub gaps: Vec<GapRun>,
    /// Ticks left out under `GapPolicy::DropSteps`.
    pub dropped_steps: Vec<usize>,
    /// Ticks on the full control clock.
    pub ticks: usize,
    /// What was derived because the recording lacks it (`ee_pose`, `gripper`, `action`,
    /// `task`, `instruction`, `episode_id`, `success`).
    pub derived: Vec<String>,
}

/// Reads `path` (an MCAP file or a rosbag2 folder) with gra-repro's layout.
pub fn read_episode(
    path: &Path,
    options: &ReadOptions,
) -> Result<(Episode, ReadReport), EpisodeError> {
    read_recording(path, options, &ReadSetup::default())
}

/// The files of a recording: the file itself, or a rosbag2 folder's files in the order its
/// `metadata.yaml` lists them. They are read (streamed) later; here each must be a file.
pub fn recording_parts(path: &Path) -> Result<Vec<Part<'static>>, EpisodeError> {
    let files = if is_rosbag2_folder(path) {
        rosbag2_files(path)?
    } else {
        vec![path.to_path_buf()]
    };
    files
        .into_iter()
        .map(|file| match std::fs::metadata(&file) {
            Ok(m) if m.is_dir() => Err(EpisodeError::BadMetadata {
                detail: match super::folder::nested_note(&file) {
                    Some(note) => format!(
                        "a folder without `{}` whose {note}\n\nhint: {}",
                        super::rosbag2_folder::METADATA_FILE,
                        super::folder::NESTED_HINT
                    ),
                    None => format!(
                        "a folder without `{}`: not a rosbag2 recording\n\nhint: give an \
                         MCAP file or a rosbag2 folder (`ros2 bag record -s mcap`)",
                        super::rosbag2_folder::METADATA_FILE
                    ),
                },
                file,
            }),
            Ok(_) => Ok(Part::on_disk(file)),
            Err(source) => Err(EpisodeError::Io { file, source }),
        })
        .collect()
}

/// Reads `path` (an MCAP file or a rosbag2 folder) as `setup` says.
pub fn read_recording(
    path: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
) -> Result<(Episode, ReadReport), EpisodeError> {
    let parts = recording_parts(path)?;
    read_parts(&parts, path, options, setup)
}

/// Reads an episode from bytes with gra-repro's layout; `file` names it in errors.
pub fn read_episode_bytes(
    bytes: &[u8],
    file: &Path,
    options: &ReadOptions,
) -> Result<(Episode, ReadReport), EpisodeError> {
    let parts = [Part {
        file: file.to_path_buf(),
        bytes: Some(bytes),
    }];
    read_parts(&parts, file, options, &ReadSetup::default())
}

/// Reads the files of one recording; `label` (the file or folder) names it in errors.
pub fn read_parts(
    parts: &[Part<'_>],
    label: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
) -> Result<(Episode, ReadReport), EpisodeError> {
    if !(options.control_hz.is_finite() && options.control_hz > 0.0) {
        return Err(EpisodeError::BadParameter {
            name: "control_hz",
            detail: format!("must be a positive rate in Hz, got {}", options.control_hz),
        });
    }
    let layout;
    let mapping = match setup.mapping {
        Some(mapping) => mapping,
        None => {
            layout = EpisodeMapping::gra_layout(&options.camera);
            &layout
        }
    };
    let resolved;
    let mapping = match mapping.topics.fallbacks.is_empty() {
        true => mapping,
        false => {
            resolved = mapping.resolve(&topic_types(parts)?.into_keys().collect());
            &resolved
        }
    };
    let recording = gather_recording(parts, label, mapping)?;
    Assembly::new(recording, parts, label, options, setup, mapping).run()
}

/// A stream's arm joints and finger width after selection by name.
struct JointStreams {
    arm: Vec<Sample<Vec<f64>>>,
    /// Finger width per joint message, when the gripper comes from the joints.
    fingers: Vec<Sample<f64>>,
}

/// The assembly of one recording: checks, derivations and resampling, collecting problems.
struct Assembly<'a> {
    g: Recording,
    parts: &'a [Part<'a>],
    label: &'a Path,
    options: &'a ReadOptions,
    setup: &'a ReadSetup<'a>,
    mapping: &'a EpisodeMapping,
    problems: Vec<EpisodeError>,
    derived: Vec<String>,
}

impl<'a> Assembly<'a> {
    fn new(
        g: Recording,
        parts: &'a [Part<'a>],
        label: &'a Path,
        options: &'a ReadOptions,
        setup: &'a ReadSetup<'a>,
        mapping: &'a EpisodeMapping,
    ) -> Self {
        Self {
            g,
            parts,
            label,
            options,
            setup,
            mapping,
            problems: Vec::new(),
            derived: Vec::new(),
        }
    }

    fn file(&self) -> PathBuf {
        self.label.to_path_buf()
    }

    fn bad_metadata(&mut self, detail: String) {
        self.problems.push(EpisodeError::BadMetadata {
            file: self.file(),
            detail,
        });
    }

    /// Selects the arm joints (and the finger width, when the gripper comes from the joints)
    /// of every joint message by name.
    fn select_joints(&mut self, arm: Option<&[String]>, fingers: &[String]) -> JointStreams {
        let topic = self.mapping.topics.joint_states.clone();
        let from_joints = self.mapping.topic(Role::Gripper).is_none();
        let mut out = JointStreams {
            arm: Vec::with_capacity(self.g.joints.len()),
            fingers: Vec::new(),
        };
        let mut first_count = None;
        for sample in std::mem::take(&mut self.g.joints) {
            let t = sample.log_time_ns;
            let Joints { names, positions } = &sample.value;
            let arm_values = match select_arm(names, positions, arm, fingers) {
                Ok(values) => values,
                Err(detail) => {
                    let problem = EpisodeError::BadMessage {
                        file: self.file(),
                        place: place(&topic, t),
                        detail,
                    };
                    self.g.problem(&topic, "joint_names", problem);
                    continue;
                }
            };
            if arm_values.iter().any(|v| !v.is_finite()) {
                let problem = EpisodeError::NonFinite {
                    file: self.file(),
                    place: place(&topic, t),
                    field: "joint_states.position",
                };
                self.g.problem(&topic, "non_finite", problem);
                continue;
            }
            let count = *first_count.get_or_insert(arm_values.len());
            if arm_values.len() != count {
                let problem = EpisodeError::BadMessage {
                    file: self.file(),
                    place: place(&topic, t),
                    detail: format!(
                        "{} joint positions, earlier messages had {count}",
                        arm_values.len()
                    ),
                };
                self.g.problem(&topic, "joint_count", problem);
                continue;
            }
            if from_joints {
                match finger_width(names, positions, fingers) {
                    Some(width) if width.is_finite() => out.fingers.push(Sample {
                        log_time_ns: t,
                        stamp_ns: sample.stamp_ns,
                        value: width,
                    }),
                    Some(_) => {
                        let problem = EpisodeError::NonFinite {
                            file: self.file(),
                            place: place(&topic, t),
                            field: "finger joint position",
                        };
                        self.g.problem(&topic, "finger_non_finite", problem);
                    }
                    None => {}
                }
            }
            out.arm.push(Sample {
                log_time_ns: t,
                stamp_ns: sample.stamp_ns,
                value: arm_values,
            });
        }
        out
    }

    fn run(mut self) -> Result<(Episode, ReadReport), EpisodeError> {
        if self.setup.mapping.is_none() && !self.any_layout_topic() {
            // Not gra-repro's layout and no mapping: one problem that leads to the mapping,
            // not one "missing" per layout topic.
            let problem = self.needs_mapping();
            return Err(self.fail(vec![problem]));
        }
        self.check_presence();
        let robot = self.robot();
        let chain = self.chain(robot.as_ref());
        let arm_names: Option<Vec<String>> = (self.mapping.joints.arm.clone())
            .or_else(|| chain.as_ref().ok().map(|c| c.variable_names.clone()));
        let fingers = if self.mapping.joints.fingers.is_empty() {
            // The URDF's finger joints that the recording carries; without a URDF chain,
            // Franka's finger names.
            let recorded = (self.g.joints.first()).map_or(&[][..], |s| &s.value.names[..]);
            match (&robot, &chain) {
                (Some(robot), Ok(chain)) => finger_joint_names(robot, &chain.variable_joints)
                    .into_iter()
                    .filter(|name| recorded.contains(name))
                    .collect(),
                _ => franka_fingers(recorded),
            }
        } else {
            self.mapping.joints.fingers.clone()
        };
        let mut joints = self.select_joints(arm_names.as_deref(), &fingers);
        let needs_fk = self.mapping.topic(Role::EePose).is_none();
        let fk = if needs_fk {
            self.derived.push("ee_pose".into());
            match &chain {
                Ok(chain) if arm_names.as_ref().is_none_or(|a| a.len() == chain.dof()) => {
                    Some(chain.clone())
                }
                Ok(chain) => {
                    self.bad_metadata(format!(
                        "`[joints] arm` names {} joints, the URDF chain to `{}` has {} ({})",
                        arm_names.as_ref().map_or(0, Vec::len),
                        chain.tip_link,
                        chain.dof(),
                        chain.variable_names.join(", ")
                    ));
                    None
                }
                Err(why) => {
                    self.bad_metadata(format!(
                        "no `ee_pose` topic is mapped and FK cannot replace it: {why}\n\nhint: \
                         give the URDF of the robot (input `robot`, `episode check --robot`), \
                         or map `ee_pose` to a `geometry_msgs/msg/PoseStamped` topic"
                    ));
                    None
                }
            }
        } else {
            None
        };
        if self.mapping.topic(Role::Gripper).is_none() {
            self.derived.push("gripper".into());
            if joints.fingers.is_empty() && !joints.arm.is_empty() {
                self.bad_metadata(format!(
                    "no gripper width: no `gripper` topic is mapped and the joint states carry \
                     no finger joints{}\n\nhint: map `gripper` to a `std_msgs/msg/Float64` or \
                     finger `sensor_msgs/msg/JointState` topic, or name the finger joints in \
                     `[joints] fingers`",
                    if fingers.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", fingers.join(", "))
                    }
                ));
            }
        }
        if self.mapping.topic(Role::Action).is_none() {
            self.derived.push("action".into());
        }
        let camera = self.camera(robot.as_ref());
        let meta = self.meta();
        self.sort_streams(&mut joints);
        let mut problems = std::mem::take(&mut self.g.problems);
        problems.append(&mut self.problems);
        let streams_empty = self.g.images.is_empty()
            || joints.arm.is_empty()
            || (self.mapping.topic(Role::Action).is_some() && self.g.actions.is_empty());
        if let (Some(camera), false) = (camera, streams_empty) {
            // Gaps and bad frames are looked for even when other problems were found, so the
            // report is whole.
            let built = self.steps(&joints, fk.as_ref(), &camera, &mut problems);
            if let (Some((steps, report)), Some(meta), true) = (built, meta, problems.is_empty()) {
                let episode = Episode {
                    meta,
                    camera,
                    urdf: self.g.urdf.take(),
                    control_hz: self.options.control_hz,
                    steps,
                };
                return Ok((episode, report));
            }
        }
        Err(self.fail(problems))
    }

    fn fail(&self, problems: Vec<EpisodeError>) -> EpisodeError {
        EpisodeError::from_problems(self.label, problems).unwrap_or_else(|| {
            EpisodeError::BadMetadata {
                file: self.file(),
                detail: "the recording could not be assembled".into(),
            }
        })
    }

    /// Resamples every stream onto the control clock, decodes the frames the kept ticks show
    /// and builds the steps, deriving what the recording lacks. Gaps (under `on_gap = fail`)
    /// and bad frames are added to `problems`.
    fn steps(
        &mut self,
        joints: &JointStreams,
        fk: Option<&SerialChain>,
        camera: &Camera,
        problems: &mut Vec<EpisodeError>,
    ) -> Option<(Vec<EpisodeStep>, ReadReport)> {
        let (t0, grid) = match self.clock(joints) {
            Some(clock) => clock,
            None => {
                problems.append(&mut self.problems);
                return None;
            }
        };
        let ticks = grid.len();
        let rule = self.options.resample;
        let mut report = ReadReport {
            ticks,
            ..Default::default()
        };
        let picks = self.resample_streams(joints, &grid, &mut report);
        if self.options.on_gap == GapPolicy::Fail {
            // A missing topic is one problem already, not a gap as well.
            let missing: BTreeSet<String> = (problems.iter())
                .filter_map(|p| match p {
                    EpisodeError::MissingTopic { topic, .. }
                    | EpisodeError::WrongSchema { topic, .. } => Some(topic.clone()),
                    _ => None,
                })
                .collect();
            for run in report.gaps.iter().filter(|r| !missing.contains(&r.topic)) {
                problems.push(gap_error(run, &grid, t0, rule, self.label));
            }
        }
        let kept: Vec<usize> = (0..ticks).filter(|&k| picks.complete(k)).collect();
        let kept_set: BTreeSet<usize> = kept.iter().copied().collect();
        report.dropped_steps = (0..ticks).filter(|k| !kept_set.contains(k)).collect();
        let mut frames = match self.decode_frames(&kept, &picks.image, camera) {
            Ok(frames) => frames,
            Err(error) => {
                problems.push(error);
                return None;
            }
        };
        if !problems.is_empty() {
            return None;
        }
        let mut steps = Vec::with_capacity(kept.len());
        for &k in &kept {
            let (Some(ip), Some(jp), Some(gp)) = (picks.image[k], picks.joint[k], picks.gripper[k])
            else {
                continue;
            };
            let image = frames.take(ip.nearest())?;
            let joint_positions_rad = joints_at(&joints.arm, jp);
            let ee_pose = match (picks.pose[k], fk) {
                (Some(pp), _) => pose_at(&self.g.poses, pp),
                (None, Some(chain)) => chain.fk_unchecked(&joint_positions_rad),
                (None, None) => return None,
            };
            let gripper_width_m = if self.mapping.topic(Role::Gripper).is_some() {
                scalar_at(&self.g.gripper, gp)
            } else {
                scalar_at(&joints.fingers, gp)
            };
            let action = match picks.action[k] {
                Some(ap) => self.g.actions[ap.nearest()].value,
                None => [0.0; 7], // derived below, once every pose is known
            };
            steps.push(EpisodeStep {
                time_ns: grid[k] - t0,
                image,
                joint_positions_rad,
                ee_pose,
                gripper_width_m,
                action,
            });
        }
        if self.mapping.topic(Role::Action).is_none() {
            derive_actions(&mut steps, self.mapping.derive.gripper_open_above_m);
        }
        self.tally_topics(&mut report);
        report.derived = std::mem::take(&mut self.derived);
        Some((steps, report))
    }

    /// The frames the kept ticks show, each read and decoded once (the second pass) and
    /// checked against the camera's size. The first bad frame is the error.
    fn decode_frames(
        &self,
        kept: &[usize],
        image_picks: &[Option<Pick>],
        camera: &Camera,
    ) -> Result<FrameCache, EpisodeError> {
        // Sample index → (its message's ordinal → (sample, log time)), and each frame's uses.
        let mut wanted: BTreeMap<usize, (usize, u64)> = BTreeMap::new();
        let mut uses: BTreeMap<usize, usize> = BTreeMap::new();
        for &k in kept {
            if let Some(p) = image_picks[k] {
                let sample = &self.g.images[p.nearest()];
                wanted.insert(sample.value, (p.nearest(), sample.log_time_ns));
                *uses.entry(p.nearest()).or_insert(0) += 1;
            }
        }
        let topic = &self.mapping.topics.image;
        let schema = self.g.topic_types.get(topic).cloned().unwrap_or_default();
        let request = FrameRequest {
            parts: self.parts,
            label: self.label,
            topic,
            schema: &schema,
            size: (camera.width, camera.height),
            frames: self.setup.frames,
        };
        let frames = read_frames(&request, &wanted)?;
        Ok(FrameCache { frames, uses })
    }

    /// Message counts of the mapped topics read, and the names of the other topics.
    fn tally_topics(&self, report: &mut ReadReport) {
        let used: BTreeSet<&str> = (self.mapping.mapped_roles().into_iter())
            .map(|(_, topic)| topic)
            .chain(self.mapping.topics.tf.iter().map(String::as_str))
            .chain([TOPIC_ROBOT_DESCRIPTION])
            .collect();
        for (topic, count) in &self.g.counts {
            if used.contains(topic.as_str()) {
                report.messages.insert(topic.clone(), *count);
            } else {
                report.ignored_topics.push(topic.clone());
            }
        }
    }
}

/// The actions of a recording without an action topic: step t's command is the move from
/// EE pose t to t+1 (`geometry::actions::delta_actions`, the paper's Δa in the base frame) with
/// the gripper command 1 (open) when the width at t+1 is at least `open_above_m` (default: 90 %
/// of the episode's largest width), else 0; the last step holds still with its own state.
pub fn derive_actions(steps: &mut [EpisodeStep], open_above_m: Option<f64>) {
    let Some(widest) = steps.iter().map(|s| s.gripper_width_m).reduce(f64::max) else {
        return;
    };
    let threshold = open_above_m.unwrap_or(0.9 * widest);
    let state: Vec<f64> = steps
        .iter()
        .map(|s| f64::from(u8::from(s.gripper_width_m >= threshold)))
        .collect();
    let poses: Vec<Isometry3<f64>> = steps.iter().map(|s| s.ee_pose).collect();
    let deltas = crate::geometry::actions::delta_actions(&poses, &state);
    let last = steps.len() - 1;
    for (t, step) in steps.iter_mut().enumerate() {
        step.action = match deltas.get(t) {
            Some(delta) => *delta,
            None => {
                let mut hold = [0.0; 7];
                hold[6] = state[last];
                hold
            }
        };
    }
}

/// Decoded frames and how many kept ticks still use each.
struct FrameCache {
    frames: BTreeMap<usize, RgbImage>,
    uses: BTreeMap<usize, usize>,
}

impl FrameCache {
    /// Frame `frame_index` for one tick: the last use moves it out instead of copying it.
    fn take(&mut self, frame_index: usize) -> Option<RgbImage> {
        let remaining = self.uses.entry(frame_index).or_insert(1);
        *remaining -= 1;
        if *remaining == 0 {
            self.frames.remove(&frame_index)
        } else {
            self.frames.get(&frame_index).cloned()
        }
    }
}

mod clock;
mod facts;

#[cfg(test)]
mod tests;

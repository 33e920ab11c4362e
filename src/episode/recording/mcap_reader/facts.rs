//! The recording's facts beside its streams: every mapped topic present, the robot and its FK
//! chain, the recorded camera (intrinsics from camera_info, extrinsics from TF or the
//! calibration attachment, compared with the recipe's) and the episode's task, instruction, id
//! and success.

use super::Assembly;
use crate::camera::Camera;
use crate::episode::EpisodeMeta;
use crate::episode::error::EpisodeError;
use crate::episode::recording::calibration_check::compare_cameras;
use crate::episode::recording::layout::*;
use crate::episode::recording::tf_tree::TfTree;
use crate::robot::{Robot, SerialChain};
use std::collections::BTreeSet;

impl Assembly<'_> {
    /// Whether any topic of the mapping is recorded.
    pub(super) fn any_layout_topic(&self) -> bool {
        (self.mapping.mapped_roles().iter())
            .any(|(_, topic)| self.g.counts.get(*topic).copied().unwrap_or(0) > 0)
    }

    /// The problem of a recording in another layout read without a mapping: the topics
    /// present by message type, and the commands that make and check a mapping.
    pub(super) fn needs_mapping(&self) -> EpisodeError {
        let mut by_type: std::collections::BTreeMap<&str, Vec<&str>> = Default::default();
        for (topic, schema) in &self.g.topic_types {
            let schema = if schema.is_empty() {
                "(no schema)"
            } else {
                schema.as_str()
            };
            by_type.entry(schema).or_default().push(topic);
        }
        let listing: Vec<String> = (by_type.iter())
            .map(|(schema, topics)| format!("\n      {schema}: {}", topics.join(", ")))
            .collect();
        let file = self.label.display();
        EpisodeError::BadMetadata {
            file: self.file(),
            detail: format!(
                "not in gra-repro's own layout (none of its topics is recorded) and no mapping \
                 was given; the recording's topics by message type:{}\n\nhint: write a reader \
                 mapping that names them (`gra-repro episode mapping-template {file} --out \
                 mapping.toml` fills one in from these topics), then check with `gra-repro \
                 episode check {file} --mapping mapping.toml`; the same file is the node's \
                 `mapping` input (a Franka + RealSense rig: mappings/fr3_realsense_d435.toml)",
                listing.concat()
            ),
        }
    }

    /// Every mapped topic must be present with messages; a missing one names the present
    /// topics of its type ("map it with …").
    pub(super) fn check_presence(&mut self) {
        for (role, topic) in self.mapping.mapped_roles() {
            if self.g.counts.get(topic).copied().unwrap_or(0) > 0 {
                continue;
            }
            let mapped: BTreeSet<&str> = self
                .mapping
                .mapped_roles()
                .iter()
                .map(|(_, t)| *t)
                .collect();
            let candidates = self
                .g
                .candidates(role)
                .into_iter()
                .filter(|t| !mapped.contains(t.as_str()))
                .collect();
            self.problems.push(EpisodeError::MissingTopic {
                file: self.file(),
                topic: topic.to_string(),
                available: self.g.topics(),
                role: self.setup.mapping.map(|_| role.key()),
                candidates,
            });
        }
    }

    /// The robot for names and FK: the recipe's, else the episode's attachment.
    pub(super) fn robot(&self) -> Option<Robot> {
        if let Some(robot) = self.setup.robot {
            return Some(robot.clone());
        }
        Robot::from_urdf_str(self.g.urdf.as_deref()?).ok()
    }

    /// The FK chain to the TCP, or why there is none.
    pub(super) fn chain(&self, robot: Option<&Robot>) -> Result<SerialChain, String> {
        let robot = robot.ok_or_else(|| {
            "no URDF: the recording has no `robot.urdf` attachment and none was given".to_string()
        })?;
        let tip =
            (self.mapping.joints.tip_link.as_deref()).unwrap_or_else(|| robot.default_tip_link());
        robot.chain(tip).map_err(|e| e.to_string())
    }

    /// The base frame: the mapping's, else the URDF's root link when TF places the camera
    /// below it, else `base` (gra-repro's legacy frame).
    pub(super) fn base_frame(
        &self,
        tree: &TfTree,
        robot: Option<&Robot>,
        camera_frame: &str,
    ) -> String {
        if let Some(base) = &self.mapping.frames.base {
            return base.clone();
        }
        if let Some(robot) = robot {
            let root = &robot.links[robot.root_link].name;
            if tree.pose(root, camera_frame).is_some() {
                return root.clone();
            }
        }
        BASE_FRAME.to_string()
    }

    /// The recorded camera: intrinsics from camera_info, `base_T_camera` composed from TF (or
    /// the calibration attachment), compared with the recipe's camera.
    #[allow(non_snake_case)]
    pub(super) fn camera(&mut self, robot: Option<&Robot>) -> Option<Camera> {
        let info_topic = self.mapping.topics.camera_info.clone();
        let info = self.g.camera_info.clone()?;
        let camera_frame = (self.mapping.frames.camera.clone())
            .or_else(|| self.g.image_frame_id.clone().filter(|f| !f.is_empty()))
            .unwrap_or_else(|| info.header.frame_id.clone());
        let mut tree = TfTree::default();
        for transforms in &self.g.transforms {
            tree.extend(transforms);
        }
        let base = self.base_frame(&tree, robot, &camera_frame);
        let from_file = (self.g.calibration.as_ref())
            .and_then(|c| c.camera.iter().find(|c| c.name == self.options.camera))
            .and_then(|c| c.to_camera())
            .map(|c| c.base_T_camera);
        let Some(base_T_camera) = tree.pose(&base, &camera_frame).or(from_file) else {
            let above = tree.ancestors(&camera_frame);
            self.bad_metadata(format!(
                "no extrinsics for the camera: no TF chain {base} → {camera_frame} on [{}] \
                 ({}), and no `{CALIBRATION_ATTACHMENT}` entry\n\nhint: record the camera \
                 mount on `/tf_static` (e.g. fr3_link0 → camera_link → \
                 camera_color_optical_frame), or set `[frames] base` and `[frames] camera` in \
                 the mapping to the recorded frame names",
                self.mapping.topics.tf.join(", "),
                if above.is_empty() {
                    format!("no transform has child `{camera_frame}`")
                } else {
                    format!("`{camera_frame}` hangs below {}", above.join(" → "))
                }
            ));
            return None;
        };
        let mut distortion = [0.0; 5];
        for (d, v) in distortion.iter_mut().zip(&info.d) {
            *d = *v;
        }
        let (fx, cx, fy, cy) = (info.k[0], info.k[2], info.k[4], info.k[5]);
        if [fx, fy, cx, cy]
            .iter()
            .chain(&distortion)
            .any(|v| !v.is_finite())
            || fx <= 0.0
            || fy <= 0.0
            || info.width == 0
            || info.height == 0
        {
            self.bad_metadata(format!(
                "`{info_topic}`: intrinsics not finite and positive"
            ));
            return None;
        }
        let camera = Camera {
            width: info.width,
            height: info.height,
            fx,
            fy,
            cx,
            cy,
            distortion,
            base_T_camera,
        };
        if let Some(recipe) = self.setup.camera {
            for mismatch in compare_cameras(&camera, recipe, &self.mapping.tolerance) {
                self.bad_metadata(format!(
                    "calibration: {mismatch} (`{info_topic}` and TF {base} → \
                     {camera_frame})\n\nhint: the recipe's camera file must be this rig's \
                     calibration: give the right one, or widen the mapping's [tolerance]"
                ));
            }
        }
        Some(camera)
    }

    /// Task, instruction, id and success: the `episode` metadata record, else the instruction
    /// topic and the mapping's fallbacks, the id from the file or folder name.
    pub(super) fn meta(&mut self) -> Option<EpisodeMeta> {
        let metadata = self.g.metadata.clone().unwrap_or_default();
        let fallback = &self.mapping.episode;
        let task = match metadata.get("task").or(fallback.task.as_ref()) {
            Some(task) => task.clone(),
            None => {
                self.derived.push("task (none)".into());
                String::new()
            }
        };
        let instruction = (self.g.instruction.clone())
            .or_else(|| metadata.get("instruction").cloned())
            .or_else(|| fallback.instruction.clone());
        let Some(instruction) = instruction else {
            self.bad_metadata(format!(
                "no instruction: no `/instruction` message, no `{METADATA_NAME}` metadata \
                 record with one, and none in the mapping\n\nhint: set `instruction = \"…\"` \
                 in the mapping's [episode], the node's `instruction` or `episode check \
                 --instruction`"
            ));
            return None;
        };
        let episode_id = match metadata.get("episode_id") {
            Some(id) => id.clone(),
            None => {
                self.derived.push("episode_id".into());
                self.label
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            }
        };
        let success = match metadata.get("success").map(String::as_str) {
            Some("true") => true,
            Some("false") => false,
            Some(other) => {
                self.bad_metadata(format!(
                    "metadata `success` is `{other}`, expected true or false"
                ));
                return None;
            }
            None => {
                self.derived.push("success".into());
                fallback.success
            }
        };
        Some(EpisodeMeta {
            task,
            instruction,
            episode_id,
            success,
        })
    }
}

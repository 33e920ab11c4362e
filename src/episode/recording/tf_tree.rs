//! The TF tree of a recording: `parent_T_child` transforms from `/tf_static` (and `/tf`),
//! composed into the pose of one frame in another, e.g. `fr3_link0 → camera_link →
//! camera_color_optical_frame` into `base_T_camera`. A child keeps the first transform seen
//! for it, static topics before dynamic ones: a camera mount does not move during an episode.

use super::calibration_file::isometry;
use super::ros2_messages::TransformStamped;
use nalgebra::Isometry3;
use std::collections::BTreeMap;

/// child frame → (parent frame, parent_T_child).
#[derive(Clone, Debug, Default)]
pub struct TfTree {
    parents: BTreeMap<String, (String, Isometry3<f64>)>,
}

impl TfTree {
    /// Adds transforms in order; a child already placed keeps its first transform, and a
    /// transform with a zero quaternion or a non-finite value is skipped.
    pub fn extend<'a>(&mut self, transforms: impl IntoIterator<Item = &'a TransformStamped>) {
        for t in transforms {
            if self.parents.contains_key(&t.child_frame_id) {
                continue;
            }
            if let Some(pose) = isometry(t.translation_m, t.rotation_xyzw) {
                self.parents
                    .insert(t.child_frame_id.clone(), (t.header.frame_id.clone(), pose));
            }
        }
    }

    /// `ancestor_T_frame`, composed along the chain of parents; `None` when `ancestor` is not
    /// above `frame`. The product starts from the first transform, so a one-hop chain is that
    /// transform exactly.
    pub fn pose(&self, ancestor: &str, frame: &str) -> Option<Isometry3<f64>> {
        let mut chain = Vec::new();
        let mut at = frame;
        while at != ancestor {
            let (parent, pose) = self.parents.get(at)?;
            chain.push(pose);
            at = parent;
            if chain.len() > self.parents.len() {
                return None; // a cycle
            }
        }
        let mut poses = chain.into_iter().rev();
        let first = *poses.next()?;
        Some(poses.fold(first, |acc, pose| acc * pose))
    }

    /// The root frames above `frame` (for messages), nearest first.
    pub fn ancestors(&self, frame: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut at = frame;
        while let Some((parent, _)) = self.parents.get(at) {
            if out.contains(parent) {
                break;
            }
            out.push(parent.clone());
            at = parent;
        }
        out
    }

    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::recording::ros2_messages::Header;

    fn tf(parent: &str, child: &str, xyz: [f64; 3], q: [f64; 4]) -> TransformStamped {
        TransformStamped {
            header: Header {
                stamp_ns: 0,
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            translation_m: xyz,
            rotation_xyzw: q,
        }
    }

    #[test]
    fn a_chain_composes_and_a_one_hop_chain_is_exact() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let mut tree = TfTree::default();
        tree.extend(&[
            tf(
                "fr3_link0",
                "camera_link",
                [1.0, 0.0, 0.5],
                [0.0, 0.0, half, half],
            ),
            tf(
                "camera_link",
                "optical",
                [0.0, 0.1, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ),
        ]);
        let pose = tree.pose("fr3_link0", "optical").unwrap();
        // camera_link is turned 90° about z: its y axis is the base's −x.
        assert!((pose.translation.vector - nalgebra::Vector3::new(0.9, 0.0, 0.5)).norm() < 1e-12);
        let one = tree.pose("fr3_link0", "camera_link").unwrap();
        assert_eq!(one.translation.vector.x, 1.0);
        assert!(tree.pose("base", "optical").is_none());
        assert_eq!(tree.ancestors("optical"), vec!["camera_link", "fr3_link0"]);
    }
}

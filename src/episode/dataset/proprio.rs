//! The robot state a policy reads beside the camera frame (OpenVLA-OFT's proprioceptive
//! input): the TCP position in the robot base frame, metres, and the gripper opening as a
//! fraction of the Franka Hand's 8 cm stroke (0 closed, 1 fully open). Datasets store these raw
//! values; the policy normalizes them with bounds of its training data
//! (`policy::ModelConfig::proprio_bounds`). The same function feeds the dataset builders (from
//! recorded steps) and closed-loop inference (from the live robot state), so training and
//! evaluation see identical definitions.

use nalgebra::Isometry3;

/// Values in one robot state: x, y, z, gripper opening.
pub const PROPRIO_DIM: usize = 4;

/// The Franka Hand's full opening, metres: the unit of the gripper value.
pub const GRIPPER_STROKE_M: f64 = 0.08;

/// The proprio vector of a TCP pose and a measured finger distance.
pub fn proprio_vector(ee_pose: &Isometry3<f64>, gripper_width_m: f64) -> [f32; PROPRIO_DIM] {
    let t = ee_pose.translation.vector;
    [
        t.x as f32,
        t.y as f32,
        t.z as f32,
        (gripper_width_m / GRIPPER_STROKE_M) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn position_in_metres_and_opening_as_a_fraction_of_the_stroke() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.5, -0.1, 0.25),
            UnitQuaternion::from_euler_angles(3.0, 0.1, 0.2),
        );
        assert_eq!(proprio_vector(&pose, 0.04), [0.5, -0.1, 0.25, 0.5]);
        assert_eq!(proprio_vector(&pose, 0.0)[3], 0.0);
    }
}

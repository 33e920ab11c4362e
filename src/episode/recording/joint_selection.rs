//! Picking the arm's joints (and the fingers') out of a `sensor_msgs/JointState`. Real bags
//! carry other joints, in any order (franka_ros2's merged `/joint_states` holds the arm and the
//! fingers; a mobile base adds its wheels), so joints are selected by name. Only gra-repro's
//! own legacy layout, whose joints are named `joint1 … jointN` (or not at all), is read by
//! position: its first N values are the arm, in chain order.

/// Whether `names` are gra-repro's legacy joint names `joint1, joint2, …` (or absent).
pub fn is_legacy(names: &[String]) -> bool {
    names
        .iter()
        .enumerate()
        .all(|(i, name)| *name == format!("joint{}", i + 1))
}

/// The arm joint positions of one message.
///
/// - `arm` named (the mapping's, or the URDF chain's): those joints by name; a legacy message
///   gives its first `arm.len()` values.
/// - `arm` unknown (no URDF, no mapping): a legacy message gives all its values, any other
///   every joint that is not a finger.
///
/// The error says which joints are missing and which are present.
pub fn select_arm(
    names: &[String],
    positions: &[f64],
    arm: Option<&[String]>,
    fingers: &[String],
) -> Result<Vec<f64>, String> {
    if !names.is_empty() && names.len() != positions.len() {
        return Err(format!(
            "{} joint names but {} positions",
            names.len(),
            positions.len()
        ));
    }
    let legacy = is_legacy(names);
    match arm {
        Some(arm) => {
            let by_name: Option<Vec<f64>> = arm
                .iter()
                .map(|joint| names.iter().position(|n| n == joint).map(|i| positions[i]))
                .collect();
            if let Some(values) = by_name {
                return Ok(values);
            }
            if legacy && positions.len() >= arm.len() {
                return Ok(positions[..arm.len()].to_vec());
            }
            let missing: Vec<&str> = arm
                .iter()
                .filter(|joint| !names.contains(joint))
                .map(String::as_str)
                .collect();
            Err(format!(
                "arm joint(s) {} not in the message (joints: {})\n\nhint: set `[joints] arm` in \
                 the mapping to the recorded names in chain order, or give the URDF the bag was \
                 recorded with (input `robot`, `--robot`)",
                missing.join(", "),
                if names.is_empty() {
                    "unnamed".to_string()
                } else {
                    names.join(", ")
                }
            ))
        }
        None if legacy => Ok(positions.to_vec()),
        None => Ok(names
            .iter()
            .zip(positions)
            .filter(|(name, _)| !fingers.contains(name) && !name.contains("finger"))
            .map(|(_, &value)| value)
            .collect()),
    }
}

/// The gripper width from the finger joints of one message (their sum; Franka's fingers each
/// move half the opening), `None` when the message lacks one of them.
pub fn finger_width(names: &[String], positions: &[f64], fingers: &[String]) -> Option<f64> {
    if fingers.is_empty() {
        return None;
    }
    fingers
        .iter()
        .map(|finger| {
            names
                .iter()
                .position(|n| n == finger)
                .and_then(|i| positions.get(i).copied())
        })
        .sum()
}

/// The finger joints of the URDF-style names in a message: `*_finger_joint1`, `*_finger_joint2`
/// (Franka's convention), in name order.
pub fn franka_fingers(names: &[String]) -> Vec<String> {
    let mut fingers: Vec<String> = names
        .iter()
        .filter(|n| n.ends_with("_finger_joint1") || n.ends_with("_finger_joint2"))
        .cloned()
        .collect();
    fingers.sort();
    fingers
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn arm_joints_are_picked_by_name_in_chain_order() {
        let arm = names(&["fr3_joint1", "fr3_joint2"]);
        let recorded = names(&["fr3_finger_joint1", "fr3_joint2", "wheel", "fr3_joint1"]);
        let got = select_arm(&recorded, &[0.04, 2.0, 9.0, 1.0], Some(&arm), &[]).unwrap();
        assert_eq!(got, vec![1.0, 2.0]);
        let fingers = names(&["fr3_finger_joint1", "fr3_finger_joint2"]);
        assert_eq!(
            finger_width(&recorded, &[0.04, 2.0, 9.0, 1.0], &fingers),
            None,
            "one finger of two is missing"
        );
        let error = select_arm(&names(&["a", "b"]), &[0.0, 0.0], Some(&arm), &[]).unwrap_err();
        assert!(
            error.contains("fr3_joint1, fr3_joint2") && error.contains("a, b"),
            "{error}"
        );
    }

    #[test]
    fn legacy_names_read_by_position_and_fingers_sum() {
        let legacy = names(&["joint1", "joint2", "joint3"]);
        let arm = names(&["fr3_joint1", "fr3_joint2"]);
        assert_eq!(
            select_arm(&legacy, &[1.0, 2.0, 3.0], Some(&arm), &[]).unwrap(),
            vec![1.0, 2.0]
        );
        assert_eq!(
            select_arm(&legacy, &[1.0, 2.0, 3.0], None, &[])
                .unwrap()
                .len(),
            3
        );
        let recorded = names(&["fr3_joint1", "fr3_finger_joint1", "fr3_finger_joint2"]);
        let fingers = franka_fingers(&recorded);
        assert_eq!(
            finger_width(&recorded, &[0.5, 0.03, 0.01], &fingers),
            Some(0.04)
        );
        assert_eq!(
            select_arm(&recorded, &[0.5, 0.03, 0.01], None, &fingers).unwrap(),
            vec![0.5]
        );
    }
}

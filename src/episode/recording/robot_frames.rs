//! What an episode writer needs of the robot so that viewers can draw it: the base frame (the
//! URDF's root link), the joint names of the recorded arm vector, the finger joints that the
//! measured gripper width drives, and the link transforms of every published joint (moving ones
//! per step on `/tf`, fixed ones once on `/tf_static`), as `robot_state_publisher` would
//! publish them from the same URDF and joint states.
//!
//! The arm vector of an [`crate::episode::EpisodeStep`] is the chain from the root to the URDF's default
//! tip link (its `*tcp` link). A prismatic joint off that chain is a finger: each finger moves
//! half the measured opening (a mimic joint follows its master). Any other joint off the chain
//! is not published (no project URDF has one). Units: metres, radians.

use crate::robot::{JointKind, Robot};
use nalgebra::Isometry3;

/// One transform `parent_T_child` between two link frames.
#[allow(non_snake_case)]
#[derive(Clone, Debug, PartialEq)]
pub struct LinkTransform {
    pub parent: String,
    pub child: String,
    pub parent_T_child: Isometry3<f64>,
}

/// How one published off-chain joint gets its position from the gripper width.
#[derive(Clone, Debug, PartialEq)]
struct Finger {
    /// Index into `Robot::joints`.
    joint: usize,
    multiplier: f64,
    offset: f64,
}

/// The robot of an episode as the writer publishes it.
#[derive(Clone, Debug)]
pub struct RobotFrames {
    robot: Robot,
    /// Indices into `Robot::joints` of the arm vector's joints, in vector order.
    arm: Vec<usize>,
    fingers: Vec<Finger>,
}

/// The finger joints of `robot` beside the arm joints `arm` (joint indices): every prismatic
/// joint off the arm whose master (itself, or the joint it mimics) is prismatic and off the arm
/// too, in URDF order.
fn fingers_of(robot: &Robot, arm: &[usize]) -> Vec<Finger> {
    let mut fingers = Vec::new();
    for (index, joint) in robot.joints.iter().enumerate() {
        if joint.kind != JointKind::Prismatic || arm.contains(&index) {
            continue;
        }
        let (master, multiplier, offset) = match joint.mimic {
            Some(m) => (m.master, m.multiplier, m.offset),
            None => (index, 1.0, 0.0),
        };
        if robot.joints[master].kind == JointKind::Prismatic && !arm.contains(&master) {
            fingers.push(Finger {
                joint: index,
                multiplier,
                offset,
            });
        }
    }
    fingers
}

/// The names of the finger joints of `robot` beside the arm joints `arm` (see [`fingers_of`]):
/// what the reader takes as the fingers when a mapping names none.
pub fn finger_joint_names(robot: &Robot, arm: &[usize]) -> Vec<String> {
    (fingers_of(robot, arm).iter())
        .map(|f| robot.joints[f.joint].name.clone())
        .collect()
}

impl RobotFrames {
    /// The robot of `urdf` when its chain to the default tip link has `arm_joints` variables
    /// (the length of the episode's joint vectors); `None` when the URDF does not parse or
    /// describes another arm: the writer then names the joints `joint1…N` and publishes no
    /// link transform.
    pub fn from_urdf(urdf: &str, arm_joints: usize) -> Option<RobotFrames> {
        let robot = Robot::from_urdf_str(urdf).ok()?;
        let chain = robot.chain(robot.default_tip_link()).ok()?;
        if chain.dof() != arm_joints {
            return None;
        }
        let arm = chain.variable_joints.clone();
        let fingers = fingers_of(&robot, &arm);
        Some(RobotFrames {
            robot,
            arm,
            fingers,
        })
    }

    /// The URDF's root link: the frame of EE poses and camera extrinsics.
    pub fn base_frame(&self) -> &str {
        &self.robot.links[self.robot.root_link].name
    }

    /// Names of the published joints: the arm vector's, then the fingers' in URDF order.
    pub fn joint_names(&self) -> Vec<String> {
        self.published()
            .map(|j| self.robot.joints[j].name.clone())
            .collect()
    }

    fn published(&self) -> impl Iterator<Item = usize> + '_ {
        self.arm
            .iter()
            .copied()
            .chain(self.fingers.iter().map(|f| f.joint))
    }

    /// Positions of the published joints (order of [`Self::joint_names`]): the arm vector,
    /// then each finger at half the opening `gripper_width_m` (through its mimic, if any).
    pub fn joint_positions(&self, arm_rad: &[f64], gripper_width_m: f64) -> Vec<f64> {
        let half = gripper_width_m / 2.0;
        arm_rad
            .iter()
            .copied()
            .chain(self.fingers.iter().map(|f| f.multiplier * half + f.offset))
            .collect()
    }

    /// `parent_T_child` of every published joint at these positions (order of
    /// [`Self::joint_names`]): origin · motion(q), the transforms `/tf` carries per step.
    pub fn moving_transforms(&self, arm_rad: &[f64], gripper_width_m: f64) -> Vec<LinkTransform> {
        let positions = self.joint_positions(arm_rad, gripper_width_m);
        self.published()
            .zip(positions)
            .map(|(j, q)| {
                let joint = &self.robot.joints[j];
                self.link_transform(j, joint.origin * joint.motion(q))
            })
            .collect()
    }

    /// `parent_T_child` of every fixed joint, in URDF topological order: `/tf_static`.
    pub fn fixed_transforms(&self) -> Vec<LinkTransform> {
        (0..self.robot.joints.len())
            .filter(|&j| self.robot.joints[j].kind == JointKind::Fixed)
            .map(|j| self.link_transform(j, self.robot.joints[j].origin))
            .collect()
    }

    #[allow(non_snake_case)]
    fn link_transform(&self, joint: usize, parent_T_child: Isometry3<f64>) -> LinkTransform {
        let joint = &self.robot.joints[joint];
        LinkTransform {
            parent: self.robot.links[joint.parent_link].name.clone(),
            child: self.robot.links[joint.child_link].name.clone(),
            parent_T_child,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{FR3_TCP_LINK, FR3_URDF, FRANKA_READY_POSE};

    #[test]
    fn the_fr3_publishes_its_arm_and_both_fingers() {
        let frames = RobotFrames::from_urdf(FR3_URDF, 7).unwrap();
        assert_eq!(frames.base_frame(), "fr3_link0");
        let mut expected: Vec<String> = (1..=7).map(|i| format!("fr3_joint{i}")).collect();
        expected.extend(["fr3_finger_joint1".into(), "fr3_finger_joint2".into()]);
        assert_eq!(frames.joint_names(), expected);
        let positions = frames.joint_positions(&FRANKA_READY_POSE, 0.06);
        assert_eq!(&positions[7..], &[0.03, 0.03]);
        // The reader's default fingers are the same joints, found from the URDF alone.
        let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
        let chain = robot.chain(robot.default_tip_link()).unwrap();
        assert_eq!(
            finger_joint_names(&robot, &chain.variable_joints),
            ["fr3_finger_joint1", "fr3_finger_joint2"]
        );
        assert!(
            finger_joint_names(&robot, &[]).len() == 2,
            "arm joints are revolute"
        );
    }

    #[test]
    fn chaining_the_transforms_gives_the_urdf_forward_kinematics() {
        let frames = RobotFrames::from_urdf(FR3_URDF, 7).unwrap();
        let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
        let mut transforms = frames.moving_transforms(&FRANKA_READY_POSE, 0.04);
        transforms.extend(frames.fixed_transforms());
        // Walk from the TCP up to the root through the published transforms.
        let mut pose = Isometry3::identity();
        let mut link = FR3_TCP_LINK.to_string();
        while link != frames.base_frame() {
            let t = transforms.iter().find(|t| t.child == link).unwrap();
            pose = t.parent_T_child * pose;
            link = t.parent.clone();
        }
        let fk = robot.fk_link(FR3_TCP_LINK, &FRANKA_READY_POSE).unwrap();
        let difference = (pose.to_homogeneous() - fk.to_homogeneous()).norm();
        assert!(difference < 1e-12, "{difference}");
        // Every link but the root is some transform's child, exactly once.
        for l in robot.links.iter().skip(1) {
            let parents = transforms.iter().filter(|t| t.child == l.name).count();
            assert_eq!(parents, 1, "{}", l.name);
        }
    }

    #[test]
    fn a_urdf_of_another_arm_is_not_used() {
        assert!(RobotFrames::from_urdf(FR3_URDF, 6).is_none());
        assert!(
            RobotFrames::from_urdf("<robot name=\"r\"><link name=\"base\"/></robot>", 7).is_none()
        );
        assert!(RobotFrames::from_urdf("not xml", 7).is_none());
    }
}

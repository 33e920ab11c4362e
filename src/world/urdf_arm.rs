//! The world's arm from a URDF through `crate::robot`: FK of every link, the TCP chain, DLS IK
//! (warm-started, no random restarts, so a control step never jumps to another branch), and
//! the URDF's collision primitives as the drawn shapes. The default is the project's FR3
//! (`robots/fr3.urdf`, embedded as `crate::robot::FR3_URDF`).
//!
//! Joint vectors seen by the world hold the TCP chain's variables (the 7 arm joints); the
//! prismatic finger joints outside that chain are set to half the gripper width each.

use super::arm::{ArmFrames, ArmKinematics, ArmVisual, BodyPart, IkSolution, JointTable};
use super::shape::Shape;
use crate::robot::{IkParams, IkSolver, Robot, RobotError, SerialChain, Shape as RobotShape};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// A URDF robot as the world's arm.
#[derive(Clone, Debug)]
pub struct UrdfArm {
    robot: Robot,
    chain: SerialChain,
    ik_params: IkParams,
    joint_table: JointTable,
    /// For each chain variable, its index in the robot's independent joint vector.
    chain_to_full: Vec<usize>,
    /// Independent prismatic joints outside the chain (the fingers), with their limits.
    fingers: Vec<(usize, f64, f64)>,
    /// Link index of the joint frames (the child of each chain joint), the hand and the TCP.
    joint_links: Vec<usize>,
    hand_link: usize,
    tcp_link: usize,
    parts: Vec<BodyPart>,
}

impl UrdfArm {
    /// The project's FR3 with Franka's ready posture as rest posture.
    pub fn fr3() -> Result<Self, RobotError> {
        Self::from_urdf(
            crate::robot::FR3_URDF,
            crate::robot::FR3_TCP_LINK,
            &crate::robot::FRANKA_READY_POSE,
        )
    }

    /// Any serial arm: URDF text, its TCP link and a rest posture (one value per chain joint).
    pub fn from_urdf(urdf: &str, tcp_link: &str, rest_rad: &[f64]) -> Result<Self, RobotError> {
        let robot = Robot::from_urdf_str(urdf)?;
        let chain = robot.chain(tcp_link)?;
        chain.check_joints(rest_rad)?;
        let lower_rad = chain.limits.iter().map(|l| l.lower).collect();
        let upper_rad = chain.limits.iter().map(|l| l.upper).collect();
        let speed_rad_s = chain
            .variable_joints
            .iter()
            .map(|&j| robot.joints[j].limits.velocity)
            .collect();
        let chain_to_full = chain
            .variable_joints
            .iter()
            .map(|j| {
                robot
                    .independent_joints
                    .iter()
                    .position(|k| k == j)
                    .expect("chain variables are independent joints")
            })
            .collect();
        let fingers = robot
            .independent_joints
            .iter()
            .enumerate()
            .filter(|(_, j)| !chain.variable_joints.contains(j))
            .filter(|(_, j)| robot.joints[**j].kind == crate::robot::JointKind::Prismatic)
            .map(|(full, &j)| {
                (
                    full,
                    robot.joints[j].limits.lower,
                    robot.joints[j].limits.upper,
                )
            })
            .collect();
        let joint_links = std::iter::once(robot.root_link)
            .chain(
                chain
                    .variable_joints
                    .iter()
                    .map(|&j| robot.joints[j].child_link),
            )
            .collect();
        let tcp = robot.link_index(tcp_link)?;
        let hand_link = robot
            .links
            .iter()
            .position(|l| l.name.ends_with("hand"))
            .unwrap_or(tcp);
        let parts = robot
            .links
            .iter()
            .map(|l| {
                if l.name.contains("finger") {
                    BodyPart::Finger
                } else if l.name.contains("hand") {
                    BodyPart::Hand
                } else {
                    BodyPart::Link
                }
            })
            .collect();
        let ik_params = IkParams {
            max_iterations: 40,
            restarts: 0,
            rest_posture: Some(rest_rad.to_vec()),
            ..IkParams::default()
        };
        Ok(Self {
            robot,
            chain,
            ik_params,
            joint_table: JointTable {
                lower_rad,
                upper_rad,
                speed_rad_s,
                rest_rad: rest_rad.to_vec(),
            },
            chain_to_full,
            fingers,
            joint_links,
            hand_link,
            tcp_link: tcp,
            parts,
        })
    }

    fn full_joint_vector(&self, q: &[f64], gripper_width_m: f64) -> Vec<f64> {
        let mut full = vec![0.0; self.robot.independent_joints.len()];
        for (i, &index) in self.chain_to_full.iter().enumerate() {
            full[index] = q.get(i).copied().unwrap_or(self.joint_table.rest_rad[i]);
        }
        for &(index, lower, upper) in &self.fingers {
            full[index] = (0.5 * gripper_width_m).clamp(lower, upper);
        }
        full
    }

    fn link_poses(&self, q: &[f64], gripper_width_m: f64) -> Vec<Isometry3<f64>> {
        let full = self.full_joint_vector(q, gripper_width_m);
        self.robot
            .link_poses(&full)
            .unwrap_or_else(|_| vec![Isometry3::identity(); self.robot.links.len()])
    }
}

impl ArmKinematics for UrdfArm {
    fn joint_count(&self) -> usize {
        self.chain.dof()
    }

    fn joint_table(&self) -> &JointTable {
        &self.joint_table
    }

    fn frames(&self, q: &[f64]) -> ArmFrames {
        let poses = self.link_poses(q, 0.0);
        let joints = self
            .joint_links
            .iter()
            .map(|&l| poses[l])
            .collect::<Vec<_>>();
        ArmFrames {
            flange: *joints.last().unwrap_or(&Isometry3::identity()),
            joints,
            hand: poses[self.hand_link],
            tcp: poses[self.tcp_link],
        }
    }

    fn solve_ik(&self, target: &Isometry3<f64>, seed: &[f64]) -> IkSolution {
        let failed = |q: &[f64]| IkSolution {
            joint_positions_rad: q.to_vec(),
            converged: false,
            position_error_m: f64::INFINITY,
            rotation_error_rad: f64::INFINITY,
        };
        let Ok(mut solver) = IkSolver::new(&self.chain, self.ik_params.clone()) else {
            return failed(seed);
        };
        match solver.solve(target, seed) {
            Ok(result) => IkSolution {
                converged: result.converged,
                position_error_m: result.position_residual_m,
                rotation_error_rad: result.orientation_residual_rad,
                joint_positions_rad: result.joints,
            },
            Err(_) => failed(seed),
        }
    }

    fn visuals(&self, q: &[f64], gripper_width_m: f64, out: &mut Vec<ArmVisual>) {
        let poses = self.link_poses(q, gripper_width_m);
        for (index, link) in self.robot.links.iter().enumerate() {
            let part = self.parts[index];
            for collision in &link.collisions {
                let pose = poses[index] * collision.link_T_shape;
                let visual = |shape, pose| ArmVisual { shape, pose, part };
                match collision.shape {
                    RobotShape::Box { half_extents_m } => out.push(visual(
                        Shape::Box {
                            half_extents_m,
                            centre_m: [0.0; 3],
                        },
                        pose,
                    )),
                    RobotShape::Cylinder { radius_m, length_m } => {
                        out.push(visual(cylinder(radius_m, length_m), pose));
                    }
                    RobotShape::Sphere { radius_m } => out.push(visual(sphere(radius_m), pose)),
                    RobotShape::Capsule { radius_m, length_m } => {
                        out.push(visual(cylinder(radius_m, length_m), pose));
                        for end in [-0.5, 0.5] {
                            let cap = Isometry3::from_parts(
                                Translation3::new(0.0, 0.0, end * length_m),
                                UnitQuaternion::identity(),
                            );
                            out.push(visual(sphere(radius_m), pose * cap));
                        }
                    }
                }
            }
        }
    }
}

/// A drawn cylinder along z, centred on its frame.
fn cylinder(radius_m: f64, length_m: f64) -> Shape {
    Shape::Cylinder {
        radius_m,
        half_height_m: 0.5 * length_m,
        centre_m: [0.0; 3],
    }
}

/// A drawn sphere centred on its frame.
fn sphere(radius_m: f64) -> Shape {
    Shape::Ellipsoid {
        radii_m: [radius_m; 3],
        centre_m: [0.0; 3],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::arm::{Fr3Arm, top_down_rotation};

    #[test]
    fn urdf_fr3_agrees_with_the_dh_table() {
        let urdf = UrdfArm::fr3().unwrap();
        let dh = Fr3Arm::default();
        for q in [
            crate::robot::FRANKA_READY_POSE.to_vec(),
            vec![0.4, -0.2, -0.3, -2.2, 0.5, 2.0, -0.6],
        ] {
            let a = urdf.frames(&q);
            let b = dh.frames(&q);
            let gap = (a.tcp.to_homogeneous() - b.tcp.to_homogeneous())
                .abs()
                .max();
            assert!(gap < 1e-9, "TCP differs by {gap}");
            let gap = (a.hand.to_homogeneous() - b.hand.to_homogeneous())
                .abs()
                .max();
            assert!(gap < 1e-9, "hand differs by {gap}");
        }
        assert_eq!(urdf.joint_limits_rad().0, dh.joint_limits_rad().0);
    }

    #[test]
    fn fingers_open_with_the_gripper_width() {
        let urdf = UrdfArm::fr3().unwrap();
        let q = crate::robot::FRANKA_READY_POSE;
        let mut visuals = Vec::new();
        urdf.visuals(&q, 0.06, &mut visuals);
        let fingers: Vec<_> = visuals
            .iter()
            .filter(|v| v.part == BodyPart::Finger)
            .map(|v| v.pose.translation.vector)
            .collect();
        assert_eq!(fingers.len(), 2);
        // Finger boxes sit 1 cm outside each finger joint: centres 0.06 + 2·0.01 apart.
        assert!(((fingers[0] - fingers[1]).norm() - 0.08).abs() < 1e-9);
    }

    #[test]
    fn small_control_steps_converge_without_restarts() {
        let urdf = UrdfArm::fr3().unwrap();
        let mut q = urdf.rest_posture_rad().to_vec();
        let start = urdf.frames(&q).tcp.translation.vector;
        for step in 1..=20 {
            let p = start + nalgebra::Vector3::new(0.01, -0.01, -0.015) * step as f64;
            let target = Isometry3::from_parts(Translation3::from(p), top_down_rotation(0.0));
            let solution = urdf.solve_ik(&target, &q);
            assert!(solution.converged, "step {step}: {solution:?}");
            q = solution.joint_positions_rad;
        }
    }
}

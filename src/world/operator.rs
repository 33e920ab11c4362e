//! The scripted teleoperator: a state machine that watches the true scene (privileged, as a
//! person at the robot does) and issues 10 Hz delta end-effector commands with human-like
//! variation drawn from a seed: cruise speed, hesitation pauses, overshoot then correction on
//! the long moves, grasp height and timing, release timing, small command noise. It re-grasps
//! after a missed grasp.
//!
//! Phases: reach above the object → descend → close → lift → carry above the target → lower →
//! open → retreat → idle. Commands follow the `tabletop` convention: translation in metres
//! per step, roll-pitch-yaw of R_goal·R_tcpᵀ (clamped), gripper 1 = open, 0 = closed.

use super::arm::{top_down_rotation, yaw_of};
use super::error::{WorldError, check_range};
use super::tabletop::TabletopState;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Ranges of the operator's habits; each episode draws its own values inside them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorParams {
    /// Cruise speed range, m/s (default 0.15–0.3: a careful teleoperator).
    pub speed_min_m_s: f64,
    pub speed_max_m_s: f64,
    /// Probability of a pause when a phase begins, and its longest length in steps
    /// (defaults 0.3 and 4).
    pub hesitation_probability: f64,
    pub hesitation_max_steps: usize,
    /// Largest overshoot past a carry/reach goal before correcting, metres (default 0.025).
    pub overshoot_max_m: f64,
    /// Spread of the grasp point around the object's grasp point, metres (default 0.004).
    pub grasp_noise_m: f64,
    /// Longest wait before closing or opening the gripper, steps (default 3).
    pub grip_delay_max_steps: usize,
    /// Per-step command noise, metres (default 0.001).
    pub command_noise_m: f64,
    /// Control rate the speeds refer to, Hz (default 10).
    pub control_hz: f64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            speed_min_m_s: 0.15,
            speed_max_m_s: 0.3,
            hesitation_probability: 0.3,
            hesitation_max_steps: 4,
            overshoot_max_m: 0.025,
            grasp_noise_m: 0.004,
            grip_delay_max_steps: 3,
            command_noise_m: 0.001,
            control_hz: 10.0,
        }
    }
}

impl OperatorParams {
    pub fn validate(&self) -> Result<(), WorldError> {
        check_range("operator.speed_min_m_s", self.speed_min_m_s, 0.01, 1.0)?;
        check_range(
            "operator.speed_max_m_s",
            self.speed_max_m_s,
            self.speed_min_m_s,
            1.0,
        )?;
        check_range(
            "operator.hesitation_probability",
            self.hesitation_probability,
            0.0,
            1.0,
        )?;
        check_range("operator.overshoot_max_m", self.overshoot_max_m, 0.0, 0.1)?;
        check_range("operator.grasp_noise_m", self.grasp_noise_m, 0.0, 0.02)?;
        check_range("operator.command_noise_m", self.command_noise_m, 0.0, 0.01)?;
        check_range("operator.control_hz", self.control_hz, 1.0, 1000.0)
    }
}

/// Where the operator is in the task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    ReachAbove,
    Descend,
    Close,
    Lift,
    Carry,
    Lower,
    Open,
    Retreat,
    Idle,
}

/// One operator for one episode.
#[derive(Clone, Debug)]
pub struct ScriptedOperator {
    rng: ChaCha8Rng,
    params: OperatorParams,
    pub phase: Phase,
    speed_m_per_step: f64,
    approach_height_m: f64,
    carry_height_m: f64,
    place_clearance_m: f64,
    grasp_offset_m: Vector3<f64>,
    overshoot_m: Vector3<f64>,
    overshoot_pending: bool,
    pause_steps: usize,
    wait_steps: usize,
    phase_steps: usize,
    /// The gripper value of the last command (1 before the first): a hesitation pause holds
    /// it, so a pause never opens or closes the gripper by itself.
    last_gripper: f64,
    grasp_yaw_rad: Option<f64>,
    /// TCP height above the object's bottom when it was grasped.
    hold_height_m: f64,
    retreat_goal: Option<Vector3<f64>>,
}

impl ScriptedOperator {
    pub fn new(params: OperatorParams, seed: u64) -> Result<Self, WorldError> {
        params.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let hz = params.control_hz;
        let speed_m_per_step = rng.random_range(params.speed_min_m_s..=params.speed_max_m_s) / hz;
        let approach_height_m = rng.random_range(0.07..=0.13);
        let carry_height_m = rng.random_range(0.12..=0.2);
        let place_clearance_m = rng.random_range(0.003..=0.015);
        let g = params.grasp_noise_m;
        let grasp_offset_m = Vector3::new(
            rng.random_range(-g..=g),
            rng.random_range(-g..=g),
            rng.random_range(-g..=g),
        );
        Ok(Self {
            rng,
            params,
            phase: Phase::ReachAbove,
            speed_m_per_step,
            approach_height_m,
            carry_height_m,
            place_clearance_m,
            grasp_offset_m,
            overshoot_m: Vector3::zeros(),
            overshoot_pending: false,
            pause_steps: 0,
            wait_steps: 0,
            phase_steps: 0,
            last_gripper: 1.0,
            grasp_yaw_rad: None,
            hold_height_m: 0.0,
            retreat_goal: None,
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
        if self.rng.random_bool(self.params.hesitation_probability) {
            self.pause_steps = self
                .rng
                .random_range(1..=self.params.hesitation_max_steps.max(1));
        }
        self.wait_steps = self.rng.random_range(0..=self.params.grip_delay_max_steps);
        if matches!(phase, Phase::ReachAbove | Phase::Carry) && self.params.overshoot_max_m > 0.0 {
            let magnitude = self.rng.random_range(0.0..=self.params.overshoot_max_m);
            let angle = self.rng.random_range(0.0..std::f64::consts::TAU);
            self.overshoot_m = Vector3::new(angle.cos(), angle.sin(), 0.0) * magnitude;
            self.overshoot_pending = magnitude > 0.005;
        } else {
            self.overshoot_pending = false;
        }
    }

    /// A move toward `goal` (position and yaw) at the episode's speed, slowing near the goal
    /// like a person does (at most half the remaining distance per step); returns the command
    /// and whether the goal is reached (within 4 mm and 0.05 rad).
    fn move_to(
        &mut self,
        tcp: &Isometry3<f64>,
        goal: Vector3<f64>,
        yaw: f64,
        gripper: f64,
    ) -> ([f64; 7], bool) {
        let error = goal - tcp.translation.vector;
        let distance = error.norm();
        let step_length = self
            .speed_m_per_step
            .min(0.5 * distance)
            .max(distance.min(0.002));
        let mut translation = if distance > 1e-9 {
            error * (step_length / distance)
        } else {
            Vector3::zeros()
        };
        let noise = self.params.command_noise_m;
        if noise > 0.0 {
            for k in 0..3 {
                translation[k] += self.rng.random_range(-noise..=noise);
            }
        }
        let goal_rotation: UnitQuaternion<f64> = top_down_rotation(yaw);
        let rotation_error = goal_rotation * tcp.rotation.inverse();
        let mut axis_angle = rotation_error.scaled_axis();
        let angle = axis_angle.norm();
        if angle > 0.15 {
            axis_angle *= 0.15 / angle;
        }
        let (roll, pitch, yaw_step) = UnitQuaternion::from_scaled_axis(axis_angle).euler_angles();
        let reached = distance < 0.004 && angle < 0.05;
        (
            [
                translation.x,
                translation.y,
                translation.z,
                roll,
                pitch,
                yaw_step,
                gripper,
            ],
            reached,
        )
    }

    /// The next command for the observed state.
    pub fn command(&mut self, state: &TabletopState) -> [f64; 7] {
        self.phase_steps += 1;
        // A pause holds the last gripper command. Returning the value of the phase just
        // entered instead closed the gripper at the start of `Close` before its wait re-opened
        // it (39 of 100 cube episodes closed, opened and closed again at the grasp).
        let command = if self.pause_steps > 0 {
            self.pause_steps -= 1;
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.last_gripper]
        } else {
            self.phase_command(state)
        };
        self.last_gripper = command[6];
        command
    }

    /// The command of the current phase (no pause).
    fn phase_command(&mut self, state: &TabletopState) -> [f64; 7] {
        let tcp = state.frames.tcp;
        let yaw_now = yaw_of(&tcp);
        let grasp_yaw = self.grasp_yaw(state, yaw_now);
        match self.phase {
            Phase::ReachAbove => self.reach_above(state, &tcp, grasp_yaw),
            Phase::Descend => self.descend(state, &tcp, grasp_yaw),
            Phase::Close => self.close(state, &tcp),
            Phase::Lift => self.lift(&tcp, yaw_now),
            Phase::Carry => self.carry(state, &tcp, yaw_now),
            Phase::Lower => self.lower(state, &tcp, yaw_now),
            Phase::Open => self.open(state),
            Phase::Retreat => self.retreat(&tcp, yaw_now),
            Phase::Idle => [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        }
    }

    /// The grasp yaw, chosen once per grasp attempt: the object's symmetric yaw closest to
    /// the TCP's.
    fn grasp_yaw(&mut self, state: &TabletopState, yaw_now: f64) -> f64 {
        let object_yaw = yaw_of(&state.object_pose);
        *self
            .grasp_yaw_rad
            .get_or_insert_with(|| state.task.object().grasp_yaw_near(object_yaw, yaw_now))
    }

    /// While an overshoot is pending, the move to `goal` plus the overshoot; it ends when
    /// reached or after 60 steps of the phase.
    fn overshoot_move(
        &mut self,
        tcp: &Isometry3<f64>,
        goal: Vector3<f64>,
        yaw: f64,
        gripper: f64,
    ) -> Option<[f64; 7]> {
        if !self.overshoot_pending {
            return None;
        }
        let (command, reached) = self.move_to(tcp, goal + self.overshoot_m, yaw, gripper);
        if reached || self.phase_steps > 60 {
            self.overshoot_pending = false;
        }
        Some(command)
    }

    /// Above the object at the approach height, the gripper open.
    fn reach_above(
        &mut self,
        state: &TabletopState,
        tcp: &Isometry3<f64>,
        grasp_yaw: f64,
    ) -> [f64; 7] {
        let object_position = state.object_pose.translation.vector;
        let mut goal = object_position + self.grasp_offset_m;
        goal.z = object_position.z + state.task.object().grasp_height_m + self.approach_height_m;
        if let Some(command) = self.overshoot_move(tcp, goal, grasp_yaw, 1.0) {
            return command;
        }
        let (command, reached) = self.move_to(tcp, goal, grasp_yaw, 1.0);
        if reached && state.gripper_width_m >= 0.079 {
            self.enter(Phase::Descend);
        }
        command
    }

    /// Down to the grasp point.
    fn descend(&mut self, state: &TabletopState, tcp: &Isometry3<f64>, grasp_yaw: f64) -> [f64; 7] {
        let object_position = state.object_pose.translation.vector;
        let mut goal = object_position + self.grasp_offset_m;
        goal.z = object_position.z + state.task.object().grasp_height_m + self.grasp_offset_m.z;
        let (command, reached) = self.move_to(tcp, goal, grasp_yaw, 1.0);
        if reached {
            self.enter(Phase::Close);
        }
        command
    }

    /// Closes after the grip delay; a missed grasp goes back up for another try.
    fn close(&mut self, state: &TabletopState, tcp: &Isometry3<f64>) -> [f64; 7] {
        if self.wait_steps > 0 {
            self.wait_steps -= 1;
            return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        }
        if state.is_held() {
            self.hold_height_m = tcp.translation.vector.z - state.object_pose.translation.vector.z;
            self.enter(Phase::Lift);
        } else if state.gripper_width_m <= 0.0 || self.phase_steps > 30 {
            // Missed: open, go back up and try again with a fresh grasp point.
            self.grasp_yaw_rad = None;
            self.grasp_offset_m *= 0.3;
            self.enter(Phase::ReachAbove);
            return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        }
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    }

    /// Straight up to the carry height.
    fn lift(&mut self, tcp: &Isometry3<f64>, yaw_now: f64) -> [f64; 7] {
        let mut goal = tcp.translation.vector;
        goal.z = self.carry_height_m;
        let (command, reached) = self.move_to(tcp, goal, yaw_now, 0.0);
        if reached || tcp.translation.vector.z >= self.carry_height_m - 0.004 {
            self.enter(Phase::Carry);
        }
        command
    }

    /// Over the target at the carry height.
    fn carry(&mut self, state: &TabletopState, tcp: &Isometry3<f64>, yaw_now: f64) -> [f64; 7] {
        let mut goal = state.target_pose.translation.vector;
        goal.z = self.carry_height_m;
        if let Some(command) = self.overshoot_move(tcp, goal, yaw_now, 0.0) {
            return command;
        }
        // Carry the object's centre (not the TCP) over the target's centre.
        let object_offset = state.object_pose.translation.vector - tcp.translation.vector;
        goal.x -= object_offset.x;
        goal.y -= object_offset.y;
        let (command, reached) = self.move_to(tcp, goal, yaw_now, 0.0);
        if reached {
            self.enter(Phase::Lower);
        }
        command
    }

    /// Down until the object sits just above the target.
    fn lower(&mut self, state: &TabletopState, tcp: &Isometry3<f64>, yaw_now: f64) -> [f64; 7] {
        let mut goal = tcp.translation.vector;
        goal.z = state.task.target().height_m + self.hold_height_m + self.place_clearance_m;
        let (command, reached) = self.move_to(tcp, goal, yaw_now, 0.0);
        if reached {
            self.enter(Phase::Open);
        }
        command
    }

    /// Opens after the release delay.
    fn open(&mut self, state: &TabletopState) -> [f64; 7] {
        if self.wait_steps > 0 {
            self.wait_steps -= 1;
            return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        }
        if state.gripper_width_m >= 0.079 {
            self.enter(Phase::Retreat);
        }
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    }

    /// 10 cm straight up from where the release happened.
    fn retreat(&mut self, tcp: &Isometry3<f64>, yaw_now: f64) -> [f64; 7] {
        let goal = *self.retreat_goal.get_or_insert_with(|| {
            let mut goal = tcp.translation.vector;
            goal.z += 0.1;
            goal
        });
        let (command, reached) = self.move_to(tcp, goal, yaw_now, 1.0);
        if reached {
            self.enter(Phase::Idle);
        }
        command
    }
}

//! Closed-loop evaluation with the paper's protocol: at every 10 Hz control step the policy
//! sees the camera image, the instruction and the proprioception and returns a chunk of delta
//! actions; the first is executed and the policy is queried again (the paper's [`Protocol`];
//! more actions per query and temporal ensembling are options of it); a trial ends on success or
//! after 30 s. N trials per task (30 by default) start from seeded initial states that depend
//! only on (seed, task, trial index), so every method meets the same scenes.
//!
//! Outcomes: success (object on/in the target, not dropped, gripper released), or a failure
//! reason: missed grasp (the gripper closed on nothing and the object was never held), dropped
//! (released from too high or tilted), misplaced (set down off the target), timeout
//! (anything else when time runs out, e.g. still holding, or never tried).

use super::arm::ArmKinematics;
use super::error::{WorldError, check_range};
use super::object_rules::{ObjectState, Support};
use super::operator::{OperatorParams, ScriptedOperator};
use super::protocol::Protocol;
use super::render::{RenderStyle, Renderer, camera_at_resolution};
use super::scene::{InitialState, SceneParams};
use super::scene_primitives::state_primitives;
use super::tabletop::{ControllerParams, Tabletop, TabletopState};
use super::task::Task;
use crate::camera::Camera;
use crate::image::RgbImage;
use nalgebra::Isometry3;
use std::sync::Arc;

/// What a policy sees at one control step.
pub struct Observation<'a> {
    pub image: &'a RgbImage,
    pub instruction: &'a str,
    pub joint_positions_rad: &'a [f64],
    pub ee_pose: &'a Isometry3<f64>,
    pub gripper_width_m: f64,
    pub step: usize,
    /// The simulator's full state. PRIVILEGED: only scripted stand-ins for a person (the
    /// teleoperator) may read it; a learned policy must use the fields above.
    pub privileged_state: &'a TabletopState,
}

/// Anything that maps observations to chunks of delta actions `[dx, dy, dz, roll, pitch,
/// yaw, gripper]` (base frame, metres, radians, gripper 1 = open).
pub trait Policy {
    /// The method's name in result tables.
    fn name(&self) -> &str;
    /// Called before each trial with that trial's seed.
    fn reset(&mut self, task: Task, trial_seed: u64) -> Result<(), WorldError>;
    /// The action chunk for this observation (at least one action).
    fn act(&mut self, observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError>;
}

/// How a trial ended.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TrialOutcome {
    Success,
    MissedGrasp,
    Dropped,
    Misplaced,
    Timeout,
}

/// One trial's log line.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrialLog {
    pub trial: usize,
    /// The seed of the trial's initial state (absent for recorded real-robot trials).
    #[serde(default)]
    pub seed: Option<u64>,
    pub outcome: TrialOutcome,
    /// Control steps taken (absent when not recorded).
    #[serde(default)]
    pub steps: Option<usize>,
    /// Free text, e.g. the experimenter's remark.
    #[serde(default)]
    pub note: Option<String>,
    /// Simulated trials: the closest the TCP came to the object's grasp point (its position
    /// raised by the task's grasp height, where the scripted operator closes), metres. A
    /// graded signal where every trial fails: it tells a policy that reaches the object but
    /// misses the ±2 cm grasp window from one that goes elsewhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closest_approach_m: Option<f64>,
}

/// The result of N trials of one method on one task: one table cell.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EvalResult {
    pub method: String,
    pub task: Task,
    /// `simulated` for trials run here; anything else (e.g. `real robot, judged by a person`)
    /// for recorded trials.
    pub source: String,
    pub trials: usize,
    pub successes: usize,
    /// successes / trials, in [0, 1].
    pub success_rate: f64,
    /// Mean of the trials' `closest_approach_m`, where they have one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_closest_approach_m: Option<f64>,
    pub log: Vec<TrialLog>,
}

impl EvalResult {
    /// Builds the counts from the per-trial log.
    pub fn from_log(method: &str, task: Task, source: &str, log: Vec<TrialLog>) -> Self {
        let successes = log
            .iter()
            .filter(|t| t.outcome == TrialOutcome::Success)
            .count();
        let trials = log.len();
        let approaches: Vec<f64> = log.iter().filter_map(|t| t.closest_approach_m).collect();
        let mean_closest_approach_m = (!approaches.is_empty())
            .then(|| approaches.iter().sum::<f64>() / approaches.len() as f64);
        Self {
            method: method.to_string(),
            task,
            source: source.to_string(),
            trials,
            successes,
            success_rate: if trials == 0 {
                0.0
            } else {
                successes as f64 / trials as f64
            },
            mean_closest_approach_m,
            log,
        }
    }
}

/// The evaluation protocol.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EvalParams {
    /// Trials per task (the paper's 30).
    pub trials: usize,
    /// Seed of the shared initial states.
    pub seed: u64,
    /// Trial length limit, seconds (the paper's 30).
    pub timeout_s: f64,
    /// Resolution of the policy's camera image (default 64×64, the mini VLA's input).
    pub image_width: u32,
    pub image_height: u32,
    pub scene: SceneParams,
    pub controller: ControllerParams,
    /// How the policy's chunks become executed actions (default the paper's, [`Protocol::PAPER`]).
    pub protocol: Protocol,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            trials: 30,
            seed: 0,
            timeout_s: 30.0,
            image_width: 64,
            image_height: 64,
            scene: SceneParams::default(),
            controller: ControllerParams::default(),
            protocol: Protocol::PAPER,
        }
    }
}

/// The trial length limits `evaluate` accepts, seconds.
pub const TIMEOUT_RANGE_S: (f64, f64) = (0.1, 3600.0);

impl EvalParams {
    /// Checks the protocol's numbers: the one validation of them (`evaluate` runs it, and
    /// `eval.closed_loop` at plan time).
    pub fn validate(&self) -> Result<(), WorldError> {
        let (low, high) = TIMEOUT_RANGE_S;
        check_range("eval.timeout_s", self.timeout_s, low, high)?;
        if self.image_width == 0 || self.image_height == 0 {
            return Err(WorldError::InvalidParameter {
                name: "eval.image_width/image_height".to_string(),
                value: format!("{}x{}", self.image_width, self.image_height),
                expected: "both at least 1".to_string(),
            });
        }
        self.protocol.validate().map_err(|e| match e {
            WorldError::InvalidParameter {
                name,
                value,
                expected,
            } => WorldError::InvalidParameter {
                name: format!("eval.{name}"),
                value,
                expected,
            },
            other => other,
        })
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014) of a 64-bit value: decorrelates nearby seeds.
pub fn split_mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of trial `index` of `task`: a function of the three only.
pub fn trial_seed(seed: u64, task: Task, index: usize) -> u64 {
    let task_index = Task::ALL.iter().position(|t| *t == task).unwrap_or(0) as u64;
    split_mix64(split_mix64(seed ^ (task_index << 56)) ^ index as u64)
}

/// The initial states every method is evaluated from.
pub fn initial_states(
    arm: &dyn ArmKinematics,
    task: Task,
    params: &EvalParams,
) -> Result<Vec<(u64, InitialState)>, WorldError> {
    (0..params.trials)
        .map(|i| {
            let seed = trial_seed(params.seed, task, i);
            params
                .scene
                .sample(task, arm.rest_posture_rad(), arm.joint_limits_rad(), seed)
                .map(|state| (seed, state))
        })
        .collect()
}

/// The failure reason of a state at the end of a trial (or `Success`).
pub fn classify(state: &TabletopState) -> TrialOutcome {
    if state.success() {
        return TrialOutcome::Success;
    }
    match state.object_state {
        ObjectState::Held { .. } => TrialOutcome::Timeout,
        ObjectState::Resting { dropped: true, .. } => TrialOutcome::Dropped,
        ObjectState::Resting { support, .. } => {
            if !state.events.ever_held {
                if state.events.empty_closures > 0 {
                    TrialOutcome::MissedGrasp
                } else {
                    TrialOutcome::Timeout
                }
            } else if support == Support::Table {
                TrialOutcome::Misplaced
            } else {
                // On the target but the gripper never opened past the object.
                TrialOutcome::Timeout
            }
        }
    }
}

/// Runs one trial from `initial`; returns the log line and the final state.
#[allow(clippy::too_many_arguments)]
pub fn run_trial(
    policy: &mut dyn Policy,
    arm: &Arc<dyn ArmKinematics>,
    camera: &Camera,
    initial: &InitialState,
    trial: usize,
    seed: u64,
    params: &EvalParams,
    renderer: &mut Renderer,
) -> Result<(TrialLog, TabletopState), WorldError> {
    let mut world = Tabletop::new(arm.clone(), params.controller.clone(), initial)?;
    policy.reset(initial.task, seed)?;
    let camera = camera_at_resolution(camera, params.image_width, params.image_height);
    let style = RenderStyle::default();
    let max_steps = (params.timeout_s * params.controller.control_hz).round() as usize;
    let instruction = initial.task.instruction();
    let mut primitives = Vec::new();
    let mut visuals = Vec::new();
    let mut steps = 0;
    let grasp_height_m = initial.task.object().grasp_height_m;
    let mut closest_approach_m = f64::INFINITY;
    // Actions still to execute from the last chunk, in order.
    let mut pending = std::collections::VecDeque::new();
    while steps < max_steps && !world.state.success() {
        let tcp = world.tcp();
        closest_approach_m =
            closest_approach_m.min(grasp_point_distance(&world.state, &tcp, grasp_height_m));
        if pending.is_empty() {
            state_primitives(arm.as_ref(), &world.state, &mut visuals, &mut primitives);
            let image = renderer.render(&camera, &primitives, &style);
            let observation = Observation {
                image: &image,
                instruction,
                joint_positions_rad: &world.state.joint_positions_rad,
                ee_pose: &tcp,
                gripper_width_m: world.state.gripper_width_m,
                step: steps,
                privileged_state: &world.state,
            };
            let chunk = policy.act(&observation)?;
            if chunk.is_empty() {
                return Err(WorldError::Shape {
                    what: format!("policy `{}` at step {steps}", policy.name()),
                    message: "returned an empty action chunk; return at least one action"
                        .to_string(),
                });
            }
            pending.extend(chunk.into_iter().take(params.protocol.actions_per_query));
        }
        let action = pending.pop_front().expect("a chunk was just queued");
        world.step(&action)?;
        steps += 1;
    }
    let outcome = classify(&world.state);
    closest_approach_m = closest_approach_m.min(grasp_point_distance(
        &world.state,
        &world.tcp(),
        grasp_height_m,
    ));
    Ok((
        TrialLog {
            trial,
            seed: Some(seed),
            outcome,
            steps: Some(steps),
            note: None,
            closest_approach_m: Some(closest_approach_m),
        },
        world.state,
    ))
}

/// Distance of the TCP to the object's grasp point: its position raised by `grasp_height_m`.
fn grasp_point_distance(
    state: &TabletopState,
    tcp: &nalgebra::Isometry3<f64>,
    grasp_height_m: f64,
) -> f64 {
    let mut grasp_point = state.object_pose.translation.vector;
    grasp_point.z += grasp_height_m;
    (tcp.translation.vector - grasp_point).norm()
}

/// Evaluates `policy` on `task` over the shared initial states.
pub fn evaluate(
    policy: &mut dyn Policy,
    arm: &Arc<dyn ArmKinematics>,
    camera: &Camera,
    task: Task,
    params: &EvalParams,
) -> Result<EvalResult, WorldError> {
    params.validate()?;
    let mut renderer = Renderer::new();
    let mut log = Vec::with_capacity(params.trials);
    for (trial, (seed, initial)) in initial_states(arm.as_ref(), task, params)?
        .into_iter()
        .enumerate()
    {
        let (line, _) = run_trial(
            policy,
            arm,
            camera,
            &initial,
            trial,
            seed,
            params,
            &mut renderer,
        )?;
        log.push(line);
    }
    Ok(EvalResult::from_log(policy.name(), task, "simulated", log))
}

/// The scripted teleoperator as a policy (reads the privileged state, chunk of one action).
pub struct ScriptedPolicy {
    params: OperatorParams,
    operator: Option<ScriptedOperator>,
}

impl ScriptedPolicy {
    pub fn new(params: OperatorParams) -> Self {
        Self {
            params,
            operator: None,
        }
    }
}

impl Policy for ScriptedPolicy {
    fn name(&self) -> &str {
        "scripted operator"
    }

    fn reset(&mut self, _task: Task, trial_seed: u64) -> Result<(), WorldError> {
        self.operator = Some(ScriptedOperator::new(
            self.params.clone(),
            split_mix64(trial_seed),
        )?);
        Ok(())
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError> {
        let operator = self.operator.as_mut().ok_or_else(|| WorldError::Shape {
            what: "scripted policy".to_string(),
            message: "act called before reset".to_string(),
        })?;
        Ok(vec![operator.command(observation.privileged_state)])
    }
}

/// Outputs all-zero actions (no motion, gripper command 0 = closed): the floor of the table.
pub struct ZeroPolicy;

impl Policy for ZeroPolicy {
    fn name(&self) -> &str {
        "zero action"
    }

    fn reset(&mut self, _task: Task, _trial_seed: u64) -> Result<(), WorldError> {
        Ok(())
    }

    fn act(&mut self, _observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError> {
        Ok(vec![[0.0; 7]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::protocol::TemporalEnsemble;
    use crate::world::scene::default_camera;
    use crate::world::urdf_arm::UrdfArm;

    fn arm() -> Arc<dyn ArmKinematics> {
        Arc::new(UrdfArm::fr3().unwrap())
    }

    /// Every chunk: x = 0.01·(query index + position in the chunk), the gripper open for the
    /// first action only.
    struct CountingChunks {
        queries: usize,
    }

    impl Policy for CountingChunks {
        fn name(&self) -> &str {
            "counting"
        }
        fn reset(&mut self, _task: Task, _seed: u64) -> Result<(), WorldError> {
            self.queries = 0;
            Ok(())
        }
        fn act(&mut self, _observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError> {
            let q = self.queries as f64;
            self.queries += 1;
            Ok((0..5)
                .map(|i| {
                    let mut a = [0.0; 7];
                    a[0] = 0.01 * (q + i as f64);
                    a[6] = if i == 0 { 1.0 } else { 0.0 };
                    a
                })
                .collect())
        }
    }

    #[test]
    fn the_protocol_is_validated_once_with_its_own_ranges() {
        assert!(EvalParams::default().validate().is_ok());
        let bad = |edit: fn(&mut EvalParams)| {
            let mut params = EvalParams::default();
            edit(&mut params);
            params.validate().unwrap_err().to_string()
        };
        assert!(bad(|p| p.timeout_s = 0.05).contains("eval.timeout_s"));
        assert!(bad(|p| p.timeout_s = f64::NAN).contains("eval.timeout_s"));
        assert!(bad(|p| p.protocol.actions_per_query = 0).contains("eval.actions_per_query"));
        assert!(bad(|p| p.protocol.temporal_ensemble = 1).contains("eval.temporal_ensemble"));
        let both = |p: &mut EvalParams| {
            p.protocol = Protocol {
                actions_per_query: 8,
                temporal_ensemble: 8,
            }
        };
        assert!(bad(both).contains("actions_per_query = 1"));
        let ensemble = Protocol {
            actions_per_query: 1,
            temporal_ensemble: 8,
        };
        assert!(ensemble.validate().is_ok());
        assert_eq!(Protocol::default(), Protocol::PAPER);
        assert!(bad(|p| p.image_width = 0).contains("eval.image_width"));
        let edge = EvalParams {
            timeout_s: TIMEOUT_RANGE_S.1,
            ..EvalParams::default()
        };
        assert!(edge.validate().is_ok());
    }

    #[test]
    fn a_query_executes_as_many_actions_as_asked_then_asks_again() {
        let arm = arm();
        let camera = default_camera().unwrap();
        let initial = SceneParams::default()
            .sample(
                Task::CubePad,
                arm.rest_posture_rad(),
                arm.joint_limits_rad(),
                3,
            )
            .unwrap();
        // 1 s at 10 Hz = 10 steps; the chunks hold 5 actions.
        for (actions_per_query, queries) in [(1, 10), (4, 3), (8, 2)] {
            let params = EvalParams {
                timeout_s: 1.0,
                image_width: 8,
                image_height: 8,
                protocol: Protocol {
                    actions_per_query,
                    temporal_ensemble: 0,
                },
                ..EvalParams::default()
            };
            let mut policy = CountingChunks { queries: 0 };
            let (log, _) = run_trial(
                &mut policy,
                &arm,
                &camera,
                &initial,
                0,
                3,
                &params,
                &mut Renderer::new(),
            )
            .unwrap();
            assert_eq!(log.steps, Some(10));
            assert_eq!(policy.queries, queries, "{actions_per_query} per query");
        }
    }

    #[test]
    fn temporal_ensembling_averages_what_each_chunk_said_about_this_step() {
        let arm = arm();
        let state = Tabletop::new(
            arm.clone(),
            ControllerParams::default(),
            &SceneParams::default()
                .sample(
                    Task::CubePad,
                    arm.rest_posture_rad(),
                    arm.joint_limits_rad(),
                    3,
                )
                .unwrap(),
        )
        .unwrap()
        .state;
        let image = RgbImage::filled(4, 4, [0, 0, 0]);
        let observation = Observation {
            image: &image,
            instruction: "put the cube on the pad",
            joint_positions_rad: &state.joint_positions_rad,
            ee_pose: &state.frames.tcp,
            gripper_width_m: state.gripper_width_m,
            step: 0,
            privileged_state: &state,
        };
        let mut ensemble = TemporalEnsemble::new(Box::new(CountingChunks { queries: 0 }), 3);
        let mut executed = Vec::new();
        for _ in 0..4 {
            let actions = ensemble.act(&observation).unwrap();
            assert_eq!(actions.len(), 1);
            executed.push((actions[0][0], actions[0][6]));
        }
        // Query q's chunk says x = 0.01·q' for step q' (consistent chunks): the mean agrees.
        // The gripper: open only in the newest chunk's first action.
        let want = [
            (0.0, 1.0),
            (0.01, 0.5),
            (0.02, 1.0 / 3.0),
            (0.03, 1.0 / 3.0),
        ];
        for ((x, g), (want_x, want_g)) in executed.iter().zip(want) {
            assert!(
                (x - want_x).abs() < 1e-12 && (g - want_g).abs() < 1e-12,
                "{executed:?}"
            );
        }
        // A reset forgets the past chunks; one step of history is the first action alone.
        ensemble.reset(Task::CubePad, 0).unwrap();
        assert_eq!(ensemble.act(&observation).unwrap()[0][6], 1.0);
        let mut first_only = TemporalEnsemble::new(Box::new(CountingChunks { queries: 0 }), 1);
        for _ in 0..3 {
            assert_eq!(first_only.act(&observation).unwrap()[0][6], 1.0);
        }
    }

    #[test]
    fn scripted_operator_succeeds_in_at_least_95_percent_of_trials_on_every_task() {
        let arm = arm();
        let params = EvalParams::default();
        for task in Task::ALL {
            let mut policy = ScriptedPolicy::new(OperatorParams::default());
            let result =
                evaluate(&mut policy, &arm, &default_camera().unwrap(), task, &params).unwrap();
            let failures: Vec<_> = result
                .log
                .iter()
                .filter(|t| t.outcome != TrialOutcome::Success)
                .collect();
            assert_eq!(result.trials, 30);
            eprintln!(
                "{task}: {}/{}, closest approach {:?} m ({failures:?})",
                result.successes, result.trials, result.mean_closest_approach_m
            );
            assert!(result.success_rate >= 0.95, "{task}: {failures:?}");
            // The operator closes at the grasp point, up to its 4 mm grasp noise and offset.
            let approach = result.mean_closest_approach_m.unwrap();
            assert!(approach < 0.01, "{task}: closest approach {approach} m");
        }
    }

    #[test]
    fn zero_policy_never_succeeds_and_misses_the_grasp() {
        let arm = arm();
        let params = EvalParams {
            trials: 5,
            timeout_s: 3.0,
            ..EvalParams::default()
        };
        for task in Task::ALL {
            let result = evaluate(
                &mut ZeroPolicy,
                &arm,
                &default_camera().unwrap(),
                task,
                &params,
            )
            .unwrap();
            assert_eq!(result.successes, 0);
            assert!(
                result
                    .log
                    .iter()
                    .all(|t| t.outcome == TrialOutcome::MissedGrasp)
            );
            // It never leaves the start pose, well above and away from every object.
            for t in &result.log {
                let approach = t.closest_approach_m.unwrap();
                assert!(approach > 0.1, "{task}: closest approach {approach} m");
            }
        }
    }

    #[test]
    fn evaluation_is_deterministic_and_initial_states_are_shared() {
        let arm = arm();
        let params = EvalParams {
            trials: 3,
            ..EvalParams::default()
        };
        let a = initial_states(arm.as_ref(), Task::CupCoaster, &params).unwrap();
        let b = initial_states(arm.as_ref(), Task::CupCoaster, &params).unwrap();
        assert_eq!(a, b);
        let c = initial_states(arm.as_ref(), Task::CubePad, &params).unwrap();
        assert_ne!(a[0].1.object_pose, c[0].1.object_pose);
        let mut policy = ScriptedPolicy::new(OperatorParams::default());
        let camera = default_camera().unwrap();
        let mut run = || {
            let result = evaluate(&mut policy, &arm, &camera, Task::CupCoaster, &params);
            serde_json::to_string(&result.unwrap()).unwrap()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn failure_reasons_follow_the_last_thing_that_happened() {
        let arm = arm();
        let params = EvalParams {
            trials: 1,
            ..EvalParams::default()
        };
        let (_, initial) = initial_states(arm.as_ref(), Task::CubePad, &params)
            .unwrap()
            .remove(0);
        let world = Tabletop::new(arm, params.controller.clone(), &initial).unwrap();
        let mut state = world.state.clone();
        assert_eq!(classify(&state), TrialOutcome::Timeout);
        state.events.empty_closures = 1;
        assert_eq!(classify(&state), TrialOutcome::MissedGrasp);
        state.events.ever_held = true;
        assert_eq!(classify(&state), TrialOutcome::Misplaced);
        state.object_state = ObjectState::Resting {
            support: Support::Target,
            dropped: true,
        };
        assert_eq!(classify(&state), TrialOutcome::Dropped);
        state.object_state = ObjectState::Held {
            tcp_t_object: Isometry3::identity(),
        };
        assert_eq!(classify(&state), TrialOutcome::Timeout);
        state.object_state = ObjectState::Resting {
            support: Support::Target,
            dropped: false,
        };
        state.contact_width_m = 0.05;
        state.gripper_width_m = 0.08;
        assert_eq!(classify(&state), TrialOutcome::Success);
        state.gripper_width_m = 0.05;
        assert_eq!(classify(&state), TrialOutcome::Timeout);
    }
}

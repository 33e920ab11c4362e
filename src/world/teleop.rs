//! Simulated teleoperation (D_real): the scripted operator drives the tabletop at 10 Hz and
//! every step is recorded as a `crate::episode::EpisodeStep` (camera frame before the command,
//! joints, TCP pose, gripper width, the command), N episodes per task from a seed.
//!
//! Scenes come from `trial_seed(seed ^ TELEOP_SEED_SALT, task, i)`, disjoint from the
//! evaluation's scenes for the same seed. Writing MCAP is the episode module's job.

use super::arm::ArmKinematics;
use super::error::WorldError;
use super::evaluate::{split_mix64, trial_seed};
use super::operator::{OperatorParams, Phase, ScriptedOperator};
use super::render::{RenderStyle, Renderer, camera_at_resolution};
use super::scene::{InitialState, SceneParams};
use super::scene_primitives::state_primitives;
use super::tabletop::{ControllerParams, Tabletop};
use super::task::Task;
use crate::camera::Camera;
use crate::episode::{Episode, EpisodeMeta, EpisodeStep};
use std::sync::Arc;

/// Mixed into the seed of teleop scenes so they never coincide with evaluation scenes.
pub const TELEOP_SEED_SALT: u64 = 0x7E1E_0DA7_A000_0001;

/// How many episodes, from which seed, recorded how.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopParams {
    /// Episodes per task (the paper's N_real = 25).
    pub episodes: usize,
    pub seed: u64,
    /// Recorded image size (default 64×64, the mini VLA's input; 640×480 is the D435's).
    pub image_width: u32,
    pub image_height: u32,
    /// An episode is cut after this many steps (default 300 = 30 s at 10 Hz).
    pub max_steps: usize,
    pub operator: OperatorParams,
    pub scene: SceneParams,
    pub controller: ControllerParams,
}

impl Default for TeleopParams {
    fn default() -> Self {
        Self {
            episodes: 25,
            seed: 0,
            image_width: 64,
            image_height: 64,
            max_steps: 300,
            operator: OperatorParams::default(),
            scene: SceneParams::default(),
            controller: ControllerParams::default(),
        }
    }
}

/// The seed and the initial state of episode `index` of `task`.
pub fn episode_start(
    arm: &dyn ArmKinematics,
    task: Task,
    index: usize,
    params: &TeleopParams,
) -> Result<(u64, InitialState), WorldError> {
    let seed = trial_seed(params.seed ^ TELEOP_SEED_SALT, task, index);
    let initial =
        params
            .scene
            .sample(task, arm.rest_posture_rad(), arm.joint_limits_rad(), seed)?;
    Ok((seed, initial))
}

/// Records episode `index` of `task`. `urdf` is stored in the episode as the robot description.
pub fn record_episode(
    arm: &Arc<dyn ArmKinematics>,
    camera: &Camera,
    urdf: Option<&str>,
    task: Task,
    index: usize,
    params: &TeleopParams,
    renderer: &mut Renderer,
) -> Result<Episode, WorldError> {
    let (seed, initial) = episode_start(arm.as_ref(), task, index, params)?;
    let mut world = Tabletop::new(arm.clone(), params.controller.clone(), &initial)?;
    let mut operator = ScriptedOperator::new(params.operator.clone(), split_mix64(seed))?;
    let camera_small = camera_at_resolution(camera, params.image_width, params.image_height);
    let style = RenderStyle::default();
    let period_ns = (1e9 / params.controller.control_hz).round() as u64;
    let mut primitives = Vec::new();
    let mut visuals = Vec::new();
    let mut steps = Vec::new();
    for step in 0..params.max_steps {
        state_primitives(arm.as_ref(), &world.state, &mut visuals, &mut primitives);
        let image = renderer.render(&camera_small, &primitives, &style);
        let action = operator.command(&world.state);
        steps.push(EpisodeStep {
            time_ns: step as u64 * period_ns,
            image,
            joint_positions_rad: world.state.joint_positions_rad.clone(),
            ee_pose: world.tcp(),
            gripper_width_m: world.state.gripper_width_m,
            action,
        });
        if operator.phase == Phase::Idle {
            break;
        }
        world.step(&action)?;
    }
    Ok(Episode {
        meta: EpisodeMeta {
            task: task.id().to_string(),
            instruction: task.instruction().to_string(),
            episode_id: format!("{}-{index:04}", task.id()),
            success: world.state.success(),
        },
        camera: camera_small,
        urdf: urdf.map(str::to_string),
        control_hz: params.controller.control_hz,
        steps,
    })
}

/// Records `params.episodes` episodes of `task`.
pub fn record_episodes(
    arm: &Arc<dyn ArmKinematics>,
    camera: &Camera,
    urdf: Option<&str>,
    task: Task,
    params: &TeleopParams,
) -> Result<Vec<Episode>, WorldError> {
    let mut renderer = Renderer::new();
    (0..params.episodes)
        .map(|i| record_episode(arm, camera, urdf, task, i, params, &mut renderer))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::scene::default_camera;
    use crate::world::urdf_arm::UrdfArm;

    #[test]
    fn episodes_succeed_vary_and_reproduce_bit_for_bit() {
        let arm: Arc<dyn ArmKinematics> = Arc::new(UrdfArm::fr3().unwrap());
        let params = TeleopParams {
            episodes: 4,
            ..TeleopParams::default()
        };
        let urdf = Some(crate::robot::FR3_URDF);
        let camera = default_camera().unwrap();
        let record = || record_episodes(&arm, &camera, urdf, Task::CubePad, &params).unwrap();
        let a = record();
        assert_eq!(a, record());
        let lengths: Vec<usize> = a.iter().map(|e| e.steps.len()).collect();
        assert!(a.iter().all(|e| e.meta.success), "{lengths:?}");
        assert!(lengths.windows(2).any(|w| w[0] != w[1]), "{lengths:?}");
        let episode = &a[0];
        assert_eq!(episode.meta.instruction, "put the cube on the pad");
        assert_eq!(episode.meta.episode_id, "cube_pad-0000");
        // Recorded actions replay the recorded motion: the TCP moves by the commanded
        // translation wherever no limit clamps it (operator commands stay below 4 cm/step).
        let mut checked = 0;
        for pair in episode.steps.windows(2) {
            let moved = pair[1].ee_pose.translation.vector - pair[0].ee_pose.translation.vector;
            let commanded =
                nalgebra::Vector3::new(pair[0].action[0], pair[0].action[1], pair[0].action[2]);
            if pair[0].ee_pose.translation.z > 0.01 && commanded.norm() > 0.0 {
                assert!(
                    (moved - commanded).norm() < 2e-3,
                    "{moved:?} vs {commanded:?}"
                );
                checked += 1;
            }
        }
        assert!(checked > 10);
        // The gripper closes (0) while carrying and the recorded width shows the object.
        assert!(
            episode
                .steps
                .iter()
                .any(|s| s.action[6] == 0.0 && (s.gripper_width_m - 0.05).abs() < 0.004)
        );
    }

    /// Regression: a hesitation pause returned the gripper value of the phase just entered,
    /// so 39 of 100 cube episodes closed, re-opened and closed again at the grasp. Every
    /// successful episode now closes once on the object and opens once to release it; the
    /// only other closes are re-grasps after a miss (the gripper shut on nothing).
    #[test]
    fn every_successful_episode_closes_once_and_opens_once() {
        let arm: Arc<dyn ArmKinematics> = Arc::new(UrdfArm::fr3().unwrap());
        let params = TeleopParams {
            episodes: 40,
            image_width: 16,
            image_height: 16,
            ..TeleopParams::default()
        };
        let camera = default_camera().unwrap();
        for task in [Task::CubePad, Task::CupCoaster, Task::MangoPlate] {
            let episodes = record_episodes(&arm, &camera, None, task, &params).unwrap();
            let (mut successes, mut without_miss) = (0, 0);
            for episode in episodes.iter().filter(|e| e.meta.success) {
                successes += 1;
                let steps = &episode.steps;
                // Each closed stretch of commands, and the gripper width at its end.
                let mut stretches = Vec::new();
                let mut start = None;
                for (i, step) in steps.iter().enumerate() {
                    match (start, step.action[6] <= 0.5) {
                        (None, true) => start = Some(i),
                        (Some(s), false) => {
                            stretches.push((s, step.gripper_width_m));
                            start = None;
                        }
                        _ => {}
                    }
                }
                assert!(
                    start.is_none(),
                    "{}: never released",
                    episode.meta.episode_id
                );
                let misses = stretches.iter().filter(|(_, width)| *width < 0.002).count();
                let grasps = stretches.len() - misses;
                assert_eq!(
                    grasps, 1,
                    "{}: {} closes on the object; stretches (start step, width at the open) {stretches:?}",
                    episode.meta.episode_id, grasps
                );
                without_miss += usize::from(misses == 0);
            }
            assert!(successes >= 36, "{task}: {successes} of 40 succeeded");
            assert!(without_miss >= 30, "{task}: {without_miss} without a miss");
        }
    }

    /// Replays, open loop, the first action of every dataset row of an episode from the
    /// episode's own initial state.
    struct ReplayRows {
        actions: Vec<[f64; 7]>,
    }

    impl crate::world::evaluate::Policy for ReplayRows {
        fn name(&self) -> &str {
            "replay"
        }
        fn reset(&mut self, _task: Task, _seed: u64) -> Result<(), WorldError> {
            Ok(())
        }
        fn act(
            &mut self,
            observation: &crate::world::evaluate::Observation<'_>,
        ) -> Result<Vec<[f64; 7]>, WorldError> {
            // Past the rows: stand still, the gripper held.
            let still = crate::episode::dataset::action_chunks::neutral_action(
                self.actions.last().expect("rows"),
            );
            Ok(vec![
                self.actions.get(observation.step).copied().unwrap_or(still),
            ])
        }
    }

    /// How many of the episodes the rows of `chunk`-chunked datasets replay to a success.
    fn replayed_successes(
        arm: &Arc<dyn ArmKinematics>,
        episodes: &[Episode],
        camera: &Camera,
        teleop: &TeleopParams,
        chunk: crate::episode::ChunkParams,
    ) -> usize {
        use crate::episode::{RealDatasetParams, build_real_dataset};
        use crate::world::evaluate::{EvalParams, TrialOutcome, run_trial};
        let dataset_params = RealDatasetParams {
            image_width: 16,
            image_height: 16,
            chunk,
            skip_idle: false,
            ..RealDatasetParams::default()
        };
        let dataset = build_real_dataset(episodes, camera, &dataset_params, None).unwrap();
        let stats = dataset.info.action_stats.clone().unwrap();
        let eval = EvalParams::default();
        let mut renderer = Renderer::new();
        let mut successes = 0;
        for e in 0..episodes.len() {
            let actions = (0..dataset.len())
                .filter(|&row| dataset.episode_index[row] as usize == e)
                .map(|row| {
                    let first = dataset.action_chunk(row);
                    stats.unnormalize(&std::array::from_fn(|d| f64::from(first[d])))
                })
                .collect();
            let (seed, initial) = episode_start(arm.as_ref(), Task::CubePad, e, teleop).unwrap();
            let mut replay = ReplayRows { actions };
            let (log, _) = run_trial(
                &mut replay,
                arm,
                camera,
                &initial,
                e,
                seed,
                &eval,
                &mut renderer,
            )
            .unwrap();
            successes += usize::from(log.outcome == TrialOutcome::Success);
        }
        successes
    }

    #[test]
    fn the_dataset_labels_replay_the_episodes() {
        // The training labels (normalized, then un-normalized) executed one per step from each
        // episode's initial state place the cube again. OFT's drop-tail rule cuts the release
        // out of episodes that end when the task is done, so its rows replay no success.
        use crate::episode::{ChunkParams, TailRule};
        let arm: Arc<dyn ArmKinematics> = Arc::new(UrdfArm::fr3().unwrap());
        let camera = default_camera().unwrap();
        let params = TeleopParams {
            episodes: 6,
            image_width: 16,
            image_height: 16,
            ..TeleopParams::default()
        };
        let episodes = record_episodes(&arm, &camera, None, Task::CubePad, &params).unwrap();
        let padded = ChunkParams::default();
        assert_eq!(padded.tail, TailRule::PadNeutral);
        let dropped = ChunkParams {
            tail: TailRule::Drop,
            ..padded
        };
        let padded_successes = replayed_successes(&arm, &episodes, &camera, &params, padded);
        let dropped_successes = replayed_successes(&arm, &episodes, &camera, &params, dropped);
        assert!(padded_successes >= 5, "{padded_successes}/6");
        assert_eq!(dropped_successes, 0);
    }
}

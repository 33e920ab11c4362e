//! Delta actions of an episode and their chunks. An episode of N control steps has N − 1
//! transitions; transition t is `delta_actions` between EE poses t and t+1 (translation in
//! metres, rotation R_{t+1}·R_tᵀ as roll-pitch-yaw) with the gripper state reached at t+1,
//! which is the gripper command issued at step t (1 open, 0 closed). A chunk at t holds
//! transitions t … t+L−1 (L = 24 in the paper). The tail rule says what happens near the end:
//! OFT drops chunk starts past N−1−L (the last L−1 transitions start no chunk); padding starts
//! a chunk at every transition and fills past the end with the neutral action (no motion,
//! gripper held at its last state).

use super::action_normalization::{ACTION_DIM, ActionStats};
use crate::episode::Episode;
use crate::episode::error::EpisodeError;

/// What to do with chunks that would run past the episode's end.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TailRule {
    /// OpenVLA-OFT: no chunk starts in the last L−1 transitions.
    Drop,
    /// Every transition starts a chunk; the tail is padded with neutral actions.
    PadNeutral,
}

/// Chunking parameters.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct ChunkParams {
    /// Chunk length L (default 24).
    pub length: usize,
    /// Default `pad_neutral`. OFT's `drop` suits recordings that run on after the task is done;
    /// the simulated teleop stops as soon as the operator has retreated, so dropping the last
    /// L−1 = 23 transitions would cut the place, the release and the retreat out of every
    /// episode (replaying the dropped dataset's own labels then fails every episode).
    pub tail: TailRule,
}

impl Default for ChunkParams {
    fn default() -> Self {
        Self {
            length: 24,
            tail: TailRule::PadNeutral,
        }
    }
}

/// The N − 1 raw delta actions of an episode.
pub fn episode_delta_actions(episode: &Episode) -> Vec<[f64; ACTION_DIM]> {
    let poses: Vec<_> = episode.steps.iter().map(|s| s.ee_pose).collect();
    // Gripper state at step k = the command issued at step k − 1 (at step 0: its own command).
    let gripper: Vec<f64> = (0..episode.steps.len())
        .map(|k| episode.steps[k.saturating_sub(1)].action[ACTION_DIM - 1])
        .collect();
    crate::geometry::actions::delta_actions(&poses, &gripper)
}

/// The neutral action after `last`: no translation or rotation, the gripper held.
pub fn neutral_action(last: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
    let mut a = [0.0; ACTION_DIM];
    a[ACTION_DIM - 1] = last[ACTION_DIM - 1];
    a
}

/// The transitions that start a chunk under `params`, for `transitions` transitions.
pub fn chunk_starts(transitions: usize, params: &ChunkParams) -> Vec<usize> {
    match params.tail {
        TailRule::Drop => (0..(transitions + 1).saturating_sub(params.length)).collect(),
        TailRule::PadNeutral => (0..transitions).collect(),
    }
}

/// The normalized chunk starting at `start`: L actions, `f32`, padded per the tail rule.
pub fn normalized_chunk(
    actions: &[[f64; ACTION_DIM]],
    start: usize,
    params: &ChunkParams,
    stats: &ActionStats,
) -> Result<Vec<[f32; ACTION_DIM]>, EpisodeError> {
    if params.length == 0 {
        return Err(EpisodeError::BadParameter {
            name: "chunk.length",
            detail: "must be at least 1".into(),
        });
    }
    let Some(last) = actions.last() else {
        return Err(EpisodeError::BadParameter {
            name: "actions",
            detail: "an episode needs at least two steps to have a transition".into(),
        });
    };
    let neutral = neutral_action(last);
    Ok((start..start + params.length)
        .map(|t| {
            let raw = actions.get(t).unwrap_or(&neutral);
            stats.normalize(raw).map(|v| v as f32)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::dataset::action_normalization::NormalizationParams;
    use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};

    #[test]
    fn tail_rules_count_and_pad_as_specified() {
        let drop = ChunkParams {
            length: 4,
            tail: TailRule::Drop,
        };
        let pad = ChunkParams {
            length: 4,
            tail: TailRule::PadNeutral,
        };
        // 10 transitions, L = 4: OFT keeps starts 0..=6 (drops the last L − 1 = 3).
        assert_eq!(chunk_starts(10, &drop), (0..7).collect::<Vec<_>>());
        assert_eq!(chunk_starts(10, &pad), (0..10).collect::<Vec<_>>());
        assert!(chunk_starts(2, &drop).is_empty());
        // Padding: actions 0..9 with dx = t + 1, gripper closing at the end.
        let actions: Vec<[f64; 7]> = (0..10)
            .map(|t| {
                [
                    t as f64 + 1.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    if t < 9 { 1.0 } else { 0.0 },
                ]
            })
            .collect();
        let stats = ActionStats::compute(&actions, &NormalizationParams::default()).unwrap();
        let chunk = normalized_chunk(&actions, 8, &pad, &stats).unwrap();
        assert_eq!(chunk.len(), 4);
        let expect = |raw: [f64; 7]| stats.normalize(&raw).map(|v| v as f32);
        assert_eq!(chunk[0], expect(actions[8]));
        assert_eq!(chunk[1], expect(actions[9]));
        // Past the end: dx = 0 (below q01 = 1.09 → −1), gripper held closed (→ −1).
        assert_eq!(chunk[2], expect([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(chunk[3], chunk[2]);
        assert_eq!(chunk[2][0], -1.0);
        assert!(
            normalized_chunk(
                &actions,
                0,
                &ChunkParams {
                    length: 0,
                    tail: TailRule::Drop
                },
                &stats
            )
            .is_err()
        );
    }

    #[test]
    fn episode_actions_are_the_recorded_deltas() {
        let episode = synthetic_episode(&SyntheticSpec::default());
        let actions = episode_delta_actions(&episode);
        assert_eq!(actions.len(), episode.steps.len() - 1);
        // The synthetic episode commands exactly the next pose's delta: the recomputed
        // transitions match the recorded commands (gripper included).
        for (t, a) in actions.iter().enumerate() {
            for (got, want) in a.iter().zip(&episode.steps[t].action) {
                assert!((got - want).abs() < 1e-12, "t {t}: {a:?}");
            }
        }
    }
}

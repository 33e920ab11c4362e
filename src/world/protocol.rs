//! The execution protocol of a closed-loop evaluation: how a policy's chunks of actions become
//! the actions the robot executes (the paper's: the first action of each chunk, then a new
//! query), with its two options, several actions per query and ACT's temporal ensembling.

use super::error::WorldError;
use super::evaluate::{Observation, Policy};
use super::task::Task;

/// The execution protocol: how a policy's chunks of actions become the actions the robot
/// executes. The one definition of it: `eval.closed_loop`'s fields are this type's, and the
/// recipes state which protocol a table runs (`recipes/base.toml`'s `protocol`).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Actions of each chunk executed, open loop, before the policy is queried again (1: the
    /// paper's receding horizon; OpenVLA-OFT executes whole chunks of 8 on LIBERO).
    pub actions_per_query: usize,
    /// Execute the mean of what the last N chunks predicted for each step (ACT's temporal
    /// ensembling, uniform weights, [`TemporalEnsemble`]) instead of the newest chunk's first
    /// action: 0 = off (the paper's), N ≥ 2 averages N chunks and needs one action per query; 1
    /// is refused (an ensemble of one chunk is no ensemble).
    pub temporal_ensemble: usize,
}

impl Protocol {
    /// The paper's protocol: the first action of every chunk, then a new query; no ensemble.
    pub const PAPER: Self = Self {
        actions_per_query: 1,
        temporal_ensemble: 0,
    };

    /// Checks the two numbers and how they combine; an error names the field and the fix.
    pub fn validate(&self) -> Result<(), WorldError> {
        let invalid = |name: &str, value: usize, expected: &str| WorldError::InvalidParameter {
            name: name.to_string(),
            value: value.to_string(),
            expected: expected.to_string(),
        };
        if self.actions_per_query == 0 {
            return Err(invalid(
                "actions_per_query",
                0,
                "at least 1 (1 = the paper's receding horizon)",
            ));
        }
        if self.temporal_ensemble == 1 {
            return Err(invalid(
                "temporal_ensemble",
                1,
                "0 (off) or the number N ≥ 2 of chunks to average: one chunk is no ensemble",
            ));
        }
        if self.temporal_ensemble > 1 && self.actions_per_query > 1 {
            return Err(invalid(
                "temporal_ensemble",
                self.temporal_ensemble,
                "0 when more than one action runs per query (temporal ensembling executes one \
                 action per query): set `actions_per_query = 1` or `temporal_ensemble = 0`",
            ));
        }
        Ok(())
    }

    /// `policy` under this protocol's ensembling (itself when `temporal_ensemble` is 0); the
    /// open-loop actions per query are [`evaluate`]'s part.
    pub fn wrap(&self, policy: Box<dyn Policy>) -> Box<dyn Policy> {
        if self.temporal_ensemble > 1 {
            Box::new(TemporalEnsemble::new(policy, self.temporal_ensemble))
        } else {
            policy
        }
    }
}

impl Default for Protocol {
    fn default() -> Self {
        Self::PAPER
    }
}

/// ACT's temporal ensembling (Zhao et al. 2023) with uniform weights: each step executes the
/// mean of what the chunks predicted in the last `steps` queries say about this step (the
/// current chunk's first action, the previous chunk's second, …). The paper executes the first
/// action of each chunk alone; this is an option of the evaluation, off by default.
///
/// Averaging reads the timing of a coming grasp or release from the whole chunk. Measured at
/// `mini`: at the grasp point a chunk regressed with L1 says "open" for its first action and
/// "close" from its second or third on, so the first action alone seldom closes. In the
/// datasets one row per episode turns the command to "close", and about two rows of the last
/// millimetres before it say "open" (README, "Results at the default scale").
pub struct TemporalEnsemble {
    inner: Box<dyn Policy>,
    steps: usize,
    /// The last chunks, newest first.
    history: std::collections::VecDeque<Vec<[f64; 7]>>,
}

impl TemporalEnsemble {
    /// Averages over the chunks of the last `steps` queries (at least 1; 1 = the first action).
    pub fn new(inner: Box<dyn Policy>, steps: usize) -> Self {
        Self {
            inner,
            steps: steps.max(1),
            history: std::collections::VecDeque::new(),
        }
    }
}

impl Policy for TemporalEnsemble {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn reset(&mut self, task: Task, trial_seed: u64) -> Result<(), WorldError> {
        self.history.clear();
        self.inner.reset(task, trial_seed)
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError> {
        let chunk = self.inner.act(observation)?;
        if chunk.is_empty() {
            // Let the caller report the empty chunk.
            return Ok(chunk);
        }
        self.history.push_front(chunk);
        self.history.truncate(self.steps);
        let mut sum = [0.0; 7];
        let mut count = 0.0;
        // The chunk from `age` queries ago predicted this step as its action `age`.
        for (age, past) in self.history.iter().enumerate() {
            if let Some(action) = past.get(age) {
                for (total, value) in sum.iter_mut().zip(action) {
                    *total += value;
                }
                count += 1.0;
            }
        }
        Ok(vec![sum.map(|total| total / count)])
    }
}

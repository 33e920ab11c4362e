//! `reduce.success`: the replicates of one table cell (inputs `r0`, `r1`, …: the `trials` logs
//! of `eval.closed_loop` nodes, one per training seed or other replicate parameter) pooled into
//! one success cell with its Wilson 95 % interval and the per-trial outcomes that the table's
//! paired bootstrap reads. The engine adds one per cell of a table with `replicates`.
//!
//! Output `cell`: `{"succ", "n", "rate", "ci_low", "ci_high", "approach_cm"?, "replicates",
//! "replicate_rates", "failures", "outcomes", "trial_seeds"}` (rates in percent; `outcomes[r][i]`
//! is 1 where trial `i` of replicate `r` succeeded; `trial_seeds[r][i]` the seed of its initial
//! state, which pairs it with the same trial of another row).

use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::report::statistics::wilson_interval;
use crate::world::evaluate::{EvalResult, TrialOutcome};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReduceSuccessParams {
    /// Each input's replicate parameters (`[{"train_seed": 0}, {"train_seed": 1}]`), in input
    /// order; written by the engine from the table's `replicates`.
    pub replicates: Vec<serde_json::Map<String, serde_json::Value>>,
}

/// The pooled cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PooledCell {
    pub succ: usize,
    pub n: usize,
    /// Percent.
    pub rate: f64,
    /// Wilson 95 % interval of the pooled rate, percent.
    pub ci_low: f64,
    pub ci_high: f64,
    /// Mean closest approach to the grasp point over every trial, cm (simulated trials).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approach_cm: Option<f64>,
    pub replicates: usize,
    /// Each replicate's success rate, percent.
    pub replicate_rates: Vec<f64>,
    /// Trials per outcome other than success (`missed_grasp`, `dropped`, …), over replicates.
    pub failures: BTreeMap<String, usize>,
    pub outcomes: Vec<Vec<u8>>,
    pub trial_seeds: Vec<Vec<Option<u64>>>,
}

/// Pools evaluation results, in replicate order.
pub fn pool(results: &[EvalResult]) -> Result<PooledCell, String> {
    let (mut succ, mut n) = (0, 0);
    let mut approaches = Vec::new();
    let mut failures = BTreeMap::new();
    let mut outcomes = Vec::new();
    let mut trial_seeds = Vec::new();
    let mut replicate_rates = Vec::new();
    // Counts come from the per-trial log, not from the result's summary fields.
    for result in results {
        if result.log.is_empty() {
            return Err(format!("the `{}` result has no trials", result.method));
        }
        let mut replicate_outcomes = Vec::with_capacity(result.log.len());
        for trial in &result.log {
            let success = trial.outcome == TrialOutcome::Success;
            if !success {
                let name = serde_json::to_value(trial.outcome)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default();
                *failures.entry(name).or_insert(0) += 1;
            }
            approaches.extend(trial.closest_approach_m);
            replicate_outcomes.push(u8::from(success));
        }
        let successes = replicate_outcomes
            .iter()
            .map(|&o| usize::from(o))
            .sum::<usize>();
        succ += successes;
        n += result.log.len();
        replicate_rates.push(100.0 * successes as f64 / result.log.len() as f64);
        outcomes.push(replicate_outcomes);
        trial_seeds.push(result.log.iter().map(|t| t.seed).collect());
    }
    let interval = wilson_interval(succ, n).ok_or("no trials to pool")?;
    Ok(PooledCell {
        succ,
        n,
        rate: 100.0 * succ as f64 / n as f64,
        ci_low: interval.low,
        ci_high: interval.high,
        approach_cm: (approaches.len() == n)
            .then(|| 100.0 * approaches.iter().sum::<f64>() / n as f64),
        replicates: results.len(),
        replicate_rates,
        failures,
        outcomes,
        trial_seeds,
    })
}

pub struct ReduceSuccess;

impl TypedOp for ReduceSuccess {
    type Params = ReduceSuccessParams;
    const NAME: &'static str = "reduce.success";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "pools a table cell's replicate trial logs into a success cell with its Wilson interval";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &ReduceSuccessParams) -> Resources {
        Resources::local()
    }

    fn signature(params: &ReduceSuccessParams) -> Signature {
        let inputs: Vec<String> = (0..params.replicates.len())
            .map(|i| format!("r{i}"))
            .collect();
        let names: Vec<&str> = inputs.iter().map(String::as_str).collect();
        Signature::new(&names, &["cell"]).files(&[("cell", "json")])
    }

    /// As metric-stable as the evaluations it pools (`eval.closed_loop`'s tolerance): an
    /// outcome that flips on another CPU moves the pooled numbers by as much.
    fn determinism(_params: &ReduceSuccessParams) -> Determinism {
        Determinism::MetricStable {
            abs: 1.0,
            rel: 0.15,
        }
    }

    fn check(
        params: &ReduceSuccessParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.replicates.is_empty() {
            return Err(ParamsError::at("replicates", "no replicates to pool"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &ReduceSuccessParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let mut results = Vec::new();
        let mut digests = Vec::new();
        for i in 0..params.replicates.len() {
            let name = format!("r{i}");
            let digest = context.input_digest(&name)?;
            if let Some(first) = digests.iter().position(|d| *d == digest) {
                return Err(OpError::new(format!(
                    "replicates {} and {} gave the same trials ({:?} and {:?}): the replicate \
                     parameter does not reach this cell's node, so pooling would count its \
                     trials twice",
                    first, i, params.replicates[first], params.replicates[i]
                ))
                .with_hint("drop `replicates` for this table or row, or make the node depend on the parameter"));
            }
            digests.push(digest);
            let result: EvalResult = context.input_json(&name).map_err(|e| {
                OpError::new(format!(
                    "input `{name}` is not an evaluation's trial log: {e}"
                ))
                .with_hint("make the table's `cell` an `eval.closed_loop` node's `trials`")
            })?;
            results.push(result);
        }
        let cell = pool(&results).map_err(OpError::new)?;
        context.log(format!(
            "{} / {} over {} replicate(s)",
            cell.succ, cell.n, cell.replicates
        ));
        context.put_output_json("cell", &cell)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::evaluate::TrialLog;
    use crate::world::task::Task;

    fn result(outcomes: &[TrialOutcome]) -> EvalResult {
        let log = outcomes
            .iter()
            .enumerate()
            .map(|(i, &outcome)| TrialLog {
                trial: i,
                seed: Some(100 + i as u64),
                outcome,
                steps: Some(10),
                note: None,
                closest_approach_m: Some(0.01 * (i + 1) as f64),
            })
            .collect();
        EvalResult::from_log("m", Task::CubePad, "simulated", log)
    }

    #[test]
    fn pools_counts_intervals_failures_and_outcomes() {
        use TrialOutcome::*;
        let cell = pool(&[
            result(&[Success, MissedGrasp, Success, Timeout]),
            result(&[Success, Success, Dropped, Timeout]),
        ])
        .unwrap();
        assert_eq!((cell.succ, cell.n, cell.rate), (4, 8, 50.0));
        assert_eq!(cell.replicate_rates, vec![50.0, 50.0]);
        assert_eq!(cell.outcomes, vec![vec![1, 0, 1, 0], vec![1, 1, 0, 0]]);
        assert_eq!(
            cell.trial_seeds[1],
            vec![Some(100), Some(101), Some(102), Some(103)]
        );
        assert_eq!(
            cell.failures,
            BTreeMap::from([
                ("dropped".to_string(), 1),
                ("missed_grasp".to_string(), 1),
                ("timeout".to_string(), 2)
            ])
        );
        assert!((cell.approach_cm.unwrap() - 2.5).abs() < 1e-9);
        let wilson = wilson_interval(4, 8).unwrap();
        assert_eq!((cell.ci_low, cell.ci_high), (wilson.low, wilson.high));
        assert!(pool(&[result(&[])]).is_err());
    }
}

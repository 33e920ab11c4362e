//! Success cells: one evaluation's (`SuccessCell`, the `success` output of
//! `eval.closed_loop`) and a table cell's replicates pooled into one (`pool`, the `cell` of
//! `reduce.success`): counts from the per-trial logs, the Wilson 95 % interval, failures by
//! reason, and the per-trial outcomes and initial-state seeds the table's paired bootstrap
//! reads.

use super::statistics::wilson_interval;
use crate::world::evaluate::{EvalResult, TrialOutcome};
use serde::Serialize;
use std::collections::BTreeMap;

/// One evaluation's table cell (`eval.closed_loop`'s `success`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SuccessCell {
    pub succ: usize,
    pub n: usize,
    /// Percent.
    pub rate: f64,
    /// Simulated trials: the mean closest approach of the TCP to the object's grasp point, cm
    /// (`world::EvalResult::mean_closest_approach_m`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approach_cm: Option<f64>,
}

impl SuccessCell {
    /// The cell of `result`: its counts, the rate and the mean closest approach in percent
    /// and centimetres.
    pub fn of(result: &EvalResult) -> SuccessCell {
        SuccessCell {
            succ: result.successes,
            n: result.trials,
            rate: 100.0 * result.success_rate,
            approach_cm: result.mean_closest_approach_m.map(|m| 100.0 * m),
        }
    }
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

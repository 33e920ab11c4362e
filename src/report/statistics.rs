//! Interval estimates for success rates: the Wilson score interval of one pooled cell, and a
//! seeded, paired, hierarchical bootstrap of a mean over columns (and of its difference
//! against a reference row) from per-trial outcomes.
//!
//! Outcomes are `outcomes[replicate][trial]` (a replicate is one training seed; trial `i` of
//! every row starts from the same initial state, so rows are paired by (replicate, trial)).
//! A bootstrap draw resamples, per column, the replicates with replacement and then, inside
//! each drawn replicate, its trials with replacement (the two levels of variation: training
//! seed and initial state; Davison & Hinkley 1997, §3.8), using the same draws for the row and
//! its reference. With one replicate it reflects the initial states only. Rates are percent.
//! Plain data in, numbers out: no IO.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// z for a two-sided 95 % interval.
const Z_95: f64 = 1.959_963_984_540_054;

/// A 95 % interval, percent.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    pub low: f64,
    pub high: f64,
}

impl Interval {
    /// Whether 0 lies outside the interval (a difference that the data support).
    pub fn excludes_zero(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }
}

/// The Wilson score interval (Wilson 1927) of `successes` in `trials`, percent; `None` for no
/// trials. Unlike the normal approximation it stays inside [0, 100] and is not empty at 0 or
/// at `trials` successes.
pub fn wilson_interval(successes: usize, trials: usize) -> Option<Interval> {
    if trials == 0 || successes > trials {
        return None;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z_95 * Z_95;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
    Some(Interval {
        low: 100.0 * (centre - half).max(0.0),
        high: 100.0 * (centre + half).min(1.0),
    })
}

/// How many resamples and from which seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bootstrap {
    pub resamples: usize,
    pub seed: u64,
}

/// Why an interval cannot be computed.
#[derive(Clone, Debug, PartialEq)]
pub struct StatisticsError(pub String);

impl std::fmt::Display for StatisticsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for StatisticsError {}

/// One row's outcomes in one column.
pub type CellOutcomes = Vec<Vec<bool>>;

fn check_shape(
    row: &[CellOutcomes],
    reference: Option<&[CellOutcomes]>,
) -> Result<(), StatisticsError> {
    if row.is_empty() {
        return Err(StatisticsError("no columns to average".into()));
    }
    for (column, cell) in row.iter().enumerate() {
        if cell.is_empty() || cell.iter().any(Vec::is_empty) {
            return Err(StatisticsError(format!(
                "column {column}: a replicate has no trials"
            )));
        }
        if let Some(reference) = reference {
            let other = reference.get(column).ok_or_else(|| {
                StatisticsError(format!("column {column}: the reference row has no cell"))
            })?;
            let shape = |c: &CellOutcomes| c.iter().map(Vec::len).collect::<Vec<_>>();
            if shape(cell) != shape(other) {
                return Err(StatisticsError(format!(
                    "column {column}: {:?} trials per replicate against the reference's {:?}; \
                     a paired comparison needs the same replicates and trials",
                    shape(cell),
                    shape(other)
                )));
            }
        }
    }
    Ok(())
}

fn rate(cell: &CellOutcomes) -> f64 {
    let (hits, count) = cell
        .iter()
        .flatten()
        .fold((0usize, 0usize), |(h, n), &o| (h + usize::from(o), n + 1));
    100.0 * hits as f64 / count as f64
}

/// The mean over columns of a row's pooled success rates and its bootstrap interval; with a
/// reference row, the mean over columns of the paired difference (row − reference) and its
/// interval. Returns (estimate, interval).
pub fn bootstrap_mean(
    row: &[CellOutcomes],
    reference: Option<&[CellOutcomes]>,
    bootstrap: Bootstrap,
) -> Result<(f64, Interval), StatisticsError> {
    check_shape(row, reference)?;
    if bootstrap.resamples < 100 {
        return Err(StatisticsError(format!(
            "{} bootstrap resamples are too few for a 95 % interval (at least 100)",
            bootstrap.resamples
        )));
    }
    let columns = row.len() as f64;
    let estimate = row
        .iter()
        .enumerate()
        .map(|(c, cell)| rate(cell) - reference.map_or(0.0, |r| rate(&r[c])))
        .sum::<f64>()
        / columns;
    let mut rng = ChaCha8Rng::seed_from_u64(bootstrap.seed);
    let mut draws = Vec::with_capacity(bootstrap.resamples);
    for _ in 0..bootstrap.resamples {
        let mut total = 0.0;
        for (c, cell) in row.iter().enumerate() {
            let (mut sum, mut count) = (0i64, 0usize);
            for _ in 0..cell.len() {
                let replicate = rng.random_range(0..cell.len());
                let trials = &cell[replicate];
                for _ in 0..trials.len() {
                    let trial = rng.random_range(0..trials.len());
                    sum += i64::from(trials[trial]);
                    if let Some(reference) = reference {
                        sum -= i64::from(reference[c][replicate][trial]);
                    }
                    count += 1;
                }
            }
            total += 100.0 * sum as f64 / count as f64;
        }
        draws.push(total / columns);
    }
    draws.sort_by(f64::total_cmp);
    Ok((
        estimate,
        Interval {
            low: percentile(&draws, 0.025),
            high: percentile(&draws, 0.975),
        },
    ))
}

/// The `q` quantile of sorted values, linear between order statistics.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let position = q * (sorted.len() - 1) as f64;
    let below = position.floor() as usize;
    let above = position.ceil() as usize;
    let fraction = position - below as f64;
    sorted[below] * (1.0 - fraction) + sorted[above] * fraction
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOOTSTRAP: Bootstrap = Bootstrap {
        resamples: 2000,
        seed: 0,
    };

    /// Reference values from statsmodels 0.15,
    /// `proportion_confint(count, nobs, alpha=0.05, method="wilson")`, rounded to 4 decimals.
    #[test]
    fn wilson_matches_statsmodels() {
        for (successes, trials, low, high) in [
            (0, 30, 0.0, 0.1135),
            (15, 30, 0.3315, 0.6685),
            (30, 30, 0.8865, 1.0),
            (57, 100, 0.4722, 0.6627),
        ] {
            let interval = wilson_interval(successes, trials).unwrap();
            assert!((interval.low / 100.0 - low).abs() < 1e-4, "{interval:?}");
            assert!((interval.high / 100.0 - high).abs() < 1e-4, "{interval:?}");
        }
        assert_eq!(wilson_interval(1, 0), None);
    }

    fn cell(successes: &[usize], trials: usize) -> CellOutcomes {
        successes
            .iter()
            .map(|&s| (0..trials).map(|i| i < s).collect())
            .collect()
    }

    #[test]
    fn identical_rows_differ_by_exactly_zero() {
        let row = vec![cell(&[40, 45], 100), cell(&[10, 20], 100)];
        let (delta, interval) = bootstrap_mean(&row, Some(&row), BOOTSTRAP).unwrap();
        assert_eq!(delta, 0.0);
        assert_eq!(
            interval,
            Interval {
                low: 0.0,
                high: 0.0
            }
        );
    }

    #[test]
    fn a_large_paired_difference_excludes_zero_and_a_small_one_does_not() {
        let reference = vec![cell(&[20], 100), cell(&[30], 100)];
        let better = vec![cell(&[60], 100), cell(&[70], 100)];
        let (delta, interval) = bootstrap_mean(&better, Some(&reference), BOOTSTRAP).unwrap();
        assert_eq!(delta, 40.0);
        assert!(interval.excludes_zero() && interval.low < 40.0 && interval.high > 40.0);
        let close = vec![cell(&[22], 100), cell(&[31], 100)];
        let (_, interval) = bootstrap_mean(&close, Some(&reference), BOOTSTRAP).unwrap();
        assert!(!interval.excludes_zero(), "{interval:?}");
    }

    #[test]
    fn the_mean_interval_covers_the_mean_and_is_reproducible() {
        let row = vec![cell(&[50, 60, 55], 100)];
        let (mean, interval) = bootstrap_mean(&row, None, BOOTSTRAP).unwrap();
        assert!((mean - 55.0).abs() < 1e-9);
        assert!(interval.low < 55.0 && interval.high > 55.0);
        assert_eq!(bootstrap_mean(&row, None, BOOTSTRAP).unwrap().1, interval);
        let other_seed = Bootstrap {
            seed: 1,
            ..BOOTSTRAP
        };
        assert_ne!(bootstrap_mean(&row, None, other_seed).unwrap().1, interval);
    }

    #[test]
    fn unpaired_shapes_are_refused() {
        let a = vec![cell(&[50], 100)];
        let b = vec![cell(&[50], 90)];
        let error = bootstrap_mean(&a, Some(&b), BOOTSTRAP).unwrap_err();
        assert!(error.0.contains("same replicates and trials"), "{error}");
    }
}

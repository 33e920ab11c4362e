//! Resampling recorded streams onto the control clock. A stream is a list of log times
//! (sorted ascending); for each control tick t the rule picks what to use:
//! the sample nearest t (ties go to the earlier one), or, with linear interpolation, the
//! weighted pair (i, i+1) with t_i ≤ t ≤ t_{i+1} and weight w = (t − t_i)/(t_{i+1} − t_i).
//! Either way the tick is valid only if the nearest sample lies within `max_skew_ns` of t;
//! otherwise it is a gap. Images and commanded actions are always taken nearest (a frame or a
//! command cannot be blended); joint states, EE pose and gripper width follow the rule.

/// Nearest sample or linear interpolation between the two bracketing samples.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    Nearest,
    Linear,
}

/// The resampling rule.
#[derive(
    Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct ResampleRule {
    /// Default `linear`.
    pub interpolation: Interpolation,
    /// A tick whose nearest sample is farther than this is a gap. Default 100 ms: one control
    /// period at 10 Hz, so one dropped message is bridged by its neighbour and two are not.
    pub max_skew_ns: u64,
}

impl Default for ResampleRule {
    fn default() -> Self {
        Self {
            interpolation: Interpolation::Linear,
            max_skew_ns: 100_000_000,
        }
    }
}

/// What to use at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pick {
    /// Sample `i` as is.
    At(usize),
    /// `(1 − w)·sample_i + w·sample_{i+1}`.
    Between(usize, f64),
}

impl Pick {
    /// The sample index that dominates (for images, actions and error places).
    pub fn nearest(self) -> usize {
        match self {
            Pick::At(i) => i,
            Pick::Between(i, w) => {
                if w > 0.5 {
                    i + 1
                } else {
                    i
                }
            }
        }
    }
}

/// The pick for tick `t` over ascending `times`, or `None` when no sample lies within the skew.
pub fn pick(times: &[u64], t: u64, interpolation: Interpolation, max_skew_ns: u64) -> Option<Pick> {
    if times.is_empty() {
        return None;
    }
    // First index with times[i] > t; the bracket is (upper - 1, upper).
    let upper = times.partition_point(|&s| s <= t);
    let before = upper.checked_sub(1);
    let after = (upper < times.len()).then_some(upper);
    let nearest = match (before, after) {
        (Some(b), Some(a)) => {
            if t - times[b] <= times[a] - t {
                b
            } else {
                a
            }
        }
        (Some(b), None) => b,
        (None, Some(a)) => a,
        (None, None) => return None,
    };
    if times[nearest].abs_diff(t) > max_skew_ns {
        return None;
    }
    match (interpolation, before, after) {
        (Interpolation::Linear, Some(b), Some(a)) if times[b] != t => {
            let w = (t - times[b]) as f64 / (times[a] - times[b]) as f64;
            Some(Pick::Between(b, w))
        }
        _ => Some(Pick::At(nearest)),
    }
}

/// A run of consecutive ticks without a valid sample on one stream.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct GapRun {
    pub topic: String,
    /// First and last missing tick index.
    pub first_step: usize,
    pub last_step: usize,
}

/// Groups the indices of missing ticks (ascending) into runs.
pub fn gap_runs(topic: &str, missing: &[usize]) -> Vec<GapRun> {
    let mut runs: Vec<GapRun> = Vec::new();
    for &step in missing {
        match runs.last_mut() {
            Some(run) if run.last_step + 1 == step => run.last_step = step,
            _ => runs.push(GapRun {
                topic: topic.to_string(),
                first_step: step,
                last_step: step,
            }),
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_and_linear_picks_follow_the_rule() {
        let times = [0, 100, 250];
        // Nearest: 40 → 0, 60 → 100, ties (50) → the earlier sample.
        assert_eq!(
            pick(&times, 40, Interpolation::Nearest, 60),
            Some(Pick::At(0))
        );
        assert_eq!(
            pick(&times, 60, Interpolation::Nearest, 60),
            Some(Pick::At(1))
        );
        assert_eq!(
            pick(&times, 50, Interpolation::Nearest, 60),
            Some(Pick::At(0))
        );
        // Linear: 175 between 100 and 250 at w = 0.5; an exact hit is that sample.
        assert_eq!(
            pick(&times, 175, Interpolation::Linear, 80),
            Some(Pick::Between(1, 0.5))
        );
        assert_eq!(
            pick(&times, 100, Interpolation::Linear, 0),
            Some(Pick::At(1))
        );
        // Skew: 175 is 75 from its nearest sample.
        assert_eq!(pick(&times, 175, Interpolation::Linear, 74), None);
        // Beyond the ends: nearest only.
        assert_eq!(
            pick(&times, 300, Interpolation::Linear, 60),
            Some(Pick::At(2))
        );
        assert_eq!(pick(&[], 0, Interpolation::Linear, 60), None);
    }

    #[test]
    fn missing_ticks_group_into_runs() {
        let runs = gap_runs("/a", &[2, 3, 4, 9]);
        assert_eq!(runs.len(), 2);
        assert_eq!((runs[0].first_step, runs[0].last_step), (2, 4));
        assert_eq!((runs[1].first_step, runs[1].last_step), (9, 9));
    }
}

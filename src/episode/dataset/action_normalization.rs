//! Action normalization statistics and OpenVLA-OFT's "bounds_q99" normalization of 7-dim delta
//! actions `[dx, dy, dz, roll, pitch, yaw, gripper]` (metres, radians, gripper 1 open 0 closed).
//!
//! Statistics are taken over ALL raw transitions of all training episodes, per dimension: min,
//! max, mean, std and the 1st/99th percentiles, with numpy's default quantile definition
//! (`np.quantile(x, q)`, method "linear", Hyndman–Fan type 7): sort, h = (n − 1)·q,
//! q(x) = x[⌊h⌋] + (h − ⌊h⌋)·(x[⌊h⌋+1] − x[⌊h⌋]).
//!
//! Normalization (OFT `normalize_action_and_proprio`, `NormalizationType.BOUNDS_Q99`):
//! x̂ = clip(2·(x − q01)/(q99 − q01 + 1e-8) − 1, −1, 1) for normalized dimensions; a dimension
//! whose min equals its max maps to 0; dimensions outside the mask pass through unchanged.
//! Un-normalization inverts it: x = (x̂ + 1)/2 · (q99 − q01 + 1e-8) + q01 (a constant dimension
//! returns its constant). The gripper is normalized with the others by default (the paper: all
//! 7 dims in [−1, 1]); `GripperMode::Absolute` keeps OFT's absolute 1/0 gripper.

use crate::episode::error::EpisodeError;

/// Action dimensionality.
pub const ACTION_DIM: usize = 7;
/// OFT's epsilon in the bounds denominator.
pub const BOUNDS_EPSILON: f64 = 1e-8;

/// How the gripper dimension is treated.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum GripperMode {
    /// The paper: the gripper is normalized like the other six dimensions (binary 0/1 → −1/1).
    Normalized,
    /// OpenVLA-OFT: the gripper stays absolute (1 open, 0 closed), outside the mask.
    Absolute,
}

/// Parameters of the normalization (a natural recipe-node parameter).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizationParams {
    /// Default `normalized`.
    pub gripper: GripperMode,
}

impl Default for NormalizationParams {
    fn default() -> Self {
        Self {
            gripper: GripperMode::Normalized,
        }
    }
}

/// Per-dimension statistics, saved as JSON beside the model and used to un-normalize.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionStats {
    pub q01: [f64; ACTION_DIM],
    pub q99: [f64; ACTION_DIM],
    pub min: [f64; ACTION_DIM],
    pub max: [f64; ACTION_DIM],
    pub mean: [f64; ACTION_DIM],
    /// Population standard deviation (numpy's default `ddof=0`).
    pub std: [f64; ACTION_DIM],
    /// Which dimensions are normalized (OFT's `mask`).
    pub mask: [bool; ACTION_DIM],
    /// Number of transitions the statistics were taken over.
    pub num_transitions: usize,
}

/// numpy's default quantile ("linear") of `sorted` (ascending, non-empty), `q` in [0, 1].
pub fn quantile_linear(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let lower = h.floor() as usize;
    let upper = (lower + 1).min(sorted.len() - 1);
    sorted[lower] + (h - lower as f64) * (sorted[upper] - sorted[lower])
}

impl ActionStats {
    /// Statistics over all transitions. Errors on no transitions or a non-finite value.
    pub fn compute(
        actions: &[[f64; ACTION_DIM]],
        params: &NormalizationParams,
    ) -> Result<Self, EpisodeError> {
        if actions.is_empty() {
            return Err(EpisodeError::BadParameter {
                name: "actions",
                detail: "no transitions to compute normalization statistics over".into(),
            });
        }
        if let Some(i) = actions
            .iter()
            .position(|a| a.iter().any(|v| !v.is_finite()))
        {
            return Err(EpisodeError::BadParameter {
                name: "actions",
                detail: format!("transition {i} has a NaN or infinite value"),
            });
        }
        let n = actions.len() as f64;
        let mut stats = ActionStats {
            q01: [0.0; ACTION_DIM],
            q99: [0.0; ACTION_DIM],
            min: [0.0; ACTION_DIM],
            max: [0.0; ACTION_DIM],
            mean: [0.0; ACTION_DIM],
            std: [0.0; ACTION_DIM],
            mask: [true; ACTION_DIM],
            num_transitions: actions.len(),
        };
        stats.mask[ACTION_DIM - 1] = params.gripper == GripperMode::Normalized;
        for d in 0..ACTION_DIM {
            let mut column: Vec<f64> = actions.iter().map(|a| a[d]).collect();
            column.sort_by(f64::total_cmp);
            let mean = column.iter().sum::<f64>() / n;
            let variance = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            stats.q01[d] = quantile_linear(&column, 0.01);
            stats.q99[d] = quantile_linear(&column, 0.99);
            stats.min[d] = column[0];
            stats.max[d] = column[column.len() - 1];
            stats.mean[d] = mean;
            stats.std[d] = variance.sqrt();
        }
        Ok(stats)
    }

    /// bounds_q99 normalization of one action.
    pub fn normalize(&self, action: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
        let mut out = *action;
        for d in 0..ACTION_DIM {
            if !self.mask[d] {
                continue;
            }
            out[d] = if self.min[d] == self.max[d] {
                0.0
            } else {
                let range = self.q99[d] - self.q01[d] + BOUNDS_EPSILON;
                (2.0 * (action[d] - self.q01[d]) / range - 1.0).clamp(-1.0, 1.0)
            };
        }
        out
    }

    /// Inverse of [`Self::normalize`] (exact inside [q01, q99]; clipped values return the bound).
    pub fn unnormalize(&self, normalized: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
        let mut out = *normalized;
        for d in 0..ACTION_DIM {
            if !self.mask[d] {
                continue;
            }
            out[d] = if self.min[d] == self.max[d] {
                self.min[d]
            } else {
                let range = self.q99[d] - self.q01[d] + BOUNDS_EPSILON;
                (normalized[d] + 1.0) / 2.0 * range + self.q01[d]
            };
        }
        out
    }

    pub fn to_json(&self) -> String {
        // Plain numbers and booleans always serialize.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    pub fn from_json(text: &str) -> Result<Self, EpisodeError> {
        serde_json::from_str(text).map_err(|e| EpisodeError::BadParameter {
            name: "action_stats",
            detail: format!("not action statistics JSON: {e}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Five transitions; reference values from numpy 1.26:
    /// `np.quantile([3,0,4,1,2], [0.01, 0.99])` = [0.04, 3.96];
    /// `np.quantile([-1,10,0,0,0], [0.01, 0.99])` = [-0.96, 9.6];
    /// `np.quantile([0,0,1,1,1], [0.01, 0.99])` = [0.0, 1.0].
    fn actions() -> Vec<[f64; 7]> {
        let d0 = [3.0, 0.0, 4.0, 1.0, 2.0];
        let d1 = [-1.0, 10.0, 0.0, 0.0, 0.0];
        let grip = [0.0, 0.0, 1.0, 1.0, 1.0];
        (0..5)
            .map(|i| [d0[i], d1[i], 0.5, 0.5, 0.5, 0.5, grip[i]])
            .collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn quantiles_match_numpy_linear() {
        let stats = ActionStats::compute(&actions(), &NormalizationParams::default()).unwrap();
        assert!(close(stats.q01[0], 0.04) && close(stats.q99[0], 3.96));
        assert!(close(stats.q01[1], -0.96) && close(stats.q99[1], 9.6));
        assert!(close(stats.q01[6], 0.0) && close(stats.q99[6], 1.0));
        assert_eq!((stats.min[0], stats.max[0]), (0.0, 4.0));
        assert!(close(stats.mean[0], 2.0) && close(stats.std[0], 2f64.sqrt()));
        assert_eq!(quantile_linear(&[7.0], 0.99), 7.0);
    }

    #[test]
    fn bounds_q99_by_hand_including_a_constant_dimension() {
        let stats = ActionStats::compute(&actions(), &NormalizationParams::default()).unwrap();
        // dim 0: 2·(2 − 0.04)/(3.92 + 1e-8) − 1 = −2.55e-9; 4 and 0 clip to ±1;
        // 1: 2·0.96/(3.92 + 1e-8) − 1 = −0.510204…
        let n = stats.normalize(&[2.0, 0.0, 0.5, 0.5, 0.5, 0.5, 1.0]);
        assert!(n[0].abs() < 1e-8, "{}", n[0]);
        assert!(close(
            stats.normalize(&[1.0; 7])[0],
            2.0 * 0.96 / (3.92 + 1e-8) - 1.0
        ));
        assert_eq!(stats.normalize(&[4.0; 7])[0], 1.0);
        assert_eq!(stats.normalize(&[0.0; 7])[0], -1.0);
        // dim 1: 2·(0 + 0.96)/(10.56 + 1e-8) − 1 = −0.818181…
        assert!(close(n[1], 2.0 * 0.96 / (10.56 + 1e-8) - 1.0));
        // dims 2–5 are constant (min = max = 0.5): 0 whatever the input.
        assert_eq!(&n[2..6], &[0.0; 4]);
        assert_eq!(stats.normalize(&[9.0; 7])[3], 0.0);
        // The gripper 0/1 → −1/+1 (to within the epsilon: 2/(1 + 1e-8) − 1).
        assert!(close(n[6], 2.0 / (1.0 + 1e-8) - 1.0));
        assert!(close(stats.normalize(&[0.0; 7])[6], -1.0));
        // Round trip inside the bounds; constants return their value.
        let x = [1.5, 3.0, 0.5, 0.5, 0.5, 0.5, 1.0];
        let back = stats.unnormalize(&stats.normalize(&x));
        for d in 0..7 {
            assert!(close(back[d], x[d]), "dim {d}: {} vs {}", back[d], x[d]);
        }
    }

    #[test]
    fn absolute_gripper_passes_through_and_stats_round_trip_as_json() {
        let params = NormalizationParams {
            gripper: GripperMode::Absolute,
        };
        let stats = ActionStats::compute(&actions(), &params).unwrap();
        assert!(!stats.mask[6]);
        assert_eq!(
            stats.normalize(&[2.0, 0.0, 0.5, 0.5, 0.5, 0.5, 1.0])[6],
            1.0
        );
        assert_eq!(
            stats.unnormalize(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])[6],
            0.0
        );
        let back = ActionStats::from_json(&stats.to_json()).unwrap();
        assert_eq!(back, stats);
        assert!(ActionStats::compute(&[], &params).is_err());
        assert!(ActionStats::compute(&[[f64::NAN; 7]], &params).is_err());
    }
}

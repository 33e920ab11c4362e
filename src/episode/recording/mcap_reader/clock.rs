//! The control clock and resampling: each stream sorted by log time with its sensor clock
//! checked, the clock's ticks (from the first to the last command, else where every stream
//! overlaps), every stream's pick per tick, and the values at a pick (nearest, or blended).

use super::{Assembly, JointStreams, MAX_TICKS_PER_MESSAGE};
use crate::episode::error::EpisodeError;
use crate::episode::recording::ReadReport;
use crate::episode::recording::gather::{Sample, place};
use crate::episode::recording::mapping::Role;
use crate::episode::recording::resample::{
    GapRun, Interpolation, Pick, ResampleRule, gap_runs, pick,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::path::Path;

impl Assembly<'_> {
    /// Sorts each stream by log time and checks its clock.
    pub(super) fn sort_streams(&mut self, joints: &mut JointStreams) {
        let label = self.file();
        let t = self.mapping.topics.clone();
        let mut checks = Vec::new();
        checks.push(sort_and_check(&mut self.g.images, &label, &t.image));
        checks.push(sort_and_check(&mut joints.arm, &label, &t.joint_states));
        joints.fingers.sort_by_key(|s| s.log_time_ns);
        if let Some(topic) = &t.ee_pose {
            checks.push(sort_and_check(&mut self.g.poses, &label, topic));
        }
        if let Some(topic) = &t.gripper {
            checks.push(sort_and_check(&mut self.g.gripper, &label, topic));
        }
        if let Some(topic) = &t.action {
            checks.push(sort_and_check(&mut self.g.actions, &label, topic));
        }
        self.problems
            .extend(checks.into_iter().filter_map(Result::err));
    }

    /// The control clock: from the first to the last command when actions are recorded, else
    /// over the span where every resampled stream has samples.
    pub(super) fn clock(&mut self, joints: &JointStreams) -> Option<(u64, Vec<u64>)> {
        let period_ns = 1e9 / self.options.control_hz;
        let (t0, t_end) = if self.mapping.topic(Role::Action).is_some() {
            (
                self.g.actions.first()?.log_time_ns,
                self.g.actions.last()?.log_time_ns,
            )
        } else {
            let mut spans = vec![span(&self.g.images)?, span(&joints.arm)?];
            if self.mapping.topic(Role::EePose).is_some() {
                spans.push(span(&self.g.poses)?);
            }
            if self.mapping.topic(Role::Gripper).is_some() {
                spans.push(span(&self.g.gripper)?);
            } else {
                spans.push(span(&joints.fingers)?);
            }
            let start = spans.iter().map(|s| s.0).max()?;
            let end = spans.iter().map(|s| s.1).min()?;
            if end < start {
                self.bad_metadata(format!(
                    "the streams do not overlap in time (images {}–{} ns, joints {}–{} ns): \
                     no control step has every stream",
                    spans[0].0, spans[0].1, spans[1].0, spans[1].1
                ));
                return None;
            }
            (start, end)
        };
        let ticks = ((t_end - t0) as f64 / period_ns + 0.5).floor() + 1.0;
        // A tick is kept only where every stream has a message near it, so a clock with far
        // more ticks than the densest stream has messages is a corrupt log time (one message
        // years away), not a recording: refused before the grid is allocated.
        let densest = [
            self.g.images.len(),
            joints.arm.len(),
            self.g.poses.len(),
            self.g.gripper.len(),
            self.g.actions.len(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        let most = densest
            .saturating_mul(MAX_TICKS_PER_MESSAGE)
            .saturating_add(1024);
        if ticks.is_nan() || ticks > most as f64 {
            self.bad_metadata(format!(
                "the streams span {} ns, {ticks:.0} control steps at {} Hz for at most \
                 {densest} messages per stream: a log time is corrupt",
                t_end - t0,
                self.options.control_hz
            ));
            return None;
        }
        let ticks = ticks as usize;
        let grid = (0..ticks)
            .map(|k| t0 + (k as f64 * period_ns).round() as u64)
            .collect();
        Some((t0, grid))
    }

    /// Resamples every stream onto the clock, recording each one's largest skew and its gaps.
    pub(super) fn resample_streams(
        &self,
        joints: &JointStreams,
        grid: &[u64],
        report: &mut ReadReport,
    ) -> Picks {
        let ticks = grid.len();
        let rule = self.options.resample;
        let mut resample = |topic: &str, stream_times: &[u64], interpolation: Interpolation| {
            let picks: Vec<Option<Pick>> = grid
                .iter()
                .map(|&t| pick(stream_times, t, interpolation, rule.max_skew_ns))
                .collect();
            let skew = grid
                .iter()
                .zip(&picks)
                .filter_map(|(&t, p)| p.map(|p| stream_times[p.nearest()].abs_diff(t)))
                .max()
                .unwrap_or(0);
            report.max_skew_ns.insert(topic.to_string(), skew);
            let holes: Vec<usize> = (0..ticks).filter(|&k| picks[k].is_none()).collect();
            report.gaps.extend(gap_runs(topic, &holes));
            picks
        };
        let t = &self.mapping.topics;
        Picks {
            image: resample(&t.image, &times(&self.g.images), Interpolation::Nearest),
            joint: resample(&t.joint_states, &times(&joints.arm), rule.interpolation),
            pose: match &t.ee_pose {
                Some(topic) => resample(topic, &times(&self.g.poses), rule.interpolation),
                None => vec![None; ticks],
            },
            pose_required: t.ee_pose.is_some(),
            gripper: match &t.gripper {
                Some(topic) => resample(topic, &times(&self.g.gripper), rule.interpolation),
                None => resample(
                    &format!("{} (fingers)", t.joint_states),
                    &times(&joints.fingers),
                    rule.interpolation,
                ),
            },
            action: match &t.action {
                Some(topic) => resample(topic, &times(&self.g.actions), Interpolation::Nearest),
                None => vec![None; ticks],
            },
            action_required: t.action.is_some(),
        }
    }
}

pub(super) fn lerp(a: f64, b: f64, w: f64) -> f64 {
    a + (b - a) * w
}

pub(super) fn times<T>(samples: &[Sample<T>]) -> Vec<u64> {
    samples.iter().map(|s| s.log_time_ns).collect()
}

/// Sorts a stream by log time and checks that its sensor clock advances with it.
pub(super) fn sort_and_check<T>(
    samples: &mut [Sample<T>],
    file: &Path,
    topic: &str,
) -> Result<(), EpisodeError> {
    samples.sort_by_key(|s| s.log_time_ns);
    for pair in samples.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let stamps_stall = matches!((a.stamp_ns, b.stamp_ns), (Some(x), Some(y)) if y <= x);
        if stamps_stall || a.log_time_ns == b.log_time_ns {
            return Err(EpisodeError::NonMonotonicClock {
                file: file.to_path_buf(),
                place: place(topic, b.log_time_ns),
                previous_stamp_ns: a.stamp_ns.unwrap_or(a.log_time_ns),
                stamp_ns: b.stamp_ns.unwrap_or(b.log_time_ns),
            });
        }
    }
    Ok(())
}

/// First and last log time of a stream.
pub(super) fn span<T>(samples: &[Sample<T>]) -> Option<(u64, u64)> {
    Some((samples.first()?.log_time_ns, samples.last()?.log_time_ns))
}

/// Each stream's pick per control tick (`None`: a gap, or a derived stream).
pub(super) struct Picks {
    pub(super) image: Vec<Option<Pick>>,
    pub(super) joint: Vec<Option<Pick>>,
    pub(super) pose: Vec<Option<Pick>>,
    pub(super) pose_required: bool,
    pub(super) gripper: Vec<Option<Pick>>,
    pub(super) action: Vec<Option<Pick>>,
    pub(super) action_required: bool,
}

impl Picks {
    /// Whether every recorded stream has a sample at tick `k`.
    pub(super) fn complete(&self, k: usize) -> bool {
        self.image[k].is_some()
            && self.joint[k].is_some()
            && (!self.pose_required || self.pose[k].is_some())
            && self.gripper[k].is_some()
            && (!self.action_required || self.action[k].is_some())
    }
}

/// Joint positions at a pick: the sample, or the linear blend of two.
pub(super) fn joints_at(joints: &[Sample<Vec<f64>>], pick: Pick) -> Vec<f64> {
    match pick {
        Pick::At(i) => joints[i].value.clone(),
        Pick::Between(i, w) => joints[i]
            .value
            .iter()
            .zip(&joints[i + 1].value)
            .map(|(&a, &b)| lerp(a, b, w))
            .collect(),
    }
}

/// End-effector pose at a pick: the sample, or lerped translation and slerped rotation.
pub(super) fn pose_at(poses: &[Sample<Isometry3<f64>>], pick: Pick) -> Isometry3<f64> {
    match pick {
        Pick::At(i) => poses[i].value,
        Pick::Between(i, w) => {
            let (a, b) = (&poses[i].value, &poses[i + 1].value);
            let translation = a.translation.vector.lerp(&b.translation.vector, w);
            // Slerp along the shorter arc; antipodal pairs (no unique arc) keep the nearer.
            let rotation: UnitQuaternion<f64> = a
                .rotation
                .try_slerp(&b.rotation, w, 1e-9)
                .unwrap_or(if w > 0.5 { b.rotation } else { a.rotation });
            Isometry3::from_parts(Translation3::from(translation), rotation)
        }
    }
}

/// A scalar stream (gripper width) at a pick: the sample, or the linear blend of two.
pub(super) fn scalar_at(samples: &[Sample<f64>], pick: Pick) -> f64 {
    match pick {
        Pick::At(i) => samples[i].value,
        Pick::Between(i, w) => lerp(samples[i].value, samples[i + 1].value, w),
    }
}

/// The error for a gap run under `GapPolicy::Fail`, its times from the first tick.
pub(super) fn gap_error(
    run: &GapRun,
    grid: &[u64],
    t0: u64,
    rule: ResampleRule,
    file: &Path,
) -> EpisodeError {
    EpisodeError::Gap {
        file: file.to_path_buf(),
        topic: run.topic.clone(),
        from_ns: grid[run.first_step] - t0,
        to_ns: grid[run.last_step] - t0,
        missing_steps: run.last_step - run.first_step + 1,
        max_skew_ns: rule.max_skew_ns,
    }
}

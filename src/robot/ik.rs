//! Inverse kinematics on a `SerialChain`: damped least squares with Levenberg–Marquardt step
//! control, joint-limit clamping, weighted position/orientation error, a null-space pull toward
//! a rest posture, warm starts and seeded random restarts. Every solve returns an honest
//! `IkResult`: whether it converged, the residuals it reached and the iterations it spent.
//!
//! Error (base frame): e = (w_p·(p* − p), w_o·log(R*·Rᵀ)) with log the rotation vector. Step:
//!   Δq = J_wᵀ (J_w J_wᵀ + λ I)⁻¹ e_w  +  (I − J_w⁺ J_w)·k·(q_rest − q),
//! with J_w⁺ = J_wᵀ (J_w J_wᵀ + λ I)⁻¹ the damped pseudo-inverse (Wampler 1986; Nakamura &
//! Hanafusa 1986) and λ = μ·E + λ_min, E = ½‖e_w‖², the error-dependent damping of Sugihara
//! (2011, "Solvability-unconcerned inverse kinematics by the Levenberg–Marquardt method").
//! μ shrinks after an accepted step and grows tenfold after a rejected one (Marquardt 1963).

use super::chain::SerialChain;
use super::error::{RobotError, check_finite};
use nalgebra::{Isometry3, Matrix6, Matrix6xX, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// IK solver settings (a natural node parameter). Defaults in `Default`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IkParams {
    /// Iterations per attempt (each costs one FK + Jacobian). Default 100.
    pub max_iterations: usize,
    /// Converged when the position error is at most this, metres. Default 1e-5.
    pub position_tolerance_m: f64,
    /// Converged when the orientation error angle is at most this, radians. Default 1e-4.
    pub orientation_tolerance_rad: f64,
    /// Weight of the position error (per metre). Default 1.
    pub position_weight: f64,
    /// Weight of the orientation error (per radian); 0 solves for position only. Default 0.5.
    pub orientation_weight: f64,
    /// Gain k of the null-space pull toward `rest_posture` (per iteration). Default 0.1.
    pub null_space_gain: f64,
    /// Posture the redundant degrees of freedom are pulled toward; `None` = limits' midpoints.
    pub rest_posture: Option<Vec<f64>>,
    /// Extra attempts from random in-limit postures when the first attempt fails. Default 8.
    pub restarts: usize,
    /// Seed of the restart postures (ChaCha8). Default 0.
    pub seed: u64,
}

impl Default for IkParams {
    fn default() -> Self {
        IkParams {
            max_iterations: 100,
            position_tolerance_m: 1e-5,
            orientation_tolerance_rad: 1e-4,
            position_weight: 1.0,
            orientation_weight: 0.5,
            null_space_gain: 0.1,
            rest_posture: None,
            restarts: 8,
            seed: 0,
        }
    }
}

/// What one IK solve achieved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IkResult {
    /// The best joint vector found (converged or not), within limits.
    pub joints: Vec<f64>,
    pub converged: bool,
    /// ‖p* − p‖ at `joints`, metres.
    pub position_residual_m: f64,
    /// Angle of R*·Rᵀ at `joints`, radians.
    pub orientation_residual_rad: f64,
    /// Iterations spent over all attempts.
    pub iterations: usize,
    /// Random restarts used (0 when the first attempt converged).
    pub restarts_used: usize,
}

/// A reusable solver for one chain; holds preallocated work buffers.
#[derive(Clone, Debug)]
pub struct IkSolver<'a> {
    chain: &'a SerialChain,
    params: IkParams,
    rest: Vec<f64>,
    jacobian: Matrix6xX<f64>,
    jacobian_trial: Matrix6xX<f64>,
    jacobian_locked: Matrix6xX<f64>,
    q_trial: Vec<f64>,
    step: Vec<f64>,
    pull: Vec<f64>,
    scratch: Vec<f64>,
    locked: Vec<bool>,
}

/// Lower bound of the damping λ (squared weighted-error units): keeps J_w J_wᵀ + λI invertible
/// at singularities without slowing convergence measurably.
const DAMPING_MIN: f64 = 1e-9;
const MU_MIN: f64 = 1e-3;
const MU_MAX: f64 = 1e8;

impl<'a> IkSolver<'a> {
    pub fn new(chain: &'a SerialChain, params: IkParams) -> Result<IkSolver<'a>, RobotError> {
        let rest = match &params.rest_posture {
            Some(rest) => {
                chain.check_joints(rest)?;
                let mut rest = rest.clone();
                chain.clamp_to_limits(&mut rest);
                rest
            }
            None => chain.mid_posture(),
        };
        let numbers = [
            params.position_tolerance_m,
            params.orientation_tolerance_rad,
            params.position_weight,
            params.orientation_weight,
            params.null_space_gain,
        ];
        check_finite(&numbers, "IK parameters (tolerances, weights, gain)")?;
        let dof = chain.dof();
        Ok(IkSolver {
            chain,
            params,
            rest,
            jacobian: Matrix6xX::zeros(dof),
            jacobian_trial: Matrix6xX::zeros(dof),
            jacobian_locked: Matrix6xX::zeros(dof),
            q_trial: vec![0.0; dof],
            step: vec![0.0; dof],
            pull: vec![0.0; dof],
            scratch: vec![0.0; dof],
            locked: vec![false; dof],
        })
    }

    pub fn params(&self) -> &IkParams {
        &self.params
    }

    /// Solves for `target` (base_T_tip) starting from `seed` (warm start: pass the previous
    /// solution along a trajectory).
    pub fn solve(&mut self, target: &Isometry3<f64>, seed: &[f64]) -> Result<IkResult, RobotError> {
        self.chain.check_joints(seed)?;
        let target_values = [
            target.translation.x,
            target.translation.y,
            target.translation.z,
            target.rotation.w,
            target.rotation.i,
            target.rotation.j,
            target.rotation.k,
        ];
        check_finite(&target_values, "IK target (x, y, z, qw, qx, qy, qz)")?;
        let mut best: Option<(f64, IkResult)> = None;
        let mut iterations = 0;
        let mut rng: Option<ChaCha8Rng> = None;
        for attempt in 0..=self.params.restarts {
            let start = if attempt == 0 {
                let mut q = seed.to_vec();
                self.chain.clamp_to_limits(&mut q);
                q
            } else {
                let rng = rng.get_or_insert_with(|| ChaCha8Rng::seed_from_u64(self.params.seed));
                self.random_posture(rng)
            };
            let (q, cost, used) = self.attempt(target, start);
            iterations += used;
            let pose = self.chain.fk_unchecked(&q);
            let (position, orientation) = residuals(target, &pose);
            let converged = self.converged(position, orientation);
            let result = IkResult {
                joints: q,
                converged,
                position_residual_m: position,
                orientation_residual_rad: orientation,
                iterations,
                restarts_used: attempt,
            };
            if converged {
                return Ok(result);
            }
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, result));
            }
        }
        let (_, mut result) = best.expect("at least one attempt ran");
        result.iterations = iterations;
        result.restarts_used = self.params.restarts;
        Ok(result)
    }

    /// Solves a sequence of targets, each warm-started from the previous solution (the first
    /// from `start`).
    pub fn solve_trajectory(
        &mut self,
        targets: &[Isometry3<f64>],
        start: &[f64],
    ) -> Result<Vec<IkResult>, RobotError> {
        let mut seed = start.to_vec();
        let mut results = Vec::with_capacity(targets.len());
        for target in targets {
            let result = self.solve(target, &seed)?;
            seed.clone_from(&result.joints);
            results.push(result);
        }
        Ok(results)
    }

    fn converged(&self, position_m: f64, orientation_rad: f64) -> bool {
        position_m <= self.params.position_tolerance_m
            && (self.params.orientation_weight == 0.0
                || orientation_rad <= self.params.orientation_tolerance_rad)
    }

    fn random_posture(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.chain
            .limits
            .iter()
            .map(|l| {
                let (lower, upper) = if l.lower.is_finite() && l.upper.is_finite() {
                    (l.lower, l.upper)
                } else {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                };
                if upper > lower {
                    rng.random_range(lower..=upper)
                } else {
                    lower
                }
            })
            .collect()
    }

    /// Weighted error vector e_w and cost E = ½‖e_w‖² at `pose`.
    fn weighted_error(
        &self,
        target: &Isometry3<f64>,
        pose: &Isometry3<f64>,
    ) -> (Vector6<f64>, f64) {
        let p = (target.translation.vector - pose.translation.vector) * self.params.position_weight;
        let o = (target.rotation * pose.rotation.inverse()).scaled_axis()
            * self.params.orientation_weight;
        let e = Vector6::new(p.x, p.y, p.z, o.x, o.y, o.z);
        let cost = 0.5 * e.norm_squared();
        (e, cost)
    }

    /// One LM attempt from `start`; returns the final posture, its cost and iterations used.
    fn attempt(&mut self, target: &Isometry3<f64>, mut q: Vec<f64>) -> (Vec<f64>, f64, usize) {
        let chain = self.chain;
        let (position_weight, orientation_weight) =
            (self.params.position_weight, self.params.orientation_weight);
        let mut pose = chain.fk_jacobian_into(&q, &mut self.jacobian);
        weight_rows(&mut self.jacobian, position_weight, orientation_weight);
        let (mut error, mut cost) = self.weighted_error(target, &pose);
        let mut mu = 1.0_f64;
        let mut used = 0;
        while used < self.params.max_iterations {
            let (position, orientation) = residuals(target, &pose);
            if self.converged(position, orientation) {
                break;
            }
            used += 1;
            let lambda = mu * cost + DAMPING_MIN;
            // Null-space pull, damped with the same factor so a rejected step shrinks it too.
            let gain = self.params.null_space_gain / mu.max(1.0);
            for ((z, rest), value) in self.pull.iter_mut().zip(&self.rest).zip(&q) {
                *z = gain * (rest - value);
            }
            if !self.limited_step(&q, &error, lambda) {
                mu *= 10.0;
                if mu > MU_MAX {
                    break;
                }
                continue;
            }
            for ((trial, value), delta) in self.q_trial.iter_mut().zip(&q).zip(&self.step) {
                *trial = value + delta;
            }
            chain.clamp_to_limits(&mut self.q_trial);
            let trial_pose = chain.fk_jacobian_into(&self.q_trial, &mut self.jacobian_trial);
            let (trial_error, trial_cost) = self.weighted_error(target, &trial_pose);
            if trial_cost < cost {
                q.copy_from_slice(&self.q_trial);
                std::mem::swap(&mut self.jacobian, &mut self.jacobian_trial);
                weight_rows(&mut self.jacobian, position_weight, orientation_weight);
                pose = trial_pose;
                error = trial_error;
                cost = trial_cost;
                mu = (mu * 0.3).max(MU_MIN);
            } else {
                mu *= 10.0;
                if mu > MU_MAX {
                    break;
                }
            }
        }
        (q, cost, used)
    }

    /// The damped step from `q` into `self.step`, respecting the limits; false when the
    /// damped system is not positive definite. Active set: a joint at a limit that the step
    /// pushes further out is locked (its column and pull removed) and the step recomputed, so
    /// the other joints take over instead of the clamp silently eating the motion.
    fn limited_step(&mut self, q: &[f64], error: &Vector6<f64>, lambda: f64) -> bool {
        if !dls_step(
            &self.jacobian,
            error,
            lambda,
            &self.pull,
            &mut self.step,
            &mut self.scratch,
        ) {
            return false;
        }
        let mut any_locked = false;
        for (index, limits) in self.chain.limits.iter().enumerate() {
            let (value, delta) = (q[index], self.step[index]);
            let locked =
                (value <= limits.lower && delta < 0.0) || (value >= limits.upper && delta > 0.0);
            self.locked[index] = locked;
            any_locked |= locked;
        }
        if !any_locked {
            return true;
        }
        self.jacobian_locked.copy_from(&self.jacobian);
        for (index, &locked) in self.locked.iter().enumerate() {
            if locked {
                self.jacobian_locked.column_mut(index).fill(0.0);
                self.pull[index] = 0.0;
            }
        }
        dls_step(
            &self.jacobian_locked,
            error,
            lambda,
            &self.pull,
            &mut self.step,
            &mut self.scratch,
        )
    }
}

/// One damped least-squares step with a null-space term (module doc): writes
/// Δq = J_wᵀ A⁻¹ e_w + z − J_wᵀ A⁻¹ J_w z, A = J_w J_wᵀ + λI, into `step`; false when A is not
/// positive definite.
fn dls_step(
    jacobian: &Matrix6xX<f64>,
    error: &Vector6<f64>,
    lambda: f64,
    pull: &[f64],
    step: &mut [f64],
    scratch: &mut [f64],
) -> bool {
    let mut gram = gram(jacobian);
    for d in 0..6 {
        gram[(d, d)] += lambda;
    }
    let Some(cholesky) = gram.cholesky() else {
        return false;
    };
    let x = cholesky.solve(error);
    transpose_times(jacobian, &x, step);
    if pull.iter().any(|z| *z != 0.0) {
        let mut jz = Vector6::zeros();
        for (column, z) in jacobian.column_iter().zip(pull) {
            jz += column * *z;
        }
        let back = cholesky.solve(&jz);
        transpose_times(jacobian, &back, scratch);
        for ((s, z), projected) in step.iter_mut().zip(pull).zip(scratch.iter()) {
            *s += z - projected;
        }
    }
    true
}

/// Unweighted residuals: position distance (m) and rotation angle (rad) between two poses.
pub fn residuals(target: &Isometry3<f64>, pose: &Isometry3<f64>) -> (f64, f64) {
    let position = (target.translation.vector - pose.translation.vector).norm();
    let orientation = target.rotation.angle_to(&pose.rotation);
    (position, orientation)
}

/// Scales the linear rows by the position weight and the angular rows by the orientation one.
fn weight_rows(jacobian: &mut Matrix6xX<f64>, position_weight: f64, orientation_weight: f64) {
    for row in 0..3 {
        jacobian.row_mut(row).scale_mut(position_weight);
        jacobian.row_mut(row + 3).scale_mut(orientation_weight);
    }
}

/// J·Jᵀ for a 6 × n matrix without allocating.
fn gram(jacobian: &Matrix6xX<f64>) -> Matrix6<f64> {
    let mut out = Matrix6::zeros();
    for column in jacobian.column_iter() {
        for i in 0..6 {
            for k in i..6 {
                out[(i, k)] += column[i] * column[k];
            }
        }
    }
    for i in 0..6 {
        for k in 0..i {
            out[(i, k)] = out[(k, i)];
        }
    }
    out
}

/// out = Jᵀ·x for a 6 × n matrix.
fn transpose_times(jacobian: &Matrix6xX<f64>, x: &Vector6<f64>, out: &mut [f64]) {
    for (value, column) in out.iter_mut().zip(jacobian.column_iter()) {
        *value = column.dot(x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{FR3_TCP_LINK, FR3_URDF, FRANKA_READY_POSE, Robot};
    use nalgebra::{Translation3, UnitQuaternion};

    fn fr3_chain() -> SerialChain {
        Robot::from_urdf_str(FR3_URDF)
            .unwrap()
            .chain(FR3_TCP_LINK)
            .unwrap()
    }

    fn params() -> IkParams {
        IkParams {
            rest_posture: Some(FRANKA_READY_POSE.to_vec()),
            ..IkParams::default()
        }
    }

    #[test]
    fn random_reachable_poses_converge_or_say_so() {
        for (urdf, tip) in [
            (FR3_URDF, FR3_TCP_LINK),
            (crate::robot::PANDA_URDF, crate::robot::PANDA_TCP_LINK),
        ] {
            let chain = Robot::from_urdf_str(urdf).unwrap().chain(tip).unwrap();
            let mut solver = IkSolver::new(&chain, params()).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let trials = 1000;
            let mut converged = 0;
            for _ in 0..trials {
                let q: Vec<f64> = chain
                    .limits
                    .iter()
                    .map(|l| rng.random_range(l.lower..=l.upper))
                    .collect();
                let target = chain.fk(&q).unwrap();
                let result = solver.solve(&target, &FRANKA_READY_POSE).unwrap();
                // Whatever it reports must be true of the joints it returns.
                let reached = chain.fk(&result.joints).unwrap();
                let (position, orientation) = residuals(&target, &reached);
                assert!((position - result.position_residual_m).abs() < 1e-12);
                assert!((orientation - result.orientation_residual_rad).abs() < 1e-12);
                for (value, limits) in result.joints.iter().zip(&chain.limits) {
                    assert!(*value >= limits.lower && *value <= limits.upper);
                }
                if result.converged {
                    assert!(position <= 1e-4 && orientation <= 1e-3);
                    converged += 1;
                } else {
                    assert!(
                        position > 1e-5 || orientation > 1e-4,
                        "non-convergence must be real"
                    );
                }
            }
            eprintln!("IK {tip}: {converged}/{trials} converged");
            assert!(
                converged * 100 >= trials * 99,
                "{tip}: only {converged}/{trials} converged"
            );
        }
    }

    #[test]
    fn unreachable_targets_report_non_convergence() {
        let chain = fr3_chain();
        let mut solver = IkSolver::new(&chain, params()).unwrap();
        let far =
            Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), UnitQuaternion::identity());
        let result = solver.solve(&far, &FRANKA_READY_POSE).unwrap();
        assert!(!result.converged);
        assert!(result.position_residual_m > 0.8, "{result:?}");
        assert_eq!(result.restarts_used, params().restarts);
    }

    #[test]
    fn warm_start_tracks_a_trajectory_in_few_iterations() {
        let chain = fr3_chain();
        let mut solver = IkSolver::new(&chain, params()).unwrap();
        let start = chain.fk(&FRANKA_READY_POSE).unwrap();
        let targets: Vec<Isometry3<f64>> = (1..=80)
            .map(|i| {
                let s = i as f64 / 80.0;
                let offset = Translation3::new(0.15 * s, -0.2 * s, -0.25 * s);
                Isometry3::from_parts(offset * start.translation, start.rotation)
            })
            .collect();
        let results = solver
            .solve_trajectory(&targets, &FRANKA_READY_POSE)
            .unwrap();
        assert!(results.iter().all(|r| r.converged && r.restarts_used == 0));
        let mean = results.iter().map(|r| r.iterations).sum::<usize>() as f64 / 80.0;
        assert!(mean <= 4.0, "mean iterations {mean}");
        // The null-space pull keeps the redundant elbow near the rest posture.
        let last = &results.last().unwrap().joints;
        assert!((last[2] - FRANKA_READY_POSE[2]).abs() < 0.5, "{last:?}");
    }

    #[test]
    fn position_only_targets_ignore_orientation() {
        let chain = fr3_chain();
        let only_position = IkParams {
            orientation_weight: 0.0,
            ..params()
        };
        let mut solver = IkSolver::new(&chain, only_position).unwrap();
        let target = Isometry3::from_parts(
            Translation3::new(0.5, 0.1, 0.2),
            UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1),
        );
        let result = solver.solve(&target, &FRANKA_READY_POSE).unwrap();
        assert!(result.converged && result.position_residual_m <= 1e-5);
        let nan = Isometry3::from_parts(
            Translation3::new(f64::NAN, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        assert!(matches!(
            solver.solve(&nan, &FRANKA_READY_POSE),
            Err(RobotError::NonFinite { .. })
        ));
        assert!(matches!(
            solver.solve(&target, &[0.0; 3]),
            Err(RobotError::JointCount { .. })
        ));
    }
}

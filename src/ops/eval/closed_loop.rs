//! `eval.closed_loop`: N trials of one policy on one task with the paper's protocol (receding
//! horizon at 10 Hz, 30 s timeout, seeded initial states shared by every method; chunk
//! execution and temporal ensembling are options, off by default), or recorded
//! real-robot trials read into the same result. Outputs `success` (the table cell,
//! `{"succ", "n", "rate", "approach_cm"?}`: the rate in percent, the mean closest approach to
//! the grasp point for simulated trials) and `trials` (the per-trial log: outcome, which names
//! the failure reason, steps, seed, closest approach).

mod params;
mod trials;

pub use params::{ClosedLoopParams, PolicyKind};

use crate::engine::op::{
    Determinism, OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp,
};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::report::success::SuccessCell;
use params::eval_params;
use std::collections::BTreeMap;
use trials::{recorded, simulated};

pub struct ClosedLoop;

impl TypedOp for ClosedLoop {
    type Params = ClosedLoopParams;
    const NAME: &'static str = "eval.closed_loop";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "closed-loop trials of a policy on a task (outputs `success` cell and `trials` log)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &ClosedLoopParams) -> Resources {
        Resources::training()
    }

    fn signature(params: &ClosedLoopParams) -> Signature {
        let outputs = ["success", "trials"];
        let signature = match params.policy_kind {
            PolicyKind::Trained => {
                Signature::new(&["policy", "robot", "camera"], &outputs).with_optional(&["stats"])
            }
            PolicyKind::Scripted | PolicyKind::Zero => {
                Signature::new(&["robot", "camera"], &outputs)
            }
            PolicyKind::Recorded => {
                Signature::new(&["trials"], &outputs).with_optional(&["robot", "camera"])
            }
        };
        signature.files(&[("success", "json"), ("trials", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    /// The TCP link and the rest posture against the URDF a `source` node feeds in.
    fn check_inputs(
        params: &ClosedLoopParams,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        let Some(robot) = crate::ops::plan_checks::source_robot("robot", inputs) else {
            return Ok(());
        };
        let rest = params
            .rest_posture_rad
            .as_deref()
            .unwrap_or(&crate::robot::FRANKA_READY_POSE);
        crate::ops::plan_checks::check_chain(
            &*robot?,
            &params.tcp_link,
            "tcp_link",
            Some((rest, "rest_posture_rad")),
        )
    }

    fn determinism(params: &ClosedLoopParams) -> Determinism {
        match params.policy_kind {
            // One trial flips when float inference rounds differently on another CPU and a
            // rollout crosses a decision boundary: allow a trial plus 15 % of the successes.
            PolicyKind::Trained => Determinism::MetricStable {
                abs: 1.0,
                rel: 0.15,
            },
            _ => Determinism::Bitwise,
        }
    }

    fn check(
        params: &ClosedLoopParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.policy_kind != PolicyKind::Recorded && params.n_trials == 0 {
            return Err(ParamsError::at("n_trials", "must be at least 1"));
        }
        params
            .protocol()
            .map_err(|(field, message)| ParamsError::at(field, message))?;
        if !(1.0..=1000.0).contains(&params.control_hz) {
            return Err(ParamsError::at("control_hz", "must be in [1, 1000]"));
        }
        // The protocol's numbers (world::evaluate::EvalParams and its Protocol) are the domain's
        // to check, reported here at the field before anything runs.
        eval_params(params).validate().map_err(|e| {
            let field = match &e {
                crate::world::WorldError::InvalidParameter { name, .. } => name
                    .trim_start_matches("eval.")
                    .split('/')
                    .next()
                    .unwrap_or_default()
                    .to_string(),
                _ => String::new(),
            };
            ParamsError::at(&field, e.to_string())
        })?;
        params
            .scene
            .validate()
            .map_err(|e| ParamsError::at("scene", e.to_string()))?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &ClosedLoopParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let result = if params.policy_kind == PolicyKind::Recorded {
            recorded(params, ctx)?
        } else {
            simulated(params, ctx)?
        };
        let cell = SuccessCell::of(&result);
        ctx.log(format!(
            "{}: {}/{} on {}",
            result.method, cell.succ, cell.n, result.task
        ));
        ctx.put_output_json("success", &cell)?;
        ctx.put_output_json("trials", &result)?;
        Ok(())
    }
}

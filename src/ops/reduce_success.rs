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
use crate::report::success::pool;
use crate::world::evaluate::EvalResult;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReduceSuccessParams {
    /// Each input's replicate parameters (`[{"train_seed": 0}, {"train_seed": 1}]`), in input
    /// order; written by the engine from the table's `replicates`.
    pub replicates: Vec<serde_json::Map<String, serde_json::Value>>,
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

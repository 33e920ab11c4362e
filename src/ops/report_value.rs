//! `report.value`: a value of the resolved recipe as a table cell `{"value": …}`, so that a
//! table such as the hyper-parameter table is generated from the recipes themselves rather
//! than typed in.

use crate::engine::op::{OpError, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportValueParams {
    /// Any value, usually built from `${…}` references to the recipe's parameters.
    pub value: serde_json::Value,
}

pub struct ReportValue;

impl TypedOp for ReportValue {
    type Params = ReportValueParams;
    const NAME: &'static str = "report.value";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "a resolved recipe value as a table cell {\"value\": …}";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &ReportValueParams) -> Resources {
        Resources::local()
    }

    fn signature(_params: &ReportValueParams) -> Signature {
        Signature::new(&[], &["value"]).files(&[("value", "json")])
    }

    fn run(params: &ReportValueParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        context.put_output_json("value", &serde_json::json!({ "value": params.value }))?;
        Ok(())
    }
}

//! `report.preservation_figure`: the information preservation gap figure from four
//! `diag.preservation_gap` cells (the pre-trained and the Stage 1 backbone × waypoint and
//! Δaction targets): panel (a) R→R and S→R σ-normalized L1 with their split std, panel (b) the
//! gap S→R − R→R. Outputs `png` and `svg` (both with the labels) and `values` (the numbers
//! drawn, canonical JSON).

use crate::engine::op::{OpError, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::report::figure::{Bar, BarChart, BarGroup, Figure, Series, render_raster, render_svg};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PreservationFigureParams {
    /// The figure's title (say which world and task the numbers come from).
    pub title: String,
}

/// The fields of a `diag.preservation_gap` cell the figure draws.
#[derive(Clone, Debug, Deserialize, Serialize)]
struct GapCell {
    r_to_r_mean: f64,
    r_to_r_std: f64,
    s_to_r_mean: f64,
    s_to_r_std: f64,
    gap_mean: f64,
    gap_std: f64,
}

/// The inputs, in drawing order, with their group labels.
const INPUTS: [(&str, &str); 4] = [
    ("pretrained_waypoints", "pre-trained · waypoints"),
    ("pretrained_delta_actions", "pre-trained · Δactions"),
    ("stage1_waypoints", "Stage 1 · waypoints"),
    ("stage1_delta_actions", "Stage 1 · Δactions"),
];

pub struct PreservationFigure;

impl TypedOp for PreservationFigure {
    type Params = PreservationFigureParams;
    const NAME: &'static str = "report.preservation_figure";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "preservation-gap bar chart (R→R, S→R, gap) from four diag.preservation_gap cells";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &PreservationFigureParams) -> Resources {
        Resources::local()
    }

    fn signature(_params: &PreservationFigureParams) -> Signature {
        Signature::new(&INPUTS.map(|(name, _)| name), &["png", "svg", "values"]).files(&[
            ("png", "png"),
            ("svg", "svg"),
            ("values", "json"),
        ])
    }

    fn run(params: &PreservationFigureParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let mut cells = Vec::new();
        for (name, _) in INPUTS {
            let value: serde_json::Value = ctx.input_json(name)?;
            let cell: GapCell = serde_json::from_value(value).map_err(|e| {
                OpError::new(format!(
                    "input `{name}` is not a preservation-gap cell: {e}"
                ))
                .with_hint("connect the `cell` output of a diag.preservation_gap node")
            })?;
            cells.push(cell);
        }
        let bar = Bar::symmetric;
        let groups = |bars: &dyn Fn(&GapCell) -> Vec<Bar>| -> Vec<BarGroup> {
            INPUTS
                .iter()
                .zip(&cells)
                .map(|((_, label), cell)| BarGroup {
                    label: label.to_string(),
                    bars: bars(cell),
                })
                .collect()
        };
        let figure = Figure {
            title: params.title.clone(),
            panels: vec![
                BarChart {
                    title: "(a) probe error on real validation frames".into(),
                    y_label: "nL1 (σ)".into(),
                    series: vec![
                        Series {
                            label: "R→R (in-domain)".into(),
                            rgb: [31, 119, 180],
                        },
                        Series {
                            label: "S→R (transfer)".into(),
                            rgb: [255, 127, 14],
                        },
                    ],
                    groups: groups(&|c| {
                        vec![
                            bar(c.r_to_r_mean, c.r_to_r_std),
                            bar(c.s_to_r_mean, c.s_to_r_std),
                        ]
                    }),
                },
                BarChart {
                    title: "(b) preservation gap nL1(S→R) − nL1(R→R)".into(),
                    y_label: "gap (σ)".into(),
                    series: vec![Series {
                        label: "gap (lower is better)".into(),
                        rgb: [44, 160, 44],
                    }],
                    groups: groups(&|c| vec![bar(c.gap_mean, c.gap_std)]),
                },
            ],
        };
        let svg = render_svg(&figure).map_err(|e| OpError::new(e.to_string()))?;
        let png = render_raster(&figure)
            .map_err(|e| OpError::new(e.to_string()))?
            .to_png()
            .map_err(|e| OpError::new(format!("cannot encode the PNG: {e}")))?;
        let values: serde_json::Map<String, serde_json::Value> = INPUTS
            .iter()
            .zip(&cells)
            .map(|((name, _), cell)| (name.to_string(), serde_json::json!(cell)))
            .collect();
        ctx.put_output_bytes("png", &png)?;
        ctx.put_output_bytes("svg", svg.as_bytes())?;
        ctx.put_output_json("values", &values)?;
        Ok(())
    }
}

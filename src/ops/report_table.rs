//! `report.table`: a table file's cells rendered to Markdown, CSV, LaTeX (booktabs) and JSON.
//! The engine adds one such node per table, with one input per cell (`r{row}c{column}`) except
//! the cells a row declares `absent`, which are listed in `absent` and written as missing.

use crate::engine::op::{OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::engine::target::cell_input;
use crate::report::table::{
    RowData, TableData, TableFigure, TableFormat, check_templates, figure_layout, render,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportTableParams {
    pub title: String,
    #[serde(default)]
    pub description: Option<String>,
    pub column_labels: Vec<String>,
    pub row_labels: Vec<String>,
    #[serde(default)]
    pub format: TableFormat,
    /// Per column, its own template (tables with `[[column]]`s); `format.value` where empty.
    #[serde(default)]
    pub column_templates: Vec<Option<String>>,
    /// Cells no node fills (`r{row}c{column}`), written as the missing value "—".
    #[serde(default)]
    pub absent: Vec<String>,
    /// Per row, its own reference row for the delta (a row's `delta_vs`); empty for none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub row_delta_vs: Vec<Option<String>>,
    /// Also draw the table as a bar chart or a heat map (outputs `png` and `svg`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub figure: Option<TableFigure>,
}

pub struct ReportTable;

impl TypedOp for ReportTable {
    type Params = ReportTableParams;
    const NAME: &'static str = "report.table";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "renders a table's cells to Markdown, CSV, LaTeX and JSON";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &ReportTableParams) -> Resources {
        Resources::local()
    }

    fn signature(params: &ReportTableParams) -> Signature {
        let mut outputs = vec!["markdown", "csv", "latex", "json"];
        if params.figure.is_some() {
            outputs.extend(["png", "svg"]);
        }
        let signature = Signature {
            any_inputs: true,
            ..Signature::new(&[], &outputs)
        };
        signature.files(&[
            ("markdown", "md"),
            ("csv", "csv"),
            ("latex", "tex"),
            ("json", "json"),
            ("png", "png"),
            ("svg", "svg"),
        ])
    }

    fn check(
        params: &ReportTableParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        check_templates(&params.format, &params.column_templates)
            .map_err(|message| ParamsError::at("format", message))?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &ReportTableParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let mut rows = Vec::new();
        for (r, label) in params.row_labels.iter().enumerate() {
            let mut cells = Vec::new();
            for c in 0..params.column_labels.len() {
                let name = cell_input(r, c);
                cells.push(if params.absent.contains(&name) {
                    serde_json::Value::Null
                } else {
                    context.input_json::<serde_json::Value>(&name)?
                });
            }
            rows.push(RowData {
                label: label.clone(),
                cells,
                delta_vs: params.row_delta_vs.get(r).cloned().flatten(),
            });
        }
        let table = TableData {
            title: params.title.clone(),
            description: params.description.clone(),
            column_labels: params.column_labels.clone(),
            column_templates: params.column_templates.clone(),
            rows,
            format: params.format.clone(),
        };
        let rendered = render(&table).map_err(OpError::new)?;
        context.put_output_bytes("markdown", rendered.markdown.as_bytes())?;
        context.put_output_bytes("csv", rendered.csv.as_bytes())?;
        context.put_output_bytes("latex", rendered.latex.as_bytes())?;
        context.put_output_json("json", &rendered.json)?;
        if let Some(figure) = &params.figure {
            let layout = figure_layout(&table, &rendered, figure).map_err(OpError::new)?;
            let svg = layout.svg();
            let png = layout
                .raster()
                .to_png()
                .map_err(|e| OpError::new(format!("cannot encode the figure: {e}")))?;
            context.put_output_bytes("png", &png)?;
            context.put_output_bytes("svg", svg.as_bytes())?;
        }
        Ok(())
    }
}

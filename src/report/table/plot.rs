//! A table drawn as a figure: bars (one group per column, one bar per row, the cells'
//! intervals as whiskers) or a heat map of the rows × columns grid (per-column deltas on a
//! diverging scale).

use super::super::figure::{Bar, BarChart, BarGroup, Figure, Layout, Series};
use super::super::heat_map::{ColourScale, HeatCell, HeatMap, HeatRow};
use super::{DeltaPlacement, MISSING, Rendered, TableData, drawn_field, field};
use serde::{Deserialize, Serialize};

/// A table drawn as a figure (the `report.table` node then also writes `png` and `svg`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TableFigure {
    /// `bars` (the default): one group of bars per column, one bar per row, the height the
    /// format's summary field (e.g. `rate`), the whisker `ci_low`–`ci_high` where the cell has
    /// them. `heat_map`: the rows × columns grid, each cell coloured by its summary field and
    /// written with its text; in a table with `format.deltas = "columns"`, the rows that have a
    /// reference row, coloured by their paired Δ on a scale centred on 0.
    #[serde(default, skip_serializing_if = "FigureKind::is_bars")]
    pub kind: FigureKind,
    /// Bars: the y axis label, e.g. "success rate (%)". Heat maps: the label beside the row
    /// labels.
    pub y_label: String,
    /// Bars: the label under the groups, e.g. "actions per query". Heat maps: under the column
    /// labels.
    #[serde(default)]
    pub x_label: Option<String>,
    /// Heat maps: the colour bar's label (the summary field's name when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_label: Option<String>,
    /// Heat maps: the colour scale's ends, e.g. `[0, 100]` for success rates (the cells' lowest
    /// and highest values when absent; ± the largest |Δ| for deltas).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_range: Option<[f64; 2]>,
}

/// Which figure a table is drawn as.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum FigureKind {
    #[default]
    Bars,
    HeatMap,
}

impl FigureKind {
    fn is_bars(&self) -> bool {
        *self == FigureKind::Bars
    }
}

/// The tab10 palette's first colours (matplotlib), one per row.
const SERIES_RGB: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

/// The figure of a rendered table (see [`TableFigure`]), laid out.
pub fn figure_layout(
    table: &TableData,
    rendered: &Rendered,
    figure: &TableFigure,
) -> Result<Layout, String> {
    match figure.kind {
        FigureKind::Bars => {
            super::super::figure::layout(&figure_of(table, figure)?).map_err(|e| e.to_string())
        }
        FigureKind::HeatMap => heat_map_of(table, rendered, figure)?
            .layout()
            .map_err(|e| e.to_string()),
    }
}

/// The heat map of a rendered table.
pub(super) fn heat_map_of(
    table: &TableData,
    rendered: &Rendered,
    figure: &TableFigure,
) -> Result<HeatMap, String> {
    let name = drawn_field(table)?;
    let deltas = table.format.deltas == DeltaPlacement::Columns;
    let mut rows = Vec::new();
    for (r, row) in table.rows.iter().enumerate() {
        let json = &rendered.json["rows"][r];
        if deltas && json.get("deltas").is_none() {
            continue;
        }
        let mut cells = Vec::new();
        for (c, cell) in row.cells.iter().enumerate() {
            let text = json["text"][c].as_str().unwrap_or(MISSING).to_string();
            let value = if deltas {
                json["deltas"][c]["delta"].as_f64()
            } else if cell.is_null() {
                None
            } else {
                Some(
                    field(cell, &name)
                        .and_then(serde_json::Value::as_f64)
                        .ok_or_else(|| {
                            format!("row `{}`: a cell has no number `{name}`", row.label)
                        })?,
                )
            };
            cells.push(HeatCell { value, text });
        }
        rows.push(HeatRow {
            label: row.label.clone(),
            cells,
        });
    }
    if rows.is_empty() {
        return Err("a heat map of per-column deltas needs a row with `delta_vs`".into());
    }
    Ok(HeatMap {
        title: table.title.clone(),
        x_label: figure.x_label.clone().unwrap_or_default(),
        y_label: figure.y_label.clone(),
        value_label: figure
            .value_label
            .clone()
            .unwrap_or_else(|| if deltas { format!("Δ {name}") } else { name }),
        columns: table.column_labels.clone(),
        rows,
        scale: if deltas {
            ColourScale::Diverging
        } else {
            ColourScale::Sequential
        },
        range: figure.value_range.map(|[low, high]| (low, high)),
    })
}

/// The bar chart of a table (see [`TableFigure`]).
fn figure_of(table: &TableData, figure: &TableFigure) -> Result<Figure, String> {
    if table.rows.len() > SERIES_RGB.len() {
        return Err(format!(
            "a bar chart draws at most {} rows, this table has {}; draw it as `kind = \"heat_map\"`",
            SERIES_RGB.len(),
            table.rows.len()
        ));
    }
    let name = drawn_field(table)?;
    let series = table
        .rows
        .iter()
        .zip(SERIES_RGB)
        .map(|(row, rgb)| Series {
            label: row.label.clone(),
            rgb,
        })
        .collect();
    let mut groups = Vec::new();
    for (c, label) in table.column_labels.iter().enumerate() {
        let mut bars = Vec::new();
        for row in &table.rows {
            let cell = &row.cells[c];
            let value = field(cell, &name)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| format!("row `{}`: a cell has no number `{name}`", row.label))?;
            let low = field(cell, "ci_low").and_then(serde_json::Value::as_f64);
            let high = field(cell, "ci_high").and_then(serde_json::Value::as_f64);
            bars.push(Bar {
                value,
                whisker: low.zip(high),
            });
        }
        groups.push(BarGroup {
            label: label.clone(),
            bars,
        });
    }
    Ok(Figure {
        title: table.title.clone(),
        panels: vec![BarChart {
            title: figure.x_label.clone().unwrap_or_default(),
            y_label: figure.y_label.clone(),
            series,
            groups,
        }],
    })
}

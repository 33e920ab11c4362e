//! A results table: rows × columns of cells (JSON objects of named numbers such as
//! `{"succ": 27, "n": 30, "rate": 90.0}`), a template that writes a cell
//! (`"{succ} / {rate:.1}"`), an optional mean column over the columns and a delta column
//! against a named row. Rendered as Markdown, CSV, LaTeX (booktabs) and JSON. A column may
//! have its own template (columns of different measurements); a `null` cell (a row without
//! the measurement) or a template field whose value is `null` is written as [`MISSING`].

use serde::{Deserialize, Serialize};

/// How a missing value is written (Markdown, CSV, JSON text; LaTeX `---`).
pub const MISSING: &str = "—";

/// How cells and summary columns are written.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TableFormat {
    /// The cell template; `{value}` when absent.
    pub value: Option<String>,
    pub mean: bool,
    /// The field of the mean and delta; the template's last field when absent.
    pub field: Option<String>,
    /// Decimals of the mean and delta columns (1 when absent).
    pub decimals: Option<usize>,
    /// The label of the row deltas are taken against.
    pub delta_vs: Option<String>,
}

/// A table ready to render.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableData {
    pub title: String,
    pub description: Option<String>,
    pub column_labels: Vec<String>,
    /// Per column, its own template; `format.value` where empty or `None`.
    #[serde(default)]
    pub column_templates: Vec<Option<String>>,
    pub rows: Vec<RowData>,
    pub format: TableFormat,
}

/// One row's label and cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowData {
    pub label: String,
    pub cells: Vec<serde_json::Value>,
}

/// A rendered table.
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    pub markdown: String,
    pub csv: String,
    pub latex: String,
    pub json: serde_json::Value,
}

/// A template piece.
#[derive(Clone, Debug, PartialEq)]
enum Piece {
    Text(String),
    Field {
        name: String,
        decimals: Option<usize>,
        sign: bool,
    },
}

fn parse_template(template: &str) -> Result<Vec<Piece>, String> {
    let mut pieces = Vec::new();
    let mut rest = template;
    while let Some(start) = rest.find('{') {
        if start > 0 {
            pieces.push(Piece::Text(rest[..start].to_string()));
        }
        let end = rest[start..]
            .find('}')
            .ok_or_else(|| format!("unclosed `{{` in the template `{template}`"))?;
        let spec = &rest[start + 1..start + end];
        let (name, format) = spec.split_once(':').unwrap_or((spec, ""));
        let sign = format.starts_with('+');
        let format = format.trim_start_matches('+');
        let decimals = match format.strip_prefix('.') {
            Some(n) => Some(
                n.parse::<usize>()
                    .map_err(|_| format!("`{{{spec}}}`: write `{{field:.N}}` for N decimals"))?,
            ),
            None if format.is_empty() => None,
            None => return Err(format!("`{{{spec}}}`: unknown format `{format}`")),
        };
        pieces.push(Piece::Field {
            name: name.trim().to_string(),
            decimals,
            sign,
        });
        rest = &rest[start + end + 1..];
    }
    if !rest.is_empty() {
        pieces.push(Piece::Text(rest.to_string()));
    }
    Ok(pieces)
}

fn field<'a>(cell: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    name.split('.')
        .try_fold(cell, |value, part| value.get(part))
}

fn number(value: f64, decimals: Option<usize>, sign: bool) -> String {
    let text = match decimals {
        Some(d) => format!("{value:.d$}"),
        None => format!("{value}"),
    };
    if sign && value >= 0.0 && !text.starts_with('-') {
        format!("+{text}")
    } else {
        text
    }
}

fn write_cell(pieces: &[Piece], cell: &serde_json::Value) -> Result<String, String> {
    if cell.is_null() {
        return Ok(MISSING.to_string());
    }
    let mut out = String::new();
    for piece in pieces {
        match piece {
            Piece::Text(t) => out.push_str(t),
            Piece::Field {
                name,
                decimals,
                sign,
            } => {
                let value = field(cell, name)
                    .ok_or_else(|| format!("the cell {cell} has no field `{name}`"))?;
                match value {
                    serde_json::Value::Null => return Ok(MISSING.to_string()),
                    serde_json::Value::Number(n) if decimals.is_none() && n.is_i64() => {
                        out.push_str(&number(n.as_f64().unwrap_or_default(), Some(0), *sign))
                    }
                    serde_json::Value::Number(n) => {
                        out.push_str(&number(n.as_f64().unwrap_or_default(), *decimals, *sign))
                    }
                    serde_json::Value::String(s) => out.push_str(s),
                    other => out.push_str(&other.to_string()),
                }
            }
        }
    }
    Ok(out)
}

/// Renders a table in every format.
pub fn render(table: &TableData) -> Result<Rendered, String> {
    let template = table
        .format
        .value
        .clone()
        .unwrap_or_else(|| "{value}".to_string());
    let pieces = parse_template(&template)?;
    let column_pieces = (0..table.column_labels.len())
        .map(|c| match table.column_templates.get(c) {
            Some(Some(own)) => parse_template(own),
            _ => Ok(pieces.clone()),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let summary_field = table.format.field.clone().or_else(|| {
        pieces.iter().rev().find_map(|p| match p {
            Piece::Field { name, .. } => Some(name.clone()),
            Piece::Text(_) => None,
        })
    });
    let decimals = table.format.decimals.unwrap_or(1);
    let wants_mean = table.format.mean || table.format.delta_vs.is_some();

    let mut text_rows: Vec<Vec<String>> = Vec::new();
    let mut means: Vec<Option<f64>> = Vec::new();
    for row in &table.rows {
        if row.cells.len() != table.column_labels.len() {
            return Err(format!(
                "row `{}` has {} cells for {} columns",
                row.label,
                row.cells.len(),
                table.column_labels.len()
            ));
        }
        let cells = row
            .cells
            .iter()
            .zip(&column_pieces)
            .map(|(c, pieces)| write_cell(pieces, c))
            .collect::<Result<Vec<_>, _>>()?;
        text_rows.push(cells);
        let mean = match (&summary_field, wants_mean) {
            (Some(name), true) => {
                let values: Option<Vec<f64>> = row
                    .cells
                    .iter()
                    .map(|c| field(c, name).and_then(serde_json::Value::as_f64))
                    .collect();
                let values = values
                    .ok_or_else(|| format!("row `{}`: a cell has no number `{name}`", row.label))?;
                Some(values.iter().sum::<f64>() / values.len().max(1) as f64)
            }
            _ => None,
        };
        means.push(mean);
    }
    let reference_mean = match &table.format.delta_vs {
        Some(label) => {
            let index = table
                .rows
                .iter()
                .position(|r| &r.label == label)
                .ok_or_else(|| format!("`delta_vs` names `{label}`, which is no row"))?;
            means[index]
        }
        None => None,
    };

    let mut header: Vec<String> = vec![String::new()];
    header.extend(table.column_labels.iter().cloned());
    if table.format.mean {
        header.push("Mean".to_string());
    }
    if let Some(label) = &table.format.delta_vs {
        header.push(format!("Δ vs {label}"));
    }
    let mut body: Vec<Vec<String>> = Vec::new();
    let mut json_rows = Vec::new();
    for (i, row) in table.rows.iter().enumerate() {
        let mut line = vec![row.label.clone()];
        line.extend(text_rows[i].iter().cloned());
        let mut json_row = serde_json::json!({
            "label": row.label,
            "cells": row.cells,
            "text": text_rows[i],
        });
        if table.format.mean {
            let mean = means[i].expect("computed when wanted");
            line.push(number(mean, Some(decimals), false));
            json_row["mean"] = serde_json::json!(mean);
        }
        if let Some(label) = &table.format.delta_vs {
            let delta = means[i].expect("computed") - reference_mean.expect("computed");
            if &row.label == label {
                line.push("—".to_string());
            } else {
                line.push(number(delta, Some(decimals), true));
            }
            json_row["delta"] = serde_json::json!(delta);
        }
        body.push(line);
        json_rows.push(json_row);
    }

    Ok(Rendered {
        markdown: markdown(table, &header, &body),
        csv: csv(&header, &body),
        latex: latex(table, &header, &body),
        json: serde_json::json!({
            "title": table.title,
            "description": table.description,
            "columns": header[1..].to_vec(),
            "rows": json_rows,
        }),
    })
}

fn markdown(table: &TableData, header: &[String], body: &[Vec<String>]) -> String {
    let columns = header.len();
    let mut widths = vec![3usize; columns];
    for line in std::iter::once(header).chain(body.iter().map(Vec::as_slice)) {
        for (i, cell) in line.iter().enumerate() {
            widths[i] = widths[i].max(cell.chars().count());
        }
    }
    let pad = |text: &str, width: usize| {
        let fill = width - text.chars().count();
        format!("{text}{}", " ".repeat(fill))
    };
    let mut out = format!("### {}\n\n", table.title);
    if let Some(description) = &table.description {
        out.push_str(description.trim());
        out.push_str("\n\n");
    }
    let write_line = |out: &mut String, line: &[String]| {
        out.push('|');
        for (i, cell) in line.iter().enumerate() {
            out.push(' ');
            out.push_str(&pad(cell, widths[i]));
            out.push_str(" |");
        }
        out.push('\n');
    };
    write_line(&mut out, header);
    // Columns of numbers (`12 / 40.0`, `+3.1`, `0.020 ± 0.002`) align right, text left.
    let numeric: Vec<bool> = (0..columns)
        .map(|i| {
            i > 0
                && body.iter().all(|line| {
                    line[i]
                        .chars()
                        .next()
                        .is_some_and(|c| c.is_ascii_digit() || "+-−—".contains(c))
                })
        })
        .collect();
    out.push('|');
    for (i, width) in widths.iter().enumerate() {
        if numeric[i] {
            out.push_str(&format!(" {}: |", "-".repeat(width - 1)));
        } else {
            out.push_str(&format!(" {} |", "-".repeat(*width)));
        }
    }
    out.push('\n');
    for line in body {
        write_line(&mut out, line);
    }
    out
}

fn csv(header: &[String], body: &[Vec<String>]) -> String {
    let quote = |text: &str| {
        if text.contains([',', '"', '\n']) {
            format!("\"{}\"", text.replace('"', "\"\""))
        } else {
            text.to_string()
        }
    };
    let mut out = String::new();
    for line in std::iter::once(header).chain(body.iter().map(Vec::as_slice)) {
        let cells: Vec<String> = line.iter().map(|c| quote(c)).collect();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

fn latex_escape(text: &str) -> String {
    let mut out = String::new();
    for c in text.chars() {
        match c {
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out.push_str("\\textasciitilde{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            '\\' => out.push_str("\\textbackslash{}"),
            'Δ' => out.push_str("$\\Delta$"),
            '—' => out.push_str("---"),
            '→' => out.push_str("$\\rightarrow$"),
            '±' => out.push_str("$\\pm$"),
            _ => out.push(c),
        }
    }
    out
}

fn latex(table: &TableData, header: &[String], body: &[Vec<String>]) -> String {
    let mut out = String::new();
    out.push_str("% Generated by gra-repro; requires \\usepackage{booktabs}.\n");
    out.push_str("\\begin{table}[t]\n\\centering\n");
    out.push_str(&format!("\\caption{{{}}}\n", latex_escape(&table.title)));
    out.push_str(&format!(
        "\\begin{{tabular}}{{l{}}}\n",
        "c".repeat(header.len() - 1)
    ));
    out.push_str("\\toprule\n");
    let line = |cells: &[String]| {
        cells
            .iter()
            .map(|c| latex_escape(c))
            .collect::<Vec<_>>()
            .join(" & ")
            + " \\\\\n"
    };
    out.push_str(&line(header));
    out.push_str("\\midrule\n");
    for row in body {
        out.push_str(&line(row));
    }
    out.push_str("\\bottomrule\n\\end{tabular}\n\\end{table}\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn table() -> TableData {
        TableData {
            title: "Main results".into(),
            description: None,
            column_labels: vec!["cube_pad".into(), "cup_coaster".into()],
            column_templates: Vec::new(),
            rows: vec![
                RowData {
                    label: "Real-only".into(),
                    cells: vec![
                        json!({"succ": 12, "rate": 40.0}),
                        json!({"succ": 9, "rate": 30.0}),
                    ],
                },
                RowData {
                    label: "GRA".into(),
                    cells: vec![
                        json!({"succ": 21, "rate": 70.0}),
                        json!({"succ": 18, "rate": 60.0}),
                    ],
                },
            ],
            format: TableFormat {
                value: Some("{succ} / {rate:.1}".into()),
                mean: true,
                field: None,
                decimals: None,
                delta_vs: Some("Real-only".into()),
            },
        }
    }

    #[test]
    fn markdown_has_cells_mean_and_delta() {
        let rendered = render(&table()).unwrap();
        let expected = "\
### Main results

|           | cube_pad  | cup_coaster | Mean | Δ vs Real-only |
| --------- | --------: | ----------: | ---: | -------------: |
| Real-only | 12 / 40.0 | 9 / 30.0    | 35.0 | —              |
| GRA       | 21 / 70.0 | 18 / 60.0   | 65.0 | +30.0          |
";
        assert_eq!(rendered.markdown, expected);
        assert_eq!(rendered.json["rows"][1]["delta"], json!(30.0));
    }

    #[test]
    fn csv_and_latex_escape_what_they_must() {
        let mut t = table();
        t.rows[1].label = "GRA, 25 demos".into();
        let rendered = render(&t).unwrap();
        assert!(
            rendered
                .csv
                .contains("\n\"GRA, 25 demos\",21 / 70.0,18 / 60.0,65.0,+30.0\n"),
            "{}",
            rendered.csv
        );
        assert!(rendered.latex.contains("\\toprule"));
        assert!(
            rendered
                .latex
                .contains("cube\\_pad & cup\\_coaster & Mean & $\\Delta$ vs Real-only \\\\")
        );
    }

    #[test]
    fn columns_have_their_own_templates_and_null_cells_are_missing() {
        let probe = json!({"l1_px_mean": 2.345, "l1_px_std": 0.5, "pos_mm": 9.26});
        let table = TableData {
            title: "Diagnostics".into(),
            description: None,
            column_labels: vec!["L1 (px)".into(), "Pos. (mm)".into()],
            column_templates: vec![
                Some("{l1_px_mean:.2} ± {l1_px_std:.2}".into()),
                Some("{pos_mm:.2}".into()),
            ],
            rows: vec![
                RowData {
                    label: "Pre-trained".into(),
                    cells: vec![probe.clone(), serde_json::Value::Null],
                },
                RowData {
                    label: "GRA".into(),
                    cells: vec![probe.clone(), json!({"pos_mm": null})],
                },
                RowData {
                    label: "Real-only".into(),
                    cells: vec![probe.clone(), probe],
                },
            ],
            format: TableFormat::default(),
        };
        let rendered = render(&table).unwrap();
        let text: Vec<_> = (0..3)
            .map(|r| rendered.json["rows"][r]["text"].clone())
            .collect();
        assert_eq!(text[0], json!(["2.35 ± 0.50", "—"]));
        assert_eq!(text[1], json!(["2.35 ± 0.50", "—"]));
        assert_eq!(text[2], json!(["2.35 ± 0.50", "9.26"]));
        assert!(
            rendered
                .latex
                .contains("Pre-trained & 2.35 $\\pm$ 0.50 & --- \\\\"),
            "{}",
            rendered.latex
        );
        assert!(
            rendered
                .markdown
                .contains("| Pre-trained | 2.35 ± 0.50 | —         |"),
            "{}",
            rendered.markdown
        );
    }

    #[test]
    fn a_missing_field_is_an_error() {
        let mut t = table();
        t.rows[0].cells[0] = json!({"succ": 1});
        assert!(render(&t).unwrap_err().contains("no field `rate`"));
    }
}

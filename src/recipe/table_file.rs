//! A table file resolved: every row × column instantiated as a resolved recipe with the row's
//! `set`, the column's parameter value and the command line's overrides (in that order of
//! precedence, the command line last).

use super::compose::read_file;
use super::diagnostic::Diagnostic;
use super::model::{CellFormat, TableFile};
use super::overrides::Override;
use super::recipe_file::{LoadOptions, RecipeSpec, load_recipe};
use super::sources::{FileId, Sources, Span};
use super::suggestion::did_you_mean;
use super::value::{Item, PathStep, Table, Value, path_steps};
use std::path::{Path, PathBuf};

/// A resolved table.
#[derive(Clone, Debug)]
pub struct TableSpec {
    pub file: FileId,
    pub path: PathBuf,
    pub title: String,
    pub description: Option<String>,
    /// The scale profile the cells were resolved at.
    pub scale: String,
    /// The recipe parameter the columns set, `None` for a single-column table.
    pub column_param: Option<String>,
    pub column_labels: Vec<String>,
    /// Per column, its own cell template (`[[column]]` tables); empty otherwise.
    pub column_templates: Vec<Option<String>>,
    pub format: CellFormat,
    pub rows: Vec<RowSpec>,
    /// The op that combines each cell's replicates, when the table has `replicates`.
    pub reduce: Option<String>,
    /// The bar chart of the table, if it has one.
    pub figure: Option<crate::report::table::TableFigure>,
}

/// A row: its label and one cell per column.
#[derive(Clone, Debug)]
pub struct RowSpec {
    pub label: String,
    pub label_span: Span,
    /// The row's own reference row for the delta.
    pub delta_vs: Option<String>,
    pub cells: Vec<CellSpec>,
}

/// A cell: the recipe instances built for it and the node output that fills it.
#[derive(Clone, Debug)]
pub struct CellSpec {
    /// One instance per combination of the table's replicate values (one, unassigned, in a
    /// table without replicates); never empty.
    pub replicates: Vec<Replicate>,
    pub node: String,
    pub output: String,
    /// Where the cell reference was written (the table's or the row's `cell`).
    pub span: Span,
    /// The row lists this column in `absent`: no node fills it, it is written as missing.
    pub absent: bool,
}

impl CellSpec {
    /// The first replicate (the only one in a table without replicates).
    pub fn first(&self) -> &Replicate {
        &self.replicates[0]
    }
}

/// One instance of a cell's recipe: the replicate parameters' values, the recipe and the
/// overrides it was instantiated with (row, column, replicate, command line).
#[derive(Clone, Debug)]
pub struct Replicate {
    /// Parameter → value, e.g. `{"train_seed": 1}`; empty without replicates.
    pub assignment: serde_json::Map<String, serde_json::Value>,
    pub recipe: RecipeSpec,
    pub overrides: Vec<Override>,
}

/// Whether a file is a table (it has `[[row]]`) rather than a recipe.
pub fn is_table_file(path: &Path) -> bool {
    super::compose::read_recipe_text(path)
        .map(|text| text.lines().any(|l| l.trim_start().starts_with("[[row]]")))
        .unwrap_or(false)
}

/// Loads a table file and instantiates its cells.
pub fn load_table(
    sources: &mut Sources,
    path: &Path,
    scale: Option<&str>,
    cli_overrides: &[Override],
) -> Result<TableSpec, Diagnostic> {
    let (table, file) = read_file(sources, path, None)?;
    let whole = Item {
        value: Value::Table(table.clone()),
        span: Span {
            file,
            start: 0,
            end: 0,
        },
    };
    let json = whole
        .to_json()
        .map_err(|e| Diagnostic::at(sources, e.span, e.message))?;
    let typed: TableFile = serde_path_to_error::deserialize(json)
        .map_err(|error| serde_error(sources, &whole, &error))?;
    let scale = scale
        .map(str::to_string)
        .or(typed.scale.clone())
        .unwrap_or_else(|| super::project::DEFAULT_SCALE.to_string());

    if typed.columns.len() > 1 {
        let entry = table.get("columns").expect("columns exist");
        return Err(Diagnostic::at(
            sources,
            entry.item.span,
            "`columns` may set one parameter only",
        )
        .with_hint("make the other parameter a row's `set`, or split the table"));
    }
    if !typed.column.is_empty() {
        if let Some(entry) = table.get("columns") {
            return Err(Diagnostic::at(
                sources,
                entry.item.span,
                "a table has either `columns` (values of one parameter) or `[[column]]`s, not both",
            )
            .with_hint("make the parameter a row's `set`"));
        }
        for field in ["column_labels"] {
            if let Some(entry) = table.get(field) {
                return Err(Diagnostic::at(
                    sources,
                    entry.item.span,
                    "with `[[column]]`s each column has its own `label`",
                ));
            }
        }
        if typed.format.mean || typed.format.delta_vs.is_some() {
            let entry = table.get("format").expect("format was read");
            return Err(Diagnostic::at(
                sources,
                entry.item.span,
                "`mean` and `delta_vs` average over columns of one measurement; `[[column]]`s measure different things",
            ));
        }
    }
    let column_entries: Vec<&Item> = match table.get("column").map(|e| &e.item.value) {
        Some(Value::Array(items)) => items.iter().collect(),
        _ => Vec::new(),
    };
    let columns_entry = table.get("columns");
    let (column_param, column_items): (Option<String>, Vec<Item>) =
        match columns_entry.map(|e| &e.item.value) {
            Some(Value::Table(columns)) if !columns.entries.is_empty() => {
                let (param, entry) = columns.entries.iter().next().expect("one column");
                let Value::Array(items) = &entry.item.value else {
                    return Err(Diagnostic::at(
                        sources,
                        entry.item.span,
                        "a column parameter takes an array of values",
                    ));
                };
                (Some(param.clone()), items.clone())
            }
            _ => (None, Vec::new()),
        };
    let column_count = column_items.len().max(typed.column.len()).max(1);
    let column_labels = match &typed.column_labels {
        _ if !typed.column.is_empty() => {
            let labels: Vec<String> = typed.column.iter().map(|c| c.label.clone()).collect();
            for (i, label) in labels.iter().enumerate() {
                if labels[..i].contains(label) {
                    return Err(Diagnostic::at(
                        sources,
                        field_span(column_entries[i], "label"),
                        format!("two columns are labelled `{label}`"),
                    ));
                }
            }
            labels
        }
        Some(labels) if labels.len() != column_count => {
            let entry = table.get("column_labels").expect("present");
            return Err(Diagnostic::at(
                sources,
                entry.item.span,
                format!("{} column labels for {column_count} columns", labels.len()),
            ));
        }
        Some(labels) => labels.clone(),
        None if column_items.is_empty() => vec!["value".to_string()],
        None => column_items.iter().map(item_label).collect(),
    };

    let replicates = replicate_combinations(sources, path, &table, &typed, &scale, cli_overrides)?;
    let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let rows_entry = table.get("row").expect("serde checked `row`");
    let Value::Array(row_items) = &rows_entry.item.value else {
        unreachable!("serde checked that `row` is an array")
    };
    let table_cell = table
        .get("cell")
        .expect("serde checked `cell`")
        .item
        .clone();
    let mut rows: Vec<RowSpec> = Vec::new();
    for (row_index, row_item) in row_items.iter().enumerate() {
        let row_file = &typed.row[row_index];
        let Value::Table(row_table) = &row_item.value else {
            unreachable!("serde checked rows")
        };
        let label_span = row_table.get("label").expect("label").item.span;
        if let Some(previous) = rows.iter().find(|r| r.label == row_file.label) {
            return Err(Diagnostic::at(
                sources,
                label_span,
                format!("two rows are labelled `{}`", row_file.label),
            )
            .with_note(sources, previous.label_span, "the first one is here"));
        }
        let recipe_span = row_table.get("recipe").expect("recipe").item.span;
        let cell_item = row_table
            .get("cell")
            .map(|e| e.item.clone())
            .unwrap_or_else(|| table_cell.clone());
        let mut column_cells = Vec::new();
        for column in 0..column_count {
            // A `[[column]]`'s own `cell` wins over the row's and the table's.
            let own = column_entries
                .get(column)
                .and_then(|entry| entry.value.as_table())
                .and_then(|t| t.get("cell"))
                .map(|e| e.item.clone());
            let item = own.unwrap_or_else(|| cell_item.clone());
            let (node, output) = split_cell(sources, &item)?;
            column_cells.push((item, node, output));
        }
        let absent_entry = row_table.get("absent");
        for (i, label) in row_file.absent.iter().enumerate() {
            if !typed.column.iter().any(|c| &c.label == label) {
                let span = match absent_entry.map(|e| &e.item.value) {
                    Some(Value::Array(items)) => items[i].span,
                    _ => label_span,
                };
                return Err(Diagnostic::at(
                    sources,
                    span,
                    format!("`absent` names `{label}`, which is no `[[column]]`'s label"),
                )
                .with_optional_hint(did_you_mean(
                    label,
                    typed.column.iter().map(|c| c.label.as_str()),
                )));
            }
        }
        let mut row_overrides = Vec::new();
        if let Some(set) = row_table.get("set")
            && let Value::Table(set_table) = &set.item.value
        {
            flatten_overrides(set_table, &mut Vec::new(), &mut row_overrides);
        }
        let mut cells = Vec::new();
        for column in 0..column_count {
            let mut overrides = row_overrides.clone();
            if let (Some(param), Some(item)) = (&column_param, column_items.get(column)) {
                overrides.push(Override {
                    path: param.split('.').map(str::to_string).collect(),
                    path_span: item.span,
                    item: item.clone(),
                });
            }
            let mut instances = Vec::new();
            for combination in &replicates {
                let mut overrides = overrides.clone();
                let mut assignment = serde_json::Map::new();
                for (param, item) in combination {
                    overrides.push(Override {
                        path: param.split('.').map(str::to_string).collect(),
                        path_span: item.span,
                        item: item.clone(),
                    });
                    let value = item
                        .to_json()
                        .map_err(|e| Diagnostic::at(sources, e.span, e.message))?;
                    assignment.insert(param.clone(), value);
                }
                overrides.extend(cli_overrides.iter().cloned());
                let options = LoadOptions {
                    scale: Some(scale.clone()),
                    overrides: overrides.clone(),
                };
                let recipe = load_recipe(
                    sources,
                    &base_dir.join(&row_file.recipe),
                    Some(recipe_span),
                    &options,
                )?;
                instances.push(Replicate {
                    assignment,
                    recipe,
                    overrides,
                });
            }
            let recipe = &instances[0].recipe;
            let (cell_item, node, output) = &column_cells[column];
            let absent = row_file.absent.contains(&column_labels[column]);
            if !absent && !recipe.nodes.contains_key(node) {
                let mut diagnostic = Diagnostic::at(
                    sources,
                    cell_item.span,
                    format!(
                        "the cell node `{node}` is not a node of `{}`",
                        row_file.recipe
                    ),
                )
                .with_optional_hint(did_you_mean(node, recipe.nodes.keys().map(String::as_str)));
                if !typed.column.is_empty() {
                    diagnostic = diagnostic.with_note(
                        sources,
                        label_span,
                        format!(
                            "if row `{}` has nothing to show in `{}`, list it in the row's `absent = [\"{}\"]`",
                            row_file.label, column_labels[column], column_labels[column]
                        ),
                    );
                }
                return Err(diagnostic);
            }
            cells.push(CellSpec {
                replicates: instances,
                node: node.clone(),
                output: output.clone(),
                span: cell_item.span,
                absent,
            });
        }
        rows.push(RowSpec {
            label: row_file.label.clone(),
            label_span,
            delta_vs: row_file.delta_vs.clone(),
            cells,
        });
    }
    if let Some(reference) = &typed.format.delta_vs
        && !rows.iter().any(|r| &r.label == reference)
    {
        let span = table
            .get_path(&["format".to_string(), "delta_vs".to_string()])
            .map(|e| e.item.span)
            .expect("present");
        return Err(unknown_row(sources, span, reference, &rows));
    }
    for (row_index, row) in rows.iter().enumerate() {
        let Some(reference) = &row.delta_vs else {
            continue;
        };
        if !rows.iter().any(|r| &r.label == reference) {
            let row_table = row_items[row_index].value.as_table();
            let span = row_table
                .and_then(|t| t.get("delta_vs"))
                .map_or(row.label_span, |e| e.item.span);
            return Err(unknown_row(sources, span, reference, &rows));
        }
    }
    Ok(TableSpec {
        file,
        path: path.to_path_buf(),
        title: typed.title,
        description: typed.description,
        scale,
        column_param,
        column_labels,
        column_templates: typed.column.iter().map(|c| c.value.clone()).collect(),
        format: typed.format,
        rows,
        reduce: typed.reduce,
        figure: typed.figure,
    })
}

/// A `delta_vs` (the table's or a row's) that names no row.
fn unknown_row(sources: &Sources, span: Span, reference: &str, rows: &[RowSpec]) -> Diagnostic {
    Diagnostic::at(
        sources,
        span,
        format!("`delta_vs` names `{reference}`, which is no row's label"),
    )
    .with_optional_hint(did_you_mean(
        reference,
        rows.iter().map(|r| r.label.as_str()),
    ))
}

/// Every combination of the table's replicate values, parameters in name order (one empty
/// combination without replicates). A list is written in the table or named in the scale
/// profile as `"${scale.NAME}"` (a `--set scale.NAME=[…]` wins over the profile).
fn replicate_combinations(
    sources: &mut Sources,
    path: &Path,
    table: &Table,
    typed: &TableFile,
    scale: &str,
    cli_overrides: &[Override],
) -> Result<Vec<Vec<(String, Item)>>, Diagnostic> {
    let Some(entry) = table.get("replicates") else {
        return Ok(vec![Vec::new()]);
    };
    let Some(replicates) = entry.item.value.as_table() else {
        return Err(Diagnostic::at(
            sources,
            entry.item.span,
            "`replicates` maps parameters to lists of values",
        )
        .with_hint("write for example `replicates = { train_seed = [0, 1, 2] }`"));
    };
    if typed.reduce.is_none() {
        return Err(Diagnostic::at(
            sources,
            entry.key_span,
            "`replicates` needs a `reduce` op that combines them into the cell",
        )
        .with_hint("add `reduce = \"reduce.success\"` (pools `eval.trials` into a success cell)"));
    }
    let mut scale_table: Option<Table> = None;
    let mut combinations: Vec<Vec<(String, Item)>> = vec![Vec::new()];
    for (param, entry) in &replicates.entries {
        let values: Vec<Item> = match &entry.item.value {
            Value::Array(items) => items.clone(),
            Value::String(text) => {
                let Some(name) = text
                    .strip_prefix("${scale.")
                    .and_then(|rest| rest.strip_suffix('}'))
                else {
                    return Err(Diagnostic::at(
                        sources,
                        entry.item.span,
                        format!("replicates of `{param}`: a list, or `\"${{scale.NAME}}\"`"),
                    ));
                };
                let from_cli = cli_overrides
                    .iter()
                    .find(|o| o.path.len() == 2 && o.path[0] == "scale" && o.path[1] == name)
                    .map(|o| o.item.clone());
                let item = match from_cli {
                    Some(item) => item,
                    None => {
                        if scale_table.is_none() {
                            scale_table =
                                super::recipe_file::load_scale(sources, path, Some(scale))?;
                        }
                        let found = scale_table.as_ref().and_then(|t| t.get(name));
                        let Some(found) = found else {
                            return Err(Diagnostic::at(
                                sources,
                                entry.item.span,
                                format!("the scale profile `{scale}` has no value `{name}`"),
                            )
                            .with_optional_hint(
                                scale_table
                                    .as_ref()
                                    .and_then(|t| did_you_mean(name, t.keys())),
                            ));
                        };
                        found.item.clone()
                    }
                };
                match item.value {
                    Value::Array(items) => items,
                    _ => {
                        return Err(Diagnostic::at(
                            sources,
                            item.span,
                            format!("`scale.{name}` must be a list of values of `{param}`"),
                        ));
                    }
                }
            }
            _ => {
                return Err(Diagnostic::at(
                    sources,
                    entry.item.span,
                    format!("replicates of `{param}`: a list, or `\"${{scale.NAME}}\"`"),
                ));
            }
        };
        if values.is_empty() {
            return Err(Diagnostic::at(
                sources,
                entry.item.span,
                format!("replicates of `{param}`: the list is empty"),
            ));
        }
        combinations = combinations
            .into_iter()
            .flat_map(|prefix| {
                values.iter().map(move |value| {
                    let mut next = prefix.clone();
                    next.push((param.clone(), value.clone()));
                    next
                })
            })
            .collect();
    }
    Ok(combinations)
}

/// The span of `field` in a table item, or the item's.
fn field_span(item: &Item, field: &str) -> Span {
    item.value
        .as_table()
        .and_then(|t| t.get(field))
        .map_or(item.span, |e| e.item.span)
}

fn item_label(item: &Item) -> String {
    match &item.value {
        Value::String(s) => s.clone(),
        Value::Integer(i) => i.to_string(),
        Value::Float(x) => x.to_string(),
        Value::Boolean(b) => b.to_string(),
        other => other.type_name().to_string(),
    }
}

fn split_cell(sources: &Sources, item: &Item) -> Result<(String, String), Diagnostic> {
    match &item.value {
        Value::String(text) => match text.split_once('.') {
            Some((node, output)) if !node.is_empty() && !output.is_empty() => {
                Ok((node.to_string(), output.to_string()))
            }
            _ => Err(Diagnostic::at(
                sources,
                item.span,
                format!("`cell` must name `node.output`, not `{text}`"),
            )
            .with_hint("write for example `cell = \"eval.success\"`")),
        },
        _ => Err(Diagnostic::at(
            sources,
            item.span,
            "`cell` must be a string",
        )),
    }
}

/// `set = { n_real = 100, node.stage2.anchor_weight = 0 }` → one override per leaf.
fn flatten_overrides(table: &Table, prefix: &mut Vec<String>, out: &mut Vec<Override>) {
    for (key, entry) in &table.entries {
        prefix.push(key.clone());
        match &entry.item.value {
            Value::Table(inner) => flatten_overrides(inner, prefix, out),
            _ => out.push(Override {
                path: prefix.clone(),
                path_span: entry.key_span,
                item: entry.item.clone(),
            }),
        }
        prefix.pop();
    }
}

/// Places a serde error (wrong type, unknown or missing field) at its span, with a
/// suggestion for unknown fields.
pub fn serde_error(
    sources: &Sources,
    root: &Item,
    error: &serde_path_to_error::Error<serde_json::Error>,
) -> Diagnostic {
    let steps = path_steps(error.path());
    let message = error.inner().to_string();
    if let Some((field, expected)) = parse_unknown_field(&message) {
        let mut parent = steps.clone();
        let last = parent.pop();
        let span = key_span(root, &parent, &field)
            .or_else(|| last.map(|_| root.span_at(&steps)))
            .unwrap_or(root.span);
        return Diagnostic::at(sources, span, format!("unknown field `{field}`"))
            .with_optional_hint(
                did_you_mean(&field, expected.iter().map(String::as_str)).or_else(|| {
                    (!expected.is_empty()).then(|| {
                        format!(
                            "the fields here are {}",
                            expected
                                .iter()
                                .map(|e| format!("`{e}`"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    })
                }),
            );
    }
    let span = root.span_at(&steps);
    let place = if steps.is_empty() {
        String::new()
    } else {
        format!(" at `{}`", display_steps(&steps))
    };
    let message = message
        .split(" at line ")
        .next()
        .unwrap_or(&message)
        .to_string();
    Diagnostic::at(sources, span, format!("{message}{place}"))
}

fn key_span(root: &Item, parent: &[PathStep], field: &str) -> Option<Span> {
    let mut item = root;
    for step in parent {
        item = match (&item.value, step) {
            (Value::Table(t), PathStep::Key(k)) => &t.get(k)?.item,
            (Value::Array(a), PathStep::Index(i)) => a.get(*i)?,
            _ => return None,
        };
    }
    match &item.value {
        Value::Table(t) => t.get(field).map(|e| e.key_span),
        _ => None,
    }
}

pub fn display_steps(steps: &[PathStep]) -> String {
    let mut out = String::new();
    for step in steps {
        match step {
            PathStep::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            PathStep::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// Reads serde's "unknown field `x`, expected one of `a`, `b`" (or "expected `a`").
pub fn parse_unknown_field(message: &str) -> Option<(String, Vec<String>)> {
    let rest = message.strip_prefix("unknown field `")?;
    let (field, rest) = rest.split_once('`')?;
    let expected = rest
        .split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, s)| s.to_string())
        .collect();
    Some((field.to_string(), expected))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_serde_unknown_field_messages() {
        let (field, expected) =
            parse_unknown_field("unknown field `titel`, expected one of `title`, `cell`").unwrap();
        assert_eq!(field, "titel");
        assert_eq!(expected, vec!["title", "cell"]);
    }
}

//! `diff A B`: what two recipes (or two tables) really differ in after resolution — the
//! parameters (`path: old → new`), the nodes whose ids change and why, the nodes they share,
//! and, for recipes, which cells of the project's tables would move if B replaced A; for two
//! points of tables (`TABLE:ROW/COLUMN`), which cells the project's tables read from A's
//! nodes that B's change.

use super::graph::Graph;
use super::json_diff::{Change, changes};
use super::registry::Registry;
use super::target::{Target, TargetKind, TargetOptions, load_target};
use crate::recipe::project::{find_project_root, project_tables};
use crate::recipe::{Diagnostic, Sources};
use std::collections::BTreeMap;
use std::path::Path;

/// A node present in both, with a different id.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ChangedNode {
    pub name: String,
    pub op: String,
    pub reasons: Vec<String>,
}

/// A table cell whose node would change.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MovedCell {
    pub table: String,
    pub row: String,
    pub column: String,
}

/// The semantic difference of two targets.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TargetDiff {
    pub params: Vec<Change>,
    pub changed: Vec<ChangedNode>,
    pub shared: Vec<String>,
    pub only_in_a: Vec<String>,
    pub only_in_b: Vec<String>,
    pub cells: Vec<MovedCell>,
}

/// Names of a target's nodes → graph index (a table's nodes by label).
fn named_nodes(target: &Target) -> BTreeMap<String, usize> {
    match &target.kind {
        TargetKind::Recipe { nodes, .. } => nodes.clone(),
        TargetKind::Table { .. } => target
            .graph
            .nodes
            .iter()
            .enumerate()
            .flat_map(|(i, n)| n.labels.iter().map(move |l| (strip_table(l), i)))
            .collect(),
    }
}

fn strip_table(label: &str) -> String {
    label
        .split_once(" › ")
        .map_or(label, |(_, rest)| rest)
        .to_string()
}

/// A table's shape as JSON, for comparing two tables.
fn table_shape(target: &Target) -> serde_json::Value {
    match &target.kind {
        TargetKind::Recipe { .. } => serde_json::Value::Null,
        TargetKind::Table { spec, .. } => serde_json::json!({
            "title": spec.title,
            "scale": spec.scale,
            "rows": spec.rows.iter().map(|r| r.label.clone()).collect::<Vec<_>>(),
            "columns": spec.column_labels,
            "format": spec.format,
        }),
    }
}

/// Compares two loaded targets.
pub fn diff_targets(
    registry: &Registry,
    a: &Target,
    b: &Target,
    options: &TargetOptions,
) -> Result<TargetDiff, Box<(Diagnostic, Sources)>> {
    let mut diff = diff_nodes(a, b);
    if let (TargetKind::Recipe { .. }, TargetKind::Recipe { .. }) = (&a.kind, &b.kind) {
        diff.cells = moved_cells(registry, &a.path, &b.path, options)?;
    }
    Ok(diff)
}

/// Compares two points of tables ([`super::target::load_point`]): their parameters and
/// nodes, and the cells of the project's tables that point `a` computes (the same node) and
/// point `b` computes differently.
pub fn diff_points(
    registry: &Registry,
    a: &Target,
    b: &Target,
    options: &TargetOptions,
) -> TargetDiff {
    let mut diff = diff_nodes(a, b);
    let nodes_a = named_nodes(a);
    // The ids, in A, of the nodes B changes.
    let changed: std::collections::BTreeSet<_> = diff
        .changed
        .iter()
        .map(|node| a.graph.nodes[nodes_a[&node.name]].id)
        .collect();
    for table in tables_near(&a.path) {
        let Ok(target) = load_target(registry, &table, options) else {
            continue;
        };
        let TargetKind::Table { spec, cells, .. } = &target.kind else {
            continue;
        };
        for (r, row) in cells.iter().enumerate() {
            for (c, cell) in row.iter().enumerate() {
                let Some((index, _)) = cell else { continue };
                if cell_recipe_node(&target, spec, *index).is_some_and(|id| changed.contains(&id)) {
                    diff.cells.push(MovedCell {
                        table: crate::recipe::sources::display_path(&table),
                        row: spec.rows[r].label.clone(),
                        column: spec.column_labels[c].clone(),
                    });
                }
            }
        }
    }
    diff
}

/// The id of the recipe node that fills a table's cell (node `index`): the node itself, or,
/// in a table with replicates, its reduce node's first replicate, which is what one recipe
/// built with that replicate's overrides makes.
fn cell_recipe_node(
    target: &Target,
    spec: &crate::recipe::table_file::TableSpec,
    index: usize,
) -> Option<crate::store::Digest> {
    let node = &target.graph.nodes[index];
    match &spec.reduce {
        Some(_) => node
            .inputs
            .get("r0")
            .map(|(i, _)| target.graph.nodes[*i].id),
        None => Some(node.id),
    }
}

/// The `tables/*.toml` of the project `near` lies in, sorted.
fn tables_near(near: &Path) -> Vec<std::path::PathBuf> {
    find_project_root(near).map_or_else(Vec::new, |root| project_tables(&root))
}

/// The parameters and nodes two targets differ in (no cells).
fn diff_nodes(a: &Target, b: &Target) -> TargetDiff {
    let mut diff = TargetDiff {
        params: changes(&resolved_params(a), &resolved_params(b)),
        ..TargetDiff::default()
    };
    let nodes_a = named_nodes(a);
    let nodes_b = named_nodes(b);
    for (name, &ia) in &nodes_a {
        match nodes_b.get(name) {
            None => diff.only_in_a.push(name.clone()),
            Some(&ib) => {
                let (na, nb) = (&a.graph.nodes[ia], &b.graph.nodes[ib]);
                if na.id == nb.id {
                    diff.shared.push(name.clone());
                } else {
                    diff.changed.push(ChangedNode {
                        name: name.clone(),
                        op: nb.op.to_string(),
                        reasons: node_reasons(&a.graph, ia, &b.graph, ib),
                    });
                }
            }
        }
    }
    diff.only_in_b = nodes_b
        .keys()
        .filter(|n| !nodes_a.contains_key(*n))
        .cloned()
        .collect();
    diff
}

/// The recipe's resolved parameters (with the scale) as JSON; tables by their shape.
fn resolved_params(target: &Target) -> serde_json::Value {
    match &target.kind {
        TargetKind::Recipe { params, .. } => params.clone(),
        TargetKind::Table { .. } => table_shape(target),
    }
}

fn node_reasons(a: &Graph, ia: usize, b: &Graph, ib: usize) -> Vec<String> {
    let (na, nb) = (&a.nodes[ia], &b.nodes[ib]);
    let mut reasons = Vec::new();
    if na.op != nb.op {
        reasons.push(format!("op `{}` → `{}`", na.op, nb.op));
        return reasons;
    }
    for change in changes(&na.params, &nb.params) {
        reasons.push(format!("param {change}"));
    }
    for (input, (pa, oa)) in &na.inputs {
        match nb.inputs.get(input) {
            None => reasons.push(format!("input `{input}` removed")),
            Some((pb, ob)) => {
                if a.nodes[*pa].id != b.nodes[*pb].id || oa != ob {
                    reasons.push(format!(
                        "input `{input}` changes (from `{}`)",
                        strip_table(b.nodes[*pb].label())
                    ));
                }
            }
        }
    }
    for input in nb.inputs.keys() {
        if !na.inputs.contains_key(input) {
            reasons.push(format!("input `{input}` added"));
        }
    }
    reasons
}

/// Cells of the project's tables whose rows use recipe `a` and would move under `b`.
fn moved_cells(
    registry: &Registry,
    a: &Path,
    b: &Path,
    options: &TargetOptions,
) -> Result<Vec<MovedCell>, Box<(Diagnostic, Sources)>> {
    let a_canonical = std::fs::canonicalize(a).ok();
    let mut moved = Vec::new();
    for table in tables_near(a) {
        let Ok(target) = load_target(registry, &table, options) else {
            continue;
        };
        let TargetKind::Table { spec, cells, .. } = &target.kind else {
            continue;
        };
        for (r, row) in spec.rows.iter().enumerate() {
            let recipe_path = &row.cells[0].first().recipe.path;
            if std::fs::canonicalize(recipe_path).ok() != a_canonical {
                continue;
            }
            for (c, cell) in row.cells.iter().enumerate() {
                // The overrides carry spans into the table's texts.
                let mut sources = target.sources.clone();
                let swapped = crate::recipe::recipe_file::load_recipe(
                    &mut sources,
                    b,
                    None,
                    &crate::recipe::recipe_file::LoadOptions {
                        scale: Some(spec.scale.clone()),
                        overrides: cell.first().overrides.clone(),
                    },
                );
                let Ok(swapped) = swapped else { continue };
                let mut builder = super::graph::GraphBuilder::new(registry, &sources);
                let Ok(nodes) = builder.add_recipe(&swapped, "swap") else {
                    continue;
                };
                let Some((old_index, _)) = &cells[r][c] else {
                    continue;
                };
                let new_id = nodes.get(&cell.node).map(|&i| builder.graph.nodes[i].id);
                if new_id != cell_recipe_node(&target, spec, *old_index) {
                    moved.push(MovedCell {
                        table: crate::recipe::sources::display_path(&table),
                        row: row.label.clone(),
                        column: spec.column_labels[c].clone(),
                    });
                }
            }
        }
    }
    Ok(moved)
}

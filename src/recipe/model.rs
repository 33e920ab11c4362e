//! The typed shape of table files (validated with serde, `deny_unknown_fields`) and the
//! documented shape of recipe files, from which `schemas/*.json` are generated.
//!
//! Recipe files are checked by hand in [`super::recipe_file`] because their node fields depend
//! on the op; the engine adds each op's parameter schema to the recipe schema.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A table file: rows (one recipe each) × columns (values of one recipe parameter).
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TableFile {
    /// The table's caption.
    pub title: String,
    /// A longer description, shown under the title.
    #[serde(default)]
    pub description: Option<String>,
    /// The scale profile (a file in `recipes/scales/`) used when `--scale` is not given.
    #[serde(default)]
    pub scale: Option<String>,
    /// One recipe parameter and its values, one column each: `columns = { task = ["cube_pad"] }`.
    /// Leave empty for a table with a single column.
    #[serde(default)]
    pub columns: BTreeMap<String, Vec<serde_json::Value>>,
    /// Column headings, one per value; the values themselves by default.
    #[serde(default)]
    pub column_labels: Option<Vec<String>>,
    /// Columns of different measurements of the same rows (instead of `columns`): each has
    /// its label, and may name its own cell node and template.
    #[serde(default)]
    pub column: Vec<ColumnFile>,
    /// The node output that fills a cell, as `node.output`; a JSON object of named numbers
    /// (with `replicates`, the output each replicate gives `reduce`, e.g. `eval.trials`).
    pub cell: String,
    /// Recipe parameters each cell is built for several values of, e.g. training seeds:
    /// `replicates = { train_seed = [0, 1, 2] }`, or a list of the scale profile,
    /// `{ train_seed = "${scale.train_seeds}" }`. Every combination (parameters in name order)
    /// is one instance of the cell's recipe; `reduce` combines their `cell` outputs into the
    /// cell. Identical nodes of different instances still run once.
    #[serde(default)]
    pub replicates: BTreeMap<String, serde_json::Value>,
    /// The op that combines a cell's replicates (its inputs `r0`, `r1`, … in replicate order)
    /// into the cell, e.g. `reduce.success`; required with `replicates`.
    #[serde(default)]
    pub reduce: Option<String>,
    /// How cells, means and deltas are written.
    #[serde(default)]
    pub format: CellFormat,
    /// Also draw the table as a bar chart (the `report.table` node then writes `png` and
    /// `svg`): one group per column, one bar per row, whiskers from `ci_low` to `ci_high`.
    #[serde(default)]
    pub figure: Option<crate::report::table::TableFigure>,
    /// The rows, in order.
    pub row: Vec<RowFile>,
}

/// One row: a label, a recipe and the parameters it sets.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RowFile {
    /// The row's label, also the name `format.delta_vs` refers to.
    pub label: String,
    /// The recipe, relative to the table file.
    pub recipe: String,
    /// Recipe parameters (or `node.NAME.FIELD` fields) this row sets.
    #[serde(default)]
    pub set: BTreeMap<String, serde_json::Value>,
    /// Overrides the table's `cell` for this row.
    #[serde(default)]
    pub cell: Option<String>,
    /// The label of this row's own reference row for the delta column (instead of
    /// `format.delta_vs`), e.g. a 100-demo row against its 25-demo row.
    #[serde(default)]
    pub delta_vs: Option<String>,
    /// Labels of `[[column]]`s this row has no value for (the recipe lacks what they measure,
    /// such as an action head); written as the format's missing value, "—".
    #[serde(default)]
    pub absent: Vec<String>,
}

/// One measurement column of a table with `[[column]]`s.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ColumnFile {
    /// The column heading.
    pub label: String,
    /// The node output that fills this column's cells (`node.output`); the row's or the
    /// table's `cell` when absent.
    #[serde(default)]
    pub cell: Option<String>,
    /// The cell template of this column (`"{l1_px_mean:.1} ± {l1_px_std:.1}"`); the table's
    /// `format.value` when absent.
    #[serde(default)]
    pub value: Option<String>,
}

/// Formats of a cell and of the summary columns (the report's own type).
pub type CellFormat = crate::report::table::TableFormat;

/// The documented shape of a recipe file (node fields beyond `op` and `in` are the op's
/// parameters; see the generated schema for each op).
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecipeFile {
    /// Parent recipes, relative to this file, applied in order before this one.
    #[serde(default)]
    pub extends: Vec<String>,
    /// What the recipe computes.
    #[serde(default)]
    pub description: Option<String>,
    /// Parameters, referenced as `${name}` (the scale profile as `${scale.name}`).
    #[serde(default)]
    pub params: BTreeMap<String, serde_json::Value>,
    /// The nodes, by name.
    #[serde(default)]
    pub node: BTreeMap<String, NodeFile>,
}

/// A node: its op, its inputs (`name = "node.output"`) and the op's parameters.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
pub struct NodeFile {
    /// The op, e.g. `exec` or `train.stage1`.
    pub op: String,
    /// Inputs: input name → `node.output`.
    #[serde(default, rename = "in")]
    pub inputs: BTreeMap<String, String>,
    /// What the node asks of the machine that runs it; never part of its key.
    #[serde(default)]
    pub resources: Option<ResourcesFile>,
    /// The op's parameters.
    #[serde(flatten)]
    pub params: BTreeMap<String, serde_json::Value>,
}

/// A node's `resources` table (read in [`super::resources`]); every field optional, the op's
/// defaults filling the rest.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ResourcesFile {
    /// Cores (Slurm `--cpus-per-task`), 1 to 4096.
    pub cpus: Option<u32>,
    /// Memory in GiB (Slurm `--mem`).
    pub mem_gb: Option<f64>,
    /// GPUs (Slurm `--gres=gpu:N`), 0 to 64.
    pub gpus: Option<u32>,
    /// Wall-time limit as Slurm writes it: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH:MM:SS`.
    pub time: Option<String>,
    /// Run in the coordinating process even under a cluster executor.
    pub local: Option<bool>,
}

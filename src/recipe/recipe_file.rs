//! A recipe file resolved: `extends` applied, the scale profile loaded, overrides applied,
//! references substituted, nodes split into op, inputs and parameters.

use super::compose::{load_with_extends, merge_into, read_file, set_path};
use super::diagnostic::Diagnostic;
use super::interpolate::{resolve_namespace, substitute};
use super::overrides::{Override, Target};
use super::project::{DEFAULT_SCALE, PAPER_VALUES, find_project_root, scale_names, scale_path};
use super::resources::{ResourceRequest, parse_resources};
use super::sources::{FileId, Sources, Span};
use super::suggestion::did_you_mean;
use super::value::{Entry, Item, Table, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The keys a recipe file may have at its top level (`extends` is consumed by composition).
pub const RECIPE_KEYS: [&str; 4] = ["extends", "description", "params", "node"];

/// How to load a recipe.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// The scale profile; `None` uses [`DEFAULT_SCALE`].
    pub scale: Option<String>,
    /// Applied in order, later ones win.
    pub overrides: Vec<Override>,
}

/// A resolved recipe.
#[derive(Clone, Debug)]
pub struct RecipeSpec {
    pub file: FileId,
    pub path: PathBuf,
    pub description: Option<String>,
    /// The parameter namespace after overrides and substitution, with the scale under `scale`.
    pub params: Table,
    pub nodes: BTreeMap<String, NodeSpec>,
}

/// A node of a recipe.
#[derive(Clone, Debug)]
pub struct NodeSpec {
    pub name: String,
    pub name_span: Span,
    pub op: String,
    pub op_span: Span,
    pub inputs: BTreeMap<String, InputRef>,
    /// The op's parameters, references substituted.
    pub fields: Table,
    /// What the node asks of the machine that runs it (`resources = { … }`); never in a key.
    pub resources: ResourceRequest,
}

/// An input: which node's which output, and where it was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputRef {
    pub node: String,
    pub output: String,
    pub span: Span,
}

/// Loads and resolves the recipe at `path`.
pub fn load_recipe(
    sources: &mut Sources,
    path: &Path,
    referenced_at: Option<Span>,
    options: &LoadOptions,
) -> Result<RecipeSpec, Diagnostic> {
    let (mut table, file) = load_with_extends(sources, path, referenced_at)?;
    check_top_level_keys(sources, &table)?;
    let description = match table.get("description") {
        Some(entry) => Some(expect_string(sources, &entry.item, "description")?.to_string()),
        None => None,
    };
    let mut params = take_table(sources, &mut table, "params")?;
    let mut nodes_table = take_table(sources, &mut table, "node")?;
    let mut scale = load_scale(sources, path, options.scale.as_deref())?;

    for o in &options.overrides {
        match o.target() {
            Target::Param => override_param(sources, &mut params, o)?,
            Target::Scale => override_scale(sources, scale.as_mut(), o)?,
            Target::Node => override_node_field(sources, &mut nodes_table, o)?,
        }
    }

    let mut namespace = params;
    if let Some(scale) = scale {
        let start = Span {
            file,
            start: 0,
            end: 0,
        };
        namespace.entries.insert(
            "scale".to_string(),
            Entry {
                key_span: start,
                item: Item {
                    value: Value::Table(scale),
                    span: start,
                },
            },
        );
    }
    let namespace = resolve_namespace(sources, &namespace)?;

    let mut nodes = BTreeMap::new();
    for (name, entry) in &nodes_table.entries {
        let node = resolve_node(sources, &namespace, name, entry)?;
        nodes.insert(name.clone(), node);
    }
    check_inputs_defined(sources, &nodes)?;
    Ok(RecipeSpec {
        file,
        path: path.to_path_buf(),
        description,
        params: namespace,
        nodes,
    })
}

/// Every top-level key of a recipe is one of [`RECIPE_KEYS`].
fn check_top_level_keys(sources: &Sources, table: &Table) -> Result<(), Diagnostic> {
    for (key, entry) in &table.entries {
        if !RECIPE_KEYS.contains(&key.as_str()) {
            return Err(Diagnostic::at(
                sources,
                entry.key_span,
                format!("unknown top-level key `{key}` in a recipe"),
            )
            .with_optional_hint(did_you_mean(key, RECIPE_KEYS).or_else(|| {
                Some(
                    "a recipe has `extends`, `description`, `[params]` and `[node.NAME]` tables"
                        .into(),
                )
            })));
        }
    }
    Ok(())
}

/// Applies `--set NAME=…` to an existing parameter (a typo never adds one).
fn override_param(sources: &Sources, params: &mut Table, o: &Override) -> Result<(), Diagnostic> {
    if params.get_path(&o.path).is_none() {
        let hint = did_you_mean(&o.path[0], params.keys());
        return Err(Diagnostic::at(
            sources,
            o.path_span,
            format!("the recipe has no parameter `{}`", o.dotted()),
        )
        .with_optional_hint(hint.or_else(|| {
            Some(format!(
                "parameters of this recipe: {}",
                params.keys().collect::<Vec<_>>().join(", ")
            ))
        })));
    }
    set_path(params, &o.path, o.path_span, o.item.clone());
    Ok(())
}

/// Applies `--set scale.NAME=…` to an existing value of the loaded scale profile.
fn override_scale(
    sources: &Sources,
    scale: Option<&mut Table>,
    o: &Override,
) -> Result<(), Diagnostic> {
    let Some(scale_table) = scale else {
        return Err(Diagnostic::at(
            sources,
            o.path_span,
            "no scale profile is loaded to override",
        ));
    };
    if scale_table.get_path(&o.path[1..]).is_none() {
        let hint = o
            .path
            .get(1)
            .and_then(|p| did_you_mean(p, scale_table.keys()));
        return Err(Diagnostic::at(
            sources,
            o.path_span,
            format!("the scale profile has no value `{}`", o.dotted()),
        )
        .with_optional_hint(hint));
    }
    set_path(scale_table, &o.path[1..], o.path_span, o.item.clone());
    Ok(())
}

/// Applies `--set node.NAME.FIELD=…` to a field of an existing node.
fn override_node_field(
    sources: &Sources,
    nodes_table: &mut Table,
    o: &Override,
) -> Result<(), Diagnostic> {
    let name = o.path.get(1).cloned().unwrap_or_default();
    if o.path.len() < 3 || nodes_table.get(&name).is_none() {
        let hint = did_you_mean(&name, nodes_table.keys());
        return Err(Diagnostic::at(
            sources,
            o.path_span,
            format!("`{}` names no field of a node of this recipe", o.dotted()),
        )
        .with_optional_hint(hint.map(|h| format!("{h} (write `node.NAME.FIELD=value`)"))));
    }
    if !set_path(nodes_table, &o.path[1..], o.path_span, o.item.clone()) {
        return Err(Diagnostic::at(
            sources,
            o.path_span,
            format!("`{}` goes through a value that is not a table", o.dotted()),
        ));
    }
    Ok(())
}

/// Every node's inputs come from nodes of the recipe.
fn check_inputs_defined(
    sources: &Sources,
    nodes: &BTreeMap<String, NodeSpec>,
) -> Result<(), Diagnostic> {
    for node in nodes.values() {
        for input in node.inputs.values() {
            if !nodes.contains_key(&input.node) {
                return Err(Diagnostic::at(
                    sources,
                    input.span,
                    format!(
                        "node `{}` takes an input from `{}`, which this recipe does not define",
                        node.name, input.node
                    ),
                )
                .with_optional_hint(did_you_mean(&input.node, nodes.keys().map(String::as_str))));
            }
        }
    }
    Ok(())
}

/// Loads the scale profile, or `None` when the recipe is outside a project with scales.
pub(crate) fn load_scale(
    sources: &mut Sources,
    recipe_path: &Path,
    requested: Option<&str>,
) -> Result<Option<Table>, Diagnostic> {
    let Some(root) = find_project_root(recipe_path) else {
        return match requested {
            Some(name) => Err(Diagnostic::new(format!(
                "scale `{name}` was requested, but no `recipes/scales/` folder lies above `{}`",
                super::sources::display_path(recipe_path)
            ))),
            None => Ok(None),
        };
    };
    let name = requested.unwrap_or(DEFAULT_SCALE);
    let path = scale_path(&root, name);
    if !path.is_file() {
        let names = scale_names(&root);
        return Err(
            Diagnostic::new(format!("unknown scale `{name}`")).with_optional_hint(
                did_you_mean(name, names.iter().map(String::as_str))
                    .or_else(|| Some(format!("the scales of this project: {}", names.join(", ")))),
            ),
        );
    }
    let (table, file) = read_file(sources, &path, None)?;
    let mut table = resolve_scale(sources, &root, table)?;
    let span = Span {
        file,
        start: 0,
        end: 0,
    };
    let mut named = Table::default();
    named.entries.insert(
        "name".to_string(),
        Entry {
            key_span: span,
            item: Item {
                value: Value::String(name.to_string()),
                span,
            },
        },
    );
    merge_into(&mut named, std::mem::take(&mut table));
    Ok(Some(named))
}

/// The scale's values with its `${paper.NAME}` references resolved from the project's
/// [`PAPER_VALUES`] (a scale without references is returned as it is).
fn resolve_scale(sources: &mut Sources, root: &Path, scale: Table) -> Result<Table, Diagnostic> {
    let paper_path = root.join(PAPER_VALUES);
    if !paper_path.is_file() {
        return resolve_namespace(sources, &scale);
    }
    let (mut paper_file, _) = read_file(sources, &paper_path, None)?;
    let mut params = take_table(sources, &mut paper_file, "params")?;
    let mut namespace = Table::default();
    if let Some(paper) = params.entries.remove("paper") {
        namespace.entries.insert("paper".to_string(), paper);
    }
    merge_into(&mut namespace, scale);
    let mut resolved = resolve_namespace(sources, &namespace)?;
    resolved.entries.remove("paper");
    Ok(resolved)
}

fn resolve_node(
    sources: &Sources,
    namespace: &Table,
    name: &str,
    entry: &Entry,
) -> Result<NodeSpec, Diagnostic> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
    {
        return Err(Diagnostic::at(
            sources,
            entry.key_span,
            format!("`{name}` is not a valid node name"),
        )
        .with_hint("node names use lowercase letters, digits and `_`"));
    }
    let table = expect_table(sources, &entry.item, &format!("node.{name}"))?;
    let Some(op_entry) = table.get("op") else {
        return Err(Diagnostic::at(
            sources,
            entry.key_span,
            format!("node `{name}` has no `op`"),
        )
        .with_hint("add `op = \"NAME\"`; `gra-repro ops` lists the ops"));
    };
    let op_item = substitute(sources, namespace, &op_entry.item)?;
    let op = expect_string(sources, &op_item, "op")?.to_string();
    let mut inputs = BTreeMap::new();
    if let Some(in_entry) = table.get("in") {
        let in_table = expect_table(sources, &in_entry.item, "in")?;
        for (input, reference) in &in_table.entries {
            if let Some(problem) = super::names::name_problem(input) {
                return Err(Diagnostic::at(
                    sources,
                    reference.key_span,
                    format!("the input name `{input}` {problem}: an input name is one file name"),
                )
                .with_hint(
                    "an exec node reads input NAME at `inputs/NAME` of its work folder; name \
                     it like a file, e.g. `in = { frames = \"generate.frames\" }`",
                ));
            }
            let item = substitute(sources, namespace, &reference.item)?;
            let text = expect_string(sources, &item, &format!("in.{input}"))?;
            let Some((node, output)) = text.split_once('.') else {
                return Err(Diagnostic::at(
                    sources,
                    item.span,
                    format!("input `{input}` must name `node.output`, not `{text}`"),
                )
                .with_hint("write for example `in = { frames = \"generate.frames\" }`"));
            };
            inputs.insert(
                input.clone(),
                InputRef {
                    node: node.to_string(),
                    output: output.to_string(),
                    span: item.span,
                },
            );
        }
    }
    let resources = match table.get("resources") {
        Some(entry) => {
            parse_resources(sources, &substitute(sources, namespace, &entry.item)?, name)?
        }
        None => ResourceRequest::default(),
    };
    let mut fields = Table::default();
    for (key, field) in &table.entries {
        if key == "op" || key == "in" || key == "resources" {
            continue;
        }
        fields.entries.insert(
            key.clone(),
            Entry {
                key_span: field.key_span,
                item: substitute(sources, namespace, &field.item)?,
            },
        );
    }
    Ok(NodeSpec {
        name: name.to_string(),
        name_span: entry.key_span,
        op,
        op_span: op_item.span,
        inputs,
        fields,
        resources,
    })
}

/// Moves the table under `key` out of `table` (an empty one if absent).
fn take_table(sources: &Sources, table: &mut Table, key: &str) -> Result<Table, Diagnostic> {
    match table.entries.remove(key) {
        None => Ok(Table::default()),
        Some(Entry {
            item:
                Item {
                    value: Value::Table(inner),
                    ..
                },
            ..
        }) => Ok(inner),
        Some(entry) => Err(expect_table(sources, &entry.item, key)
            .expect_err("a value that is not a table is refused")),
    }
}

pub(crate) fn expect_table<'a>(
    sources: &Sources,
    item: &'a Item,
    what: &str,
) -> Result<&'a Table, Diagnostic> {
    match &item.value {
        Value::Table(table) => Ok(table),
        other => Err(Diagnostic::at(
            sources,
            item.span,
            format!("`{what}` must be a table, not {}", other.type_name()),
        )),
    }
}

pub(crate) fn expect_string<'a>(
    sources: &Sources,
    item: &'a Item,
    what: &str,
) -> Result<&'a str, Diagnostic> {
    match &item.value {
        Value::String(s) => Ok(s),
        other => Err(Diagnostic::at(
            sources,
            item.span,
            format!("`{what}` must be a string, not {}", other.type_name()),
        )),
    }
}

//! The replicates of a table's cells: every combination of the values its `replicates` lists,
//! written in the table or named in the scale profile (`"${scale.NAME}"`).

use crate::recipe::diagnostic::Diagnostic;
use crate::recipe::model::TableFile;
use crate::recipe::overrides::Override;
use crate::recipe::recipe_file::load_scale;
use crate::recipe::sources::Sources;
use crate::recipe::suggestion::did_you_mean;
use crate::recipe::value::{Entry, Item, Table, Value};
use std::path::Path;

/// Every combination of the table's replicate values, parameters in name order (one empty
/// combination without replicates). A list is written in the table or named in the scale
/// profile as `"${scale.NAME}"` (a `--set scale.NAME=[…]` wins over the profile).
pub(super) fn replicate_combinations(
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
    let mut scale_lists = ScaleLists {
        path,
        scale,
        cli_overrides,
        profile: None,
    };
    let mut combinations: Vec<Vec<(String, Item)>> = vec![Vec::new()];
    for (param, entry) in &replicates.entries {
        let values: Vec<Item> = match &entry.item.value {
            Value::Array(items) => items.clone(),
            value => {
                let name = match value {
                    Value::String(text) => text
                        .strip_prefix("${scale.")
                        .and_then(|rest| rest.strip_suffix('}')),
                    _ => None,
                };
                let Some(name) = name else {
                    return Err(Diagnostic::at(
                        sources,
                        entry.item.span,
                        format!("replicates of `{param}`: a list, or `\"${{scale.NAME}}\"`"),
                    ));
                };
                scale_lists.list(sources, param, entry, name)?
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

/// The lists a replicate may name as `"${scale.NAME}"`: the command line's
/// `--set scale.NAME=[…]`, else the scale profile's (read when first needed).
struct ScaleLists<'a> {
    /// The table file, whose project holds the scale profiles.
    path: &'a Path,
    scale: &'a str,
    cli_overrides: &'a [Override],
    profile: Option<Table>,
}

impl ScaleLists<'_> {
    /// The values of the list `scale.NAME` that the replicates of `param` (written at
    /// `entry`) name.
    fn list(
        &mut self,
        sources: &mut Sources,
        param: &str,
        entry: &Entry,
        name: &str,
    ) -> Result<Vec<Item>, Diagnostic> {
        let from_cli = self
            .cli_overrides
            .iter()
            .find(|o| o.path.len() == 2 && o.path[0] == "scale" && o.path[1] == name)
            .map(|o| o.item.clone());
        let item = match from_cli {
            Some(item) => item,
            None => {
                if self.profile.is_none() {
                    self.profile = load_scale(sources, self.path, Some(self.scale))?;
                }
                let found = self.profile.as_ref().and_then(|t| t.get(name));
                let Some(found) = found else {
                    return Err(Diagnostic::at(
                        sources,
                        entry.item.span,
                        format!("the scale profile `{}` has no value `{name}`", self.scale),
                    )
                    .with_optional_hint(
                        self.profile
                            .as_ref()
                            .and_then(|t| did_you_mean(name, t.keys())),
                    ));
                };
                found.item.clone()
            }
        };
        match item.value {
            Value::Array(items) => Ok(items),
            _ => Err(Diagnostic::at(
                sources,
                item.span,
                format!("`scale.{name}` must be a list of values of `{param}`"),
            )),
        }
    }
}

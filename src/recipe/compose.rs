//! Loading a file with its `extends` chain, and merging tables.
//!
//! `extends = ["../base.toml", …]` lists parents, paths relative to the extending file. Parents
//! apply in order, then the file itself: tables merge key by key, recursively; any other value
//! (arrays included) replaces the inherited one. So an ablation states only what it changes.

use super::diagnostic::Diagnostic;
use super::parse::parse_table;
use super::sources::{Sources, Span};
use super::suggestion::did_you_mean;
use super::value::{Entry, Item, Table, Value};
use std::path::{Path, PathBuf};

/// The largest recipe or table file read (far above any real one; a device or a runaway file
/// is refused before it is read).
pub const MAX_RECIPE_BYTES: u64 = 16 << 20;

/// The text of a recipe or table file: a regular file (symbolic links followed) of at most
/// [`MAX_RECIPE_BYTES`], in UTF-8 (an error names the line and column of the first bad byte).
pub fn read_recipe_text(path: &Path) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind};
    let metadata = std::fs::metadata(path)?;
    if !metadata.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "it is not a regular file (a recipe is a TOML file)",
        ));
    }
    if metadata.len() > MAX_RECIPE_BYTES {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!(
                "it is {} bytes; a recipe is at most {MAX_RECIPE_BYTES}",
                metadata.len()
            ),
        ));
    }
    let bytes = std::fs::read(path)?;
    String::from_utf8(bytes).map_err(|error| {
        let good = &error.as_bytes()[..error.utf8_error().valid_up_to()];
        let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
        let column = good.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
        Error::new(
            ErrorKind::InvalidData,
            format!(
                "line {line}, column {column}: the byte there is not UTF-8 (save the file as UTF-8)"
            ),
        )
    })
}

/// Reads and parses a file; a missing file is an error at `referenced_at` when given.
pub fn read_file(
    sources: &mut Sources,
    path: &Path,
    referenced_at: Option<Span>,
) -> Result<(Table, super::FileId), Diagnostic> {
    let text = match read_recipe_text(path) {
        Ok(text) => text,
        Err(error) => {
            let shown = super::sources::display_path(path);
            let message = format!("cannot read `{shown}`: {error}");
            let diagnostic = match referenced_at {
                Some(span) => Diagnostic::at(sources, span, message),
                None => Diagnostic::new(message),
            };
            return Err(diagnostic.with_optional_hint(missing_file_hint(path)));
        }
    };
    let file = sources.add_file(path, text);
    Ok((parse_table(sources, file)?, file))
}

/// "did you mean" among the files next to a missing one.
pub fn missing_file_hint(path: &Path) -> Option<String> {
    let dir = path.parent()?;
    let name = path.file_name()?.to_str()?;
    let siblings: Vec<String> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    did_you_mean(name, siblings.iter().map(String::as_str))
}

/// A file with its `extends` applied: the merged table (without `extends`) and the file id.
pub fn load_with_extends(
    sources: &mut Sources,
    path: &Path,
    referenced_at: Option<Span>,
) -> Result<(Table, super::FileId), Diagnostic> {
    let mut stack = Vec::new();
    load_inner(sources, path, referenced_at, &mut stack)
}

fn load_inner(
    sources: &mut Sources,
    path: &Path,
    referenced_at: Option<Span>,
    stack: &mut Vec<PathBuf>,
) -> Result<(Table, super::FileId), Diagnostic> {
    let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canonical) {
        let span = referenced_at.expect("a file on the stack was referenced by another");
        return Err(Diagnostic::at(
            sources,
            span,
            "`extends` forms a cycle: this file is already being extended",
        )
        .with_hint("remove one of the `extends` entries of the cycle"));
    }
    let (mut table, file) = read_file(sources, path, referenced_at)?;
    let parents = match table.entries.remove("extends") {
        None => Vec::new(),
        Some(entry) => extends_list(sources, &entry)?,
    };
    let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    stack.push(canonical);
    let mut merged = Table::default();
    for (parent, span) in parents {
        let (parent_table, _) = load_inner(sources, &base_dir.join(&parent), Some(span), stack)?;
        merge_into(&mut merged, parent_table);
    }
    stack.pop();
    merge_into(&mut merged, table);
    Ok((merged, file))
}

fn extends_list(sources: &Sources, entry: &Entry) -> Result<Vec<(String, Span)>, Diagnostic> {
    let not_paths = || {
        Diagnostic::at(
            sources,
            entry.item.span,
            "`extends` must be a path or an array of paths",
        )
        .with_hint("write `extends = [\"../base.toml\"]`")
    };
    match &entry.item.value {
        Value::String(s) => Ok(vec![(s.clone(), entry.item.span)]),
        Value::Array(items) => items
            .iter()
            .map(|item| match &item.value {
                Value::String(s) => Ok((s.clone(), item.span)),
                _ => Err(not_paths()),
            })
            .collect(),
        _ => Err(not_paths()),
    }
}

/// Merges `overlay` into `base`: tables recursively, other values replaced.
pub fn merge_into(base: &mut Table, overlay: Table) {
    for (key, entry) in overlay.entries {
        match base.entries.get_mut(&key) {
            Some(existing) => merge_entry(existing, entry),
            None => {
                base.entries.insert(key, entry);
            }
        }
    }
}

fn merge_entry(existing: &mut Entry, overlay: Entry) {
    match (&mut existing.item.value, overlay.item.value) {
        (Value::Table(base), Value::Table(top)) => merge_into(base, top),
        (_, value) => {
            existing.key_span = overlay.key_span;
            existing.item = Item {
                value,
                span: overlay.item.span,
            };
        }
    }
}

/// Sets `item` at a dotted path, creating intermediate tables. Returns false when a
/// non-table value sits on the way.
pub fn set_path(table: &mut Table, path: &[String], key_span: Span, item: Item) -> bool {
    let Some((first, rest)) = path.split_first() else {
        return false;
    };
    if rest.is_empty() {
        table
            .entries
            .insert(first.clone(), Entry { key_span, item });
        return true;
    }
    let entry = table.entries.entry(first.clone()).or_insert_with(|| Entry {
        key_span,
        item: Item {
            value: Value::Table(Table::default()),
            span: key_span,
        },
    });
    match &mut entry.item.value {
        Value::Table(inner) => set_path(inner, rest, key_span, item),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn child_values_override_and_tables_merge() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("base.toml"),
            "[params]\na = 1\nb = 2\n[node.x]\nop = \"exec\"\nsteps = 10\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("child.toml"),
            "extends = [\"base.toml\"]\n[params]\nb = 3\n[node.x]\nsteps = 20\n",
        )
        .unwrap();
        let mut sources = Sources::new();
        let (table, _) =
            load_with_extends(&mut sources, &dir.path().join("child.toml"), None).unwrap();
        let get = |path: &[&str]| {
            let path: Vec<String> = path.iter().map(|s| s.to_string()).collect();
            table.get_path(&path).unwrap().item.value.clone()
        };
        assert_eq!(get(&["params", "a"]), Value::Integer(1));
        assert_eq!(get(&["params", "b"]), Value::Integer(3));
        assert_eq!(get(&["node", "x", "steps"]), Value::Integer(20));
        assert_eq!(get(&["node", "x", "op"]), Value::String("exec".into()));
    }

    #[test]
    fn extends_cycles_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.toml"), "extends = \"b.toml\"\n").unwrap();
        std::fs::write(dir.path().join("b.toml"), "extends = \"a.toml\"\n").unwrap();
        let mut sources = Sources::new();
        let error = load_with_extends(&mut sources, &dir.path().join("a.toml"), None).unwrap_err();
        assert!(error.message.contains("cycle"), "{error}");
    }
}

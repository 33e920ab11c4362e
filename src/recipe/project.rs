//! Where a recipe's project lives: the nearest ancestor folder holding `recipes/scales/`, and
//! the scale profiles in it.

use std::path::{Path, PathBuf};

/// The default scale profile when neither `--scale` nor the table names one.
pub const DEFAULT_SCALE: &str = "mini";

/// The nearest ancestor of `start` (a file or folder) that contains `recipes/scales/`.
pub fn find_project_root(start: &Path) -> Option<PathBuf> {
    let absolute = std::path::absolute(start).ok()?;
    let mut dir = if absolute.is_dir() {
        absolute
    } else {
        absolute.parent()?.to_path_buf()
    };
    loop {
        if dir.join("recipes").join("scales").is_dir() {
            return Some(dir);
        }
        if !dir.pop() {
            return None;
        }
    }
}

/// The table files of a project root (`tables/*.toml`), sorted.
pub fn project_tables(root: &Path) -> Vec<PathBuf> {
    let mut tables: Vec<_> = std::fs::read_dir(root.join("tables"))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    tables.sort();
    tables
}

/// The project file whose `[params.paper]` table holds the paper's stated values: a scale
/// profile may give a value as `${paper.NAME}` (the scale is read before any recipe, so it
/// cites this file, not the recipe's own `paper` table).
pub const PAPER_VALUES: &str = "recipes/paper.toml";

/// The file of scale profile `name` under a project root.
pub fn scale_path(root: &Path, name: &str) -> PathBuf {
    root.join("recipes")
        .join("scales")
        .join(format!("{name}.toml"))
}

/// The names of the scale profiles of a project, sorted.
pub fn scale_names(root: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(root.join("recipes").join("scales"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            name.strip_suffix(".toml").map(str::to_string)
        })
        .collect();
    names.sort();
    names
}

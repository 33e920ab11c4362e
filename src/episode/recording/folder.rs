//! The recordings of a folder, by the rule every reader of episodes uses (`data.real_dataset`,
//! `episode check`, `episode info`): a rosbag2 folder is one recording; any other folder holds
//! its `*.mcap` files and rosbag2 folders, sorted by name. A folder that holds none but whose
//! subfolders do (per-episode folders without `metadata.yaml`) is told so, with the fix.

use super::rosbag2_folder::is_rosbag2_folder;
use std::path::{Path, PathBuf};

/// Whether `path` is a recording of a folder: an `*.mcap` entry or a rosbag2 folder.
pub fn is_recording(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "mcap") || is_rosbag2_folder(path)
}

/// The entries of `dir`, sorted by path.
fn sorted(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    Ok(paths)
}

/// The recordings of `dir`: `[dir]` for a rosbag2 folder, else its recordings sorted by
/// name (possibly none).
pub fn recordings(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    if is_rosbag2_folder(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    Ok(sorted(dir)?
        .into_iter()
        .filter(|p| is_recording(p))
        .collect())
}

/// Recordings below `dir`'s subfolders (not `dir`'s own), at most `depth` levels down, sorted.
pub fn nested_recordings(dir: &Path, depth: usize) -> Vec<PathBuf> {
    let mut found = Vec::new();
    if depth == 0 {
        return found;
    }
    for sub in sorted(dir).unwrap_or_default() {
        if !sub.is_dir() || is_rosbag2_folder(&sub) {
            continue;
        }
        let inner = recordings(&sub).unwrap_or_default();
        if inner.is_empty() {
            found.extend(nested_recordings(&sub, depth - 1));
        } else {
            found.extend(inner);
        }
    }
    found
}

/// The fix for a folder whose recordings sit one level too deep.
pub const NESTED_HINT: &str = "give the folder that holds them (its own entries must be the \
     `*.mcap` files and rosbag2 folders with `metadata.yaml`), or move each episode's \
     recording up into one folder";

/// What to say about a folder with no recording of its own whose subfolders hold some:
/// "its subfolders hold N recording(s) (…)"; `None` when they hold none.
pub fn nested_note(dir: &Path) -> Option<String> {
    let nested = nested_recordings(dir, 3);
    if nested.is_empty() {
        return None;
    }
    let shown: Vec<String> = nested
        .iter()
        .take(3)
        .map(|p| format!("`{}`", p.strip_prefix(dir).unwrap_or(p).display()))
        .collect();
    let more = if nested.len() > 3 {
        format!(" and {} more", nested.len() - 3)
    } else {
        String::new()
    };
    Some(format!(
        "its subfolders hold {} recording(s) ({}{more})",
        nested.len(),
        shown.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_own_recordings_and_names_nested_ones() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::write(root.join("b.mcap"), b"").unwrap();
        std::fs::write(root.join("a.mcap"), b"").unwrap();
        std::fs::write(root.join("notes.txt"), b"").unwrap();
        std::fs::create_dir(root.join("bag")).unwrap();
        std::fs::write(root.join("bag/metadata.yaml"), b"").unwrap();
        assert_eq!(
            recordings(root).unwrap(),
            vec![root.join("a.mcap"), root.join("b.mcap"), root.join("bag")]
        );
        assert_eq!(
            recordings(&root.join("bag")).unwrap(),
            vec![root.join("bag")]
        );

        let nested = tempfile::tempdir().unwrap();
        for ep in ["ep0", "ep1"] {
            std::fs::create_dir(nested.path().join(ep)).unwrap();
            std::fs::write(nested.path().join(ep).join("x.mcap"), b"").unwrap();
        }
        assert!(recordings(nested.path()).unwrap().is_empty());
        let note = nested_note(nested.path()).unwrap();
        assert_eq!(
            note,
            "its subfolders hold 2 recording(s) (`ep0/x.mcap`, `ep1/x.mcap`)"
        );
        assert_eq!(nested_note(root), None);
    }
}

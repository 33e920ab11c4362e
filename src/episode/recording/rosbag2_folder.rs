//! rosbag2's folder-per-recording layout: `metadata.yaml` beside the storage files
//! (`<name>_0.mcap`, `<name>_1.mcap`, … when `ros2 bag record` splits by size or duration).
//! The folder is one episode; its files are read in the order `metadata.yaml` lists them under
//! `rosbag2_bagfile_information.relative_file_paths`.
//!
//! Only two keys are needed (`storage_identifier`, `relative_file_paths`), so they are read by
//! a small line parser of the block YAML rosbag2 writes (and the flow form `[a, b]`) instead of
//! a YAML dependency; see ARCHITECTURE.md ("Why no YAML crate").
//!
//! **A bag is closed:** every listed file is a plain relative name of a regular file inside the
//! folder (no absolute path, no `..`, no symbolic link, each listed once), so a bag never reads
//! a file its content digest does not cover; a `source` node refuses a folder that lists
//! anything else at plan time ([`outside_reference`]). `metadata.yaml` itself is read only if
//! it is a regular file of at most [`METADATA_MAX_BYTES`].

use crate::episode::error::EpisodeError;
use std::path::{Path, PathBuf};

/// The name of rosbag2's metadata file.
pub const METADATA_FILE: &str = "metadata.yaml";

/// The largest `metadata.yaml` read (rosbag2 writes a few kilobytes per split file).
pub const METADATA_MAX_BYTES: u64 = 16 << 20;

/// Whether `path` is a rosbag2 folder (a folder holding `metadata.yaml`).
pub fn is_rosbag2_folder(path: &Path) -> bool {
    path.is_dir() && path.join(METADATA_FILE).is_file()
}

/// The text of `dir`'s `metadata.yaml`: a regular file (not a link, a pipe or a device) of at
/// most [`METADATA_MAX_BYTES`].
fn metadata_text(dir: &Path) -> Result<String, EpisodeError> {
    let metadata = dir.join(METADATA_FILE);
    let bad = |detail: String| EpisodeError::BadMetadata {
        file: metadata.clone(),
        detail,
    };
    let kind = std::fs::symlink_metadata(&metadata).map_err(|source| EpisodeError::Io {
        file: metadata.clone(),
        source,
    })?;
    if !kind.is_file() {
        return Err(bad(
            "is not a regular file (a link, a pipe or a device): a bag's metadata is a file \
             inside its folder"
                .into(),
        ));
    }
    if kind.len() > METADATA_MAX_BYTES {
        return Err(bad(format!(
            "holds {} bytes; rosbag2 writes a few kilobytes (at most {METADATA_MAX_BYTES} are read)",
            kind.len()
        )));
    }
    std::fs::read_to_string(&metadata).map_err(|source| EpisodeError::Io {
        file: metadata.clone(),
        source,
    })
}

/// Why a name listed in `relative_file_paths` is not a plain relative path inside the folder.
fn name_outside(name: &str) -> Option<&'static str> {
    use std::path::Component;
    let path = Path::new(name);
    if name.is_empty() {
        Some("is empty")
    } else if path.is_absolute() {
        Some("is an absolute path")
    } else if path.components().any(|c| matches!(c, Component::ParentDir)) {
        Some("leaves the folder through `..`")
    } else if name.contains('\0') {
        Some("holds a NUL character")
    } else {
        None
    }
}

/// Refuses a bag folder whose `metadata.yaml` lists a file outside the folder (an absolute
/// path, a `..`, a symbolic link): what a `source` node checks at plan time, since its digest
/// covers only the folder. A folder without `metadata.yaml`, or whose metadata lists no files,
/// refers to nothing and passes.
pub fn outside_reference(dir: &Path) -> Result<(), EpisodeError> {
    if std::fs::symlink_metadata(dir.join(METADATA_FILE)).is_err() {
        return Ok(());
    }
    let text = metadata_text(dir)?;
    for name in list(&text, "relative_file_paths").unwrap_or_default() {
        listed_file(dir, &name)?;
    }
    Ok(())
}

/// The path of the file `name` lists, checked to be a plain regular file inside `dir`.
fn listed_file(dir: &Path, name: &str) -> Result<PathBuf, EpisodeError> {
    let metadata = dir.join(METADATA_FILE);
    if let Some(problem) = name_outside(name) {
        return Err(EpisodeError::BadMetadata {
            file: metadata,
            detail: format!(
                "`relative_file_paths` lists `{name}`, which {problem}: a bag may list only \
                 files inside its own folder"
            ),
        });
    }
    let file = dir.join(name);
    match std::fs::symlink_metadata(&file) {
        Ok(kind) if kind.is_file() => Ok(file),
        Ok(kind) if kind.file_type().is_symlink() => Err(EpisodeError::BadMetadata {
            file: metadata,
            detail: format!(
                "`relative_file_paths` lists `{name}`, which is a symbolic link: a bag may list \
                 only files inside its own folder (copy the file in place of the link)"
            ),
        }),
        Ok(_) => Err(EpisodeError::BadMetadata {
            file: metadata,
            detail: format!(
                "`relative_file_paths` lists `{name}`, which is not a regular file (a folder, a \
                 pipe or a device)"
            ),
        }),
        Err(_) => Err(EpisodeError::Io {
            file: file.clone(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!(
                    "listed in `{METADATA_FILE}` but not in the folder (copy the whole bag \
                     folder)"
                ),
            ),
        }),
    }
}

/// The storage files of the rosbag2 folder `dir`, in recording order.
pub fn rosbag2_files(dir: &Path) -> Result<Vec<PathBuf>, EpisodeError> {
    let metadata = dir.join(METADATA_FILE);
    let text = metadata_text(dir)?;
    let bad = |detail: String| EpisodeError::BadMetadata {
        file: metadata.clone(),
        detail,
    };
    if let Some(storage) = scalar(&text, "storage_identifier")
        && storage != "mcap"
    {
        return Err(bad(format!(
            "`storage_identifier: {storage}`: only MCAP bags are read\n\nhint: convert it with \
             `ros2 bag convert` to storage `mcap`"
        )));
    }
    let names = list(&text, "relative_file_paths").ok_or_else(|| {
        bad("no `relative_file_paths` list (is this a rosbag2 metadata file?)".into())
    })?;
    if names.is_empty() {
        return Err(bad(
            "`relative_file_paths` is empty: the bag holds no file".into()
        ));
    }
    let mut files = Vec::with_capacity(names.len().min(1024));
    let mut seen = std::collections::BTreeSet::new();
    for name in names {
        // `a.mcap` and `./a.mcap` are one file.
        let normal: PathBuf = Path::new(&name)
            .components()
            .filter(|c| !matches!(c, std::path::Component::CurDir))
            .collect();
        if !seen.insert(normal) {
            return Err(bad(format!(
                "`relative_file_paths` lists `{name}` more than once: each split file of a bag \
                 is listed once"
            )));
        }
        files.push(listed_file(dir, &name)?);
    }
    Ok(files)
}

/// Strips one layer of YAML quotes.
fn unquote(value: &str) -> String {
    let value = value.trim();
    for quote in ['"', '\''] {
        if let Some(inner) = value
            .strip_prefix(quote)
            .and_then(|v| v.strip_suffix(quote))
        {
            return inner.to_string();
        }
    }
    value.to_string()
}

/// The line `key: value` (at any indentation) and its value text.
fn key_line<'a>(text: &'a str, key: &str) -> Option<(usize, &'a str, usize)> {
    text.lines().enumerate().find_map(|(index, line)| {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        let rest = trimmed.strip_prefix(key)?.strip_prefix(':')?;
        Some((index, rest.trim(), indent))
    })
}

fn scalar(text: &str, key: &str) -> Option<String> {
    let (_, value, _) = key_line(text, key)?;
    (!value.is_empty()).then(|| unquote(value))
}

/// A list value: `key: [a, b]`, or `key:` followed by `- item` lines.
fn list(text: &str, key: &str) -> Option<Vec<String>> {
    let (index, value, indent) = key_line(text, key)?;
    if let Some(inner) = value.strip_prefix('[').and_then(|v| v.strip_suffix(']')) {
        return Some(
            inner
                .split(',')
                .map(unquote)
                .filter(|item| !item.is_empty())
                .collect(),
        );
    }
    if !value.is_empty() {
        return None;
    }
    let mut items = Vec::new();
    for line in text.lines().skip(index + 1) {
        let trimmed = line.trim_start();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let line_indent = line.len() - trimmed.len();
        // rosbag2 writes the items at the key's indentation or deeper.
        match trimmed.strip_prefix("- ") {
            Some(item) if line_indent >= indent => items.push(unquote(item)),
            _ => break,
        }
    }
    Some(items)
}

#[cfg(test)]
mod tests {
    use super::*;

    const METADATA: &str = "rosbag2_bagfile_information:\n  version: 9\n  \
        storage_identifier: mcap\n  duration:\n    nanoseconds: 2000000000\n  \
        relative_file_paths:\n    - demo_0.mcap\n    - \"demo_1.mcap\"\n  files:\n    - path: \
        demo_0.mcap\n";

    #[test]
    fn the_listed_files_come_in_order_and_a_missing_one_is_named() {
        assert_eq!(
            list(METADATA, "relative_file_paths").unwrap(),
            vec!["demo_0.mcap", "demo_1.mcap"]
        );
        assert_eq!(scalar(METADATA, "storage_identifier").unwrap(), "mcap");
        assert_eq!(
            list(
                "relative_file_paths: [a.mcap, 'b.mcap']",
                "relative_file_paths"
            )
            .unwrap(),
            vec!["a.mcap", "b.mcap"]
        );
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(METADATA_FILE), METADATA).unwrap();
        std::fs::write(dir.path().join("demo_0.mcap"), b"").unwrap();
        assert!(is_rosbag2_folder(dir.path()));
        let error = rosbag2_files(dir.path()).unwrap_err().to_string();
        assert!(error.contains("demo_1.mcap"), "{error}");
        std::fs::write(dir.path().join("demo_1.mcap"), b"").unwrap();
        let files = rosbag2_files(dir.path()).unwrap();
        assert_eq!(files[1], dir.path().join("demo_1.mcap"));
    }

    #[test]
    fn a_sqlite_bag_is_refused_with_the_conversion() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(METADATA_FILE),
            "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n  relative_file_paths:\n  - a.db3\n",
        )
        .unwrap();
        let error = rosbag2_files(dir.path()).unwrap_err().to_string();
        assert!(error.contains("ros2 bag convert"), "{error}");
    }
}

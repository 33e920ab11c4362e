//! The one error of LeRobot dataset I/O: the file (inside the dataset folder), what is wrong
//! with it, and what to do about it.

use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LeRobotError {
    /// The file or folder at fault.
    pub file: PathBuf,
    pub detail: String,
    /// What the user can do about it.
    pub fix: String,
}

impl LeRobotError {
    pub fn new(file: &Path, detail: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            file: file.to_path_buf(),
            detail: detail.into(),
            fix: fix.into(),
        }
    }

    /// The error with `root` (where the dataset was materialized) spelled as `input`, so a
    /// message names `dataset/meta/info.json`, not a scratch folder of the store.
    pub fn within(self, root: &Path, input: &str) -> Self {
        let file = match self.file.strip_prefix(root) {
            Ok(relative) if relative.as_os_str().is_empty() => PathBuf::from(input),
            Ok(relative) => Path::new(input).join(relative),
            Err(_) => self.file.clone(),
        };
        let root_text = root.display().to_string();
        Self {
            file,
            detail: self.detail.replace(&root_text, input),
            fix: self.fix,
        }
    }
}

impl std::fmt::Display for LeRobotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "`{}`: {}\n\nhint: {}",
            self.file.display(),
            self.detail,
            self.fix
        )
    }
}

impl std::error::Error for LeRobotError {}

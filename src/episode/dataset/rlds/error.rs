//! The one error of writing an RLDS dataset: the file or folder (inside the dataset), what is
//! wrong, and what to do about it.

use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RldsError {
    /// The file or folder at fault.
    pub file: PathBuf,
    pub detail: String,
    /// What the user can do about it.
    pub fix: String,
}

impl RldsError {
    pub fn new(file: &Path, detail: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            file: file.to_path_buf(),
            detail: detail.into(),
            fix: fix.into(),
        }
    }

    /// The error with `root` (a scratch folder) spelled as `output`.
    pub fn within(self, root: &Path, output: &str) -> Self {
        let file = match self.file.strip_prefix(root) {
            Ok(relative) if relative.as_os_str().is_empty() => PathBuf::from(output),
            Ok(relative) => Path::new(output).join(relative),
            Err(_) => self.file.clone(),
        };
        Self { file, ..self }
    }

    pub(super) fn io(path: &Path, error: &std::io::Error) -> Self {
        Self::new(
            path,
            format!("cannot be written: {error}"),
            "check the free space and the permissions of the folder",
        )
    }
}

impl std::fmt::Display for RldsError {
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

impl std::error::Error for RldsError {}

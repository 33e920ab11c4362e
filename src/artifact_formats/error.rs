//! The one error of the artifact layouts: which file, and what is wrong with it.

use std::path::{Path, PathBuf};

/// A file or folder of an artifact that cannot be read or written as its layout says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatError {
    pub path: PathBuf,
    pub detail: String,
}

impl FormatError {
    /// An error of `path`; an empty path means the detail names its file itself (it is not
    /// repeated in front).
    pub fn new(path: &Path, detail: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            detail: detail.into(),
        }
    }

    pub fn io(path: &Path, error: &std::io::Error) -> Self {
        Self::new(path, error.to_string())
    }

    /// The error with `root` (where an input was materialized) spelled as the input's name,
    /// so messages say `episodes/episode-0003.mcap`, not a scratch path of the store.
    pub fn within(self, root: &Path, input: &str) -> Self {
        let root_text = root.display().to_string();
        let path = match self.path.strip_prefix(root) {
            _ if self.path.as_os_str().is_empty() => PathBuf::new(),
            Ok(relative) if relative.as_os_str().is_empty() => PathBuf::from(input),
            Ok(relative) => Path::new(input).join(relative),
            Err(_) => self.path.clone(),
        };
        Self {
            path,
            detail: self.detail.replace(&root_text, input),
        }
    }
}

impl std::fmt::Display for FormatError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.path.as_os_str().is_empty() {
            return write!(f, "{}", self.detail);
        }
        write!(f, "`{}`: {}", self.path.display(), self.detail)
    }
}

impl std::error::Error for FormatError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_names_the_input_instead_of_the_scratch_folder() {
        let error = FormatError::new(
            Path::new("/store/scratch/x/episodes/episode-0001.mcap"),
            "`/store/scratch/x/episodes/episode-0001.mcap` is truncated",
        )
        .within(Path::new("/store/scratch/x/episodes"), "episodes");
        assert_eq!(
            error.to_string(),
            "`episodes/episode-0001.mcap`: `episodes/episode-0001.mcap` is truncated"
        );
    }
}

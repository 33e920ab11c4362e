//! Paths as messages show them: without `.` and `dir/..` steps, and relative to the working
//! directory where they lie below it. Nothing here touches the file system or reaches a key.

/// `path` with `.` and `dir/..` steps removed (no file system access: links are not
/// resolved), so messages show `/project/bags`, not `/project/recipes/../bags`.
pub fn lexically_normal(path: &std::path::Path) -> std::path::PathBuf {
    use std::path::Component;
    let mut out = std::path::PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir
                if matches!(out.components().next_back(), Some(Component::Normal(_))) =>
            {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// `path` relative to the working directory when it lies below it, as the user types it;
/// else as it is.
pub fn user_path(path: &std::path::Path) -> std::path::PathBuf {
    std::env::current_dir()
        .ok()
        .and_then(|cwd| {
            path.strip_prefix(cwd)
                .ok()
                .map(std::path::Path::to_path_buf)
        })
        .filter(|relative| !relative.as_os_str().is_empty())
        .unwrap_or_else(|| path.to_path_buf())
}

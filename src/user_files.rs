//! Reading a file the user names (an MCAP log, a mapping, a URDF, a camera file, a points
//! file, a recipe): only a regular file is read, and only up to a bound on its size. A FIFO
//! would block the command forever, a device such as `/dev/zero` would be read until memory
//! runs out, and a socket cannot be read at all; each is refused with a message instead. The
//! file is opened without blocking (opening a FIFO otherwise waits for a writer), checked with
//! `fstat` on the open descriptor (so it cannot be swapped between the check and the read),
//! and read through a limit.

use std::io::{self, Read};
use std::path::Path;

/// What a regular file is not, for messages: `"a FIFO"`, `"a character device"`, …
fn kind_name(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if file_type.is_dir() {
        "a folder"
    } else if file_type.is_fifo() {
        "a FIFO (named pipe)"
    } else if file_type.is_char_device() {
        "a character device"
    } else if file_type.is_block_device() {
        "a block device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// The bytes of the regular file at `path`, refused (`InvalidInput`) if it is anything else
/// or holds more than `max_bytes` (`what` names the file's kind in that message).
pub fn read_regular(path: &Path, what: &str, max_bytes: u64) -> io::Result<Vec<u8>> {
    let (file, len) = open_regular(path, what)?;
    if len > max_bytes {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("holds {len} bytes, more than the {max_bytes} {what} may hold"),
        ));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    // A file that grows while it is read stops at the bound too.
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("grew past the {max_bytes} bytes {what} may hold while it was read"),
        ));
    }
    Ok(bytes)
}

/// Opens `path` for reading if it is a regular file (a FIFO or device is refused before it is
/// read, so a reader never blocks on one), with its length: what a streaming reader starts from.
pub fn open_regular(path: &Path, what: &str) -> io::Result<(std::fs::File, u64)> {
    let file = {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(path)?
    };
    let metadata = file.metadata()?;
    if !metadata.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "is {}: only a regular file is read as {what}",
                kind_name(metadata.file_type())
            ),
        ));
    }
    Ok((file, metadata.len()))
}

/// What went wrong with a file, in words for the user (never a raw "(os error N)").
pub fn io_reason(error: &io::Error) -> String {
    use io::ErrorKind as K;
    match error.kind() {
        K::NotFound => "does not exist".into(),
        K::PermissionDenied => "is not accessible (permission denied)".into(),
        K::AlreadyExists => "already exists".into(),
        K::IsADirectory => "is a folder, not a file".into(),
        K::NotADirectory => "has a part that is a file, not a folder".into(),
        K::DirectoryNotEmpty => "is a folder that is not empty".into(),
        K::StorageFull => "cannot be written: the disk is full".into(),
        K::ReadOnlyFilesystem => "cannot be written: the file system is read-only".into(),
        _ => {
            let text = error.to_string();
            match text.find(" (os error ") {
                Some(at) => text[..at].to_lowercase(),
                None => text,
            }
        }
    }
}

/// [`read_regular`] as UTF-8 text (`InvalidData` if it is not).
pub fn read_regular_text(path: &Path, what: &str, max_bytes: u64) -> io::Result<String> {
    String::from_utf8(read_regular(path, what, max_bytes)?)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "is not UTF-8 text"))
}

/// Refuses a path that is neither a regular file nor a folder (following links), before a
/// reader that walks it opens anything.
pub fn check_file_or_folder(path: &Path) -> io::Result<()> {
    let metadata = std::fs::metadata(path)?;
    if metadata.is_file() || metadata.is_dir() {
        Ok(())
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "is {}: only a regular file or a folder is read",
                kind_name(metadata.file_type())
            ),
        ))
    }
}

/// The 1-based line and column (in characters) of byte `offset` of `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let mut start = offset;
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let before = &text[..start];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

/// Where the value of the TOML key at `keys` (`["topics", "image"]`) is written in `text`,
/// as a line and column; the deepest table on the way when the key is absent, `None` when
/// the text does not parse.
pub fn toml_place(text: &str, keys: &[&str]) -> Option<(usize, usize)> {
    let parsed = toml::de::DeTable::parse(text).ok()?;
    let mut table: &toml::de::DeTable<'_> = parsed.get_ref();
    let mut place = None;
    for key in keys {
        let Some((name, value)) = table.iter().find(|(name, _)| &**name.get_ref() == *key) else {
            break;
        };
        place = Some(line_column(text, name.span().start));
        match value.get_ref() {
            toml::de::DeValue::Table(inner) => table = inner,
            _ => break,
        }
    }
    place
}

/// Bounds for the kinds of file a user names, in bytes: text formats a person writes are
/// small; logs and datasets are as large as the machine allows.
pub const TEXT_FILE_MAX_BYTES: u64 = 64 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifos_devices_and_large_files_are_refused_and_regular_files_read() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("fifo");
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo(3) on a NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        let error = read_regular(&fifo, "a mapping", 10).unwrap_err();
        assert!(error.to_string().contains("FIFO"), "{error}");
        let error = read_regular(Path::new("/dev/zero"), "a mapping", 10).unwrap_err();
        assert!(error.to_string().contains("character device"), "{error}");
        assert!(check_file_or_folder(&fifo).is_err());
        assert!(check_file_or_folder(dir.path()).is_ok());

        let file = dir.path().join("a.txt");
        std::fs::write(&file, "0123456789ab").unwrap();
        let error = read_regular(&file, "a mapping", 10).unwrap_err();
        assert!(error.to_string().contains("more than the 10"), "{error}");
        assert_eq!(
            read_regular_text(&file, "a mapping", 12).unwrap(),
            "0123456789ab"
        );
    }
}

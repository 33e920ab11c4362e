//! A folder of teleop episodes: `episode-NNNN.mcap` (NNNN the 0-based index, 4 digits), each
//! one MCAP file in the episode layout (`docs/formats.md` §1). Readers take every recording
//! sorted by name: `*.mcap` files and rosbag2 folders (`metadata.yaml` + split files, one
//! episode each), so a folder of real recordings with other names works the same way; a
//! rosbag2 folder given as the tree itself is one episode.

use super::FormatError;
use crate::episode::recording::folder;
use crate::episode::{
    Episode, ReadOptions, ReadSetup, WriterOptions, episode_to_mcap_bytes, read_recording,
};
use std::path::{Path, PathBuf};

/// The file name of episode `index`.
pub fn episode_file_name(index: usize) -> String {
    format!("episode-{index:04}.mcap")
}

/// Writes one episode as `dir/episode-NNNN.mcap` (camera topic `third_person`).
pub fn write_episode_file(
    dir: &Path,
    index: usize,
    episode: &Episode,
    options: &WriterOptions,
) -> Result<(), FormatError> {
    let path = dir.join(episode_file_name(index));
    let bytes = episode_to_mcap_bytes(
        episode,
        crate::episode::recording::layout::DEFAULT_CAMERA,
        options,
    )
    .map_err(|e| FormatError::new(&path, e.to_string()))?;
    std::fs::write(&path, bytes).map_err(|e| FormatError::io(&path, &e))
}

/// The recordings of `dir`, sorted by name: its `*.mcap` files and rosbag2 folders, or `dir`
/// itself when it is a rosbag2 folder.
pub fn episode_files(dir: &Path) -> Result<Vec<PathBuf>, FormatError> {
    let files = folder::recordings(dir).map_err(|e| FormatError::io(dir, &e))?;
    if files.is_empty() {
        return Err(FormatError::new(
            dir,
            match folder::nested_note(dir) {
                Some(note) => format!(
                    "holds no episode of its own: {note}\n\nhint: {}",
                    folder::NESTED_HINT
                ),
                None => "holds no episode (no `*.mcap` file, no rosbag2 folder with \
                         `metadata.yaml`)"
                    .to_string(),
            },
        ));
    }
    Ok(files)
}

/// Reads the first `limit` episodes of `dir` (all when `None`), in file-name order, with
/// gra-repro's layout.
pub fn read_episode_tree(
    dir: &Path,
    options: &ReadOptions,
    limit: Option<usize>,
) -> Result<Vec<Episode>, FormatError> {
    read_recordings(dir, options, &ReadSetup::default(), limit)
}

/// Reads the first `limit` recordings of `dir` (all when `None`) as `setup` says. Every
/// recording is read; the error lists the problems of all that fail, each naming its file.
pub fn read_recordings(
    dir: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
    limit: Option<usize>,
) -> Result<Vec<Episode>, FormatError> {
    read_recordings_with(dir, options, setup, limit, &mut |_, _| {})
}

/// [`read_recordings`], calling `on_read(recordings read, its steps)` after each recording.
/// One recording is read at a time, so memory is one reader's bound plus what the episodes
/// keep.
pub fn read_recordings_with(
    dir: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
    limit: Option<usize>,
    on_read: &mut dyn FnMut(usize, usize),
) -> Result<Vec<Episode>, FormatError> {
    let files = episode_files(dir)?;
    if let Some(limit) = limit
        && limit > files.len()
    {
        return Err(FormatError::new(
            dir,
            format!("holds {} episodes but {limit} were asked for", files.len()),
        ));
    }
    let take = limit.unwrap_or(files.len());
    let mut episodes = Vec::with_capacity(take);
    let mut failures = Vec::new();
    for (done, file) in files[..take].iter().enumerate() {
        match read_recording(file, options, setup) {
            Ok((episode, _)) => {
                on_read(done + 1, episode.steps.len());
                episodes.push(episode);
            }
            Err(error) => {
                on_read(done + 1, 0);
                failures.push(error.to_string());
            }
        }
    }
    match failures.len() {
        0 => Ok(episodes),
        1 => Err(FormatError::new(Path::new(""), failures.remove(0))),
        n => Err(FormatError::new(
            dir,
            format!(
                "{n} of {take} recordings have problems:\n\n{}",
                failures.join("\n\n")
            ),
        )),
    }
}

//! The in-memory training dataset shared by the real and synthetic builders, and its compact
//! binary file (docs/formats.md, "Training dataset file"). One sample per row; columns are
//! contiguous arrays:
//!
//! - `pixels`: u8, N × H × W × 3 (RGB, row-major), the frame at the sample's step resized to
//!   the model input resolution;
//! - `episode_index`, `step_index`, `instruction_id`: u32, N each;
//! - `actions`: f32, N × L × 7, normalized action chunks (empty when the dataset has none);
//! - `waypoints`: f32, N × K × 2, future EE positions in normalized image coordinates [0, 1];
//! - `ee_normalized`: f32, N × 2, the current EE position in normalized image coordinates
//!   (the convention of `camera::projection`, as the waypoints);
//! - `proprio`: f32, N × `proprio_dim`, the robot state the policy reads at the sample's step
//!   (see [`super::proprio`]; empty, `proprio_dim` 0, for generated frames, which have none).
//!
//! The file is a fixed 64-byte header, a JSON block (instructions, episode ids, action
//! statistics) and the columns, each starting at a multiple of 64 bytes; everything
//! little-endian; same dataset, same bytes. Loading memory-maps the file: the small columns
//! are decoded, the pixel column is used in place.

use super::action_normalization::ActionStats;
use crate::episode::error::EpisodeError;
use std::path::Path;

/// File magic and version.
pub const DATASET_MAGIC: [u8; 8] = *b"GRADSET\0";
pub const DATASET_VERSION: u32 = 3;
const HEADER_BYTES: usize = 64;
const ALIGN: usize = 64;

/// Where the samples come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// Teleoperation episodes: y^r from recorded EE proprioception.
    Real,
    /// Generated videos: y^s from the geometric path, optional pseudo-actions.
    Synthetic,
}

/// The descriptive part of a dataset (the JSON block of the file).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    pub kind: DatasetKind,
    pub image_width: u32,
    pub image_height: u32,
    /// L; 0 when the dataset has no actions.
    pub chunk_length: usize,
    /// K.
    pub horizon: usize,
    /// Source camera resolution (pixel errors of EE positions are reported in its pixels).
    pub camera_width: u32,
    pub camera_height: u32,
    /// Values per row of the `proprio` column: [`super::proprio::PROPRIO_DIM`], or 0 when the
    /// samples carry no robot state (generated frames).
    #[serde(default)]
    pub proprio_dim: usize,
    /// Indexed by `instruction_id`.
    pub instructions: Vec<String>,
    /// Indexed by `episode_index`.
    pub episode_ids: Vec<String>,
    /// The statistics the actions were normalized with (to un-normalize predictions).
    pub action_stats: Option<ActionStats>,
}

/// The pixel column: owned, or memory-mapped from a dataset file by [`TrainingDataset::load`]
/// (pages are read on first access, so loading costs no pixel I/O). Reads through `Deref`;
/// [`PixelColumn::to_mut`] turns a mapped column into an owned one before changing it.
pub enum PixelColumn {
    Owned(Vec<u8>),
    Mapped {
        map: memmap2::Mmap,
        start: usize,
        len: usize,
    },
}

impl std::ops::Deref for PixelColumn {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            PixelColumn::Owned(v) => v,
            PixelColumn::Mapped { map, start, len } => &map[*start..*start + *len],
        }
    }
}

impl PixelColumn {
    /// The owned bytes, copying a mapped column first.
    pub fn to_mut(&mut self) -> &mut Vec<u8> {
        if let PixelColumn::Mapped { .. } = self {
            *self = PixelColumn::Owned(self.to_vec());
        }
        match self {
            PixelColumn::Owned(v) => v,
            PixelColumn::Mapped { .. } => unreachable!("converted to owned above"),
        }
    }
}

impl Clone for PixelColumn {
    fn clone(&self) -> Self {
        PixelColumn::Owned(self.to_vec())
    }
}

impl PartialEq for PixelColumn {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl std::fmt::Debug for PixelColumn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self {
            PixelColumn::Owned(_) => "owned",
            PixelColumn::Mapped { .. } => "mapped",
        };
        write!(f, "PixelColumn({} bytes, {kind})", self.len())
    }
}

impl From<Vec<u8>> for PixelColumn {
    fn from(v: Vec<u8>) -> Self {
        PixelColumn::Owned(v)
    }
}

/// The columns after the pixels, decoded.
struct OtherColumns {
    episode_index: Vec<u32>,
    step_index: Vec<u32>,
    instruction_id: Vec<u32>,
    actions: Vec<f32>,
    waypoints: Vec<f32>,
    ee_normalized: Vec<f32>,
    proprio: Vec<f32>,
}

/// A training dataset; `RealDataset` and `SynDataset` are this type with their kind.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingDataset {
    pub info: DatasetInfo,
    pub pixels: PixelColumn,
    pub episode_index: Vec<u32>,
    pub step_index: Vec<u32>,
    pub instruction_id: Vec<u32>,
    pub actions: Vec<f32>,
    pub waypoints: Vec<f32>,
    pub ee_normalized: Vec<f32>,
    /// N × `info.proprio_dim` robot states.
    pub proprio: Vec<f32>,
}

pub type RealDataset = TrainingDataset;
pub type SynDataset = TrainingDataset;

impl TrainingDataset {
    /// The id of `instruction` in `info.instructions`, appending it when it is new.
    pub fn instruction_id_of(&mut self, instruction: &str) -> u32 {
        let instructions = &mut self.info.instructions;
        let id = match instructions.iter().position(|t| t == instruction) {
            Some(id) => id,
            None => {
                instructions.push(instruction.to_string());
                instructions.len() - 1
            }
        };
        id as u32
    }

    /// Appends what every row holds, real or synthetic: its episode, step and instruction,
    /// its waypoint targets y_t and the current EE position, both normalized image coordinates
    /// (the other columns are the builder's).
    pub fn push_row(
        &mut self,
        episode: usize,
        step: usize,
        instruction: u32,
        waypoints: &[f64],
        ee_now: [f64; 2],
    ) {
        self.episode_index.push(episode as u32);
        self.step_index.push(step as u32);
        self.instruction_id.push(instruction);
        (self.waypoints).extend(waypoints.iter().map(|&x| x as f32));
        self.ee_normalized
            .extend([ee_now[0] as f32, ee_now[1] as f32]);
    }

    /// Fills the pixel column with one frame per row, resized (area, in parallel) to the
    /// dataset's input size: the dominant cost of building a dataset.
    pub fn set_frames(&mut self, frames: &[&crate::image::RgbImage]) {
        self.pixels = super::frame_resize::resize_frames(
            frames,
            self.info.image_width,
            self.info.image_height,
        )
        .into();
    }

    /// An empty dataset with these dimensions.
    pub fn empty(info: DatasetInfo) -> Self {
        Self {
            info,
            pixels: PixelColumn::Owned(Vec::new()),
            episode_index: Vec::new(),
            step_index: Vec::new(),
            instruction_id: Vec::new(),
            actions: Vec::new(),
            waypoints: Vec::new(),
            ee_normalized: Vec::new(),
            proprio: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.episode_index.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn frame_bytes(&self) -> usize {
        self.info.image_width as usize * self.info.image_height as usize * 3
    }
    /// The H × W × 3 frame of sample `i`.
    pub fn frame(&self, i: usize) -> &[u8] {
        let n = self.frame_bytes();
        &self.pixels[i * n..(i + 1) * n]
    }
    /// The L × 7 normalized chunk of sample `i` (empty without actions).
    pub fn action_chunk(&self, i: usize) -> &[f32] {
        let n = self.info.chunk_length * 7;
        &self.actions[i * n..(i + 1) * n]
    }
    /// The K × 2 waypoints of sample `i`.
    pub fn sample_waypoints(&self, i: usize) -> &[f32] {
        let n = self.info.horizon * 2;
        &self.waypoints[i * n..(i + 1) * n]
    }

    /// The robot state of sample `i` (empty when the dataset has none).
    pub fn sample_proprio(&self, i: usize) -> &[f32] {
        let n = self.info.proprio_dim;
        &self.proprio[i * n..(i + 1) * n]
    }

    /// The samples at `indices` (in that order), as a new dataset with the same info.
    pub fn select(&self, indices: &[usize]) -> Self {
        let mut out = Self::empty(self.info.clone());
        let (f, a, w) = (
            self.frame_bytes(),
            self.info.chunk_length * 7,
            self.info.horizon * 2,
        );
        for &i in indices {
            out.pixels
                .to_mut()
                .extend_from_slice(&self.pixels[i * f..(i + 1) * f]);
            out.episode_index.push(self.episode_index[i]);
            out.step_index.push(self.step_index[i]);
            out.instruction_id.push(self.instruction_id[i]);
            out.actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            out.waypoints
                .extend_from_slice(&self.waypoints[i * w..(i + 1) * w]);
            out.ee_normalized
                .extend_from_slice(&self.ee_normalized[i * 2..(i + 1) * 2]);
            out.proprio.extend_from_slice(self.sample_proprio(i));
        }
        out
    }

    /// Appends another dataset's samples (same dimensions); its episodes and instructions are
    /// renumbered after this one's.
    pub fn append(&mut self, other: &TrainingDataset) -> Result<(), EpisodeError> {
        let same = |a: &DatasetInfo, b: &DatasetInfo| {
            (
                a.kind,
                a.image_width,
                a.image_height,
                a.chunk_length,
                a.horizon,
                a.proprio_dim,
            ) == (
                b.kind,
                b.image_width,
                b.image_height,
                b.chunk_length,
                b.horizon,
                b.proprio_dim,
            )
        };
        if !same(&self.info, &other.info) || self.info.action_stats != other.info.action_stats {
            return Err(EpisodeError::BadParameter {
                name: "dataset",
                detail: "cannot append datasets of different kind, resolution, L, K, robot state or action statistics".into(),
            });
        }
        let episode_offset = self.info.episode_ids.len() as u32;
        self.info
            .episode_ids
            .extend(other.info.episode_ids.iter().cloned());
        let mut instruction_map = Vec::new();
        for text in &other.info.instructions {
            let id = match self.info.instructions.iter().position(|t| t == text) {
                Some(id) => id,
                None => {
                    self.info.instructions.push(text.clone());
                    self.info.instructions.len() - 1
                }
            };
            instruction_map.push(id as u32);
        }
        self.pixels.to_mut().extend_from_slice(&other.pixels);
        self.episode_index
            .extend(other.episode_index.iter().map(|e| e + episode_offset));
        self.step_index.extend_from_slice(&other.step_index);
        self.instruction_id.extend(
            other
                .instruction_id
                .iter()
                .map(|&i| instruction_map[i as usize]),
        );
        self.actions.extend_from_slice(&other.actions);
        self.waypoints.extend_from_slice(&other.waypoints);
        self.ee_normalized.extend_from_slice(&other.ee_normalized);
        self.proprio.extend_from_slice(&other.proprio);
        Ok(())
    }

    /// Checks that the column lengths agree with the dimensions.
    fn validate(&self) -> Result<(), String> {
        let n = self.len();
        let checks = [
            ("pixels", self.pixels.len(), n * self.frame_bytes()),
            ("step_index", self.step_index.len(), n),
            ("instruction_id", self.instruction_id.len(), n),
            (
                "actions",
                self.actions.len(),
                n * self.info.chunk_length * 7,
            ),
            ("waypoints", self.waypoints.len(), n * self.info.horizon * 2),
            ("ee_normalized", self.ee_normalized.len(), n * 2),
            ("proprio", self.proprio.len(), n * self.info.proprio_dim),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(format!("column `{name}` has {got} values, expected {want}"));
            }
        }
        if let Some(&e) = self
            .episode_index
            .iter()
            .find(|&&e| e as usize >= self.info.episode_ids.len())
        {
            return Err(format!("episode index {e} out of range"));
        }
        if let Some(&i) = self
            .instruction_id
            .iter()
            .find(|&&i| i as usize >= self.info.instructions.len())
        {
            return Err(format!("instruction id {i} out of range"));
        }
        Ok(())
    }

    /// The file bytes (format in the module doc): [`Self::write_to`] into memory.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            HEADER_BYTES
                + self.pixels.len()
                + 4 * (self.actions.len() + self.waypoints.len())
                + 4096,
        );
        // Writing into a Vec cannot fail.
        self.write_to(&mut out)
            .expect("writing a dataset into memory cannot fail");
        out
    }

    /// Writes the file bytes (the same as [`Self::to_bytes`]) to `sink`, column by column, so a
    /// large dataset goes to a file without a second copy of it in memory.
    pub fn write_to(&self, sink: &mut impl std::io::Write) -> std::io::Result<()> {
        // Plain data always serializes.
        let json = serde_json::to_vec(&self.info).unwrap_or_default();
        let mut out = Aligned { sink, at: 0 };
        out.put(&DATASET_MAGIC)?;
        for v in [DATASET_VERSION, self.len() as u32, json.len() as u32] {
            out.put(&v.to_le_bytes())?;
        }
        out.pad_to(HEADER_BYTES)?;
        out.put(&json)?;
        out.align()?;
        out.put(&self.pixels)?;
        let mut buffer = Vec::new();
        for column in [&self.episode_index, &self.step_index, &self.instruction_id] {
            out.align()?;
            buffer.clear();
            buffer.extend(column.iter().flat_map(|v| v.to_le_bytes()));
            out.put(&buffer)?;
        }
        for column in [
            &self.actions,
            &self.waypoints,
            &self.ee_normalized,
            &self.proprio,
        ] {
            out.align()?;
            buffer.clear();
            buffer.extend(column.iter().flat_map(|v| v.to_le_bytes()));
            out.put(&buffer)?;
        }
        Ok(())
    }

    /// Parses file bytes; `file` names the file in errors.
    pub fn from_bytes(bytes: &[u8], file: &Path) -> Result<Self, EpisodeError> {
        let (info, n, pixels_at) = parse_head(bytes, file)?;
        let frame = info.image_width as usize * info.image_height as usize * 3;
        let pixel_bytes = n
            .checked_mul(frame)
            .ok_or_else(|| bad_dataset(file, "pixel column size overflows".into()))?;
        let end = pixels_at
            .checked_add(pixel_bytes)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| bad_dataset(file, "file ends inside column `pixels`".into()))?;
        let columns = parse_columns(&info, n, &bytes[end..], end, file)?;
        Self::assemble(
            info,
            PixelColumn::Owned(bytes[pixels_at..end].to_vec()),
            columns,
            file,
        )
    }

    fn assemble(
        info: DatasetInfo,
        pixels: PixelColumn,
        c: OtherColumns,
        file: &Path,
    ) -> Result<Self, EpisodeError> {
        let dataset = Self {
            info,
            pixels,
            episode_index: c.episode_index,
            step_index: c.step_index,
            instruction_id: c.instruction_id,
            actions: c.actions,
            waypoints: c.waypoints,
            ee_normalized: c.ee_normalized,
            proprio: c.proprio,
        };
        dataset.validate().map_err(|d| bad_dataset(file, d))?;
        Ok(dataset)
    }

    /// Writes the file (to a temporary sibling, then renamed: never half-written).
    pub fn save(&self, path: &Path) -> Result<(), EpisodeError> {
        let io = |source| EpisodeError::Io {
            file: path.to_path_buf(),
            source,
        };
        let temporary = path.with_extension("partial");
        std::fs::write(&temporary, self.to_bytes()).map_err(io)?;
        std::fs::rename(&temporary, path).map_err(io)
    }

    /// Loads a file by memory-mapping it: the header and the small columns are decoded now,
    /// the pixel column stays mapped and is paged in as training reads it.
    pub fn load(path: &Path) -> Result<Self, EpisodeError> {
        let io = |source| EpisodeError::Io {
            file: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: a dataset file is written once (to a temporary name, then renamed) and never
        // modified afterwards: the store keeps objects immutable and read-only. The map is
        // only read; a file truncated by another process under the map is outside that
        // contract.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        let (info, n, pixels_at) = parse_head(&map, path)?;
        let frame = info.image_width as usize * info.image_height as usize * 3;
        let end = n
            .checked_mul(frame)
            .and_then(|b| pixels_at.checked_add(b))
            .filter(|&e| e <= map.len())
            .ok_or_else(|| bad_dataset(path, "file ends inside column `pixels`".into()))?;
        let columns = parse_columns(&info, n, &map[end..], end, path)?;
        let pixels = PixelColumn::Mapped {
            map,
            start: pixels_at,
            len: end - pixels_at,
        };
        Self::assemble(info, pixels, columns, path)
    }
}

/// Decodes the columns after the pixels from `rest`, which starts at file offset `offset` (for
/// the alignment of each column).
fn parse_columns(
    info: &DatasetInfo,
    n: usize,
    rest: &[u8],
    offset: usize,
    file: &Path,
) -> Result<OtherColumns, EpisodeError> {
    let mut at = 0usize;
    let mut take = |len: usize, name: &str| -> Result<&[u8], EpisodeError> {
        at = (offset + at).div_ceil(ALIGN) * ALIGN - offset;
        let slice = rest
            .get(at..at.saturating_add(len))
            .ok_or_else(|| bad_dataset(file, format!("file ends inside column `{name}`")))?;
        at += len;
        Ok(slice)
    };
    let count = |per: usize, name: &str| {
        n.checked_mul(per)
            .ok_or_else(|| bad_dataset(file, format!("column `{name}` size overflows")))
    };
    let u32s = |b: &[u8]| {
        b.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<_>>()
    };
    let f32s = |b: &[u8]| {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<_>>()
    };
    let columns = OtherColumns {
        episode_index: u32s(take(count(4, "episode_index")?, "episode_index")?),
        step_index: u32s(take(count(4, "step_index")?, "step_index")?),
        instruction_id: u32s(take(count(4, "instruction_id")?, "instruction_id")?),
        actions: f32s(take(count(info.chunk_length * 28, "actions")?, "actions")?),
        waypoints: f32s(take(count(info.horizon * 8, "waypoints")?, "waypoints")?),
        ee_normalized: f32s(take(count(8, "ee_normalized")?, "ee_normalized")?),
        proprio: f32s(take(count(info.proprio_dim * 4, "proprio")?, "proprio")?),
    };
    if at != rest.len() {
        return Err(bad_dataset(
            file,
            format!("{} trailing bytes after the last column", rest.len() - at),
        ));
    }
    Ok(columns)
}

fn bad_dataset(file: &Path, detail: String) -> EpisodeError {
    EpisodeError::BadDataset {
        file: file.to_path_buf(),
        detail,
    }
}

/// Parses the fixed header and the JSON block: the info, the sample count and the offset of
/// the pixel column.
fn parse_head(bytes: &[u8], file: &Path) -> Result<(DatasetInfo, usize, usize), EpisodeError> {
    if bytes.len() < HEADER_BYTES || bytes[..8] != DATASET_MAGIC {
        return Err(bad_dataset(file, "missing the GRADSET header".into()));
    }
    let u32_at =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let version = u32_at(8);
    if version != DATASET_VERSION {
        return Err(bad_dataset(
            file,
            format!(
                "format version {version}, this build reads {DATASET_VERSION}; rebuild the dataset"
            ),
        ));
    }
    let n = u32_at(12) as usize;
    let json_len = u32_at(16) as usize;
    let json = bytes
        .get(HEADER_BYTES..HEADER_BYTES + json_len)
        .ok_or_else(|| bad_dataset(file, "file ends inside the JSON block".into()))?;
    let info: DatasetInfo =
        serde_json::from_slice(json).map_err(|e| bad_dataset(file, format!("JSON block: {e}")))?;
    Ok((info, n, (HEADER_BYTES + json_len).div_ceil(ALIGN) * ALIGN))
}

/// A sink that counts what was written, for the format's zero padding.
struct Aligned<'a, W: std::io::Write> {
    sink: &'a mut W,
    at: usize,
}

impl<W: std::io::Write> Aligned<'_, W> {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.sink.write_all(bytes)?;
        self.at += bytes.len();
        Ok(())
    }

    /// Zeros up to offset `to` (nothing when already past it).
    fn pad_to(&mut self, to: usize) -> std::io::Result<()> {
        const ZEROS: [u8; 64] = [0; 64];
        while self.at < to {
            let n = (to - self.at).min(ZEROS.len());
            self.put(&ZEROS[..n])?;
        }
        Ok(())
    }

    /// Zeros up to the next multiple of [`ALIGN`].
    fn align(&mut self) -> std::io::Result<()> {
        self.pad_to(self.at.div_ceil(ALIGN) * ALIGN)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn toy(samples: usize) -> TrainingDataset {
        let info = DatasetInfo {
            kind: DatasetKind::Real,
            image_width: 3,
            image_height: 2,
            chunk_length: 2,
            horizon: 2,
            camera_width: 640,
            camera_height: 480,
            proprio_dim: 2,
            instructions: vec!["a".into(), "b".into()],
            episode_ids: vec!["e0".into(), "e1".into(), "e2".into()],
            action_stats: None,
        };
        let mut d = TrainingDataset::empty(info);
        for i in 0..samples {
            d.pixels
                .to_mut()
                .extend((0..18).map(|p| (i * 18 + p) as u8));
            d.episode_index.push((i % 3) as u32);
            d.step_index.push(i as u32);
            d.instruction_id.push((i % 2) as u32);
            d.actions.extend((0..14).map(|a| (i * 14 + a) as f32 * 0.5));
            d.waypoints.extend((0..4).map(|w| w as f32 * 0.25));
            d.ee_normalized.extend([i as f32, -(i as f32)]);
            d.proprio.extend([0.1 * i as f32, 1.0]);
        }
        d
    }

    #[test]
    fn file_round_trip_is_exact_deterministic_and_aligned() {
        let d = toy(5);
        let bytes = d.to_bytes();
        assert_eq!(bytes, d.to_bytes());
        assert_eq!(&bytes[..8], b"GRADSET\0");
        let back = TrainingDataset::from_bytes(&bytes, Path::new("d.bin")).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.frame(1)[0], 18);
        assert_eq!(back.action_chunk(2)[0], 14.0);
        assert_eq!(back.sample_proprio(3), &[0.3f32, 1.0][..]);
        // Truncation and damage are typed errors.
        assert!(
            TrainingDataset::from_bytes(&bytes[..bytes.len() - 1], Path::new("d.bin")).is_err()
        );
        let mut damaged = bytes.clone();
        damaged[12] = 200; // sample count
        assert!(TrainingDataset::from_bytes(&damaged, Path::new("d.bin")).is_err());
        assert!(TrainingDataset::from_bytes(b"nonsense", Path::new("d.bin")).is_err());
        // save → load reads the same dataset through the streaming path.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.gradset");
        d.save(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), bytes);
        assert_eq!(TrainingDataset::load(&path).unwrap(), d);
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(TrainingDataset::load(&path).is_err());
        std::fs::write(&path, &bytes[..40]).unwrap();
        assert!(TrainingDataset::load(&path).is_err());
    }

    #[test]
    fn select_and_append_keep_rows_together() {
        let d = toy(6);
        let s = d.select(&[4, 1]);
        assert_eq!(s.step_index, vec![4, 1]);
        assert_eq!(s.frame(0), d.frame(4));
        assert_eq!(s.sample_proprio(0), d.sample_proprio(4));
        let mut a = d.clone();
        a.append(&s).unwrap();
        assert_eq!(a.len(), 8);
        assert_eq!(a.episode_index[6], 3 + d.episode_index[4]);
        assert_eq!(a.info.instructions.len(), 2);
    }
}

//! One linear pass over the records of an MCAP file, shared by the episode reader, `info` and
//! `check`. It works on any valid file (chunked or not, any compression, with or without
//! summary), validates chunk, data-section, summary and attachment CRCs, and turns every failure
//! of the `mcap` crate into an [`EpisodeError`] that names the file and the last message read
//! (topic, log time). A panic inside the parser is caught and reported as malformed input, so no
//! input can bring the caller down.
//!
//! Memory: a file on disk is read a top-level record at a time ([`McapSource::File`]), never
//! whole; the records of at most [`CHUNK_WINDOW`] chunks (and [`WINDOW_BYTES`]) are held at
//! once, so a pass over a 300 MB bag holds a few MB. The data-section CRC is computed as the
//! bytes go by; the summary's is read back from disk at the footer. Bytes already in memory
//! ([`McapSource::Bytes`]) are sliced without copying.
//!
//! Speed: chunks are decompressed (zstd, lz4: the libraries the `mcap` crate uses) in
//! parallel, a window at a time, and their records are visited in file order, borrowed from
//! the decompressed buffer. Decompression is what an MCAP pass spends its time on.

use super::record_lengths::parse_record;
use crate::episode::error::{EpisodeError, LogPlace};
use mcap::records::Record;
use rayon::prelude::*;
use std::borrow::Cow;
use std::collections::{BTreeMap, VecDeque};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Whether chunks are shown to the visitor (as `Record::Chunk` with compressed bytes, then
/// their records) or only their records. Showing them costs one more copy per record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkView {
    RecordsOnly,
    ChunksAndRecords,
}

/// Tracks which message was read last, for error places.
#[derive(Default)]
struct PlaceTracker {
    topics: BTreeMap<u16, String>,
    last: LogPlace,
}

impl PlaceTracker {
    fn see(&mut self, record: &Record<'_>) {
        match record {
            Record::Channel(c) => {
                self.topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, .. } => {
                self.last = LogPlace {
                    topic: self.topics.get(&header.channel_id).cloned(),
                    log_time_ns: Some(header.log_time),
                };
            }
            _ => {}
        }
    }
}

/// Maps an `mcap` error to a typed error at `after`.
pub fn mcap_error(file: &Path, error: mcap::McapError, after: LogPlace) -> EpisodeError {
    use mcap::McapError as M;
    let file = file.to_path_buf();
    let crc = |section, saved, calculated, after| EpisodeError::BadCrc {
        file: file.clone(),
        section,
        saved,
        calculated,
        after,
    };
    match error {
        // The record length limit is the file size: a record that claims more is cut off.
        // Top-level lengths past the end are found by the walk (UnexpectedEof); a record
        // longer than its chunk is corruption.
        M::UnexpectedEof => EpisodeError::Truncated { file, after },
        M::ChunkTooLarge(size) => EpisodeError::Malformed {
            file,
            detail: format!(
                "a chunk claims {size} bytes uncompressed, more than the reader's limit of \
                 {MAX_CHUNK_BYTES} (a corrupt chunk header)"
            ),
            after,
        },
        M::BadChunkCrc { saved, calculated } => crc("chunk", saved, calculated, after),
        M::BadDataCrc { saved, calculated } => crc("data section", saved, calculated, after),
        M::BadSummaryCrc { saved, calculated } => crc("summary section", saved, calculated, after),
        M::BadAttachmentCrc { saved, calculated } => crc("attachment", saved, calculated, after),
        M::Io(source) => EpisodeError::Malformed {
            file,
            detail: format!("read failed: {source}"),
            after,
        },
        other => EpisodeError::Malformed {
            file,
            detail: other.to_string(),
            after,
        },
    }
}

/// Where the bytes of an MCAP file come from.
#[derive(Clone, Copy, Debug)]
pub enum McapSource<'a> {
    /// Already in memory (a test, a fuzzer, an artifact's bytes).
    Bytes(&'a [u8]),
    /// A regular file, read a record at a time.
    File(&'a Path),
}

/// Calls `visit` on every record of `bytes` in file order (chunk contents in place of their
/// chunk, or after it with [`ChunkView::ChunksAndRecords`]).
pub fn scan_records(
    bytes: &[u8],
    file: &Path,
    view: ChunkView,
    visit: &mut dyn FnMut(&Record<'_>) -> Result<(), EpisodeError>,
) -> Result<(), EpisodeError> {
    scan_source(McapSource::Bytes(bytes), file, view, visit)
}

/// [`scan_records`] over any source; `file` names it in errors. A file that cannot be opened
/// is [`EpisodeError::Io`].
pub fn scan_source(
    source: McapSource<'_>,
    file: &Path,
    view: ChunkView,
    visit: &mut dyn FnMut(&Record<'_>) -> Result<(), EpisodeError>,
) -> Result<(), EpisodeError> {
    let mut tracker = PlaceTracker::default();
    let mut walker = match source {
        McapSource::Bytes(bytes) => Walker::new(Box::new(SliceInput { bytes, at: 0 })),
        McapSource::File(path) => {
            let (handle, len) =
                crate::user_files::open_regular(path, "an MCAP file").map_err(|source| {
                    EpisodeError::Io {
                        file: path.to_path_buf(),
                        source,
                    }
                })?;
            Walker::new(Box::new(FileInput {
                reader: std::io::BufReader::with_capacity(1 << 16, handle),
                len,
                at: 0,
            }))
        }
    };
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        scan_inner(&mut walker, file, view, &mut tracker, visit)
    }));
    match outcome {
        Ok(result) => result,
        Err(_) => Err(EpisodeError::Malformed {
            file: file.to_path_buf(),
            detail: "the MCAP parser failed on corrupt input".into(),
            after: tracker.last.clone(),
        }),
    }
}

/// Every topic of a file's channels with the schema name of its first channel, from a full
/// pass over its records (no message decoded): what `summary_topics` reads from the summary.
pub fn scanned_topics(
    source: McapSource<'_>,
    file: &Path,
) -> Result<BTreeMap<String, String>, EpisodeError> {
    let mut topics = BTreeMap::new();
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(channel) => {
                let schema = schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                topics.entry(channel.topic.clone()).or_insert(schema);
            }
            _ => {}
        }
        Ok(())
    };
    scan_source(source, file, ChunkView::RecordsOnly, &mut visit)?;
    Ok(topics)
}

/// The channels' topics and schema names from a file's summary section alone (read from the
/// footer back, a few KiB), or `None` when the file has no summary or it does not read
/// cleanly (the caller then scans the file).
pub fn summary_topics(path: &Path) -> Option<BTreeMap<String, String>> {
    use mcap::records::op;
    let (mut file, len) = crate::user_files::open_regular(path, "an MCAP file").ok()?;
    let magic = mcap::MAGIC.len() as u64;
    // Footer record: opcode, length 20, summary_start, summary_offset_start, summary_crc.
    let footer_at = len.checked_sub(magic + 29)?;
    let mut tail = vec![0u8; 29 + magic as usize];
    file.seek(SeekFrom::Start(footer_at)).ok()?;
    file.read_exact(&mut tail).ok()?;
    if tail[0] != op::FOOTER || &tail[29..] != mcap::MAGIC {
        return None;
    }
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().ok()?);
    if summary_start == 0 || summary_start >= footer_at {
        return None;
    }
    let mut summary = vec![0u8; usize::try_from(footer_at - summary_start).ok()?];
    file.seek(SeekFrom::Start(summary_start)).ok()?;
    file.read_exact(&mut summary).ok()?;
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut topics = BTreeMap::new();
    let mut at = 0usize;
    while at < summary.len() {
        let header = summary.get(at..at + 9)?;
        let length = usize::try_from(u64::from_le_bytes(header[1..9].try_into().ok()?)).ok()?;
        let body = summary.get(at + 9..(at + 9).checked_add(length)?)?;
        match parse_record(header[0], body).ok()? {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(channel) => {
                let schema = schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                topics.entry(channel.topic.clone()).or_insert(schema);
            }
            _ => {}
        }
        at += 9 + length;
    }
    // A summary without channels (only statistics or indexes) says nothing of the topics.
    (!topics.is_empty()).then_some(topics)
}

/// A top-level record: its file offset, opcode and body.
struct TopRecord<'a> {
    offset: u64,
    opcode: u8,
    body: Cow<'a, [u8]>,
}

/// The bytes of a file, consumed front to back.
trait Input<'a> {
    /// Bytes left.
    fn remaining(&self) -> u64;
    /// The next `n` bytes (`n` ≤ [`Input::remaining`]).
    fn take(&mut self, n: usize) -> std::io::Result<Cow<'a, [u8]>>;
    /// The CRC-32 of the file's bytes `start..end` (already consumed).
    fn crc_of(&mut self, start: u64, end: u64) -> std::io::Result<u32>;
}

struct SliceInput<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Input<'a> for SliceInput<'a> {
    fn remaining(&self) -> u64 {
        (self.bytes.len() - self.at) as u64
    }
    fn take(&mut self, n: usize) -> std::io::Result<Cow<'a, [u8]>> {
        let slice = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(Cow::Borrowed(slice))
    }
    fn crc_of(&mut self, start: u64, end: u64) -> std::io::Result<u32> {
        Ok(crc32fast::hash(&self.bytes[start as usize..end as usize]))
    }
}

struct FileInput {
    reader: std::io::BufReader<std::fs::File>,
    len: u64,
    at: u64,
}

impl<'a> Input<'a> for FileInput {
    fn remaining(&self) -> u64 {
        self.len.saturating_sub(self.at)
    }
    fn take(&mut self, n: usize) -> std::io::Result<Cow<'a, [u8]>> {
        // Read into reserved, not zeroed, memory: a pass reads the whole file.
        let mut buffer = Vec::with_capacity(n);
        (&mut self.reader).take(n as u64).read_to_end(&mut buffer)?;
        if buffer.len() != n {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        self.at += n as u64;
        Ok(Cow::Owned(buffer))
    }
    fn crc_of(&mut self, start: u64, end: u64) -> std::io::Result<u32> {
        let file = self.reader.get_mut();
        file.seek(SeekFrom::Start(start))?;
        let mut hasher = crc32fast::Hasher::new();
        let mut buffer = vec![0u8; 1 << 16];
        let mut left = end - start;
        while left > 0 {
            let n = buffer.len().min(left as usize);
            file.read_exact(&mut buffer[..n])?;
            hasher.update(&buffer[..n]);
            left -= n as u64;
        }
        self.reader.seek(SeekFrom::Start(self.at))?;
        Ok(hasher.finalize())
    }
}

/// Splits a file into its top-level records: magic, then `opcode u8 | length u64 | body`, up
/// to the footer and the closing magic, hashing the data section on the way.
struct Walker<'a> {
    input: Box<dyn Input<'a> + 'a>,
    offset: u64,
    started: bool,
    done: bool,
    data_crc: crc32fast::Hasher,
    /// The data-section CRC up to the DataEnd record, once it was read.
    crc_before_data_end: Option<u32>,
    /// What is wrong after the footer, returned after the footer itself.
    after_footer: Option<mcap::McapError>,
}

fn io_error(e: std::io::Error) -> mcap::McapError {
    match e.kind() {
        std::io::ErrorKind::UnexpectedEof => mcap::McapError::UnexpectedEof,
        _ => mcap::McapError::Io(e),
    }
}

impl<'a> Walker<'a> {
    fn new(input: Box<dyn Input<'a> + 'a>) -> Self {
        Self {
            input,
            offset: 0,
            started: false,
            done: false,
            data_crc: crc32fast::Hasher::new(),
            crc_before_data_end: None,
            after_footer: None,
        }
    }

    fn take(&mut self, n: usize) -> Result<Cow<'a, [u8]>, mcap::McapError> {
        let bytes = self.input.take(n).map_err(io_error)?;
        self.offset += n as u64;
        if self.crc_before_data_end.is_none() {
            self.data_crc.update(&bytes);
        }
        Ok(bytes)
    }

    /// The next record; `Ok(None)` after the footer and a valid closing magic.
    fn next_record(&mut self) -> Result<Option<TopRecord<'a>>, mcap::McapError> {
        if self.done {
            return self.after_footer.take().map_or(Ok(None), Err);
        }
        let magic = mcap::MAGIC.len();
        if !self.started {
            self.started = true;
            let have = self.input.remaining().min(magic as u64) as usize;
            let start = self.take(have)?;
            if mcap::MAGIC.starts_with(&start) && have < magic {
                return Err(mcap::McapError::UnexpectedEof);
            }
            if &start[..] != mcap::MAGIC {
                return Err(mcap::McapError::BadMagic);
            }
        }
        if self.input.remaining() < 9 {
            return Err(mcap::McapError::UnexpectedEof);
        }
        let offset = self.offset;
        let opcode_byte = self.input.take(1).map_err(io_error)?;
        let opcode = opcode_byte[0];
        if opcode == mcap::records::op::DATA_END && self.crc_before_data_end.is_none() {
            self.crc_before_data_end = Some(self.data_crc.clone().finalize());
        }
        if self.crc_before_data_end.is_none() {
            self.data_crc.update(&opcode_byte);
        }
        self.offset += 1;
        let length = self.take(8)?;
        let length = u64::from_le_bytes(length[..].try_into().expect("8 bytes"));
        if length > self.input.remaining() {
            return Err(mcap::McapError::UnexpectedEof);
        }
        let body = self.take(length as usize)?;
        if opcode == mcap::records::op::FOOTER {
            self.done = true;
            let rest = self.input.remaining();
            let tail = self.take(rest.min(magic as u64 + 1) as usize)?;
            self.after_footer = if tail.len() < magic {
                Some(mcap::McapError::UnexpectedEof)
            } else if &tail[..magic] != mcap::MAGIC {
                Some(mcap::McapError::BadMagic)
            } else if rest > magic as u64 {
                Some(mcap::McapError::BytesAfterEndMagic)
            } else {
                None
            };
        }
        Ok(Some(TopRecord {
            offset,
            opcode,
            body,
        }))
    }
}

/// Largest uncompressed chunk the reader accepts (recorders write 1–100 MiB chunks): a corrupt
/// size must not turn into a huge allocation.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Reads a decoder to its end, at most one byte past `size` (so a stream that inflates further
/// than its header says is caught by the caller's length check), reserving no more than four
/// times the `compressed` bytes up front.
fn inflate(
    decoder: impl std::io::Read,
    size: usize,
    compressed: usize,
) -> Result<Vec<u8>, mcap::McapError> {
    use std::io::Read;
    let mut out = Vec::with_capacity(size.min(compressed.saturating_mul(4)));
    decoder
        .take(size as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| mcap::McapError::DecompressionError(e.to_string()))?;
    Ok(out)
}

/// The uncompressed records of a chunk: a range of its body (uncompressed chunks) or the
/// decompressed bytes.
enum Content {
    InBody(std::ops::Range<usize>),
    Owned(Vec<u8>),
}

/// The uncompressed records section of one chunk, CRC-checked.
fn chunk_content(body: &[u8]) -> Result<Content, mcap::McapError> {
    use mcap::McapError as M;
    let Record::Chunk { header, data } = parse_record(mcap::records::op::CHUNK, body)? else {
        return Err(M::BadIndex);
    };
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(M::ChunkTooLarge(header.uncompressed_size));
    }
    let size = header.uncompressed_size as usize;
    let content = match header.compression.as_str() {
        "" => {
            let start = data.as_ptr() as usize - body.as_ptr() as usize;
            Content::InBody(start..start + data.len())
        }
        // Bounded by the declared size: a stream that inflates further is an error. Memory
        // grows with what the stream really inflates to, never with what the header declares
        // (a 100-byte chunk may claim a gigabyte), so a lying header costs nothing.
        "zstd" => Content::Owned(inflate(
            zstd::stream::read::Decoder::new(&data[..])
                .map_err(|e| M::DecompressionError(e.to_string()))?,
            size,
            data.len(),
        )?),
        "lz4" => Content::Owned(inflate(
            lz4::Decoder::new(&data[..]).map_err(|e| M::DecompressionError(e.to_string()))?,
            size,
            data.len(),
        )?),
        other => return Err(M::UnsupportedCompression(other.to_string())),
    };
    let bytes = match &content {
        Content::InBody(range) => &body[range.clone()],
        Content::Owned(bytes) => &bytes[..],
    };
    if bytes.len() != size {
        return Err(M::DecompressionError(format!(
            "chunk decompressed to {} bytes, its header says {size}",
            bytes.len()
        )));
    }
    if header.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(bytes);
        if calculated != header.uncompressed_crc {
            return Err(M::BadChunkCrc {
                saved: header.uncompressed_crc,
                calculated,
            });
        }
    }
    Ok(content)
}

/// Visits the records of a chunk's content (schemas, channels, messages only).
fn visit_chunk(
    content: &[u8],
    file: &Path,
    tracker: &mut PlaceTracker,
    visit: &mut dyn FnMut(&Record<'_>) -> Result<(), EpisodeError>,
) -> Result<(), EpisodeError> {
    use mcap::records::op;
    let mut at = 0;
    while at < content.len() {
        let eoc = || mcap_error(file, mcap::McapError::UnexpectedEoc, tracker.last.clone());
        if content.len() - at < 9 {
            return Err(eoc());
        }
        let opcode = content[at];
        let mut length = [0u8; 8];
        length.copy_from_slice(&content[at + 1..at + 9]);
        let end = usize::try_from(u64::from_le_bytes(length))
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
            .filter(|&end| end <= content.len())
            .ok_or_else(eoc)?;
        if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
            return Err(mcap_error(
                file,
                mcap::McapError::UnexpectedChunkRecord(opcode),
                tracker.last.clone(),
            ));
        }
        let record = parse_record(opcode, &content[at + 9..end])
            .map_err(|e| mcap_error(file, e, tracker.last.clone()))?;
        tracker.see(&record);
        visit(&record)?;
        at = end;
    }
    Ok(())
}

/// How many chunks are decompressed ahead, in parallel (bounds the memory held at once)...
pub const CHUNK_WINDOW: usize = 8;
/// ... and how many bytes of records are read ahead at most (one chunk is always read).
pub const WINDOW_BYTES: usize = 64 << 20;

/// A record read ahead, with its chunk's content once decompressed.
struct Ahead<'a> {
    top: TopRecord<'a>,
    content: Option<Result<Content, mcap::McapError>>,
}

/// Reads records ahead of a chunk at the front until the window is full, then decompresses
/// every chunk read in parallel. The walk's error, if any, ends the reading (records before
/// it are still visited, so the error can name the last message).
fn fill_window<'a>(
    walker: &mut Walker<'a>,
    ahead: &mut VecDeque<Ahead<'a>>,
    walk_error: &mut Option<mcap::McapError>,
) {
    use mcap::records::op;
    let mut chunks = ahead.iter().filter(|a| a.top.opcode == op::CHUNK).count();
    let mut bytes: usize = ahead.iter().map(|a| a.top.body.len()).sum();
    while walk_error.is_none() && chunks < CHUNK_WINDOW && bytes < WINDOW_BYTES {
        match walker.next_record() {
            Ok(Some(top)) => {
                chunks += usize::from(top.opcode == op::CHUNK);
                bytes += top.body.len();
                ahead.push_back(Ahead { top, content: None });
            }
            Ok(None) => break,
            Err(e) => *walk_error = Some(e),
        }
    }
    ahead
        .par_iter_mut()
        .filter(|a| a.top.opcode == op::CHUNK && a.content.is_none())
        .for_each(|a| a.content = Some(chunk_content(&a.top.body)));
}

fn scan_inner(
    walker: &mut Walker<'_>,
    file: &Path,
    view: ChunkView,
    tracker: &mut PlaceTracker,
    visit: &mut dyn FnMut(&Record<'_>) -> Result<(), EpisodeError>,
) -> Result<(), EpisodeError> {
    use mcap::records::op;
    let mut ahead: VecDeque<Ahead<'_>> = VecDeque::new();
    let mut walk_error = None;
    loop {
        if ahead.is_empty() {
            if walk_error.is_some() {
                break;
            }
            match walker.next_record() {
                Ok(Some(top)) => ahead.push_back(Ahead { top, content: None }),
                Ok(None) => break,
                Err(e) => {
                    walk_error = Some(e);
                    break;
                }
            }
        }
        if ahead[0].top.opcode == op::CHUNK && ahead[0].content.is_none() {
            fill_window(walker, &mut ahead, &mut walk_error);
        }
        let Ahead { top, content } = ahead.pop_front().expect("a record");
        let error = |e| mcap_error(file, e, tracker.last.clone());
        if top.opcode == op::CHUNK {
            if view == ChunkView::ChunksAndRecords {
                let record = parse_record(top.opcode, &top.body).map_err(error)?;
                visit(&record)?;
            }
            let content = content
                .unwrap_or(Err(mcap::McapError::BadIndex))
                .map_err(error)?;
            let bytes = match &content {
                Content::InBody(range) => &top.body[range.clone()],
                Content::Owned(bytes) => &bytes[..],
            };
            visit_chunk(bytes, file, tracker, visit)?;
            continue;
        }
        let record = parse_record(top.opcode, &top.body).map_err(error)?;
        let crc_error = match &record {
            // CRC of everything before the DataEnd record; 0 means "not computed".
            Record::DataEnd(end) if end.data_section_crc != 0 => {
                let calculated = walker.crc_before_data_end.unwrap_or_default();
                (calculated != end.data_section_crc).then_some(mcap::McapError::BadDataCrc {
                    saved: end.data_section_crc,
                    calculated,
                })
            }
            // CRC from the summary start through the footer's summary_offset_start field.
            Record::Footer(footer)
                if footer.summary_crc != 0
                    && footer.summary_start != 0
                    && footer.summary_start <= top.offset + 9 + 16 =>
            {
                let calculated = walker
                    .input
                    .crc_of(footer.summary_start, top.offset + 9 + 16)
                    .map_err(|e| error(io_error(e)))?;
                (calculated != footer.summary_crc).then_some(mcap::McapError::BadSummaryCrc {
                    saved: footer.summary_crc,
                    calculated,
                })
            }
            _ => None,
        };
        if let Some(e) = crc_error {
            return Err(mcap_error(file, e, tracker.last.clone()));
        }
        tracker.see(&record);
        visit(&record)?;
    }
    match walk_error {
        Some(e) => Err(mcap_error(file, e, tracker.last.clone())),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::recording::layout::DEFAULT_CAMERA;
    use crate::episode::recording::mcap_writer::{
        ChunkCompression, WriterOptions, episode_to_mcap_bytes,
    };
    use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};
    use proptest::prelude::*;

    /// What a pass visits, one line per record, and how it ends.
    fn pass(source: McapSource<'_>, view: ChunkView) -> (Vec<String>, Option<String>) {
        let mut seen = Vec::new();
        let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
            seen.push(match record {
                Record::Message { header, data } => {
                    format!(
                        "message {} {} {}",
                        header.channel_id,
                        header.log_time,
                        data.len()
                    )
                }
                Record::Chunk { header, .. } => format!("chunk {}", header.uncompressed_size),
                other => format!("{:?}", std::mem::discriminant(other)),
            });
            Ok(())
        };
        let end = scan_source(source, Path::new("e.mcap"), view, &mut visit).err();
        (seen, end.map(|e| e.to_string()))
    }

    fn small_file(compression: ChunkCompression) -> Vec<u8> {
        let episode = synthetic_episode(&SyntheticSpec {
            steps: 12,
            width: 32,
            height: 24,
            ..Default::default()
        });
        let options = WriterOptions {
            compression,
            // Many chunks, so the read-ahead window fills and refills.
            chunk_size_bytes: 2 << 10,
            ..Default::default()
        };
        episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &options).unwrap()
    }

    #[test]
    fn the_summary_lists_the_topics_a_scan_finds() {
        let bytes = small_file(ChunkCompression::Zstd);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let scanned = scanned_topics(McapSource::Bytes(&bytes), &path).unwrap();
        assert!(scanned.len() > 3);
        assert_eq!(summary_topics(&path), Some(scanned));
        // No summary, or a cut file: the caller scans instead.
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert_eq!(summary_topics(&path), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Streaming from disk and scanning the bytes in memory visit the same records and
        /// end the same way, for intact, cut and damaged files alike.
        #[test]
        fn a_file_streams_as_its_bytes_scan(
            zstd in any::<bool>(),
            cut in 0.0f64..1.0,
            flip in proptest::option::of((0.0f64..1.0, 1u8..=255)),
            view_chunks in any::<bool>(),
        ) {
            let compression = if zstd { ChunkCompression::Zstd } else { ChunkCompression::Lz4 };
            let mut bytes = small_file(compression);
            if let Some((at, mask)) = flip {
                let i = ((bytes.len() - 1) as f64 * at) as usize;
                bytes[i] ^= mask;
            }
            if cut < 0.5 {
                bytes.truncate((bytes.len() as f64 * cut * 2.0) as usize);
            }
            let view = if view_chunks { ChunkView::ChunksAndRecords } else { ChunkView::RecordsOnly };
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("e.mcap");
            std::fs::write(&path, &bytes).unwrap();
            let from_disk = pass(McapSource::File(&path), view);
            let in_memory = pass(McapSource::Bytes(&bytes), view);
            prop_assert_eq!(from_disk, in_memory);
        }
    }
}

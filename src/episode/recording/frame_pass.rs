//! The second pass over a recording: the frames the control clock shows, read again from the
//! files, decoded in parallel a batch at a time, checked against the camera's size and handed
//! on as [`FrameUse`] says (kept, mapped, e.g. resized to the model's resolution, or only
//! checked). The first pass ([`super::gather`]) only located them, so a read holds at most a
//! batch of recorded frames beside what the caller keeps.

use super::frame_codec::{decode_frame, decode_raw_frame};
use super::gather::{Frame, Part, place};
use super::mcap_scan::{ChunkView, scan_source};
use super::ros2_messages::{CompressedImage, Image, Ros2Type};
use crate::episode::error::EpisodeError;
use crate::image::RgbImage;
use mcap::records::Record;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

/// What the reader does with each frame it decodes.
#[derive(Clone, Copy, Default)]
pub enum FrameUse<'a> {
    /// The episode's steps hold the recorded frames.
    #[default]
    Keep,
    /// The steps hold each frame mapped (e.g. resized to the model's resolution), so only the
    /// mapped frames are held.
    Map(&'a (dyn Fn(RgbImage) -> RgbImage + Sync)),
    /// Frames are decoded and checked, then dropped: the steps hold empty (0×0) images.
    CheckOnly,
}

impl std::fmt::Debug for FrameUse<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FrameUse::Keep => "Keep",
            FrameUse::Map(_) => "Map(..)",
            FrameUse::CheckOnly => "CheckOnly",
        })
    }
}

/// Recorded frames decoded at once, at most (and at most [`BATCH_BYTES`] of them).
const BATCH_FRAMES: usize = 16;
const BATCH_BYTES: usize = 64 << 20;

/// Where the frames are and what to do with them.
pub struct FrameRequest<'a> {
    pub parts: &'a [Part<'a>],
    /// Names the recording in errors.
    pub label: &'a Path,
    pub topic: &'a str,
    /// The image topic's schema name (raw `sensor_msgs/msg/Image` or `CompressedImage`).
    pub schema: &'a str,
    /// The camera's width and height: every frame must have them.
    pub size: (u32, u32),
    pub frames: FrameUse<'a>,
}

/// A frame read from the file, waiting for its batch to be decoded.
struct Pending {
    sample: usize,
    log_time_ns: u64,
    frame: Frame,
}

/// Reads the frames `wanted` (message ordinal on the image topic → (sample index, log time)),
/// returning them by sample index. A bad frame is the error; of several, the one of the
/// smallest sample index (the earliest), so the report does not depend on batching.
pub fn read_frames(
    request: &FrameRequest<'_>,
    wanted: &BTreeMap<usize, (usize, u64)>,
) -> Result<BTreeMap<usize, RgbImage>, EpisodeError> {
    let mut out = BTreeMap::new();
    let mut first_error: Option<(usize, EpisodeError)> = None;
    let mut batch: Vec<Pending> = Vec::new();
    let mut batch_bytes = 0;
    let mut ordinal = 0;
    let raw = request.schema == Ros2Type::Image.schema_name();
    for part in request.parts {
        let mut topics: BTreeMap<u16, bool> = BTreeMap::new();
        let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
            match record {
                Record::Channel(channel) => {
                    topics.insert(channel.id, channel.topic == request.topic);
                }
                Record::Message { header, data } => {
                    if topics.get(&header.channel_id) != Some(&true) {
                        return Ok(());
                    }
                    ordinal += 1;
                    let Some(&(sample, log_time_ns)) = wanted.get(&(ordinal - 1)) else {
                        return Ok(());
                    };
                    if raw {
                        // Raw pixels are converted where they lie (a copy, not worth a
                        // batch): no intermediate copy of the message's data.
                        match raw_frame(request, data, log_time_ns) {
                            Ok(frame) => {
                                out.insert(sample, frame);
                            }
                            Err(error) => keep_first(&mut first_error, sample, error),
                        }
                        return Ok(());
                    }
                    let frame = match message_frame(data) {
                        Ok(frame) => frame,
                        Err(detail) => {
                            let error = bad_frame(request, log_time_ns, detail);
                            keep_first(&mut first_error, sample, error);
                            return Ok(());
                        }
                    };
                    batch_bytes += match &frame {
                        Frame::Encoded(bytes) => bytes.len(),
                        Frame::Raw { data, .. } => data.len(),
                    };
                    batch.push(Pending {
                        sample,
                        log_time_ns,
                        frame,
                    });
                    if batch.len() >= BATCH_FRAMES || batch_bytes >= BATCH_BYTES {
                        decode_batch(request, &mut batch, &mut out, &mut first_error);
                        batch_bytes = 0;
                    }
                }
                _ => {}
            }
            Ok(())
        };
        scan_source(
            part.source(),
            &part.file,
            ChunkView::RecordsOnly,
            &mut visit,
        )?;
    }
    decode_batch(request, &mut batch, &mut out, &mut first_error);
    match first_error {
        Some((_, error)) => Err(error),
        None => Ok(out),
    }
}

/// The frame of one `CompressedImage` message, its bytes copied out of the chunk.
fn message_frame(data: &[u8]) -> Result<Frame, String> {
    let m = CompressedImage::decode(data).map_err(|e| e.to_string())?;
    Ok(Frame::Encoded(m.data.to_vec()))
}

fn bad_frame(request: &FrameRequest<'_>, log_time_ns: u64, detail: String) -> EpisodeError {
    EpisodeError::BadMessage {
        file: request.label.to_path_buf(),
        place: place(request.topic, log_time_ns),
        detail,
    }
}

/// A frame error with the fix for its kind (unless it has one).
fn with_fix(detail: String) -> String {
    if detail.contains("\n\nhint: ") {
        return detail;
    }
    let fix = if detail.starts_with("frame is neither PNG nor JPEG") {
        "map `image` to a `sensor_msgs/msg/CompressedImage` topic of PNG or JPEG frames (e.g. \
         `…/image_raw/compressed`; not `compressedDepth` or a `theora` stream), or to the raw \
         `sensor_msgs/msg/Image` topic itself"
    } else if detail.starts_with("invalid PNG") || detail.starts_with("invalid JPEG") {
        "the frame's bytes are damaged: cut the episode before that message, or re-record it"
    } else {
        "the frame does not match its own header (size, step or encoding): check the camera \
         driver's settings, or map `image` to another stream of the camera"
    };
    format!("{detail}\n\nhint: {fix}")
}

fn keep_first(first: &mut Option<(usize, EpisodeError)>, sample: usize, error: EpisodeError) {
    if first.as_ref().is_none_or(|(s, _)| sample < *s) {
        *first = Some((sample, error));
    }
}

/// A decoded frame checked against the camera's size, then kept, mapped or dropped.
fn checked_use(
    request: &FrameRequest<'_>,
    log_time_ns: u64,
    frame: RgbImage,
) -> Result<RgbImage, EpisodeError> {
    let (width, height) = request.size;
    if (frame.width, frame.height) != (width, height) {
        return Err(bad_frame(
            request,
            log_time_ns,
            format!(
                "frame is {}×{}, camera_info says {width}×{height}\n\nhint: map `camera_info` \
                 to the camera_info topic of the same stream as `image` (e.g. \
                 `/camera/color/camera_info` with `/camera/color/image_raw`)",
                frame.width, frame.height
            ),
        ));
    }
    Ok(match request.frames {
        FrameUse::Keep => frame,
        FrameUse::Map(map) => map(frame),
        FrameUse::CheckOnly => RgbImage {
            width: 0,
            height: 0,
            data: Vec::new(),
        },
    })
}

/// A raw `sensor_msgs/msg/Image` message's frame, converted from the message in place.
fn raw_frame(
    request: &FrameRequest<'_>,
    data: &[u8],
    log_time_ns: u64,
) -> Result<RgbImage, EpisodeError> {
    let bad = |detail| bad_frame(request, log_time_ns, detail);
    let m = Image::decode(data).map_err(|e| bad(e.to_string()))?;
    let frame = decode_raw_frame(m.width, m.height, &m.encoding, m.step, m.data)
        .map_err(|detail| bad(with_fix(detail)))?;
    checked_use(request, log_time_ns, frame)
}

/// Decodes the batch in parallel (the reader's dominant cost), checks each frame's size and
/// applies the frame use.
fn decode_batch(
    request: &FrameRequest<'_>,
    batch: &mut Vec<Pending>,
    out: &mut BTreeMap<usize, RgbImage>,
    first_error: &mut Option<(usize, EpisodeError)>,
) {
    let decoded: Vec<(usize, Result<RgbImage, EpisodeError>)> = std::mem::take(batch)
        .into_par_iter()
        .map(|pending| {
            let bad = |detail| bad_frame(request, pending.log_time_ns, detail);
            let frame = match &pending.frame {
                Frame::Encoded(bytes) => decode_frame(bytes),
                Frame::Raw {
                    width,
                    height,
                    encoding,
                    step,
                    data,
                } => decode_raw_frame(*width, *height, encoding, *step, data),
            }
            .map_err(|detail| bad(with_fix(detail)));
            let frame = frame.and_then(|frame| checked_use(request, pending.log_time_ns, frame));
            (pending.sample, frame)
        })
        .collect();
    for (sample, frame) in decoded {
        match frame {
            Ok(frame) => {
                out.insert(sample, frame);
            }
            Err(error) => keep_first(first_error, sample, error),
        }
    }
}

//! `info` for any valid MCAP file, in the spirit of `mcap info`: header, time span, message
//! counts and rates per channel with their schemas, chunk compression, attachments and
//! metadata. It decodes no message, so it works on files of any layout or encoding. The struct
//! serializes (for `--json`) and displays as a human summary. Times are nanoseconds as logged;
//! a channel's rate is (messages − 1) / (last − first log time), the mean rate over its span.

use super::mcap_scan::{ChunkView, McapSource, scan_source};
use crate::episode::error::EpisodeError;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// One channel.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// `None` for a schemaless channel (schema id 0).
    pub schema_name: Option<String>,
    pub schema_encoding: Option<String>,
    pub messages: u64,
    pub first_log_time_ns: Option<u64>,
    pub last_log_time_ns: Option<u64>,
    pub rate_hz: Option<f64>,
}

/// Chunks of one compression.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CompressionInfo {
    pub chunks: u64,
    pub compressed_bytes: u64,
    pub uncompressed_bytes: u64,
}

/// One attachment.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AttachmentInfo {
    pub name: String,
    pub media_type: String,
    pub bytes: u64,
}

/// The summary of an MCAP file.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct McapInfo {
    pub file: PathBuf,
    pub file_bytes: u64,
    pub profile: String,
    pub library: String,
    pub messages: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_ns: u64,
    /// By compression name (`""` shown as `none`).
    pub compression: BTreeMap<String, CompressionInfo>,
    /// Whether the file has a summary section (footer `summary_start` ≠ 0).
    pub has_summary: bool,
    /// In channel-id order.
    pub channels: Vec<ChannelInfo>,
    pub schemas: usize,
    pub attachments: Vec<AttachmentInfo>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Reads `path` and summarises it.
pub fn mcap_info(path: &Path) -> Result<McapInfo, EpisodeError> {
    let (_, len) = crate::user_files::open_regular(path, "an MCAP file").map_err(|source| {
        EpisodeError::Io {
            file: path.to_path_buf(),
            source,
        }
    })?;
    info_of(McapSource::File(path), len, path)
}

/// Summarises an MCAP held in memory; `file` names it.
pub fn mcap_info_bytes(bytes: &[u8], file: &Path) -> Result<McapInfo, EpisodeError> {
    info_of(McapSource::Bytes(bytes), bytes.len() as u64, file)
}

fn info_of(source: McapSource<'_>, file_bytes: u64, file: &Path) -> Result<McapInfo, EpisodeError> {
    let mut info = McapInfo {
        file: file.to_path_buf(),
        file_bytes,
        profile: String::new(),
        library: String::new(),
        messages: 0,
        start_ns: None,
        end_ns: None,
        duration_ns: 0,
        compression: BTreeMap::new(),
        has_summary: false,
        channels: Vec::new(),
        schemas: 0,
        attachments: Vec::new(),
        metadata: BTreeMap::new(),
    };
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
        match record {
            Record::Header(h) => {
                info.profile = h.profile.clone();
                info.library = h.library.clone();
            }
            Record::Footer(f) => info.has_summary = f.summary_start != 0,
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
            }
            Record::Channel(c) => {
                // Channels repeat in the summary section; the first sighting holds the counts.
                channels.entry(c.id).or_insert_with(|| {
                    let schema = schemas.get(&c.schema_id);
                    ChannelInfo {
                        id: c.id,
                        topic: c.topic.clone(),
                        message_encoding: c.message_encoding.clone(),
                        schema_name: schema.map(|s| s.0.clone()),
                        schema_encoding: schema.map(|s| s.1.clone()),
                        messages: 0,
                        first_log_time_ns: None,
                        last_log_time_ns: None,
                        rate_hz: None,
                    }
                });
            }
            Record::Message { header, .. } => {
                let t = header.log_time;
                info.messages += 1;
                info.start_ns = Some(info.start_ns.map_or(t, |s| s.min(t)));
                info.end_ns = Some(info.end_ns.map_or(t, |e| e.max(t)));
                if let Some(c) = channels.get_mut(&header.channel_id) {
                    c.messages += 1;
                    c.first_log_time_ns = Some(c.first_log_time_ns.map_or(t, |s| s.min(t)));
                    c.last_log_time_ns = Some(c.last_log_time_ns.map_or(t, |e| e.max(t)));
                }
            }
            Record::Chunk { header, .. } => {
                let entry = info
                    .compression
                    .entry(header.compression.clone())
                    .or_default();
                entry.chunks += 1;
                entry.compressed_bytes += header.compressed_size;
                entry.uncompressed_bytes += header.uncompressed_size;
            }
            Record::Attachment { header, data, .. } => info.attachments.push(AttachmentInfo {
                name: header.name.clone(),
                media_type: header.media_type.clone(),
                bytes: data.len() as u64,
            }),
            Record::Metadata(m) => {
                info.metadata.insert(m.name.clone(), m.metadata.clone());
            }
            _ => {}
        }
        Ok(())
    };
    scan_source(source, file, ChunkView::ChunksAndRecords, &mut visit)?;
    info.schemas = schemas.len();
    info.duration_ns = match (info.start_ns, info.end_ns) {
        (Some(s), Some(e)) => e - s,
        _ => 0,
    };
    info.channels = channels
        .into_values()
        .map(|mut c| {
            if let (Some(first), Some(last)) = (c.first_log_time_ns, c.last_log_time_ns)
                && last > first
            {
                c.rate_hz = Some((c.messages - 1) as f64 / ((last - first) as f64 * 1e-9));
            }
            c
        })
        .collect();
    Ok(info)
}

/// One summary of several files read as one recording (a rosbag2 folder's split files):
/// channels merged by topic (messages summed, span and rate over all files), sizes and chunk
/// statistics summed, `file` the folder.
pub fn merged(folder: &Path, infos: &[McapInfo]) -> McapInfo {
    let mut channels: BTreeMap<String, ChannelInfo> = BTreeMap::new();
    let mut out = McapInfo {
        file: folder.to_path_buf(),
        file_bytes: 0,
        profile: infos.first().map(|i| i.profile.clone()).unwrap_or_default(),
        library: infos.first().map(|i| i.library.clone()).unwrap_or_default(),
        messages: 0,
        start_ns: infos.iter().filter_map(|i| i.start_ns).min(),
        end_ns: infos.iter().filter_map(|i| i.end_ns).max(),
        duration_ns: 0,
        compression: BTreeMap::new(),
        has_summary: !infos.is_empty() && infos.iter().all(|i| i.has_summary),
        channels: Vec::new(),
        schemas: 0,
        attachments: Vec::new(),
        metadata: BTreeMap::new(),
    };
    for info in infos {
        out.file_bytes += info.file_bytes;
        out.messages += info.messages;
        out.schemas = out.schemas.max(info.schemas);
        for (name, c) in &info.compression {
            let entry = out.compression.entry(name.clone()).or_default();
            entry.chunks += c.chunks;
            entry.compressed_bytes += c.compressed_bytes;
            entry.uncompressed_bytes += c.uncompressed_bytes;
        }
        out.attachments.extend(info.attachments.iter().cloned());
        for (name, entries) in &info.metadata {
            out.metadata
                .entry(name.clone())
                .or_insert_with(|| entries.clone());
        }
        for c in &info.channels {
            let entry = channels
                .entry(c.topic.clone())
                .or_insert_with(|| ChannelInfo {
                    id: c.id,
                    messages: 0,
                    first_log_time_ns: None,
                    last_log_time_ns: None,
                    rate_hz: None,
                    ..c.clone()
                });
            entry.messages += c.messages;
            entry.first_log_time_ns = entry
                .first_log_time_ns
                .into_iter()
                .chain(c.first_log_time_ns)
                .min();
            entry.last_log_time_ns = entry
                .last_log_time_ns
                .into_iter()
                .chain(c.last_log_time_ns)
                .max();
        }
    }
    out.duration_ns = match (out.start_ns, out.end_ns) {
        (Some(s), Some(e)) => e - s,
        _ => 0,
    };
    let mut channels: Vec<ChannelInfo> = channels.into_values().collect();
    channels.sort_by_key(|c| c.id);
    for c in &mut channels {
        if let (Some(first), Some(last)) = (c.first_log_time_ns, c.last_log_time_ns)
            && last > first
        {
            c.rate_hz = Some((c.messages - 1) as f64 / ((last - first) as f64 * 1e-9));
        }
    }
    out.channels = channels;
    out
}

/// A metadata value as shown: short ones whole, long or multi-line ones (rosbag2 stores its
/// whole `metadata.yaml` as `serialized_metadata`) by their size.
fn shown_value(value: &str) -> String {
    let lines = value.lines().count();
    if value.len() <= 80 && lines <= 1 {
        value.to_string()
    } else {
        format!("({lines} lines, {} bytes; `--json` shows it)", value.len())
    }
}

/// One line for a recording in a folder: size, messages, duration, topics.
pub fn one_line(info: &McapInfo) -> String {
    format!(
        "{}: {}, {} messages, {:.3} s, {} topics",
        info.file.display(),
        human_bytes(info.file_bytes),
        info.messages,
        info.duration_ns as f64 * 1e-9,
        info.channels.len()
    )
}

pub fn human_bytes(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= 1024.0 * 1024.0 {
        format!("{:.2} MiB", b / (1024.0 * 1024.0))
    } else if b >= 1024.0 {
        format!("{:.2} KiB", b / 1024.0)
    } else {
        format!("{bytes} B")
    }
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

impl fmt::Display for McapInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "file:        {} ({})",
            self.file.display(),
            human_bytes(self.file_bytes)
        )?;
        writeln!(f, "library:     {}", self.library)?;
        writeln!(f, "profile:     {}", self.profile)?;
        writeln!(f, "messages:    {}", self.messages)?;
        writeln!(f, "duration:    {:.3} s", self.duration_ns as f64 * 1e-9)?;
        if let (Some(s), Some(e)) = (self.start_ns, self.end_ns) {
            writeln!(f, "start:       {}", seconds(s))?;
            writeln!(f, "end:         {}", seconds(e))?;
        }
        writeln!(
            f,
            "summary:     {}",
            if self.has_summary { "yes" } else { "no" }
        )?;
        if self.compression.is_empty() {
            writeln!(f, "chunks:      none")?;
        } else {
            writeln!(f, "compression:")?;
            for (name, c) in &self.compression {
                let name = if name.is_empty() { "none" } else { name };
                let ratio = 100.0 * c.compressed_bytes as f64 / c.uncompressed_bytes.max(1) as f64;
                writeln!(
                    f,
                    "\t{name}: {} chunks, {} → {} ({ratio:.1}%)",
                    c.chunks,
                    human_bytes(c.uncompressed_bytes),
                    human_bytes(c.compressed_bytes)
                )?;
            }
        }
        writeln!(f, "channels:")?;
        let width = self
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(0);
        for c in &self.channels {
            let rate = c.rate_hz.map_or("-".to_string(), |r| format!("{r:.2} Hz"));
            let schema = match (&c.schema_name, &c.schema_encoding) {
                (Some(n), Some(e)) => format!("{n} [{e}/{}]", c.message_encoding),
                _ => format!("no schema [{}]", c.message_encoding),
            };
            writeln!(
                f,
                "\t({}) {:width$}  {:>7} msgs ({rate:>10}) : {schema}",
                c.id, c.topic, c.messages
            )?;
        }
        writeln!(f, "schemas:     {}", self.schemas)?;
        writeln!(f, "attachments: {}", self.attachments.len())?;
        for a in &self.attachments {
            writeln!(
                f,
                "\t{} [{}] {}",
                a.name,
                a.media_type,
                human_bytes(a.bytes)
            )?;
        }
        writeln!(f, "metadata:    {}", self.metadata.len())?;
        for (name, entries) in &self.metadata {
            let text: Vec<String> = (entries.iter())
                .map(|(k, v)| format!("{k}={}", shown_value(v)))
                .collect();
            writeln!(f, "\t{name}: {}", text.join(", "))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::recording::layout::*;
    use crate::episode::recording::mcap_writer::{
        ChunkCompression, WriterOptions, episode_to_mcap_bytes,
    };
    use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};

    #[test]
    fn episode_info_counts_rates_and_chunks() {
        let episode = synthetic_episode(&SyntheticSpec::default());
        let options = WriterOptions {
            compression: ChunkCompression::Lz4,
            chunk_size_bytes: 8 << 10,
            ..Default::default()
        };
        let bytes = episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &options).unwrap();
        let info = mcap_info_bytes(&bytes, Path::new("e.mcap")).unwrap();
        assert_eq!(info.profile, "ros2");
        assert!(info.has_summary);
        // 20 steps × 5 streams + robot_description + camera_info + tf + instruction (the
        // synthetic URDF describes no arm: no /tf).
        assert_eq!(info.messages, 104);
        assert_eq!(info.duration_ns, 1_900_000_000);
        let image = info
            .channels
            .iter()
            .find(|c| c.topic == image_topic(DEFAULT_CAMERA))
            .unwrap();
        assert_eq!(image.messages, 20);
        assert!((image.rate_hz.unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(
            image.schema_name.as_deref(),
            Some("sensor_msgs/msg/CompressedImage")
        );
        assert!(info.compression["lz4"].chunks > 1);
        assert_eq!(info.attachments.len(), 2);
        assert_eq!(info.metadata["episode"]["task"], "cube_pad");
        let text = info.to_string();
        assert!(
            text.contains("/robot/ee_pose") && text.contains("10.00 Hz"),
            "{text}"
        );
        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(json["messages"], 104);
    }

    #[test]
    fn info_reads_any_mcap_including_schemaless_json_without_summary() {
        let mut writer = mcap::WriteOptions::new()
            .use_chunks(false)
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let channel = writer
            .add_channel(0, "/odom", "json", &BTreeMap::new())
            .unwrap();
        for (i, t) in [30u64, 10, 20].into_iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: t * 1_000_000,
                publish_time: t * 1_000_000,
            };
            writer
                .write_to_known_channel(&header, b"{\"x\":1}")
                .unwrap();
        }
        writer.finish().unwrap();
        let bytes = writer.into_inner().into_inner();
        let info = mcap_info_bytes(&bytes, Path::new("odom.mcap")).unwrap();
        assert!(!info.has_summary && info.compression.is_empty());
        assert_eq!(info.channels[0].schema_name, None);
        assert_eq!(info.channels[0].messages, 3);
        assert_eq!(info.duration_ns, 20_000_000);
        assert!((info.channels[0].rate_hz.unwrap() - 100.0).abs() < 1e-9);
        assert!(matches!(
            mcap_info_bytes(&bytes[..bytes.len() - 10], Path::new("odom.mcap")),
            Err(EpisodeError::Truncated { .. })
        ));
    }
}

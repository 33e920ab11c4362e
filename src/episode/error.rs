//! The one error type of episode I/O, normalization and datasets. Every variant names the file
//! (or artifact) it concerns and, where a message is at fault, its topic and log time, so a
//! user can find the place with `mcap cat` or Foxglove; `Display` says what to do about it.

use std::fmt;
use std::path::PathBuf;

/// Where in a log a problem sits: the last message read before it (for truncation and
/// corruption) or the offending message itself.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct LogPlace {
    pub topic: Option<String>,
    /// MCAP log time, nanoseconds (as recorded, not relative to the episode start).
    pub log_time_ns: Option<u64>,
}

impl fmt::Display for LogPlace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.topic, self.log_time_ns) {
            (Some(topic), Some(t)) => write!(f, "topic `{topic}` at log time {t} ns"),
            (Some(topic), None) => write!(f, "topic `{topic}`"),
            (None, Some(t)) => write!(f, "log time {t} ns"),
            (None, None) => write!(f, "before the first message"),
        }
    }
}

/// Errors of the episode module. No function of the module panics on bad input; it returns one
/// of these.
#[derive(Debug)]
pub enum EpisodeError {
    /// The file could not be opened, read or written.
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    /// The file ends in the middle of a record (a recorder killed mid-write, a partial copy).
    Truncated { file: PathBuf, after: LogPlace },
    /// A CRC stored in the file does not match its content.
    BadCrc {
        file: PathBuf,
        /// Which CRC: chunk, data section, summary section or attachment.
        section: &'static str,
        saved: u32,
        calculated: u32,
        after: LogPlace,
    },
    /// The bytes are not a valid MCAP file (bad magic, unparsable record, unknown compression).
    Malformed {
        file: PathBuf,
        detail: String,
        after: LogPlace,
    },
    /// A topic the episode layout requires is absent (or has no message).
    MissingTopic {
        file: PathBuf,
        topic: String,
        /// Topics that are present, to help spot a renamed camera.
        available: Vec<String>,
        /// The mapping role the topic plays (`image`, `joint_states`, …), when known.
        role: Option<&'static str>,
        /// Present topics whose message type fits the role: "map it with …".
        candidates: Vec<String>,
    },
    /// A topic carries a schema or message encoding other than the layout's.
    WrongSchema {
        file: PathBuf,
        topic: String,
        expected: String,
        found: String,
    },
    /// A message could not be decoded with its schema.
    BadMessage {
        file: PathBuf,
        place: LogPlace,
        detail: String,
    },
    /// Within a topic the sensor clock (header stamp) runs backwards or repeats while the log
    /// time advances: the stream cannot be placed on the control clock.
    NonMonotonicClock {
        file: PathBuf,
        place: LogPlace,
        previous_stamp_ns: u64,
        stamp_ns: u64,
    },
    /// A pose, joint position, width or action that is NaN or infinite, or a zero quaternion.
    NonFinite {
        file: PathBuf,
        place: LogPlace,
        field: &'static str,
    },
    /// A required stream has no sample within the maximum skew of some control steps.
    Gap {
        file: PathBuf,
        topic: String,
        /// Control-clock times (relative to the first step) of the first and last missing step.
        from_ns: u64,
        to_ns: u64,
        missing_steps: usize,
        max_skew_ns: u64,
    },
    /// Attachment or metadata missing or unreadable (URDF, calibration, episode metadata).
    BadMetadata { file: PathBuf, detail: String },
    /// A parameter is out of its domain (e.g. a zero control rate, a chunk length of 0).
    BadParameter { name: &'static str, detail: String },
    /// A dataset file that is not in the documented binary format.
    BadDataset { file: PathBuf, detail: String },
    /// Several problems of one recording, every one found in one pass (each one of the
    /// variants above).
    Invalid {
        file: PathBuf,
        problems: Vec<EpisodeError>,
    },
}

impl EpisodeError {
    /// Whether the file could not be read as MCAP at all (missing, truncated, corrupt): nothing
    /// in it could be checked. `episode check` exits 2 for these, 1 for the others.
    pub fn is_unreadable(&self) -> bool {
        matches!(
            self,
            EpisodeError::Io { .. }
                | EpisodeError::Truncated { .. }
                | EpisodeError::BadCrc { .. }
                | EpisodeError::Malformed { .. }
        )
    }

    /// The place of a problem (topic and log time) where it has one.
    pub fn place(&self) -> LogPlace {
        match self {
            EpisodeError::NonMonotonicClock { place, .. }
            | EpisodeError::NonFinite { place, .. }
            | EpisodeError::BadMessage { place, .. } => place.clone(),
            EpisodeError::Gap { topic, .. }
            | EpisodeError::MissingTopic { topic, .. }
            | EpisodeError::WrongSchema { topic, .. } => LogPlace {
                topic: Some(topic.clone()),
                log_time_ns: None,
            },
            _ => LogPlace::default(),
        }
    }

    /// The problems this error stands for: itself, or those of an `Invalid`.
    pub fn problems(&self) -> Vec<&EpisodeError> {
        match self {
            EpisodeError::Invalid { problems, .. } => problems.iter().collect(),
            other => vec![other],
        }
    }

    /// One error from the problems of `file`: the problem itself when there is one.
    pub fn from_problems(file: &std::path::Path, mut problems: Vec<EpisodeError>) -> Option<Self> {
        match problems.len() {
            0 => None,
            1 => problems.pop(),
            _ => Some(EpisodeError::Invalid {
                file: file.to_path_buf(),
                problems,
            }),
        }
    }

    /// The message without the file name and the hint, and the hint: a problem's two parts.
    pub fn message_and_fix(&self) -> (String, Option<String>) {
        let text = self.to_string();
        let file_prefix = match self {
            EpisodeError::Io { file, .. }
            | EpisodeError::Truncated { file, .. }
            | EpisodeError::BadCrc { file, .. }
            | EpisodeError::Malformed { file, .. }
            | EpisodeError::MissingTopic { file, .. }
            | EpisodeError::WrongSchema { file, .. }
            | EpisodeError::BadMessage { file, .. }
            | EpisodeError::NonMonotonicClock { file, .. }
            | EpisodeError::NonFinite { file, .. }
            | EpisodeError::Gap { file, .. }
            | EpisodeError::BadMetadata { file, .. }
            | EpisodeError::BadDataset { file, .. }
            | EpisodeError::Invalid { file, .. } => Some(format!("{}: ", show(file))),
            EpisodeError::BadParameter { .. } => None,
        };
        let body = match file_prefix {
            Some(prefix) => text.strip_prefix(&prefix).unwrap_or(&text).to_string(),
            None => text,
        };
        match body.split_once("\n\nhint: ") {
            Some((message, fix)) => (message.to_string(), Some(fix.to_string())),
            None => (body, None),
        }
    }
}

fn show(file: &std::path::Path) -> String {
    file.display().to_string()
}

impl fmt::Display for EpisodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use EpisodeError::*;
        match self {
            Io { file, source } => write!(f, "{}: {source}", show(file)),
            Truncated { file, after } => write!(
                f,
                "{}: truncated MCAP file (ends mid-record after {after})\n\nhint: re-copy the \
                 file, or recover the readable prefix with `mcap recover`",
                show(file)
            ),
            BadCrc {
                file,
                section,
                saved,
                calculated,
                after,
            } => write!(
                f,
                "{}: {section} CRC mismatch (stored {saved:08x}, computed {calculated:08x}) \
                 after {after}\n\nhint: the file is corrupted; re-copy it or try `mcap recover`",
                show(file)
            ),
            Malformed {
                file,
                detail,
                after,
            } => write!(
                f,
                "{}: not a valid MCAP file: {detail} (after {after})\n\nhint: the file is \
                 damaged or not MCAP: re-copy it, or recover the readable part with `mcap \
                 recover`",
                show(file)
            ),
            MissingTopic {
                file,
                topic,
                available,
                role,
                candidates,
            } => missing_topic(f, file, topic, available, *role, candidates),
            WrongSchema {
                file,
                topic,
                expected,
                found,
            } => write!(
                f,
                "{}: topic `{topic}` has schema `{found}`, the layout expects `{expected}`\n\nhint: \
                 map the role to a topic of that type in the mapping's [topics]",
                show(file)
            ),
            BadMessage {
                file,
                place,
                detail,
            } => {
                write!(
                    f,
                    "{}: undecodable message on {place}: {detail}",
                    show(file)
                )?;
                if !detail.contains("\n\nhint: ") {
                    write!(
                        f,
                        "\n\nhint: the message does not decode as its topic's type: check what \
                         publishes it, or leave the message out (e.g. `mcap filter`)"
                    )?;
                }
                Ok(())
            }
            NonMonotonicClock {
                file,
                place,
                previous_stamp_ns,
                stamp_ns,
            } => write!(
                f,
                "{}: non-monotonic clock on {place}: header stamp {stamp_ns} ns does not \
                 advance past the previous {previous_stamp_ns} ns\n\nhint: the recorder's clock \
                 jumped; re-stamp the stream or cut the episode there",
                show(file)
            ),
            NonFinite { file, place, field } => write!(
                f,
                "{}: `{field}` is NaN, infinite or a zero quaternion on {place}\n\nhint: the \
                 recorder published an invalid value: cut the episode before that message, or \
                 leave the message out (e.g. `mcap filter --end`)",
                show(file)
            ),
            Gap {
                file,
                topic,
                from_ns,
                to_ns,
                missing_steps,
                max_skew_ns,
            } => write!(
                f,
                "{}: topic `{topic}` has no message within {max_skew_ns} ns of {missing_steps} \
                 control step(s) from {from_ns} ns to {to_ns} ns (episode time)\n\nhint: raise \
                 `max_skew_ns` or set `on_gap = \"drop_steps\"`",
                show(file)
            ),
            BadMetadata { file, detail } => write!(f, "{}: {detail}", show(file)),
            BadParameter { name, detail } => write!(f, "parameter `{name}`: {detail}"),
            BadDataset { file, detail } => {
                write!(f, "{}: not a gra dataset file: {detail}", show(file))
            }
            Invalid { file, problems } => invalid(f, file, problems),
        }
    }
}

impl std::error::Error for EpisodeError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            EpisodeError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// `MissingTopic`'s text: the topic, the present ones, and the fix.
fn missing_topic(
    f: &mut fmt::Formatter<'_>,
    file: &std::path::Path,
    topic: &str,
    available: &[String],
    role: Option<&'static str>,
    candidates: &[String],
) -> fmt::Result {
    let what = match role {
        Some(role) => format!("topic `{topic}` (role `{role}`)"),
        None => format!("required topic `{topic}`"),
    };
    write!(
        f,
        "{}: {what} is missing; present topics: [{}]",
        show(file),
        available.join(", ")
    )?;
    match (role, candidates) {
        (Some(role), [first, ..]) => write!(
            f,
            "\n\nhint: map it with `{role} = \"{first}\"` in the mapping's [topics]{}",
            if candidates.len() > 1 {
                format!(" (topics of that type: {})", candidates.join(", "))
            } else {
                String::new()
            }
        ),
        (Some(role), []) => write!(
            f,
            "\n\nhint: record that topic, or name the recording's `{role}` topic in \
             the mapping's [topics] (docs/formats.md §1, \"Reading\")"
        ),
        (None, _) => write!(
            f,
            "\n\nhint: choose the camera with its topic, or see docs/formats.md for \
             the layout"
        ),
    }
}

/// `Invalid`'s text: every problem with its place and fix.
fn invalid(
    f: &mut fmt::Formatter<'_>,
    file: &std::path::Path,
    problems: &[EpisodeError],
) -> fmt::Result {
    write!(f, "{}: {} problems", show(file), problems.len())?;
    for problem in problems {
        let place = problem.place();
        let (message, fix) = problem.message_and_fix();
        let at = match (&place.topic, place.log_time_ns) {
            (Some(t), Some(ns)) if !message.contains(&ns.to_string()) => {
                format!("{t} @ {ns} ns: ")
            }
            (Some(t), None) if !message.contains(t.as_str()) => format!("{t}: "),
            _ => String::new(),
        };
        write!(f, "\n  - {at}{message}")?;
        if let Some(fix) = fix {
            write!(f, "\n    fix: {fix}")?;
        }
    }
    Ok(())
}

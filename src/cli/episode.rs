//! `gra-repro episode info|check|mapping-template PATH`: inspect MCAP files, rosbag2 folders
//! and folders of them (any folder the pipeline reads: its `*.mcap` files and rosbag2 folders,
//! `episode::recording::folder`).
//!
//! - `info` works on ANY valid MCAP, like `mcap info`: profile, topics, schemas, message
//!   counts, duration, rates, compression, attachments, metadata (long values by their size).
//!   A rosbag2 folder is summarized as one recording (its files merged), then one line per
//!   file; a folder of recordings gets one line per recording and a total. `--json` prints the
//!   `McapInfo` object (a rosbag2 folder: `{folder, summary, files}`; a folder of recordings:
//!   `{folder, recordings}`; `docs/formats.md` §1, "`info` and `check`").
//! - `check` validates a recording exactly as `data.real_dataset` reads it: the same reader,
//!   the same mapping (`--mapping`, default gra-repro's layout), the URDF for joint names and
//!   FK (`--robot`, default the episode's attachment) and the recipe's camera the recorded
//!   calibration must match (`--camera`). It lists every problem in one report with its topic,
//!   log time and fix; `--json` prints {`file`, `image_topic`, `steps`, `derived`,
//!   `problems`: [{`topic`, `log_time_ns`, `message`, `fix`}]}. Exit 0 when the recording is a
//!   valid episode, 1 when it has problems. On a folder of recordings every one is checked:
//!   one line each (a bad one followed by its problems and fixes), then a summary; `--json`
//!   prints {`folder`, `recordings`: [the report of each], `valid`, `with_problems`}; a
//!   recording that cannot be read is one with a problem there. Exit 1 if any has problems.
//! - `mapping-template` writes a mapping skeleton for a bag: every role filled with the present
//!   topic of its message type (the likeliest by name first), the others listed in comments.
//!
//! A file that cannot be read as MCAP at all (missing, truncated, bad CRC, bad magic), or a
//! mapping, URDF or camera file that does not parse, is bad input: exit 2 with the file and
//! the place on stderr.

use super::common::{CommandResult, EXIT_FAILED, Failure, json_text, print_data};
use crate::camera::Camera;
use crate::episode::recording::episode_check::problem;
use crate::episode::recording::mapping_template::mapping_template;
use crate::episode::recording::mcap_info::{self, McapInfo, mcap_info};
use crate::episode::recording::rosbag2_folder::{is_rosbag2_folder, rosbag2_files};
use crate::episode::recording::{CheckReport, folder};
use crate::episode::{EpisodeMapping, ReadOptions, ReadSetup, check_recording};
use crate::robot::Robot;
use clap::Subcommand;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Subcommand)]
pub enum EpisodeCommand {
    /// Topics, schemas, message counts, duration and rates of any MCAP file, a rosbag2 folder
    /// (its files as one recording) or a folder of recordings (one line each).
    Info {
        /// An MCAP file, a rosbag2 folder (`metadata.yaml`), or a folder of them.
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Validate recordings as the pipeline reads them: one MCAP file, a rosbag2 folder, or
    /// every recording of a folder (one line each, then a summary; exit 1 if any fails).
    Check {
        /// An MCAP file, a rosbag2 folder (`metadata.yaml`), or a folder of them.
        file: PathBuf,
        /// The reader mapping (`mappings/*.toml`); default: gra-repro's own layout.
        #[arg(long)]
        mapping: Option<PathBuf>,
        /// The URDF for joint names and FK; default: the episode's `robot.urdf` attachment.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The recipe's camera file: the recorded calibration must match it.
        #[arg(long)]
        camera: Option<PathBuf>,
        /// The instruction of a recording without `/instruction` or metadata (the node's
        /// `instruction`; overrides the mapping's).
        #[arg(long)]
        instruction: Option<String>,
        /// The task of a recording without metadata (the node's `task`).
        #[arg(long)]
        task: Option<String>,
        /// The camera of gra-repro's layout, when no mapping is given.
        #[arg(long, default_value = "third_person")]
        camera_name: String,
        /// The control rate the episode is checked for, Hz.
        #[arg(long, default_value_t = 10.0)]
        control_hz: f64,
        #[arg(long)]
        json: bool,
    },
    /// Write a reader mapping skeleton for a recording: each role filled with the present
    /// topic of its message type, the other candidates in comments.
    MappingTemplate {
        /// An MCAP file or a rosbag2 folder (`metadata.yaml`).
        bag: PathBuf,
        /// Write the mapping to this new file (default: print it).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn usage(e: impl std::fmt::Display) -> Failure {
    Failure::Usage(format!("error: {e}"))
}

fn info_output(out: &mut String, file: &Path, json: bool) -> CommandResult {
    if file.is_dir() && !is_rosbag2_folder(file) {
        return folder_info_output(out, file, json);
    }
    if !is_rosbag2_folder(file) {
        let info = mcap_info(file).map_err(usage)?;
        if json {
            out.push_str(&json_text(&info));
        } else {
            write!(out, "{info}").ok();
        }
        return Ok(ExitCode::SUCCESS);
    }
    let (summary, infos) = rosbag2_info(file)?;
    if json {
        out.push_str(&json_text(&serde_json::json!({
            "folder": file,
            "summary": summary,
            "files": infos,
        })));
    } else {
        writeln!(
            out,
            "{}: rosbag2 folder, {} file(s) in recording order",
            file.display(),
            infos.len()
        )
        .ok();
        for info in &infos {
            writeln!(out, "\t{}", mcap_info::one_line(info)).ok();
        }
        write!(out, "\n{summary}").ok();
    }
    Ok(ExitCode::SUCCESS)
}

/// A rosbag2 folder's files summarized one by one and as one recording.
fn rosbag2_info(folder: &Path) -> Result<(McapInfo, Vec<McapInfo>), Failure> {
    let files = rosbag2_files(folder).map_err(usage)?;
    let infos = files
        .iter()
        .map(|f| mcap_info(f).map_err(usage))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((mcap_info::merged(folder, &infos), infos))
}

/// The recordings of a folder, or why it has none (with its subfolders' recordings).
fn folder_recordings(dir: &Path) -> Result<Vec<PathBuf>, Failure> {
    let files = folder::recordings(dir).map_err(|e| {
        usage(format!(
            "{}: cannot list the folder: {}",
            dir.display(),
            crate::user_files::io_reason(&e)
        ))
    })?;
    if files.is_empty() {
        return Err(usage(match folder::nested_note(dir) {
            Some(note) => format!(
                "{}: holds no recording of its own: {note}\nhint: {}",
                dir.display(),
                folder::NESTED_HINT
            ),
            None => format!(
                "{}: holds no recording (no `*.mcap` file, no rosbag2 folder with \
                 `metadata.yaml`)",
                dir.display()
            ),
        }));
    }
    Ok(files)
}

fn folder_info_output(out: &mut String, dir: &Path, json: bool) -> CommandResult {
    let mut infos = Vec::new();
    for file in folder_recordings(dir)? {
        infos.push(match is_rosbag2_folder(&file) {
            true => rosbag2_info(&file)?.0,
            false => mcap_info(&file).map_err(usage)?,
        });
    }
    if json {
        out.push_str(&json_text(&serde_json::json!({
            "folder": dir,
            "recordings": infos,
        })));
        return Ok(ExitCode::SUCCESS);
    }
    for info in &infos {
        writeln!(out, "{}", mcap_info::one_line(info)).ok();
    }
    writeln!(
        out,
        "{} recording(s), {} messages, {:.3} s, {}",
        infos.len(),
        infos.iter().map(|i| i.messages).sum::<u64>(),
        infos.iter().map(|i| i.duration_ns).sum::<u64>() as f64 * 1e-9,
        mcap_info::human_bytes(infos.iter().map(|i| i.file_bytes).sum())
    )
    .ok();
    Ok(ExitCode::SUCCESS)
}

struct CheckInputs {
    mapping: Option<EpisodeMapping>,
    robot: Option<Robot>,
    camera: Option<Camera>,
}

fn check_inputs(
    mapping: Option<&Path>,
    robot: Option<&Path>,
    camera: Option<&Path>,
) -> Result<CheckInputs, Failure> {
    let mapping = match mapping {
        Some(path) => {
            let text = crate::user_files::read_regular_text(
                path,
                "a mapping file",
                crate::user_files::TEXT_FILE_MAX_BYTES,
            )
            .map_err(|e| usage(format!("{}: {e}", path.display())))?;
            Some(EpisodeMapping::from_toml(&text, path).map_err(usage)?)
        }
        None => None,
    };
    let robot = robot
        .map(|path| Robot::from_urdf_path(path).map_err(usage))
        .transpose()?;
    let camera = camera
        .map(|path| Camera::load(path).map_err(usage))
        .transpose()?;
    Ok(CheckInputs {
        mapping,
        robot,
        camera,
    })
}

/// Writes `text` to the new file `path`, refusing one that exists; failures in words.
fn write_new_file(path: &Path, text: &str) -> Result<(), Failure> {
    use std::io::Write as _;
    let failed = |e: std::io::Error| {
        usage(format!(
            "{}: {}{}",
            path.display(),
            crate::user_files::io_reason(&e),
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                "\nhint: choose another `--out` file, or remove that one first"
            } else {
                ""
            }
        ))
    };
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(failed)?;
    file.write_all(text.as_bytes()).map_err(failed)
}

fn episode_output(out: &mut String, command: &EpisodeCommand) -> CommandResult {
    match command {
        EpisodeCommand::Info { file, json } => info_output(out, file, *json),
        EpisodeCommand::MappingTemplate { bag, out: target } => {
            let text = mapping_template(bag).map_err(usage)?;
            match target {
                Some(path) => {
                    write_new_file(path, &text)?;
                    writeln!(
                        out,
                        "wrote {}: fill in what it leaves open, then `gra-repro episode check {} \
                         --mapping {}`",
                        path.display(),
                        bag.display(),
                        path.display()
                    )
                    .ok();
                }
                None => out.push_str(&text),
            }
            Ok(ExitCode::SUCCESS)
        }
        EpisodeCommand::Check {
            file,
            mapping,
            robot,
            camera,
            instruction,
            task,
            camera_name,
            control_hz,
            json,
        } => {
            let mut inputs = check_inputs(mapping.as_deref(), robot.as_deref(), camera.as_deref())?;
            if instruction.is_some() || task.is_some() {
                let mapping = inputs
                    .mapping
                    .get_or_insert_with(|| EpisodeMapping::gra_layout(camera_name));
                if instruction.is_some() {
                    mapping.episode.instruction = instruction.clone();
                }
                if task.is_some() {
                    mapping.episode.task = task.clone();
                }
            }
            let options = ReadOptions {
                camera: camera_name.clone(),
                control_hz: *control_hz,
                ..Default::default()
            };
            let setup = ReadSetup {
                mapping: inputs.mapping.as_ref(),
                robot: inputs.robot.as_ref(),
                camera: inputs.camera.as_ref(),
                ..Default::default()
            };
            if file.is_dir() && !is_rosbag2_folder(file) {
                return check_folder_output(out, file, &options, &setup, *json);
            }
            let report = check_recording(file, &options, &setup).map_err(usage)?;
            if *json {
                out.push_str(&json_text(&report));
            } else {
                write!(out, "{report}").ok();
            }
            Ok(if report.is_ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_FAILED)
            })
        }
    }
}

/// Checks every recording of `dir`: one line each (a bad one with its problems and fixes),
/// then the summary. An unreadable recording is one with a problem.
fn check_folder_output(
    out: &mut String,
    dir: &Path,
    options: &ReadOptions,
    setup: &ReadSetup<'_>,
    json: bool,
) -> CommandResult {
    let files = folder_recordings(dir)?;
    let mut reports = Vec::with_capacity(files.len());
    for file in &files {
        let report = match check_recording(file, options, setup) {
            Ok(report) => report,
            Err(error) => CheckReport {
                file: file.clone(),
                image_topic: String::new(),
                steps: 0,
                derived: Vec::new(),
                problems: vec![problem(&error)],
            },
        };
        reports.push(report);
    }
    let valid = reports.iter().filter(|r| r.is_ok()).count();
    let failed = reports.len() - valid;
    if json {
        out.push_str(&json_text(&serde_json::json!({
            "folder": dir,
            "recordings": reports,
            "valid": valid,
            "with_problems": failed,
        })));
    } else {
        for report in &reports {
            write!(out, "{report}").ok();
        }
        writeln!(
            out,
            "{} recording(s): {valid} valid, {failed} with problems",
            reports.len()
        )
        .ok();
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILED)
    })
}

pub fn episode(command: &EpisodeCommand) -> CommandResult {
    let mut out = String::new();
    let code = episode_output(&mut out, command)?;
    print_data(&out);
    Ok(code)
}

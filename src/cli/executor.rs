//! Which executor a `run` uses and its settings: `--executor local|slurm` (or
//! `GRA_REPRO_EXECUTOR`, or `[executor] kind` of the project file), and for Slurm the
//! `[executor.slurm]` table of `gra-repro.toml` at the project root, each field overridable on
//! the command line. The project file's `[store] source_mode` is the default of `run
//! --source-mode` (`source_mode` below).

use super::common::Failure;
use crate::engine::slurm::SlurmSettings;
use crate::recipe::project::find_project_root;
use crate::store::IngestMode;
use schemars::JsonSchema;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The project file's name, at the project root.
pub const PROJECT_FILE: &str = "gra-repro.toml";

/// Where nodes run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ExecutorKind {
    /// Threads of this process (`--jobs` at once).
    Local,
    /// One Slurm job per node that is neither cached nor local.
    Slurm,
}

/// The executor flags of `run`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExecutorArgs {
    /// Where nodes run (default: `[executor] kind` of gra-repro.toml, else `local`).
    #[arg(long, value_enum, env = "GRA_REPRO_EXECUTOR")]
    pub executor: Option<ExecutorKind>,
    /// With `--executor slurm`: submit every node and exit; a later `run` collects.
    #[arg(long)]
    pub detach: bool,
    /// Slurm partition (overrides `[executor.slurm] partition`).
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm account.
    #[arg(long)]
    pub account: Option<String>,
    /// Slurm QoS.
    #[arg(long)]
    pub qos: Option<String>,
    /// An extra `sbatch` option, e.g. `--sbatch-arg=--constraint=a100` (repeatable; added to
    /// the project file's).
    #[arg(long = "sbatch-arg", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Seconds between two looks at the Slurm queue.
    #[arg(long)]
    pub poll_interval: Option<f64>,
}

/// The project file: `[executor]` and `[store]`.
#[derive(Debug, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ProjectFile {
    #[serde(default)]
    pub executor: ExecutorFile,
    #[serde(default)]
    pub store: StoreFile,
}

/// `[store]`: how `source` nodes bring files in.
#[derive(Debug, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StoreFile {
    pub source_mode: Option<SourceMode>,
}

/// How a `source` node's files enter the store (README.md, "The store"). The node's key and
/// its object's bytes are the same in every mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SourceMode {
    /// A reflink where the file system can (XFS, Btrfs), else a copy; your file is untouched.
    Auto,
    /// Always a copy of the bytes.
    Copy,
    /// A reflink, else a read-only hard link to your file (same file system), else a copy.
    Link,
}

impl SourceMode {
    pub fn ingest_mode(self) -> IngestMode {
        match self {
            SourceMode::Auto => IngestMode::Auto,
            SourceMode::Copy => IngestMode::Copy,
            SourceMode::Link => IngestMode::Link,
        }
    }
}

/// The source mode of a run of `file`: the flag, else `[store] source_mode` of the project
/// file, else `auto`.
pub fn source_mode(file: &Path, flag: Option<SourceMode>) -> Result<IngestMode, Failure> {
    let mode = match flag {
        Some(mode) => mode,
        None => read_project_file(file)?
            .0
            .store
            .source_mode
            .unwrap_or(SourceMode::Auto),
    };
    Ok(mode.ingest_mode())
}

/// `[executor]`: the default kind and the Slurm settings.
#[derive(Debug, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExecutorFile {
    pub kind: Option<ExecutorKind>,
    #[serde(default)]
    pub slurm: SlurmSettings,
}

/// The executor this run uses.
pub enum Executor {
    Local,
    Slurm {
        settings: SlurmSettings,
        detach: bool,
    },
}

/// The executor for a run of `file`, from the flags and the project file.
pub fn choose(file: &Path, args: &ExecutorArgs) -> Result<Executor, Failure> {
    let (project, path) = read_project_file(file)?;
    let kind = args
        .executor
        .or(project.executor.kind)
        .unwrap_or(ExecutorKind::Local);
    if kind == ExecutorKind::Local {
        if args.detach {
            return Err(Failure::Usage(
                "error: `--detach` needs `--executor slurm` (a local run ends with its nodes)"
                    .into(),
            ));
        }
        return Ok(Executor::Local);
    }
    let mut settings = project.executor.slurm;
    for (field, value) in [
        (&mut settings.partition, &args.partition),
        (&mut settings.account, &args.account),
        (&mut settings.qos, &args.qos),
    ] {
        if value.is_some() {
            field.clone_from(value);
        }
    }
    settings
        .sbatch_args
        .extend(args.sbatch_args.iter().cloned());
    if let Some(poll) = args.poll_interval {
        settings.poll_interval_s = poll;
    }
    settings.validate().map_err(|why| {
        let place = path
            .as_ref()
            .map(|p| {
                format!(
                    " ({} or the command line)",
                    crate::recipe::sources::display_path(p)
                )
            })
            .unwrap_or_default();
        Failure::Usage(format!("error: the Slurm settings{place}: {why}"))
    })?;
    Ok(Executor::Slurm {
        settings,
        detach: args.detach,
    })
}

/// The project file of the project holding `file`, if there is one.
fn read_project_file(file: &Path) -> Result<(ProjectFile, Option<PathBuf>), Failure> {
    let Some(path) = find_project_root(file).map(|root| root.join(PROJECT_FILE)) else {
        return Ok((ProjectFile::default(), None));
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok((ProjectFile::default(), None));
        }
        Err(e) => {
            return Err(Failure::Usage(format!(
                "error: cannot read {}: {e}",
                path.display()
            )));
        }
    };
    let project: ProjectFile = toml::from_str(&text).map_err(|e| {
        Failure::Usage(format!(
            "error: {}: {e}\nhelp: the project file holds `[executor]` (`kind = \"local\"` or \
             `\"slurm\"`), `[executor.slurm]` (partition, account, qos, sbatch_args, \
             poll_interval_s, program) and `[store]` (`source_mode = \"auto\"`, `\"copy\"` or \
             `\"link\"`); see README.md, \"Running on a cluster\" and \"The store\"",
            crate::recipe::sources::display_path(&path)
        ))
    })?;
    Ok((project, Some(path)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_project_file_reads_its_slurm_table() {
        let project: ProjectFile = toml::from_str(
            "[executor]\nkind = \"slurm\"\n[executor.slurm]\npartition = \"gpu\"\n\
             sbatch_args = [\"--constraint=a100\"]\npoll_interval_s = 5\n",
        )
        .unwrap();
        assert_eq!(project.executor.kind, Some(ExecutorKind::Slurm));
        assert_eq!(project.executor.slurm.partition.as_deref(), Some("gpu"));
        assert_eq!(project.executor.slurm.poll_interval_s, 5.0);
        assert!(toml::from_str::<ProjectFile>("[executor.slurm]\npartiton = \"x\"\n").is_err());
    }

    #[test]
    fn the_project_file_reads_its_source_mode() {
        let project: ProjectFile = toml::from_str("[store]\nsource_mode = \"link\"\n").unwrap();
        assert_eq!(project.store.source_mode, Some(SourceMode::Link));
        assert_eq!(ProjectFile::default().store.source_mode, None);
        assert!(toml::from_str::<ProjectFile>("[store]\nsource_mode = \"symlink\"\n").is_err());
    }
}

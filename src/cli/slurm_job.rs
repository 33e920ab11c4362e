//! `gra-repro slurm-job NAME` (hidden): what a Slurm job of the Slurm executor runs. Builds
//! the node of job `NAME` from its specification in the store's jobs/ folder
//! (`engine::slurm::job_spec`); exit 0 when the node is in the store, 1 when it failed (the
//! error on stderr, which Slurm writes into the job's log).

use super::Cli;
use super::common::{CommandResult, Failure, open_store};
use std::process::ExitCode;

pub fn slurm_job(cli: &Cli, name: &str) -> CommandResult {
    let registry = crate::ops::registry();
    let store = open_store(cli, None)?;
    match crate::engine::slurm::run_job(&store, &registry, name) {
        Ok(key) => {
            println!("node {key} is in the store");
            Ok(ExitCode::SUCCESS)
        }
        Err(error) => Err(Failure::Failed(format!("error: job `{name}`: {error}"))),
    }
}

//! The Slurm executor's settings: the `[executor.slurm]` table of the project file
//! (`gra-repro.toml` at the project root), each overridable on the command line. Documented in
//! README.md ("Running on a cluster").

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// How jobs are submitted and watched.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlurmSettings {
    /// `sbatch --partition`.
    #[serde(default)]
    pub partition: Option<String>,
    /// `sbatch --account`.
    #[serde(default)]
    pub account: Option<String>,
    /// `sbatch --qos`.
    #[serde(default)]
    pub qos: Option<String>,
    /// More `sbatch` options, passed as written (e.g. `["--constraint=a100"]`).
    #[serde(default)]
    pub sbatch_args: Vec<String>,
    /// Seconds between two looks at the queue (default 2).
    #[serde(default = "default_poll_interval")]
    pub poll_interval_s: f64,
    /// The gra-repro binary a job runs, on the shared filesystem (default: this binary).
    #[serde(default)]
    pub program: Option<PathBuf>,
}

fn default_poll_interval() -> f64 {
    2.0
}

impl Default for SlurmSettings {
    fn default() -> Self {
        SlurmSettings {
            partition: None,
            account: None,
            qos: None,
            sbatch_args: Vec::new(),
            poll_interval_s: default_poll_interval(),
            program: None,
        }
    }
}

impl SlurmSettings {
    /// The first problem with the settings, if any.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.poll_interval_s.is_finite()
            && self.poll_interval_s >= 0.05
            && self.poll_interval_s <= 600.0)
        {
            return Err(format!(
                "`poll_interval_s` is {}; it must be from 0.05 to 600 seconds",
                self.poll_interval_s
            ));
        }
        Ok(())
    }
}

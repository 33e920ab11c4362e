//! Slurm's own command-line clients, run as programs: `sbatch` submits, `squeue` (then
//! `sacct`, where accounting is on) says what became of a job, `scancel` cancels. Nothing here
//! schedules: Slurm does.

use super::settings::SlurmSettings;
use crate::engine::resources::Resources;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// A Slurm job id.
pub type JobId = u64;

/// What Slurm says of a job.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JobState {
    /// `PENDING`, `RUNNING`, `COMPLETED`, `FAILED`, `CANCELLED`, `TIMEOUT`, `PREEMPTED`, …
    pub state: String,
    /// Slurm's reason (`TimeLimit`, `NonZeroExitCode`, `Dependency`, …), or empty.
    pub reason: String,
}

impl JobState {
    /// The job will not run again: it completed, failed or was ended.
    pub fn is_finished(&self) -> bool {
        !matches!(
            self.state.as_str(),
            "PENDING"
                | "RUNNING"
                | "CONFIGURING"
                | "COMPLETING"
                | "SUSPENDED"
                | "REQUEUED"
                | "REQUEUE_HOLD"
                | "REQUEUE_FED"
                | "RESIZING"
                | "SIGNALING"
                | "STAGE_OUT"
                | "STOPPED"
        )
    }

    pub fn is_success(&self) -> bool {
        self.state == "COMPLETED"
    }

    /// `TIMEOUT (TimeLimit)`.
    pub fn describe(&self) -> String {
        if self.reason.is_empty() || self.reason == "None" {
            self.state.clone()
        } else {
            format!("{} ({})", self.state, self.reason)
        }
    }
}

/// One job to submit.
pub struct Submission<'a> {
    pub name: &'a str,
    pub script: &'a Path,
    pub log: &'a Path,
    pub resources: &'a Resources,
    /// Jobs that must complete successfully first (`--dependency=afterok:…`).
    pub after: &'a [JobId],
}

/// The `sbatch` options of a submission, in a fixed order.
pub fn sbatch_args(settings: &SlurmSettings, job: &Submission<'_>) -> Vec<String> {
    let r = job.resources;
    let mut args = vec![
        "--parsable".to_string(),
        format!("--job-name={}", job.name),
        format!("--output={}", job.log.display()),
        "--open-mode=append".to_string(),
        "--nodes=1".to_string(),
        "--ntasks=1".to_string(),
        format!("--cpus-per-task={}", r.cpus),
        format!("--mem={}M", r.mem_mib()),
        format!("--time={}", r.slurm_time()),
    ];
    if r.gpus > 0 {
        args.push(format!("--gres=gpu:{}", r.gpus));
    }
    for (flag, value) in [
        ("--partition", &settings.partition),
        ("--account", &settings.account),
        ("--qos", &settings.qos),
    ] {
        if let Some(value) = value {
            args.push(format!("{flag}={value}"));
        }
    }
    if !job.after.is_empty() {
        let ids: Vec<String> = job.after.iter().map(|id| id.to_string()).collect();
        args.push(format!("--dependency=afterok:{}", ids.join(":")));
        // A dependency that fails makes the dependent impossible: Slurm ends it at once
        // instead of leaving it pending for ever.
        args.push("--kill-on-invalid-dep=yes".to_string());
    }
    args.extend(settings.sbatch_args.iter().cloned());
    args.push(job.script.display().to_string());
    args
}

/// Submits a job; its id.
pub fn submit(settings: &SlurmSettings, job: &Submission<'_>) -> Result<JobId, String> {
    let args = sbatch_args(settings, job);
    let output = run_client("sbatch", &args)?;
    let text = output.trim();
    // `--parsable` prints `id` or `id;cluster`.
    let id = text.split(';').next().unwrap_or_default();
    id.parse()
        .map_err(|_| format!("sbatch printed `{text}` where a job id was expected"))
}

/// The state of each of `ids` that Slurm still knows (`squeue`, finished jobs included while
/// the controller keeps them, then `sacct` where accounting is on). Ids neither knows are left
/// out.
pub fn states(ids: &[JobId]) -> Result<BTreeMap<JobId, JobState>, String> {
    let mut states = BTreeMap::new();
    for chunk in ids.chunks(500) {
        let list: Vec<String> = chunk.iter().map(|id| id.to_string()).collect();
        let args = [
            "--noheader".to_string(),
            "--states=all".to_string(),
            format!("--jobs={}", list.join(",")),
            "--format=%i|%T|%r".to_string(),
        ];
        match run_client("squeue", &args) {
            Ok(text) => states.extend(parse_squeue(&text)),
            // One id the controller has forgotten makes squeue refuse the lot.
            Err(error) if error.contains("Invalid job id") => {}
            Err(error) => return Err(error),
        }
    }
    let missing: Vec<JobId> = ids
        .iter()
        .copied()
        .filter(|id| !states.contains_key(id))
        .collect();
    if !missing.is_empty() {
        states.extend(sacct_states(&missing));
    }
    Ok(states)
}

/// Live jobs (pending or running) whose names start with `prefix`: name → id.
pub fn live_jobs(prefix: &str) -> Result<BTreeMap<String, JobId>, String> {
    let user = std::env::var("USER")
        .ok()
        .filter(|u| !u.is_empty())
        .unwrap_or_else(current_user);
    let args = [
        "--noheader".to_string(),
        format!("--user={user}"),
        "--states=PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED".to_string(),
        "--format=%i|%j".to_string(),
    ];
    let text = run_client("squeue", &args)?;
    let mut jobs = BTreeMap::new();
    for line in text.lines() {
        if let Some((id, name)) = line.trim().split_once('|')
            && name.starts_with(prefix)
            && let Ok(id) = id.parse::<JobId>()
        {
            // The newest job of a name wins (ids grow).
            let entry = jobs.entry(name.to_string()).or_insert(id);
            *entry = (*entry).max(id);
        }
    }
    Ok(jobs)
}

/// Cancels `ids` (`scancel`); jobs already finished are no error.
pub fn cancel(ids: &[JobId]) -> Result<(), String> {
    if ids.is_empty() {
        return Ok(());
    }
    let args: Vec<String> = ids.iter().map(|id| id.to_string()).collect();
    run_client("scancel", &args).map(|_| ())
}

/// `id|STATE|reason` lines.
fn parse_squeue(text: &str) -> BTreeMap<JobId, JobState> {
    let mut states = BTreeMap::new();
    for line in text.lines() {
        let mut fields = line.trim().split('|');
        let (Some(id), Some(state)) = (fields.next(), fields.next()) else {
            continue;
        };
        // Array and het-job ids (`12_3`, `12+0`) are not ours.
        if let Ok(id) = id.parse::<JobId>() {
            states.insert(
                id,
                JobState {
                    state: state.to_string(),
                    reason: fields.next().unwrap_or_default().to_string(),
                },
            );
        }
    }
    states
}

/// What accounting knows of jobs the controller has forgotten; empty where accounting is off.
fn sacct_states(ids: &[JobId]) -> BTreeMap<JobId, JobState> {
    let list: Vec<String> = ids.iter().map(|id| id.to_string()).collect();
    let args = [
        "--noheader".to_string(),
        "--parsable2".to_string(),
        "--allocations".to_string(),
        format!("--jobs={}", list.join(",")),
        "--format=JobID,State,ExitCode".to_string(),
    ];
    let Ok(text) = run_client("sacct", &args) else {
        return BTreeMap::new();
    };
    let mut states = BTreeMap::new();
    for line in text.lines() {
        let fields: Vec<&str> = line.trim().split('|').collect();
        if let [id, state, exit] = fields[..]
            && let Ok(id) = id.parse::<JobId>()
        {
            // `CANCELLED by 0` → `CANCELLED`.
            let state = state.split_whitespace().next().unwrap_or_default();
            states.insert(
                id,
                JobState {
                    state: state.to_string(),
                    reason: format!("exit code {exit}"),
                },
            );
        }
    }
    states
}

fn current_user() -> String {
    Command::new("id")
        .arg("-un")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// Runs a Slurm client; its stdout, or an error with its stderr and the fix when it is missing.
fn run_client(program: &str, args: &[String]) -> Result<String, String> {
    let output = Command::new(program).args(args).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            format!(
                "`{program}` is not on PATH: install Slurm's client tools (Debian: \
                 `apt-get install slurm-client`), or run with `--executor local`"
            )
        } else {
            format!("cannot run `{program}`: {e}")
        }
    })?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        return Err(format!(
            "`{program}` failed ({}): {}",
            output.status,
            stderr.trim()
        ));
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squeue_lines_are_read_and_foreign_ids_skipped() {
        let states =
            parse_squeue("12|TIMEOUT|TimeLimit\n13_1|RUNNING|None\n14|PENDING|Dependency\n");
        assert_eq!(states.len(), 2);
        assert_eq!(states[&12].describe(), "TIMEOUT (TimeLimit)");
        assert!(states[&12].is_finished() && !states[&12].is_success());
        assert!(!states[&14].is_finished());
    }

    #[test]
    fn sbatch_options_carry_resources_dependencies_and_settings() {
        let settings = SlurmSettings {
            partition: Some("gpu".into()),
            sbatch_args: vec!["--constraint=a100".into()],
            ..SlurmSettings::default()
        };
        let resources = Resources {
            gpus: 1,
            ..Resources::training()
        };
        let args = sbatch_args(
            &settings,
            &Submission {
                name: "gra-x",
                script: Path::new("/s/job.sh"),
                log: Path::new("/s/job.log"),
                resources: &resources,
                after: &[4, 5],
            },
        );
        for expected in [
            "--job-name=gra-x",
            "--cpus-per-task=2",
            "--mem=4096M",
            "--time=0-04:00:00",
            "--gres=gpu:1",
            "--partition=gpu",
            "--dependency=afterok:4:5",
            "--kill-on-invalid-dep=yes",
        ] {
            assert!(
                args.contains(&expected.to_string()),
                "{expected} in {args:?}"
            );
        }
        assert_eq!(args[args.len() - 2], "--constraint=a100");
        assert_eq!(args.last().map(String::as_str), Some("/s/job.sh"));
    }
}

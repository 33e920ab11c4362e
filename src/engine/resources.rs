//! What a node asks of the machine that runs it: cores, memory, GPUs, wall time, and whether it
//! is small enough to run in the coordinating process. Each op has defaults
//! ([`crate::engine::op::TypedOp::resources`]); a recipe overrides them per node with a
//! `resources = { … }` table beside `op` and `in`. Resources never enter a node's id or key:
//! the same computation asked for with more memory is the same node, so it is cached once.
//!
//! The local executor uses `cpus` as the node's thread count only through `--jobs`; the Slurm
//! executor (`engine::slurm`) turns them into `sbatch` options.

use crate::recipe::resources::ResourceRequest;

/// The resources of one node, defaults and recipe overrides applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resources {
    /// Cores (Slurm `--cpus-per-task`); the node's thread count on a cluster.
    pub cpus: u32,
    /// Memory in GiB (Slurm `--mem`).
    pub mem_gb: f64,
    /// GPUs (Slurm `--gres=gpu:N`).
    pub gpus: u32,
    /// Wall-time limit in seconds (Slurm `--time`).
    pub time_s: u64,
    /// Run in the coordinating process even under a cluster executor (small nodes: a source's
    /// hash, a table's rendering), so a cached table never waits on a scheduler.
    pub local: bool,
}

impl Default for Resources {
    /// One core, 2 GiB, no GPU, one hour, on the cluster.
    fn default() -> Self {
        Resources {
            cpus: 1,
            mem_gb: 2.0,
            gpus: 0,
            time_s: 3600,
            local: false,
        }
    }
}

impl Resources {
    /// Small bookkeeping nodes that run where the coordinator runs.
    pub fn local() -> Self {
        Resources {
            local: true,
            ..Resources::default()
        }
    }

    /// A training or an evaluation: two cores, 4 GiB, four hours.
    pub fn training() -> Self {
        Resources {
            cpus: 2,
            mem_gb: 4.0,
            time_s: 4 * 3600,
            ..Resources::default()
        }
    }

    /// These resources with what a recipe asked for in place of the defaults.
    pub fn with_request(self, request: &ResourceRequest) -> Self {
        Resources {
            cpus: request.cpus.unwrap_or(self.cpus),
            mem_gb: request.mem_gb.unwrap_or(self.mem_gb),
            gpus: request.gpus.unwrap_or(self.gpus),
            time_s: request.time_s.unwrap_or(self.time_s),
            local: request.local.unwrap_or(self.local),
        }
    }

    /// The wall time as Slurm writes it: `D-HH:MM:SS`.
    pub fn slurm_time(&self) -> String {
        let s = self.time_s.max(1);
        format!(
            "{}-{:02}:{:02}:{:02}",
            s / 86_400,
            s % 86_400 / 3600,
            s % 3600 / 60,
            s % 60
        )
    }

    /// The memory in MiB, rounded up (Slurm `--mem` takes whole megabytes).
    pub fn mem_mib(&self) -> u64 {
        (self.mem_gb * 1024.0).ceil().max(1.0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_replaces_only_the_fields_it_names() {
        let request = ResourceRequest {
            gpus: Some(2),
            time_s: Some(90),
            ..ResourceRequest::default()
        };
        let r = Resources::training().with_request(&request);
        assert_eq!((r.cpus, r.gpus, r.time_s, r.local), (2, 2, 90, false));
        assert_eq!(r.mem_gb, 4.0);
    }

    #[test]
    fn time_and_memory_are_written_as_slurm_reads_them() {
        let r = Resources {
            time_s: 86_400 + 2 * 3600 + 3 * 60 + 4,
            mem_gb: 1.5,
            ..Resources::default()
        };
        assert_eq!(r.slurm_time(), "1-02:03:04");
        assert_eq!(r.mem_mib(), 1536);
    }
}

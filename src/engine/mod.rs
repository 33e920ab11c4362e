//! The engine: graphs from recipes, keys, plans, parallel execution with caching,
//! verification against a clean rebuild and the lock, semantic diffs and provenance.
//!
//! It knows ops only through [`op::Op`] and [`registry::Registry`], and stores only through
//! `crate::store`.

pub mod canonical;
#[cfg(test)]
mod code_graph;
pub mod cores;
pub mod cost;
pub mod diff;
pub mod execute;
pub mod export;
pub mod fingerprint;
pub mod graph;
pub mod json_diff;
pub mod key;
pub mod lock;
pub mod node;
pub mod op;
pub mod op_error;
pub mod paths;
pub mod plan;
pub mod process_groups;
pub mod progress;
pub mod provenance;
pub mod registry;
pub mod resources;
pub mod run_context;
mod schedule;
pub mod schema;
pub mod slurm;
pub mod target;
pub mod verify;

//! Integration tests of the `gra-repro` command line: one binary, one module per feature.
//! Each test builds a small project in a temporary folder (see `support`) and snapshots the
//! command's exit status, stdout and stderr with insta, filtering paths, digests and times.

mod support;

mod cache;
mod concurrency;
mod crash;
mod diff;
mod errors;
mod exec_isolation;
mod export;
mod fuzz_readers;
mod fuzz_recipes;
mod geometry_ops;
mod hardening;
mod inspect;
mod integrity;
mod keys;
mod layering;
mod lerobot_ops;
mod measure_columns;
mod pipeline_ops;
mod plan;
mod replicates;
mod rlds;
mod run;
mod schema;
mod show_gc;
mod slurm;
mod source_mode;
mod train_ops;
mod user_bags;
mod verify;

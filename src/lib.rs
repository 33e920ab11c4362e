//! gra-repro: the GRA paper's pipeline as content-addressed recipe nodes.
//!
//! Layers, top to bottom; a layer uses only those drawn below it (ARCHITECTURE.md draws the
//! same picture, `tests/layering.rs` holds the code to it):
//!
//! - `cli`: the commands, printing and exit codes;
//! - `ops`: one file per op, thin typed adapters between the engine and the domain; the
//!   registry is their list;
//! - `engine`: graphs, keys, plans, execution, verification; it knows ops only through its
//!   `Op` trait and the `Registry` value it is handed;
//! - `recipe` (files to node specifications) and `store` (content-addressed storage), side by
//!   side: neither imports the other; `recipe` borrows from the domain only the report's
//!   table format, which a table file carries, and `store` imports no other module;
//! - the domain libraries (`artifact_formats`, `camera`, `episode`, `geometry`, `hand`,
//!   `image`, `policy`, `report`, `robot`, `user_files`, `world`), which import no layer
//!   above.

pub mod artifact_formats;
pub mod camera;
pub mod episode;
pub mod geometry;
pub mod hand;
pub mod image;
pub mod policy;
pub mod recipe;
pub mod robot;
pub mod store;
pub mod user_files;
pub mod world;

pub mod cli;
pub mod engine;
pub mod ops;
pub mod report;

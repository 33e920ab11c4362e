//! The embedded world: a fully simulated tabletop that stands in for the paper's Franka FR3,
//! RealSense camera, human demonstrators and video generator, so every step of the pipeline
//! runs on a laptop. Everything here is simulated; results measured in it are a simulated
//! reproduction, not the paper's robot numbers.
//!
//! Files, in pipeline order:
//! - what is on the table: `task` (objects, targets, instructions), `shape` (primitives and
//!   their meshes);
//! - the robot: `arm` (the kinematics trait, and an FR3 straight from the DH table used as an
//!   independent reference), `urdf_arm` (the default: `robots/fr3.urdf` through `crate::robot`);
//! - the stepped world: `scene` (workspace, seeded initial states, the shipped camera),
//!   `object_rules` (grasp, settle, success), `tabletop` (10 Hz delta-EE control through IK);
//! - pixels: `scene_primitives`, `render` (z-buffered, Lambert-lit rasteriser), `pictures`
//!   (scene PNG, contact sheets, Fig. B2 waypoint overlay);
//! - data: `operator` and `teleop` (scripted teleoperation → `crate::episode::Episode`),
//!   `human_hand`, `human_demo` and `hamer_noise` (human demos → `crate::hand::HandTrack` plus
//!   the true path), `generator` (the Wan 2.2 + Mitty stand-in);
//! - evaluation: `evaluate` (the `Policy` trait and the paper's closed-loop protocol),
//!   `recorded_trials` (human-judged real-robot trials into the same result).
//!
//! Pure library: no I/O beyond reading a recorded-trials file, no clock, every random draw
//! from an explicit seed; the same inputs give the same bytes.

pub mod arm;
pub mod demo_record;
pub mod error;
pub mod evaluate;
pub mod generator;
pub mod hamer_noise;
pub mod human_demo;
pub mod human_hand;
pub mod object_rules;
pub mod operator;
pub mod pictures;
pub mod protocol;
pub mod recorded_trials;
pub mod render;
pub mod scene;
pub mod scene_primitives;
pub mod shape;
pub mod tabletop;
pub mod task;
pub mod teleop;
pub mod urdf_arm;

pub use error::WorldError;

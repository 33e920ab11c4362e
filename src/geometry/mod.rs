//! The geometric path Φ = π_cam ∘ FK ∘ IK ∘ retarget: future waypoints in normalized image
//! coordinates (`waypoints`), replay on the twin with limits and collisions (`replay`), the
//! whole derivation for one hand track with its report (`derive`), delta actions from any EE
//! trajectory (`actions`) and straight from a hand track (`retarget_actions`). Domain code:
//! knows nothing of recipes or stores.

pub mod actions;
pub mod derive;
pub mod error;
pub mod replay;
pub mod retarget_actions;
pub mod waypoints;

pub use derive::{
    DeriveParams, DeriveReport, DerivedEpisode, IkFailure, WaypointDeriver, derive_waypoints,
};
pub use error::GeometryError;
pub use replay::{BlockedFrame, Replay, ReplayParams, Twin};
pub use retarget_actions::retarget_actions;
pub use waypoints::{
    DEFAULT_HORIZON, ImagePath, Waypoints, project_path, waypoints_from_normalized,
    waypoints_from_poses, waypoints_from_positions,
};

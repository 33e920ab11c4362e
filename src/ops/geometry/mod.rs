//! Ops of the geometric path: the EE path derived from hands (for the waypoints y^s),
//! retargeted delta actions and camera calibration.

pub mod calibrate;
pub mod derive_waypoints;
pub mod retarget_actions;

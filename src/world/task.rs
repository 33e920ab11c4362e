//! The three tabletop tasks of the paper (cube→pad, cup→coaster, mango→plate): the shapes and
//! sizes of their objects and targets, colours, and the instruction given to the policy.
//!
//! Sizes follow the real objects: a 5 cm cube, a 7 cm × 9 cm cup, a 10 × 7 × 7 cm mango; a thin
//! 12 cm square pad, a 10 cm coaster and a 22 cm plate. Metres throughout.

use super::shape::Shape;

/// One of the paper's pick-and-place tasks.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    CubePad,
    CupCoaster,
    MangoPlate,
}

/// How the object may be grasped and how it looks.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSpec {
    pub name: &'static str,
    /// Shape in the object's frame: origin at the centre of its footprint on the support,
    /// z up (so the object's bottom is at local z = 0).
    pub shape: Shape,
    /// Height of the object, metres.
    pub height_m: f64,
    /// Rotational symmetry about z, radians (π/2 for the cube, 0 meaning "any angle").
    pub yaw_symmetry_rad: f64,
    /// Height above the object's bottom where a person would pinch it, metres.
    pub grasp_height_m: f64,
    pub colour: [u8; 3],
}

/// The target the object must rest on.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetSpec {
    pub name: &'static str,
    pub shape: Shape,
    /// Thickness (the object rests at this height above the table), metres.
    pub height_m: f64,
    /// The footprint in which the object's centre must come to rest, as a radius (disc) or a
    /// half side (square), metres.
    pub footprint_half_size_m: f64,
    pub square: bool,
    pub colour: [u8; 3],
}

impl Task {
    pub const ALL: [Task; 3] = [Task::CubePad, Task::CupCoaster, Task::MangoPlate];

    /// The identifier used in recipes and episode ids (`cube_pad`, …).
    pub fn id(self) -> &'static str {
        match self {
            Task::CubePad => "cube_pad",
            Task::CupCoaster => "cup_coaster",
            Task::MangoPlate => "mango_plate",
        }
    }

    /// The instruction text, as the paper phrases its prompts.
    pub fn instruction(self) -> &'static str {
        match self {
            Task::CubePad => "put the cube on the pad",
            Task::CupCoaster => "put the cup on the coaster",
            Task::MangoPlate => "put the mango on the plate",
        }
    }

    pub fn object(self) -> ObjectSpec {
        match self {
            Task::CubePad => ObjectSpec {
                name: "cube",
                shape: Shape::Box {
                    half_extents_m: [0.025, 0.025, 0.025],
                    centre_m: [0.0, 0.0, 0.025],
                },
                height_m: 0.05,
                yaw_symmetry_rad: std::f64::consts::FRAC_PI_2,
                grasp_height_m: 0.03,
                colour: [200, 40, 40],
            },
            Task::CupCoaster => ObjectSpec {
                name: "cup",
                shape: Shape::Cylinder {
                    radius_m: 0.035,
                    half_height_m: 0.045,
                    centre_m: [0.0, 0.0, 0.045],
                },
                height_m: 0.09,
                yaw_symmetry_rad: 0.0,
                grasp_height_m: 0.055,
                colour: [50, 90, 200],
            },
            Task::MangoPlate => ObjectSpec {
                name: "mango",
                shape: Shape::Ellipsoid {
                    radii_m: [0.05, 0.035, 0.035],
                    centre_m: [0.0, 0.0, 0.035],
                },
                height_m: 0.07,
                yaw_symmetry_rad: std::f64::consts::PI,
                grasp_height_m: 0.04,
                colour: [235, 170, 40],
            },
        }
    }

    pub fn target(self) -> TargetSpec {
        match self {
            Task::CubePad => TargetSpec {
                name: "pad",
                shape: Shape::Box {
                    half_extents_m: [0.06, 0.06, 0.0025],
                    centre_m: [0.0, 0.0, 0.0025],
                },
                height_m: 0.005,
                footprint_half_size_m: 0.06,
                square: true,
                colour: [40, 150, 70],
            },
            Task::CupCoaster => TargetSpec {
                name: "coaster",
                shape: Shape::Cylinder {
                    radius_m: 0.05,
                    half_height_m: 0.003,
                    centre_m: [0.0, 0.0, 0.003],
                },
                height_m: 0.006,
                footprint_half_size_m: 0.05,
                square: false,
                colour: [120, 80, 45],
            },
            Task::MangoPlate => TargetSpec {
                name: "plate",
                shape: Shape::Cylinder {
                    radius_m: 0.11,
                    half_height_m: 0.0075,
                    centre_m: [0.0, 0.0, 0.0075],
                },
                height_m: 0.015,
                footprint_half_size_m: 0.11,
                square: false,
                colour: [235, 235, 230],
            },
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

impl std::str::FromStr for Task {
    type Err = super::WorldError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Task::ALL
            .into_iter()
            .find(|task| task.id() == text)
            .ok_or_else(|| super::WorldError::InvalidParameter {
                name: "task".to_string(),
                value: text.to_string(),
                expected: "one of cube_pad, cup_coaster, mango_plate".to_string(),
            })
    }
}

impl TargetSpec {
    /// Whether a point at `offset` (object centre minus target centre, in the target's frame,
    /// metres) lies over the target's top surface.
    pub fn contains(&self, offset_xy_m: [f64; 2]) -> bool {
        if self.square {
            offset_xy_m[0].abs() <= self.footprint_half_size_m
                && offset_xy_m[1].abs() <= self.footprint_half_size_m
        } else {
            offset_xy_m[0].hypot(offset_xy_m[1]) <= self.footprint_half_size_m
        }
    }
}

impl ObjectSpec {
    /// Width of the object along a horizontal direction at angle `angle_rad` in its own frame,
    /// at the grasp height: what the fingers close to, metres.
    pub fn width_along_m(&self, angle_rad: f64) -> f64 {
        let (s, c) = angle_rad.sin_cos();
        match self.shape {
            Shape::Box { half_extents_m, .. } => {
                // Support width of a rectangle along a direction: 2(|c|·hx + |s|·hy).
                2.0 * (c.abs() * half_extents_m[0] + s.abs() * half_extents_m[1])
            }
            Shape::Cylinder { radius_m, .. } => 2.0 * radius_m,
            Shape::Ellipsoid {
                radii_m, centre_m, ..
            } => {
                // Horizontal cross-section at the grasp height is an ellipse with semi-axes
                // scaled by sqrt(1 − (h/rz)²); its support width is 2·sqrt((a c)² + (b s)²).
                let h = (self.grasp_height_m - centre_m[2]) / radii_m[2];
                let scale = (1.0 - h * h).max(0.0).sqrt();
                2.0 * scale * ((radii_m[0] * c).powi(2) + (radii_m[1] * s).powi(2)).sqrt()
            }
        }
    }

    /// The grasp yaw nearest `preferred_rad` for the object at yaw `object_yaw_rad`: the
    /// object's yaw plus a whole number of its symmetry steps (π/2 steps when any angle is
    /// symmetric), radians.
    pub fn grasp_yaw_near(&self, object_yaw_rad: f64, preferred_rad: f64) -> f64 {
        let symmetry = if self.yaw_symmetry_rad > 0.0 {
            self.yaw_symmetry_rad
        } else {
            std::f64::consts::FRAC_PI_2
        };
        object_yaw_rad + ((preferred_rad - object_yaw_rad) / symmetry).round() * symmetry
    }

    /// Radius of the smallest vertical cylinder about the object's centre that holds it.
    pub fn footprint_radius_m(&self) -> f64 {
        match self.shape {
            Shape::Box { half_extents_m, .. } => half_extents_m[0].hypot(half_extents_m[1]),
            Shape::Cylinder { radius_m, .. } => radius_m,
            Shape::Ellipsoid { radii_m, .. } => radii_m[0].max(radii_m[1]),
        }
    }
}

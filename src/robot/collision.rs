//! Collision checks on primitives: a GJK intersection test for any two convex primitives
//! (Gilbert, Johnson & Keerthi 1988, in the boolean form of Muratori's "Implementing GJK"
//! lecture), the table plane z = `table_z_m`, scene boxes given by the caller, and robot
//! self-collision between links that are not adjacent.
//!
//! Adjacency: links joined by fixed joints form one rigid body; two bodies are adjacent when one
//! movable joint joins them, and bodies hanging from the same parent body (a gripper's two
//! fingers) are treated as adjacent too: their contact is the gripper closing, not a fault.
//! The root body (the base on the table) is exempt from the table test. Units: metres.

use super::collision_shape::{PlacedShape, Shape};
use super::joint::pose_from_xyz_rpy;
use super::model::Robot;
use nalgebra::{Isometry3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;

/// A box obstacle in the base frame (a natural node parameter).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneBox {
    /// Name used in reports, e.g. `coaster`.
    pub name: String,
    /// Centre in the base frame, metres.
    pub centre_m: [f64; 3],
    /// Orientation as URDF-style roll, pitch, yaw (fixed axes x, y, z), radians.
    #[serde(default)]
    pub rpy_rad: [f64; 3],
    /// Half the box's size along its own axes, metres.
    pub half_extents_m: [f64; 3],
}

impl SceneBox {
    pub fn placed(&self) -> PlacedShape {
        PlacedShape {
            shape: Shape::Box {
                half_extents_m: self.half_extents_m,
            },
            base_T_shape: pose_from_xyz_rpy(self.centre_m, self.rpy_rad),
        }
    }
}

/// One detected contact.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Contact {
    /// Two non-adjacent links of the robot intersect.
    SelfCollision { link_a: String, link_b: String },
    /// A link reaches below the table plane.
    Table { link: String },
    /// A link intersects a scene box.
    SceneBox { link: String, object: String },
}

impl fmt::Display for Contact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Contact::SelfCollision { link_a, link_b } => {
                write!(f, "self-collision {link_a}–{link_b}")
            }
            Contact::Table { link } => write!(f, "{link} below the table"),
            Contact::SceneBox { link, object } => write!(f, "{link} hits {object}"),
        }
    }
}

/// Which link pairs and links to test, precomputed from the robot's tree.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionModel {
    /// Links that carry at least one primitive.
    links: Vec<usize>,
    /// Link pairs (indices into `Robot::links`) tested for self-collision, sorted.
    pub self_pairs: Vec<(usize, usize)>,
    /// Links tested against the table and scene boxes (all with primitives, root body excluded).
    pub environment_links: Vec<usize>,
    link_names: Vec<String>,
}

impl CollisionModel {
    pub fn new(robot: &Robot) -> CollisionModel {
        // Body of each link: the topmost link reached through fixed joints.
        let body: Vec<usize> = (0..robot.links.len())
            .map(|mut link| {
                while let Some(j) = robot.parent_joint[link] {
                    if robot.joints[j].kind.is_movable() {
                        break;
                    }
                    link = robot.joints[j].parent_link;
                }
                link
            })
            .collect();
        // Parent body of each body (through its movable joint), if any.
        let parent_body =
            |b: usize| robot.parent_joint[b].map(|j| body[robot.joints[j].parent_link]);
        let links: Vec<usize> = (0..robot.links.len())
            .filter(|&l| !robot.links[l].collisions.is_empty())
            .collect();
        let mut self_pairs = Vec::new();
        for (i, &a) in links.iter().enumerate() {
            for &b in &links[i + 1..] {
                let (ba, bb) = (body[a], body[b]);
                let adjacent = ba == bb
                    || parent_body(ba) == Some(bb)
                    || parent_body(bb) == Some(ba)
                    || (parent_body(ba).is_some() && parent_body(ba) == parent_body(bb));
                if !adjacent {
                    self_pairs.push((a, b));
                }
            }
        }
        let root_body = body[robot.root_link];
        let environment_links = links
            .iter()
            .copied()
            .filter(|&l| body[l] != root_body)
            .collect();
        CollisionModel {
            links,
            self_pairs,
            environment_links,
            link_names: robot.links.iter().map(|l| l.name.clone()).collect(),
        }
    }

    /// Every contact at the given link poses (`Robot::link_poses`), sorted and deduplicated.
    /// `table_z_m = None` skips the table test.
    pub fn contacts(
        &self,
        robot: &Robot,
        link_poses: &[Isometry3<f64>],
        table_z_m: Option<f64>,
        boxes: &[SceneBox],
        check_self: bool,
    ) -> Vec<Contact> {
        let placed = |link: usize| {
            robot.links[link]
                .collisions
                .iter()
                .map(move |c| PlacedShape {
                    shape: c.shape,
                    base_T_shape: link_poses[link] * c.link_T_shape,
                })
        };
        let mut contacts = Vec::new();
        if check_self {
            for &(a, b) in &self.self_pairs {
                if placed(a).any(|sa| placed(b).any(|sb| intersects(&sa, &sb))) {
                    contacts.push(Contact::SelfCollision {
                        link_a: self.link_names[a].clone(),
                        link_b: self.link_names[b].clone(),
                    });
                }
            }
        }
        let obstacles: Vec<PlacedShape> = boxes.iter().map(SceneBox::placed).collect();
        for &link in &self.environment_links {
            if let Some(z) = table_z_m
                && placed(link).any(|s| s.min_z_m() < z)
            {
                contacts.push(Contact::Table {
                    link: self.link_names[link].clone(),
                });
            }
            for (object, obstacle) in boxes.iter().zip(&obstacles) {
                if placed(link).any(|s| intersects(&s, obstacle)) {
                    contacts.push(Contact::SceneBox {
                        link: self.link_names[link].clone(),
                        object: object.name.clone(),
                    });
                }
            }
        }
        contacts.sort();
        contacts.dedup();
        contacts
    }

    /// Number of links with primitives.
    pub fn link_count(&self) -> usize {
        self.links.len()
    }
}

/// Whether two placed primitives intersect (touching counts as intersecting up to rounding).
/// A bounding-sphere test rejects distant pairs before GJK.
pub fn intersects(a: &PlacedShape, b: &PlacedShape) -> bool {
    let reach = a.shape.bounding_radius_m() + b.shape.bounding_radius_m();
    if (a.centre() - b.centre()).norm_squared() > reach * reach {
        return false;
    }
    gjk(a, b)
}

/// Support point of the Minkowski difference B − A along `direction`.
#[inline]
fn support(a: &PlacedShape, b: &PlacedShape, direction: &Vector3<f64>) -> Vector3<f64> {
    b.support(direction) - a.support(&-direction)
}

/// Boolean GJK: does B − A contain the origin? The simplex is kept as (a newest, b, c, d).
fn gjk(shape_a: &PlacedShape, shape_b: &PlacedShape) -> bool {
    let mut direction = shape_b.centre() - shape_a.centre();
    if direction.norm_squared() < 1e-24 {
        direction = Vector3::x();
    }
    let mut c = support(shape_a, shape_b, &direction);
    direction = -c;
    if direction.norm_squared() < 1e-24 {
        return true; // the support point is the origin: touching
    }
    let mut b = support(shape_a, shape_b, &direction);
    if b.dot(&direction) < 0.0 {
        return false;
    }
    direction = triple(&(c - b), &(-b), &(c - b));
    if direction.norm_squared() < 1e-24 {
        // The origin lies on segment bc (or b = c): pick any normal of it.
        direction = (c - b).cross(&Vector3::x());
        if direction.norm_squared() < 1e-24 {
            direction = (c - b).cross(&Vector3::z());
        }
        if direction.norm_squared() < 1e-24 {
            return true;
        }
    }
    let mut d = Vector3::zeros();
    let mut dimension = 2;
    for _ in 0..64 {
        let a = support(shape_a, shape_b, &direction);
        if a.dot(&direction) < 0.0 {
            return false; // the origin lies beyond the farthest point in this direction
        }
        dimension += 1;
        if dimension == 3 {
            // Triangle a, b, c.
            let ab = b - a;
            let ac = c - a;
            let normal = ab.cross(&ac);
            let ao = -a;
            dimension = 2;
            if ab.cross(&normal).dot(&ao) > 0.0 {
                c = a; // keep edge ab
                direction = triple(&ab, &ao, &ab);
            } else if normal.cross(&ac).dot(&ao) > 0.0 {
                b = a; // keep edge ac
                direction = triple(&ac, &ao, &ac);
            } else {
                dimension = 3;
                if normal.dot(&ao) > 0.0 {
                    d = c;
                    c = b;
                    b = a;
                    direction = normal;
                } else {
                    d = b;
                    b = a;
                    direction = -normal;
                }
            }
        } else {
            // Tetrahedron a, b, c, d: the origin is inside unless it lies beyond a face at a.
            let ao = -a;
            let abc = (b - a).cross(&(c - a));
            let acd = (c - a).cross(&(d - a));
            let adb = (d - a).cross(&(b - a));
            dimension = 3;
            if abc.dot(&ao) > 0.0 {
                d = c;
                c = b;
                b = a;
                direction = abc;
            } else if acd.dot(&ao) > 0.0 {
                b = a;
                direction = acd;
            } else if adb.dot(&ao) > 0.0 {
                c = d;
                d = b;
                b = a;
                direction = adb;
            } else {
                return true;
            }
        }
        if direction.norm_squared() < 1e-24 {
            return true; // the origin lies on the current simplex
        }
    }
    // No separating direction found within the budget: report a (conservative) contact.
    true
}

/// (u × v) × w.
#[inline]
fn triple(u: &Vector3<f64>, v: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    u.cross(v).cross(w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{FR3_URDF, FRANKA_READY_POSE};
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn at(shape: Shape, x: f64, y: f64, z: f64, rotation: UnitQuaternion<f64>) -> PlacedShape {
        PlacedShape {
            shape,
            base_T_shape: Isometry3::from_parts(Translation3::new(x, y, z), rotation),
        }
    }

    /// `shape` unrotated with its centre at `centre`.
    fn unrotated(shape: Shape, centre: &[f64]) -> PlacedShape {
        at(
            shape,
            centre[0],
            centre[1],
            centre[2],
            UnitQuaternion::identity(),
        )
    }

    #[test]
    fn gjk_agrees_with_exact_sphere_and_axis_aligned_box_tests() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut disagreements = 0;
        for _ in 0..5000 {
            let p: Vec<f64> = (0..6).map(|_| rng.random_range(-0.3..0.3)).collect();
            let (ra, rb) = (rng.random_range(0.02..0.2), rng.random_range(0.02..0.2));
            let a = unrotated(Shape::Sphere { radius_m: ra }, &p[0..3]);
            let b = unrotated(Shape::Sphere { radius_m: rb }, &p[3..6]);
            let distance =
                ((p[0] - p[3]).powi(2) + (p[1] - p[4]).powi(2) + (p[2] - p[5]).powi(2)).sqrt();
            if (distance - ra - rb).abs() > 1e-6 && intersects(&a, &b) != (distance < ra + rb) {
                disagreements += 1;
            }
            let mut half_extents = || {
                [
                    rng.random_range(0.02..0.2),
                    rng.random_range(0.02..0.2),
                    rng.random_range(0.02..0.2),
                ]
            };
            let (ha, hb) = (half_extents(), half_extents());
            let a = unrotated(Shape::Box { half_extents_m: ha }, &p[0..3]);
            let b = unrotated(Shape::Box { half_extents_m: hb }, &p[3..6]);
            let gaps: Vec<f64> = (0..3)
                .map(|k| (p[k] - p[k + 3]).abs() - ha[k] - hb[k])
                .collect();
            let overlap = gaps.iter().all(|g| *g < 0.0);
            if gaps.iter().all(|g| g.abs() > 1e-6) && intersects(&a, &b) != overlap {
                disagreements += 1;
            }
        }
        assert_eq!(disagreements, 0);
    }

    #[test]
    fn rotated_cylinders_and_capsules_meet_where_geometry_says() {
        // A cylinder lying along x (rotated about y) reaches x = ±0.2; a sphere at x = 0.25
        // of radius 0.04 misses it, of radius 0.06 touches its end face.
        let lying = UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0);
        let (radius_m, length_m) = (0.05, 0.4);
        let cylinder = at(Shape::Cylinder { radius_m, length_m }, 0.0, 0.0, 0.0, lying);
        let small = unrotated(Shape::Sphere { radius_m: 0.04 }, &[0.25, 0.0, 0.0]);
        let large = unrotated(Shape::Sphere { radius_m: 0.06 }, &[0.25, 0.0, 0.0]);
        assert!(!intersects(&cylinder, &small));
        assert!(intersects(&cylinder, &large));
        // Beside the flat end's rim: the cylinder's corner is at (0.2, 0.05); a sphere at
        // (0.23, 0.08) of radius 0.04 reaches 0.0424 from it — just overlapping the corner.
        let corner = unrotated(Shape::Sphere { radius_m: 0.045 }, &[0.23, 0.08, 0.0]);
        assert!(intersects(&cylinder, &corner));
        let capsule = at(Shape::Capsule { radius_m, length_m }, 0.0, 0.0, 0.0, lying);
        // The capsule's cap reaches x = 0.25, so the 0.04 sphere at 0.25 now overlaps.
        assert!(intersects(&capsule, &small));
        assert!((cylinder.min_z_m() + 0.05).abs() < 1e-12);
    }

    #[test]
    fn the_franka_model_flags_table_boxes_and_folded_postures_but_not_the_ready_pose() {
        let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
        let model = CollisionModel::new(&robot);
        let mut q = FRANKA_READY_POSE.to_vec();
        q.push(0.04);
        let poses = robot.link_poses(&q).unwrap();
        assert!(
            model
                .contacts(&robot, &poses, Some(0.0), &[], true)
                .is_empty()
        );
        // The fingers are never tested against each other or against the hand.
        let names =
            |(a, b): (usize, usize)| (robot.links[a].name.as_str(), robot.links[b].name.as_str());
        assert!(
            !model
                .self_pairs
                .iter()
                .any(|&p| names(p) == ("fr3_leftfinger", "fr3_rightfinger"))
        );
        assert!(
            !model
                .self_pairs
                .iter()
                .any(|&p| names(p) == ("fr3_hand", "fr3_leftfinger"))
        );
        // Raising the table to 0.5 m puts the fingers (about 0.48 m high) below it, not the base.
        let contacts = model.contacts(&robot, &poses, Some(0.5), &[], true);
        assert!(
            contacts.contains(&Contact::Table {
                link: "fr3_leftfinger".into()
            }),
            "{contacts:?}"
        );
        assert!(
            !contacts
                .iter()
                .any(|c| matches!(c, Contact::Table { link } if link == "fr3_link0"))
        );
        // A 4 cm cube between the open fingers (0.08 m apart) touches nothing; a 10 cm one
        // hits the fingers.
        let tcp = poses[robot.link_index("fr3_hand_tcp").unwrap()]
            .translation
            .vector;
        let small = SceneBox {
            name: "cube".into(),
            centre_m: tcp.into(),
            rpy_rad: [0.0; 3],
            half_extents_m: [0.02; 3],
        };
        assert!(
            model
                .contacts(
                    &robot,
                    &poses,
                    Some(0.0),
                    std::slice::from_ref(&small),
                    true
                )
                .is_empty()
        );
        let large = SceneBox {
            half_extents_m: [0.05; 3],
            ..small
        };
        let contacts = model.contacts(&robot, &poses, Some(0.0), &[large], true);
        assert!(
            contacts
                .iter()
                .any(|c| matches!(c, Contact::SceneBox { object, .. } if object == "cube")),
            "{contacts:?}"
        );
        // Shoulder forward and elbow fully bent fold the hand down onto the base.
        let folded = [
            -2.6938055975730535,
            1.1343967596001687,
            0.05127959931981119,
            -3.012244317572603,
            -1.0667897661774324,
            3.6786820811583145,
            2.9546807354707547,
            0.04,
        ];
        let contacts = model.contacts(
            &robot,
            &robot.link_poses(&folded).unwrap(),
            Some(0.0),
            &[],
            true,
        );
        assert!(
            contacts
                .iter()
                .any(|c| matches!(c, Contact::SelfCollision { .. })),
            "{contacts:?}"
        );
    }
}

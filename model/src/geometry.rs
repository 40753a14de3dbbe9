//! The boundary to parry (whose maths is glam) and the world-placed collision boxes of a hand.
//!
//! # Real-time
//! [`HandShapes::update`] does not allocate.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::{Pose, Rot3, Vector};
use parry3d_f64::shape::Cuboid;

use crate::{Frames, Group, HandModel};

/// A nalgebra isometry as a parry pose.
pub fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(Vector::new(t.x, t.y, t.z), Rot3::from_xyzw(q.i, q.j, q.k, q.w))
}

/// A parry vector as a nalgebra vector.
pub fn from_vector(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// A parry point (a vector) as a nalgebra point.
pub fn from_point(v: Vector) -> Point3<f64> {
    Point3::new(v.x, v.y, v.z)
}

/// Height of the lowest corner of a box with half edges `half` at `pose`.
pub fn lowest_z(pose: &Isometry3<f64>, half: &Vector3<f64>) -> f64 {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    pose.translation.vector.z - (m[(2, 0)].abs() * half.x + m[(2, 1)].abs() * half.y + m[(2, 2)].abs() * half.z)
}

/// A cuboid of full edge lengths `size`.
pub fn cuboid(size: &Vector3<f64>) -> Cuboid {
    Cuboid::new(Vector::new(0.5 * size.x, 0.5 * size.y, 0.5 * size.z))
}

/// Contact between two cuboids at `pos1` and `pos2` (world frame), as `parry::query::contact`
/// gives it: closest points, normals from the first toward the second, and the signed distance
/// (negative when they overlap); `None` when they are farther apart than `prediction` or a pose
/// is not finite.
///
/// # Real-time
/// No allocation. `query::contact` resolves overlapping shapes with EPA, which allocates on every
/// call; here overlapping cuboids are resolved by their 15 separating axes (the three face normals
/// of each and the nine edge cross products: the smallest overlap along them is the penetration
/// depth), and separated ones go to parry's GJK, which does not allocate. Pairs farther apart than
/// `prediction` by a cheap lower bound ([`separation_bound`]) are answered before either.
pub fn cuboid_contact(pos1: &Pose, c1: &Cuboid, pos2: &Pose, c2: &Cuboid, prediction: f64) -> Option<parry3d_f64::query::Contact> {
    let finite = |p: &Pose| p.translation.is_finite() && p.rotation.is_finite();
    if !finite(pos1) || !finite(pos2) {
        return None;
    }
    // Farther apart than `prediction` by a lower bound (exact, and the common case of the
    // planner's checks, most of whose pairs are far apart).
    if separation_bound(pos1, c1, pos2, c2) > prediction {
        return None;
    }
    match penetration(pos1, c1, pos2, c2) {
        Some(c) => Some(c),
        None => parry3d_f64::query::contact(pos1, c1, pos2, c2, prediction).ok().flatten(),
    }
}

/// A lower bound of the distance between two cuboids: the distance from the smaller one's
/// centre to the larger one, less the smaller one's bounding radius (tighter than the bounding
/// spheres' for a long or flat cuboid such as the table). Never above the true distance.
fn separation_bound(pos1: &Pose, c1: &Cuboid, pos2: &Pose, c2: &Cuboid) -> f64 {
    let (r1, r2) = (c1.half_extents.length(), c2.half_extents.length());
    let (small, big, pose_big, r) = if r1 <= r2 { (pos1, c2, pos2, r1) } else { (pos2, c1, pos1, r2) };
    sphere_to_cuboid_bound(&small.translation, r, pose_big, big)
}

/// A lower bound of the distance from anything inside the sphere of radius `r` about `center`
/// to the cuboid `shape` at `pose`: the centre's distance to the cuboid, less `r` (negative when
/// the centre is inside). Never above the true distance. No allocation.
pub fn sphere_to_cuboid_bound(center: &Vector, r: f64, pose: &Pose, shape: &Cuboid) -> f64 {
    let local = pose.rotation.inverse() * (*center - pose.translation);
    (local.abs() - shape.half_extents).max(Vector::ZERO).length() - r
}

/// The contact of two overlapping cuboids by separating axes, or `None` when an axis separates
/// them.
fn penetration(pos1: &Pose, c1: &Cuboid, pos2: &Pose, c2: &Cuboid) -> Option<parry3d_f64::query::Contact> {
    let a = [pos1.rotation * Vector::X, pos1.rotation * Vector::Y, pos1.rotation * Vector::Z];
    let b = [pos2.rotation * Vector::X, pos2.rotation * Vector::Y, pos2.rotation * Vector::Z];
    let (ha, hb) = (c1.half_extents, c2.half_extents);
    let d = pos2.translation - pos1.translation;
    let radius =
        |axes: &[Vector; 3], h: Vector, l: Vector| h.x * axes[0].dot(l).abs() + h.y * axes[1].dot(l).abs() + h.z * axes[2].dot(l).abs();
    // The axis of least overlap: (overlap, unit axis from 1 toward 2, kind: 0 face of 1, 1 face of 2, 2 edges).
    let mut best = (f64::INFINITY, Vector::X, 0u8);
    let mut test = |l: Vector, kind: u8| -> bool {
        let len = l.length();
        if len < 1e-9 {
            return true;
        }
        let l = l / len;
        let overlap = radius(&a, ha, l) + radius(&b, hb, l) - d.dot(l).abs();
        if overlap < 0.0 {
            return false;
        }
        // Face axes win ties against edge axes (their contact points are exact).
        if overlap < best.0 - if kind == 2 { 1e-9 } else { 0.0 } {
            best = (overlap, if d.dot(l) < 0.0 { -l } else { l }, kind);
        }
        true
    };
    for l in a {
        if !test(l, 0) {
            return None;
        }
    }
    for l in b {
        if !test(l, 1) {
            return None;
        }
    }
    for ea in a {
        for eb in b {
            if !test(ea.cross(eb), 2) {
                return None;
            }
        }
    }
    let (depth, n, kind) = best;
    // The deepest point of one box into the other along n.
    let support = |pos: &Pose, axes: &[Vector; 3], h: Vector, dir: Vector| {
        pos.translation
            + axes[0] * h.x * axes[0].dot(dir).signum()
            + axes[1] * h.y * axes[1].dot(dir).signum()
            + axes[2] * h.z * axes[2].dot(dir).signum()
    };
    let (p1, p2) = if kind == 0 {
        let p2 = support(pos2, &b, hb, -n);
        (p2 + n * depth, p2)
    } else {
        let p1 = support(pos1, &a, ha, n);
        (p1, p1 - n * depth)
    };
    Some(parry3d_f64::query::Contact::new(p1, p2, n, -n, -depth))
}

/// Whether any of `hands`' collision boxes cuts the segment from `a` to `b` (a line of sight).
///
/// # Real-time
/// No allocation: a bounding-sphere test per box, a ray cast for the few it cannot rule out.
pub fn segment_blocked(hands: &[&HandShapes], a: &Point3<f64>, b: &Point3<f64>) -> bool {
    use parry3d_f64::query::{Ray, RayCast};
    let d = b - a;
    let len = d.norm();
    if len < 1e-9 {
        return false;
    }
    let u = d / len;
    let ray = Ray::new(Vector::new(a.x, a.y, a.z), Vector::new(u.x, u.y, u.z));
    for shapes in hands {
        for k in 0..shapes.links.len() {
            let c = shapes.poses[k].translation.vector - a.coords;
            let along = c.dot(&u).clamp(0.0, len);
            let r = shapes.cuboids[k].half_extents.length();
            if (c - u * along).norm() > r {
                continue;
            }
            if shapes.cuboids[k].cast_ray(&shapes.parry_poses[k], &ray, len, true).is_some() {
                return true;
            }
        }
    }
    false
}

/// The collision boxes of one hand, placed in the world by [`Self::update`].
#[derive(Debug, Clone)]
pub struct HandShapes {
    /// Link index of each box (as in [`HandModel::links`]).
    pub links: Vec<usize>,
    /// Motion group of each box.
    pub groups: Vec<Group>,
    pub cuboids: Vec<Cuboid>,
    /// World pose of each box centre (nalgebra and parry forms).
    pub poses: Vec<Isometry3<f64>>,
    pub parry_poses: Vec<Pose>,
}

impl HandShapes {
    /// Shapes for every collision link of `model` (allocates; call at setup).
    pub fn new(model: &HandModel) -> Self {
        let links = model.collision_links().to_vec();
        let groups = links.iter().map(|&l| model.links()[l].group).collect();
        let cuboids = links
            .iter()
            .map(|&l| {
                let c = model.links()[l].collision.expect("collision links carry a box");
                Cuboid::new(Vector::new(c.half_extents.x, c.half_extents.y, c.half_extents.z))
            })
            .collect();
        let n = links.len();
        Self { links, groups, cuboids, poses: vec![Isometry3::identity(); n], parry_poses: vec![Pose::IDENTITY; n] }
    }

    /// The height of the lowest corner of any of the boxes, m.
    pub fn lowest_z(&self) -> f64 {
        self.poses.iter().zip(&self.cuboids).map(|(p, c)| lowest_z(p, &from_vector(c.half_extents))).fold(f64::INFINITY, f64::min)
    }

    /// A sphere holding every box's bounding sphere: centre (the middle of the boxes' centres'
    /// bounding box) and radius, m. An obstacle farther from it than a distance is farther than
    /// that from every box: the hand-level broad phase of the distance queries. No allocation.
    pub fn bounding_sphere(&self) -> (Vector3<f64>, f64) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in &self.poses {
            lo = lo.inf(&p.translation.vector);
            hi = hi.sup(&p.translation.vector);
        }
        let c = (lo + hi) / 2.0;
        let r = self
            .poses
            .iter()
            .zip(&self.cuboids)
            .map(|(p, b)| (p.translation.vector - c).norm() + b.half_extents.length())
            .fold(0.0, f64::max);
        (c, r)
    }

    /// Places the boxes for the link poses in `frames`.
    pub fn update(&mut self, model: &HandModel, frames: &Frames) {
        for (k, &l) in self.links.iter().enumerate() {
            let c = model.links()[l].collision.expect("collision links carry a box");
            let p = frames.links[l] * c.origin;
            self.poses[k] = p;
            self.parry_poses[k] = to_pose(&p);
        }
    }
}

#[cfg(test)]
mod contact_tests {
    use super::*;
    use proptest::prelude::*;

    fn pose(t: [f64; 3], axis_angle: [f64; 3]) -> Pose {
        to_pose(&Isometry3::new(Vector3::from(t), Vector3::from(axis_angle)))
    }

    fn moved(p: &Pose, by: Vector) -> Pose {
        Pose::from_parts(p.translation + by, p.rotation)
    }

    fn overlap(p1: &Pose, c1: &Cuboid, p2: &Pose, c2: &Cuboid) -> bool {
        parry3d_f64::query::intersection_test(p1, c1, p2, c2).expect("cuboids are supported").intersecting
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Separated boxes: the same contact as parry's (GJK). Overlapping boxes: the depth is
        /// the least translation that separates them: moving the second box along the normal by
        /// the depth separates them, and moving it by less along any of 24 other directions
        /// does not. (Parry's EPA is not the oracle here: it can stop short of the least depth.)
        #[test]
        fn cuboid_contact_is_the_least_separating_translation(
            h1 in prop::array::uniform3(0.005f64..0.08), h2 in prop::array::uniform3(0.005f64..0.08),
            t in prop::array::uniform3(-0.15f64..0.15), r1 in prop::array::uniform3(-3.0f64..3.0), r2 in prop::array::uniform3(-3.0f64..3.0),
            dirs in prop::collection::vec(prop::array::uniform3(-1.0f64..1.0), 24),
        ) {
            let (c1, c2) = (Cuboid::new(Vector::from(h1)), Cuboid::new(Vector::from(h2)));
            let (p1, p2) = (pose([0.01, -0.02, 0.03], r1), pose(t, r2));
            let prediction = 0.01;
            let ours = cuboid_contact(&p1, &c1, &p2, &c2, prediction);
            if overlap(&p1, &c1, &p2, &c2) {
                let c = ours.expect("overlapping boxes are in contact");
                let (depth, n) = (-c.dist, c.normal1);
                prop_assert!(depth >= 0.0 && (n.length() - 1.0).abs() < 1e-9);
                prop_assert!(!overlap(&p1, &c1, &moved(&p2, n * (depth + 1e-6)), &c2), "moving by the depth {depth} along the normal separates");
                if depth > 1e-4 {
                    for d in dirs.iter().filter_map(|d| Vector::from(*d).try_normalize()) {
                        prop_assert!(overlap(&p1, &c1, &moved(&p2, d * (depth - 1e-4)), &c2), "a shorter move along {d:?} separates: {depth} is not the least");
                    }
                }
            } else {
                let theirs = parry3d_f64::query::contact(&p1, &c1, &p2, &c2, prediction).expect("cuboids are supported");
                match (ours, theirs) {
                    (Some(a), Some(b)) => prop_assert!((a.dist - b.dist).abs() < 1e-9, "distance {} vs parry's {}", a.dist, b.dist),
                    (None, None) => {}
                    (a, b) => prop_assert!(false, "ours {a:?}, parry's {b:?}"),
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// The cull's bound is never above the true distance, for boxes as flat and long as a
        /// table and as small as a finger link.
        #[test]
        fn the_separation_bound_is_below_the_distance(
            h1 in prop::array::uniform3(0.002f64..0.6), h2 in prop::array::uniform3(0.002f64..0.05),
            t in prop::array::uniform3(-0.8f64..0.8), r1 in prop::array::uniform3(-3.0f64..3.0), r2 in prop::array::uniform3(-3.0f64..3.0),
        ) {
            let (c1, c2) = (Cuboid::new(Vector::from(h1)), Cuboid::new(Vector::from(h2)));
            let (p1, p2) = (pose([0.0, 0.0, 0.0], r1), pose(t, r2));
            let d = parry3d_f64::query::distance(&p1, &c1, &p2, &c2).expect("cuboids are supported").distance;
            prop_assert!(separation_bound(&p1, &c1, &p2, &c2) <= d + 1e-12);
            prop_assert!(separation_bound(&p2, &c2, &p1, &c1) <= d + 1e-12);
        }
    }

    #[test]
    fn a_pose_that_is_not_finite_has_no_contact() {
        let c = Cuboid::new(Vector::new(0.1, 0.1, 0.1));
        let bad = to_pose(&Isometry3::translation(f64::NAN, 0.0, 0.0));
        assert!(cuboid_contact(&bad, &c, &Pose::IDENTITY, &c, 0.01).is_none());
        assert!(cuboid_contact(&Pose::IDENTITY, &c, &Pose::IDENTITY, &c, 0.01).is_some_and(|k| k.dist < -0.19));
        // Two boxes 1 cm into each other along x.
        let k = cuboid_contact(&Pose::IDENTITY, &c, &to_pose(&Isometry3::translation(0.19, 0.0, 0.0)), &c, 0.0).expect("overlap");
        assert!((k.dist + 0.01).abs() < 1e-12 && (from_vector(k.normal1) - Vector3::x()).norm() < 1e-12, "{k:?}");
        assert!((from_point(k.point1).x - 0.1).abs() < 1e-12 && (from_point(k.point2).x - 0.09).abs() < 1e-12, "{k:?}");
    }
}

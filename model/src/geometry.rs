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

/// A cuboid of full edge lengths `size`.
pub fn cuboid(size: &Vector3<f64>) -> Cuboid {
    Cuboid::new(Vector::new(0.5 * size.x, 0.5 * size.y, 0.5 * size.z))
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

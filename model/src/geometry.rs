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

//! Per-group minimum distances of a hand to the obstacles around it (the box, the table, the other
//! hand), with parry's exact Euclidean distances between the links' collision boxes (signed:
//! negative while penetrating).
//!
//! # Real-time
//! [`GroupDistances::measure`] does not allocate.

use nalgebra::{Isometry3, Vector3};
use preshape_interfaces::GROUPS;
use preshape_model::geometry::{HandShapes, cuboid, to_pose};
use preshape_model::parry::math::Pose;
use preshape_model::parry::query;
use preshape_model::parry::shape::Cuboid;

/// Beyond this distance (m) obstacles are not measured: the group reports `f64::INFINITY`.
pub const RANGE_M: f64 = 0.3;

/// A fixed obstacle: a cuboid in the world.
#[derive(Debug, Clone, Copy)]
pub struct Obstacle {
    pub shape: Cuboid,
    pub pose: Pose,
    /// Centre and bounding radius for the range check.
    pub center: Vector3<f64>,
    pub radius: f64,
}

impl Obstacle {
    pub fn new(size: &Vector3<f64>, pose: &Isometry3<f64>) -> Self {
        Self { shape: cuboid(size), pose: to_pose(pose), center: pose.translation.vector, radius: 0.5 * size.norm() }
    }
}

/// Minimum distance of each motion group (palm, thumb, other fingers), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupDistances(pub [f64; GROUPS]);

impl GroupDistances {
    /// Measures `hand` against `obstacles` and the links of `other` (the other hand).
    pub fn measure(hand: &HandShapes, obstacles: &[Obstacle], other: Option<&HandShapes>) -> Self {
        let mut d = [f64::INFINITY; GROUPS];
        for k in 0..hand.links.len() {
            let g = hand.groups[k].index();
            let c = hand.poses[k].translation.vector;
            let r = hand.cuboids[k].half_extents.length();
            for o in obstacles {
                if (c - o.center).norm() - r - o.radius > RANGE_M {
                    continue;
                }
                if let Ok(Some(c)) = query::contact(&hand.parry_poses[k], &hand.cuboids[k], &o.pose, &o.shape, RANGE_M) {
                    d[g] = d[g].min(c.dist);
                }
            }
            if let Some(other) = other {
                for j in 0..other.links.len() {
                    let rj = other.cuboids[j].half_extents.length();
                    if (c - other.poses[j].translation.vector).norm() - r - rj > RANGE_M {
                        continue;
                    }
                    if let Ok(Some(c)) =
                        query::contact(&hand.parry_poses[k], &hand.cuboids[k], &other.parry_poses[j], &other.cuboids[j], RANGE_M)
                    {
                        d[g] = d[g].min(c.dist);
                    }
                }
            }
        }
        Self(d)
    }
}

//! Per-group minimum distances of a hand to the obstacles around it (the box, the table, the other
//! hand), with parry's exact Euclidean distances between the links' collision boxes (signed:
//! negative while penetrating).
//!
//! # Real-time
//! [`GroupDistances::measure`] does not allocate.

use nalgebra::{Isometry3, Vector3};
use preshape_interfaces::GROUPS;
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, to_pose};
use preshape_model::parry::math::Pose;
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
    /// World to the cuboid's frame, and its half extents: the exact lower bound of
    /// [`Obstacle::lower_bound`].
    pub to_local: Isometry3<f64>,
    pub half: Vector3<f64>,
}

impl Obstacle {
    pub fn new(size: &Vector3<f64>, pose: &Isometry3<f64>) -> Self {
        Self::placed(cuboid(size), pose)
    }

    fn placed(shape: Cuboid, pose: &Isometry3<f64>) -> Self {
        let half = Vector3::new(shape.half_extents.x, shape.half_extents.y, shape.half_extents.z);
        Self { shape, pose: to_pose(pose), center: pose.translation.vector, radius: half.norm(), to_local: pose.inverse(), half }
    }

    /// A lower bound of the distance from this cuboid to anything inside the sphere of radius
    /// `r` about `c` (world): the distance from `c` to the cuboid, less `r` (negative when `c`
    /// is inside). Never above the true distance, and tighter than the bounding spheres' for a
    /// long or flat cuboid (the table): the culling of a distance query.
    pub fn lower_bound(&self, c: &Vector3<f64>, r: f64) -> f64 {
        let p = self.to_local * nalgebra::Point3::from(*c);
        let outside = (p.coords.abs() - self.half).map(|x| x.max(0.0));
        outside.norm() - r
    }

    /// Collision box `k` of a hand, as an obstacle for the other hand.
    pub fn of_link(shapes: &HandShapes, k: usize) -> Self {
        Self::placed(shapes.cuboids[k], &shapes.poses[k])
    }
}

/// What does not move in a scene: the table, the scene's obstacles (`[[scene.obstacles]]`) and
/// the camera's body (`scene.camera.body_size_m`), kept in one list for the distance queries
/// ([`Self::all`]) and named for everyone else ([`Self::table`], [`Self::around`]).
#[derive(Debug, Clone)]
pub struct FixedObstacles {
    /// The table first, then the rest.
    all: Vec<Obstacle>,
    table_top_z: f64,
}

impl FixedObstacles {
    /// The fixed bodies of the scene of `c` (allocates; setup only).
    pub fn of(c: &preshape_config::Config) -> Self {
        let t = &c.scene.table;
        let all = std::iter::once(Obstacle::new(&Vector3::from(t.size_m), &t.center_pose()))
            .chain(c.scene.fixed_boxes().iter().map(|(size, pose)| Obstacle::new(size, pose)))
            .collect();
        Self { all, table_top_z: t.top_center_m[2] }
    }

    /// Every fixed body: the table and what stands around it.
    pub fn all(&self) -> &[Obstacle] {
        &self.all
    }

    /// The table.
    pub fn table(&self) -> &Obstacle {
        &self.all[0]
    }

    /// The height of the table's top, m.
    pub fn table_top_z(&self) -> f64 {
        self.table_top_z
    }

    /// What stands around the table: the scene's obstacles and the camera's body.
    pub fn around(&self) -> &[Obstacle] {
        &self.all[1..]
    }
}

/// Fills `field` with what a hand's vector field avoids: `object` (the box, and a crushed flap
/// standing from it), the `fixed` bodies, then the links of `other` (the other hand) and the
/// shapes of `other_arm` (the arm the other hand is on) as far as `field`'s capacity reaches. Returns how many of the entries are the object. No allocation
/// when `field` was made with [`field_capacity`].
pub fn fill_field(
    field: &mut Vec<Obstacle>,
    object: &[Obstacle],
    fixed: &FixedObstacles,
    other: Option<&HandShapes>,
    other_arm: &[Obstacle],
) -> usize {
    field.clear();
    for o in object.iter().chain(fixed.all()) {
        if field.len() < field.capacity() {
            field.push(*o);
        }
    }
    if let Some(other) = other {
        for k in 0..other.links.len() {
            if field.len() < field.capacity() {
                field.push(Obstacle::of_link(other, k));
            }
        }
    }
    for o in other_arm {
        if field.len() < field.capacity() {
            field.push(*o);
        }
    }
    object.len()
}

/// The most arm shapes beyond the shoulder of either arm in `setup` (the room a field keeps for
/// the other arm's).
pub fn arm_shapes(setup: &preshape_config::Setup) -> usize {
    setup.arms.iter().flatten().map(|a| a.model.shapes().iter().filter(|s| s.frame > 1).count()).max().unwrap_or(0)
}

/// The room [`fill_field`] needs: `objects` object bodies, the fixed ones, every collision
/// link of the other hand (`other_links`) and of the other arm (`arm_shapes`).
pub fn field_capacity(objects: usize, fixed: &FixedObstacles, other_links: usize, arm_shapes: usize) -> usize {
    objects + fixed.all().len() + other_links + arm_shapes
}

/// Minimum distance of each motion group (palm, thumb, other fingers), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupDistances(pub [f64; GROUPS]);

impl GroupDistances {
    /// The nearest of the groups' distances, m (`f64::INFINITY` with nothing within range).
    pub fn nearest(&self) -> f64 {
        self.0.iter().fold(f64::INFINITY, |a, &b| a.min(b))
    }

    /// Measures `hand` against `obstacles` and the links of `other` (the other hand).
    ///
    /// A pair is queried only when its bounding spheres could be closer than both the range and
    /// the group's minimum found so far (exact: a pair that cannot beat the minimum cannot change
    /// it).
    pub fn measure(hand: &HandShapes, obstacles: &[Obstacle], other: Option<&HandShapes>) -> Self {
        Self::measure_within(hand, obstacles, other, RANGE_M)
    }

    /// [`Self::measure`] out to `range_m` instead of [`RANGE_M`]: a group with nothing within it
    /// reports `f64::INFINITY` (a short range culls most pairs: the sensing's contact check).
    pub fn measure_within(hand: &HandShapes, obstacles: &[Obstacle], other: Option<&HandShapes>, range_m: f64) -> Self {
        let mut d = [f64::INFINITY; GROUPS];
        // Obstacle by obstacle, each first against the whole hand's sphere (in clutter most are
        // out of range of every link), then link by link.
        let (hc, hr) = hand.bounding_sphere();
        for o in obstacles {
            if o.lower_bound(&hc, hr) > range_m {
                continue;
            }
            for k in 0..hand.links.len() {
                let g = hand.groups[k].index();
                let r = hand.cuboids[k].half_extents.length();
                if o.lower_bound(&hand.poses[k].translation.vector, r) > range_m.min(d[g]) {
                    continue;
                }
                if let Some(c) = cuboid_contact(&hand.parry_poses[k], &hand.cuboids[k], &o.pose, &o.shape, range_m) {
                    d[g] = d[g].min(c.dist);
                }
            }
        }
        // The other hand as a whole first, sphere against sphere.
        let other = other.filter(|o| {
            let (oc, or) = o.bounding_sphere();
            (hc - oc).norm() - hr - or <= range_m
        });
        for k in 0..hand.links.len() {
            let g = hand.groups[k].index();
            let c = hand.poses[k].translation.vector;
            let r = hand.cuboids[k].half_extents.length();
            if let Some(other) = other {
                for j in 0..other.links.len() {
                    let rj = other.cuboids[j].half_extents.length();
                    if (c - other.poses[j].translation.vector).norm() - r - rj > range_m.min(d[g]) {
                        continue;
                    }
                    if let Some(c) =
                        cuboid_contact(&hand.parry_poses[k], &hand.cuboids[k], &other.parry_poses[j], &other.cuboids[j], range_m)
                    {
                        d[g] = d[g].min(c.dist);
                    }
                }
            }
        }
        Self(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// The culled measurement equals querying every pair within range.
    #[test]
    fn culling_does_not_change_the_group_minima() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let (right, left) = (&setup.hands[0], &setup.hands[1]);
        let sc = &setup.config.scene;
        let obstacles = [
            Obstacle::new(&Vector3::from(sc.box_.size_m), &sc.box_pose()),
            Obstacle::new(&Vector3::from(sc.table.size_m), &sc.table.center_pose()),
        ];
        let (mut rf, mut lf) = (right.new_frames(), left.new_frames());
        let (mut rs, mut ls) = (HandShapes::new(right), HandShapes::new(left));
        let lb = setup.config.hands.left.base_pose.to_isometry();
        left.forward(&Isometry3::from_parts(Translation3::new(0.5, 0.25, 0.2), lb.rotation), &left.open(), &mut lf);
        ls.update(left, &lf);
        let rb = setup.config.hands.right.base_pose.to_isometry();
        for i in 0..40 {
            let s = i as f64 / 40.0;
            let pose = Isometry3::from_parts(
                Translation3::new(0.45 + 0.1 * (7.0 * s).sin(), -0.45 + 0.4 * s, 0.05 + 0.25 * (1.0 - s)),
                UnitQuaternion::from_euler_angles(0.3 * (5.0 * s).cos(), 0.2 * s, 0.5 * s) * rb.rotation,
            );
            right.forward(&pose, &right.open(), &mut rf);
            rs.update(right, &rf);
            let got = GroupDistances::measure(&rs, &obstacles, Some(&ls));
            let mut want = [f64::INFINITY; GROUPS];
            for k in 0..rs.links.len() {
                let g = rs.groups[k].index();
                let others =
                    obstacles.iter().map(|o| (o.pose, o.shape)).chain((0..ls.links.len()).map(|j| (ls.parry_poses[j], ls.cuboids[j])));
                for (p, sh) in others {
                    if let Some(c) = cuboid_contact(&rs.parry_poses[k], &rs.cuboids[k], &p, &sh, RANGE_M) {
                        want[g] = want[g].min(c.dist);
                    }
                }
            }
            assert_eq!(got.0, want, "pose {i}");
        }
    }
}

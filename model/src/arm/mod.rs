//! An arm that carries a hand: a serial chain of 6 or 7 revolute joints read from URDF, from a base
//! link to a flange link, with its joint limits and its collision geometry.
//!
//! The paper: "hand base motion corresponds to arm motion. We derive arm motion so that its tip,
//! namely hand base can converge to its desired position and orientation." The arm is the part of
//! the robot below the hand's base: [`ArmModel::forward`] places every joint frame and the flange,
//! [`ArmModel::jacobian`] gives the velocity of a point carried by the flange (the hand base) for the
//! arm's joint speeds, in the convention of a hand-base displacement `[dp; dphi]` (a translation of
//! the point and a rotation about world axes through it), and [`ArmShapes`] are the arm's collision
//! shapes placed in the world for the planner's distance queries.
//!
//! ```
//! use preshape_model::arm::{ArmFrames, ArmModel};
//! let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robots/ur5.urdf");
//! let arm = ArmModel::from_urdf_file(urdf, "ur5_base", "ur5_flange").unwrap();
//! assert_eq!(arm.dof(), 6);
//! let mut frames = ArmFrames::default();
//! arm.forward(&nalgebra::Isometry3::identity(), &[0.0; 6], &mut frames);
//! // stretched out along -x: the upper arm and the forearm, 0.425 m + 0.392 m
//! assert!(frames.flange.translation.x < -0.8);
//! ```
//!
//! Collision geometry: URDF boxes become cuboids, cylinders capsules of the same radius and axis
//! length (a cylinder with its end caps rounded outward: never smaller than the cylinder), spheres
//! capsules of no length. Meshes are refused with the link's name: give an arm primitive collision
//! geometry (the shipped arms' generator, `config/robots/gen_arm_urdf.py`, shows how).
//!
//! # Real-time
//! [`ArmModel::forward`], [`ArmModel::jacobian`], [`ArmModel::point_jacobian`] and
//! [`ArmShapes::update`] write into caller-owned buffers and do not allocate.

pub mod solve;

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, SMatrix, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::shape::{Capsule, Cuboid, Shape, SharedShape};

use crate::ModelError;
use crate::geometry::to_pose;

/// The most joints an arm may have.
pub const MAX_ARM_JOINTS: usize = 7;
/// The fewest joints an arm may have (fewer cannot place a hand's base in position and orientation).
pub const MIN_ARM_JOINTS: usize = 6;

/// One revolute joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmJoint {
    /// Its URDF name.
    pub name: String,
    /// Pose of the joint frame in the previous joint's frame (the base for the first), with the fixed
    /// joints between them folded in.
    pub origin: Isometry3<f64>,
    /// The axis it turns about, in its own frame.
    pub axis: Unit<Vector3<f64>>,
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub max_speed_rad_s: f64,
    pub max_effort_nm: f64,
}

/// A collision shape of the arm.
#[derive(Debug, Clone, Copy)]
pub enum ArmGeometry {
    /// A URDF box.
    Cuboid(Cuboid),
    /// A URDF cylinder (as a capsule along its axis) or sphere (a capsule of no length).
    Capsule(Capsule),
}

impl ArmGeometry {
    /// The shape, for parry's queries.
    pub fn shape(&self) -> &dyn Shape {
        match self {
            Self::Cuboid(c) => c,
            Self::Capsule(c) => c,
        }
    }

    /// The shape as a shared one, for a scene that owns its solids.
    pub fn shared(&self) -> SharedShape {
        match self {
            Self::Cuboid(c) => SharedShape::new(*c),
            Self::Capsule(c) => SharedShape::new(*c),
        }
    }

    /// The radius of a ball about the shape's centre (its frame's origin) that holds it, m.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Self::Cuboid(c) => c.half_extents.length(),
            Self::Capsule(c) => 0.5 * (c.segment.b - c.segment.a).length() + c.radius,
        }
    }

    /// The least box about the shape: its full edge lengths and its pose in the shape's frame (a
    /// capsule's along its axis, its caps inside).
    pub fn bounding_cuboid(&self) -> (Vector3<f64>, Isometry3<f64>) {
        match self {
            Self::Cuboid(c) => (crate::geometry::from_vector(c.half_extents) * 2.0, Isometry3::identity()),
            Self::Capsule(c) => {
                let (a, b) = (crate::geometry::from_vector(c.segment.a), crate::geometry::from_vector(c.segment.b));
                let axis = b - a;
                let turn = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(UnitQuaternion::identity);
                let r = c.radius;
                (Vector3::new(2.0 * r, 2.0 * r, axis.norm() + 2.0 * r), Isometry3::from_parts(((a + b) * 0.5).into(), turn))
            }
        }
    }
}

/// One collision shape, fixed to a frame of the chain.
#[derive(Debug, Clone)]
pub struct ArmShape {
    /// The URDF link it belongs to.
    pub link: String,
    /// The frame it moves with: 0 the base, `k` the frame of joint `k - 1` (after it turns).
    pub frame: usize,
    /// Its pose in that frame.
    pub origin: Isometry3<f64>,
    pub geometry: ArmGeometry,
}

/// World poses of the chain's frames, filled by [`ArmModel::forward`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFrames {
    /// `frames[0]` the base, `frames[k]` joint `k - 1`'s frame after it turns.
    pub frames: [Isometry3<f64>; MAX_ARM_JOINTS + 1],
    /// The flange.
    pub flange: Isometry3<f64>,
}

impl Default for ArmFrames {
    fn default() -> Self {
        Self { frames: [Isometry3::identity(); MAX_ARM_JOINTS + 1], flange: Isometry3::identity() }
    }
}

/// An arm's kinematic model: its chain from base to flange, limits and collision shapes.
#[derive(Debug, Clone)]
pub struct ArmModel {
    name: String,
    joints: Vec<ArmJoint>,
    /// Pose of the flange in the last joint's frame.
    flange: Isometry3<f64>,
    shapes: Vec<ArmShape>,
}

impl ArmModel {
    /// The URDF's robot name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Joints of the chain (6 or 7), base first.
    pub fn joints(&self) -> &[ArmJoint] {
        &self.joints
    }
    /// How many joints the chain has.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
    /// Collision shapes, each on its frame.
    pub fn shapes(&self) -> &[ArmShape] {
        &self.shapes
    }

    /// Narrows joint `k`'s range (a configuration's narrower limits than the URDF's).
    pub fn narrow_joint_limits(&mut self, k: usize, lower_rad: f64, upper_rad: f64) {
        self.joints[k].lower_rad = lower_rad;
        self.joints[k].upper_rad = upper_rad;
    }

    /// The first joint outside its limits by more than `tol`, as `(joint index, value)`.
    pub fn limit_violation(&self, q: &[f64], tol: f64) -> Option<(usize, f64)> {
        q.iter().zip(&self.joints).position(|(v, j)| !(*v >= j.lower_rad - tol && *v <= j.upper_rad + tol)).map(|k| (k, q[k]))
    }

    /// The joint nearest one of its position limits at joint angles `q`, and how near, rad
    /// (negative outside its range; `(0, inf)` for an arm without joints).
    pub fn nearest_limit(&self, q: &[f64]) -> (usize, f64) {
        let room = self.joints.iter().zip(q).enumerate().map(|(k, (j, v))| (k, (j.upper_rad - v).min(v - j.lower_rad)));
        room.min_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or((0, f64::INFINITY))
    }

    /// Forward kinematics for the arm's base at `base` and joint angles `q` (the first
    /// [`Self::dof`] entries are read).
    pub fn forward(&self, base: &Isometry3<f64>, q: &[f64], out: &mut ArmFrames) {
        out.frames[0] = *base;
        for (k, j) in self.joints.iter().enumerate() {
            out.frames[k + 1] = out.frames[k] * j.origin * UnitQuaternion::from_axis_angle(&j.axis, q[k]);
        }
        out.flange = out.frames[self.dof()] * self.flange;
    }

    /// The Jacobian of a point `p` carried by the flange (the hand base): rows 0-2 its velocity,
    /// rows 3-5 the flange's angular velocity (world axes), per unit speed of each joint; columns
    /// past [`Self::dof`] are zero.
    pub fn jacobian(&self, frames: &ArmFrames, p: &Point3<f64>, out: &mut SMatrix<f64, 6, MAX_ARM_JOINTS>) {
        out.fill(0.0);
        for (k, j) in self.joints.iter().enumerate() {
            let f = &frames.frames[k + 1];
            let z = f.rotation * j.axis.into_inner();
            let o = Point3::from(f.translation.vector);
            out.fixed_view_mut::<3, 1>(0, k).copy_from(&z.cross(&(p - o)));
            out.fixed_view_mut::<3, 1>(3, k).copy_from(&z);
        }
    }

    /// The velocity Jacobian of a world point `p` moving with frame `frame` (as [`ArmShape::frame`]
    /// numbers them): only the joints before that frame move it.
    pub fn point_jacobian(&self, frames: &ArmFrames, frame: usize, p: &Point3<f64>, out: &mut SMatrix<f64, 3, MAX_ARM_JOINTS>) {
        out.fill(0.0);
        for (k, j) in self.joints.iter().enumerate().take(frame) {
            let f = &frames.frames[k + 1];
            let z = f.rotation * j.axis.into_inner();
            out.fixed_view_mut::<3, 1>(0, k).copy_from(&z.cross(&(p - Point3::from(f.translation.vector))));
        }
    }

    /// Reads and checks an arm's URDF: the chain from link `base` to link `flange`.
    pub fn from_urdf_file(path: impl AsRef<Path>, base: &str, flange: &str) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Read { file: file.clone(), reason: e.to_string() })?;
        Self::from_urdf_str(&text, base, flange, &file)
    }

    /// Parses and checks an arm's URDF text; `file` names its origin in errors.
    pub fn from_urdf_str(text: &str, base: &str, flange: &str, file: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse { file: file.into(), reason: e.to_string() })?;
        build(&robot, base, flange, file)
    }
}

/// The URDF joints from `base` down to `flange`, base first.
fn chain<'a>(robot: &'a urdf_rs::Robot, base: &str, flange: &str, file: &str) -> Result<Vec<&'a urdf_rs::Joint>, ModelError> {
    let link = |name: &str| robot.links.iter().any(|l| l.name == name);
    for name in [base, flange] {
        if !link(name) {
            return Err(ModelError::MissingArmLink { file: file.into(), link: name.into() });
        }
    }
    let by_child: HashMap<&str, &urdf_rs::Joint> = robot.joints.iter().map(|j| (j.child.link.as_str(), j)).collect();
    let mut path = Vec::new();
    let mut cur = flange;
    while cur != base {
        let Some(j) = by_child.get(cur) else {
            return Err(ModelError::NotAChain { file: file.into(), base: base.into(), flange: flange.into() });
        };
        if path.len() > robot.joints.len() {
            return Err(ModelError::NotATree { file: file.into(), link: cur.into() });
        }
        path.push(*j);
        cur = j.parent.link.as_str();
    }
    path.reverse();
    Ok(path)
}

/// Checks one revolute joint's limits and axis.
fn checked_joint(j: &urdf_rs::Joint, origin: Isometry3<f64>, file: &str) -> Result<ArmJoint, ModelError> {
    let axis = crate::urdf::checked_revolute(j, file, crate::urdf::Effort::Positive)?;
    let l = &j.limit;
    Ok(ArmJoint {
        name: j.name.clone(),
        origin,
        axis,
        lower_rad: l.lower,
        upper_rad: l.upper,
        max_speed_rad_s: l.velocity,
        max_effort_nm: l.effort,
    })
}

/// A link's collision elements as shapes on `frame`, `offset` the link's pose in that frame.
fn link_shapes(link: &urdf_rs::Link, frame: usize, offset: &Isometry3<f64>, file: &str) -> Result<Vec<ArmShape>, ModelError> {
    let bad = |size: [f64; 3]| ModelError::BadBox { file: file.into(), link: link.name.clone(), size };
    let mut shapes = Vec::new();
    for c in &link.collision {
        let geometry = match &c.geometry {
            urdf_rs::Geometry::Box { size } => {
                let s = size.0;
                if !s.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(bad(s));
                }
                ArmGeometry::Cuboid(Cuboid::new(Vector::new(0.5 * s[0], 0.5 * s[1], 0.5 * s[2])))
            }
            urdf_rs::Geometry::Cylinder { radius, length } | urdf_rs::Geometry::Capsule { radius, length } => {
                if !(radius.is_finite() && *radius > 0.0 && length.is_finite() && *length >= 0.0) {
                    return Err(bad([*radius, *radius, *length]));
                }
                ArmGeometry::Capsule(Capsule::new_z(0.5 * length, *radius))
            }
            urdf_rs::Geometry::Sphere { radius } => {
                if !(radius.is_finite() && *radius > 0.0) {
                    return Err(bad([*radius; 3]));
                }
                ArmGeometry::Capsule(Capsule::new_z(0.0, *radius))
            }
            urdf_rs::Geometry::Mesh { filename, .. } => {
                return Err(ModelError::ArmMesh { file: file.into(), link: link.name.clone(), mesh: filename.clone() });
            }
        };
        let origin = crate::urdf::iso(file, &link.name, &c.origin)?;
        shapes.push(ArmShape { link: link.name.clone(), frame, origin: offset * origin, geometry });
    }
    Ok(shapes)
}

fn build(robot: &urdf_rs::Robot, base: &str, flange: &str, file: &str) -> Result<ArmModel, ModelError> {
    let path = chain(robot, base, flange, file)?;
    let links: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    let mut joints = Vec::new();
    // The pose of the current link in the frame of the last revolute joint (the base at first).
    let mut offset = Isometry3::identity();
    let mut shapes = link_shapes(links[base], 0, &offset, file)?;
    for j in path {
        let origin = crate::urdf::iso(file, &j.name, &j.origin)?;
        match j.joint_type {
            urdf_rs::JointType::Fixed => offset *= origin,
            urdf_rs::JointType::Revolute => {
                joints.push(checked_joint(j, offset * origin, file)?);
                offset = Isometry3::identity();
            }
            ref other => {
                return Err(ModelError::UnsupportedJoint {
                    file: file.into(),
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                });
            }
        }
        shapes.extend(link_shapes(links[j.child.link.as_str()], joints.len(), &offset, file)?);
    }
    if !(MIN_ARM_JOINTS..=MAX_ARM_JOINTS).contains(&joints.len()) {
        return Err(ModelError::ArmJointCount { file: file.into(), base: base.into(), flange: flange.into(), count: joints.len() });
    }
    Ok(ArmModel { name: robot.name.clone(), joints, flange: offset, shapes })
}

/// An arm's collision shapes placed in the world, refreshed from its frames each tick.
#[derive(Debug, Clone)]
pub struct ArmShapes {
    /// World pose of each shape, in [`ArmModel::shapes`] order.
    pub poses: Vec<Pose>,
    /// World pose of each shape as nalgebra isometries.
    pub isometries: Vec<Isometry3<f64>>,
}

impl ArmShapes {
    /// Buffers for `arm`'s shapes (allocates; call at setup).
    pub fn new(arm: &ArmModel) -> Self {
        let n = arm.shapes().len();
        Self { poses: vec![Pose::IDENTITY; n], isometries: vec![Isometry3::identity(); n] }
    }

    /// Places every shape from `frames`.
    pub fn update(&mut self, arm: &ArmModel, frames: &ArmFrames) {
        for (i, s) in arm.shapes().iter().enumerate() {
            let iso = frames.frames[s.frame] * s.origin;
            self.isometries[i] = iso;
            self.poses[i] = to_pose(&iso);
        }
    }

    /// The lowest point of shape `i` (world frame): a capsule's lower end less its radius, a
    /// cuboid's lowest corner. What a clearance row from a floor or a table top is taken at.
    pub fn lowest_point(&self, arm: &ArmModel, i: usize) -> Point3<f64> {
        let iso = &self.isometries[i];
        match arm.shapes()[i].geometry {
            ArmGeometry::Cuboid(c) => {
                let m = iso.rotation.to_rotation_matrix();
                let h = [c.half_extents.x, c.half_extents.y, c.half_extents.z];
                let corner = (0..3).fold(Vector3::zeros(), |v, k| v - m.matrix().column(k) * (h[k] * m[(2, k)].signum()));
                Point3::from(iso.translation.vector + corner)
            }
            ArmGeometry::Capsule(c) => {
                let (a, b) = (
                    iso * Point3::from(crate::geometry::from_vector(c.segment.a)),
                    iso * Point3::from(crate::geometry::from_vector(c.segment.b)),
                );
                (if a.z < b.z { a } else { b }) - Vector3::z() * c.radius
            }
        }
    }

    /// The lowest point of any shape (how far the arm is above a floor or a table top).
    pub fn lowest_z(&self, arm: &ArmModel) -> f64 {
        (0..self.isometries.len()).fold(f64::INFINITY, |low, i| low.min(self.lowest_point(arm, i).z))
    }
}

/// A frame's pose as a translation and rotation, for building test poses.
pub fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

#[cfg(test)]
mod tests;

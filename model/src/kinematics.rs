//! Forward kinematics and point Jacobians.
//!
//! # Real-time
//! [`HandModel::forward`], [`HandModel::point_jacobian`] and
//! [`HandModel::point_jacobian_actuated`] write into caller-owned buffers and do not allocate.

use nalgebra::{Isometry3, Point3, SMatrix, Translation3, UnitQuaternion, Vector3};
use preshape_interfaces::JOINTS_PER_HAND;

use crate::{Finger, HandModel, LinkJoint};

/// Joints per hand (the wire's 17).
pub const NQ: usize = JOINTS_PER_HAND;
/// Columns of a full point Jacobian: 6 hand-base coordinates then the 17 joints.
pub const NX: usize = 6 + NQ;

/// World poses of every link (and of the joint frames), filled by [`HandModel::forward`].
#[derive(Debug, Clone, PartialEq)]
pub struct Frames {
    /// Pose of each link frame, index as in [`HandModel::links`].
    pub links: Vec<Isometry3<f64>>,
    /// World position of the hand base.
    pub base: Isometry3<f64>,
}

impl Frames {
    /// World pose of a link's collision box, when it has one.
    pub fn collision_pose(&self, model: &HandModel, link: usize) -> Option<Isometry3<f64>> {
        model.links()[link].collision.map(|c| self.links[link] * c.origin)
    }
}

impl HandModel {
    /// Buffers for [`Self::forward`] (allocates; call at setup).
    pub fn new_frames(&self) -> Frames {
        Frames { links: vec![Isometry3::identity(); self.links().len()], base: Isometry3::identity() }
    }

    /// Forward kinematics: world pose of every link for hand base pose `base` and joint angles
    /// `q` (wire order; coupled entries are taken as given, see [`Self::apply_coupling`]).
    pub fn forward(&self, base: &Isometry3<f64>, q: &[f64; NQ], frames: &mut Frames) {
        frames.base = *base;
        for (i, l) in self.links().iter().enumerate() {
            let pose = match (l.parent, l.joint) {
                (None, _) => *base,
                (Some(p), LinkJoint::Revolute { joint, axis }) => {
                    frames.links[p] * l.origin * UnitQuaternion::from_axis_angle(&axis, q[joint])
                }
                (Some(p), _) => frames.links[p] * l.origin,
            };
            frames.links[i] = pose;
        }
    }

    /// World position of a fingertip.
    pub fn fingertip(&self, frames: &Frames, f: Finger) -> Point3<f64> {
        Point3::from(frames.links[self.tip_link(f)].translation.vector)
    }

    /// Jacobian of a world point `p` rigidly attached to link `link`: `dp = J [dbase; dq]`, with
    /// `dbase = [dp_base; dphi_base]` (world frame, rotation about the base origin) and `dq` all 17
    /// joints in wire order (coupled joints as independent columns).
    pub fn point_jacobian(&self, frames: &Frames, link: usize, p: &Point3<f64>, out: &mut SMatrix<f64, 3, NX>) {
        out.fill(0.0);
        let r = p - Point3::from(frames.base.translation.vector);
        for k in 0..3 {
            out[(k, k)] = 1.0;
            let e = Vector3::ith(k, 1.0);
            out.fixed_view_mut::<3, 1>(0, 3 + k).copy_from(&e.cross(&r));
        }
        let mut cur = Some(link);
        while let Some(i) = cur {
            let l = &self.links()[i];
            if let LinkJoint::Revolute { joint, axis } = l.joint {
                let frame = frames.links[i];
                let z = frame.rotation * axis.into_inner();
                let o = Point3::from(frame.translation.vector);
                out.fixed_view_mut::<3, 1>(0, 6 + joint).copy_from(&z.cross(&(p - o)));
            }
            cur = l.parent;
        }
    }

    /// The hand base pose that puts `finger`'s tip (joints `q`) at `target`, the tip's direction
    /// from the base along `dir`, turning the hand from `current` as little as possible (half a
    /// turn about a perpendicular axis when the tip points exactly away from `dir`).
    ///
    /// # Real-time
    /// No allocation (`frames` is scratch).
    pub fn place_fingertip(
        &self,
        frames: &mut Frames,
        current: &UnitQuaternion<f64>,
        q: &[f64; JOINTS_PER_HAND],
        finger: Finger,
        target: &Point3<f64>,
        dir: &Vector3<f64>,
    ) -> Isometry3<f64> {
        self.forward(&Isometry3::from_parts(Translation3::identity(), *current), q, frames);
        let tip = self.fingertip(frames, finger).coords;
        let turn = turn_onto(&tip, dir);
        Isometry3::from_parts(Translation3::from(target.coords - turn * tip), turn * current)
    }

    /// Like [`Self::place_fingertip`], but the fingertip's last link (its frame's z axis, out of
    /// the finger) points along `dir`: for laying a fingertip along a surface.
    ///
    /// # Real-time
    /// No allocation (`frames` is scratch).
    pub fn align_fingertip(
        &self,
        frames: &mut Frames,
        current: &UnitQuaternion<f64>,
        q: &[f64; JOINTS_PER_HAND],
        finger: Finger,
        target: &Point3<f64>,
        dir: &Vector3<f64>,
    ) -> Isometry3<f64> {
        self.forward(&Isometry3::from_parts(Translation3::identity(), *current), q, frames);
        let link = frames.links[self.tip_link(finger)];
        let turn = turn_onto(&(link.rotation * Vector3::z()), dir);
        Isometry3::from_parts(Translation3::from(target.coords - turn * link.translation.vector), turn * current)
    }

    /// Like [`Self::point_jacobian`], with the coupling folded in: columns `6..6 + n` are the
    /// actuated joints of [`Self::actuated`] (a coupled joint's column is added, times its
    /// multiplier, to its master's); the remaining columns are zero.
    pub fn point_jacobian_actuated(
        &self,
        frames: &Frames,
        link: usize,
        p: &Point3<f64>,
        full: &mut SMatrix<f64, 3, NX>,
        out: &mut SMatrix<f64, 3, NX>,
    ) {
        self.point_jacobian(frames, link, p, full);
        out.fill(0.0);
        out.fixed_view_mut::<3, 6>(0, 0).copy_from(&full.fixed_view::<3, 6>(0, 0));
        for (a, &w) in self.actuated().iter().enumerate() {
            let mut col = full.fixed_view::<3, 1>(0, 6 + w).into_owned();
            for (i, j) in self.joints().iter().enumerate() {
                if let Some((m, k, _)) = j.mimic
                    && m == w
                {
                    col += full.fixed_view::<3, 1>(0, 6 + i) * k;
                }
            }
            out.fixed_view_mut::<3, 1>(0, 6 + a).copy_from(&col);
        }
    }
}

/// Applies a hand-base displacement `[dp; dphi]` (world translation, then a rotation about world
/// axes through the base origin) to `base`.
pub fn displace_base(base: &Isometry3<f64>, d: &[f64; 6]) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5]));
    Isometry3::from_parts(Translation3::from(base.translation.vector + Vector3::new(d[0], d[1], d[2])), rot * base.rotation)
}

/// The smallest rotation taking direction `from` onto `to` (half a turn about a perpendicular
/// axis when they are opposite).
fn turn_onto(from: &Vector3<f64>, to: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(from, to).unwrap_or_else(|| {
        let perp = if from.x.abs() < 0.9 * from.norm() { from.cross(&Vector3::x()) } else { from.cross(&Vector3::y()) };
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(perp), core::f64::consts::PI)
    })
}

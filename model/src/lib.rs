//! The robot model shared by the planner and the simulator: a hand's kinematic tree read from
//! URDF, with the coupled (mimic) joints, one collision box per link in the paper's three motion
//! groups, forward kinematics of every link and fingertip, and point Jacobians with respect to the
//! hand base (6 DoF) and the joints. [`arm`] holds the arm a hand may be mounted on: a serial chain
//! of 6 or 7 joints from URDF, its Jacobians and collision shapes.
//!
//! ```
//! use preshape_model::{HandModel, Finger};
//! let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robots/sah_right.urdf");
//! let hand = HandModel::from_urdf_file(urdf, "right_").unwrap();
//! let mut frames = hand.new_frames();
//! let q = [0.0; preshape_model::NQ]; // every joint at zero: a flat hand
//! hand.forward(&nalgebra::Isometry3::identity(), &q, &mut frames);
//! let tip = hand.fingertip(&frames, Finger::Middle);
//! assert!(tip.z > 0.25); // the straight middle finger points along the palm's z axis
//! ```
//!
//! Conventions: joint vectors are in the wire order of [`preshape_interfaces::JOINT_NAMES`]; a
//! hand-base displacement is `[dp; dphi]`, a translation of the base and a small rotation about
//! world axes through the base origin.

pub mod arm;
pub mod geometry;
mod kinematics;
pub mod motion;
mod urdf;
pub mod wire;

pub use kinematics::{Frames, NQ, NX, displace_base};
pub use parry3d_f64 as parry;
pub use urdf::ModelError;

use nalgebra::{Isometry3, Unit, Vector3};

/// The paper's motion groups (section IV): B1 palm, B2 thumb, B3 the other fingers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    Palm = 0,
    Thumb = 1,
    Fingers = 2,
}

impl Group {
    pub const ALL: [Group; 3] = [Group::Palm, Group::Thumb, Group::Fingers];
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// The four fingers of the SAH, in tip order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Finger {
    Thumb = 0,
    Index = 1,
    Middle = 2,
    Ring = 3,
}

impl Finger {
    pub const ALL: [Finger; 4] = [Finger::Thumb, Finger::Index, Finger::Middle, Finger::Ring];
    pub const fn name(self) -> &'static str {
        match self {
            Finger::Thumb => "thumb",
            Finger::Index => "index",
            Finger::Middle => "middle",
            Finger::Ring => "ring",
        }
    }
}

/// A link's collision box: a cuboid placed in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollisionBox {
    /// Pose of the box centre in the link frame.
    pub origin: Isometry3<f64>,
    /// Half the edge lengths, m.
    pub half_extents: Vector3<f64>,
}

/// A link's mass properties, as its URDF `<inertial>` gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// Pose of the centre of mass (and of the inertia's frame) in the link frame.
    pub origin: Isometry3<f64>,
    pub mass_kg: f64,
    /// Inertia about the centre of mass in `origin`'s frame, kg m^2.
    pub inertia: nalgebra::Matrix3<f64>,
}

/// How a link hangs from its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkJoint {
    /// The root (the hand base).
    Root,
    /// Rigidly attached (a frame such as a fingertip).
    Fixed,
    /// A revolute joint, by wire index, turning about `axis` (in the joint frame).
    Revolute { joint: usize, axis: Unit<Vector3<f64>> },
}

/// One link of the tree. Links are stored parents first.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    /// Index of the parent link; `None` for the root.
    pub parent: Option<usize>,
    /// Pose of the joint frame in the parent link frame (the URDF joint origin).
    pub origin: Isometry3<f64>,
    pub joint: LinkJoint,
    /// The collision box; `None` only for frames (fingertips).
    pub collision: Option<CollisionBox>,
    pub group: Group,
    /// Mass properties; `None` for massless frames (fingertips).
    pub inertial: Option<Inertial>,
}

/// One joint in wire order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// Full URDF name (with the hand's prefix).
    pub name: String,
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub max_speed_rad_s: f64,
    pub max_effort_nm: f64,
    /// `Some((master, multiplier, offset))` when this joint follows `master` (wire index):
    /// `q = multiplier * q_master + offset`.
    pub mimic: Option<(usize, f64, f64)>,
    /// Index of the link this joint moves.
    pub link: usize,
}

/// A hand's kinematic model.
#[derive(Debug, Clone, PartialEq)]
pub struct HandModel {
    name: String,
    links: Vec<Link>,
    joints: Vec<JointInfo>,
    /// Wire indices of the independent (actuated) joints, in wire order.
    actuated: Vec<usize>,
    /// Link index of each fingertip frame, in [`Finger`] order.
    tips: [usize; 4],
    /// Links that carry a collision box.
    collision_links: Vec<usize>,
    /// Per link: bit `j` set when wire joint `j` lies on the chain from the root to the link.
    chain_mask: Vec<u32>,
}

impl HandModel {
    /// The robot name of the URDF.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// All links, parents first.
    pub fn links(&self) -> &[Link] {
        &self.links
    }
    /// Index of the link called `name` (full URDF name).
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
    /// The joints in wire order.
    pub fn joints(&self) -> &[JointInfo] {
        &self.joints
    }
    /// Wire indices of the actuated joints (13 for the SAH).
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
    }
    /// Links that carry a collision box (18 for the SAH), parents first.
    pub fn collision_links(&self) -> &[usize] {
        &self.collision_links
    }
    /// Link index of a fingertip frame.
    pub fn tip_link(&self, f: Finger) -> usize {
        self.tips[f as usize]
    }
    /// Whether wire joint `joint` moves link `link`.
    pub fn joint_moves_link(&self, joint: usize, link: usize) -> bool {
        self.chain_mask[link] & (1 << joint) != 0
    }

    /// Narrows joint `w`'s range (and that of the joints coupled to it, through their mapping).
    pub fn narrow_joint_limits(&mut self, w: usize, lower_rad: f64, upper_rad: f64) {
        self.joints[w].lower_rad = lower_rad;
        self.joints[w].upper_rad = upper_rad;
        for i in 0..self.joints.len() {
            if let Some((m, k, off)) = self.joints[i].mimic
                && m == w
            {
                let (a, b) = (k * lower_rad + off, k * upper_rad + off);
                self.joints[i].lower_rad = a.min(b);
                self.joints[i].upper_rad = a.max(b);
            }
        }
    }

    /// Caps every joint's speed limit at `max_rad_s`.
    pub fn cap_joint_speed(&mut self, max_rad_s: f64) {
        for j in &mut self.joints {
            j.max_speed_rad_s = j.max_speed_rad_s.min(max_rad_s);
        }
    }

    /// Joint angles in the middle of every range, with the coupling applied.
    pub fn neutral(&self) -> [f64; NQ] {
        let mut q = [0.0; NQ];
        for (qi, j) in q.iter_mut().zip(&self.joints) {
            *qi = 0.5 * (j.lower_rad + j.upper_rad);
        }
        self.apply_coupling(&mut q);
        q
    }

    /// Joint angles at the lower end of every range (the open hand), coupled.
    pub fn open(&self) -> [f64; NQ] {
        let mut q = [0.0; NQ];
        for (qi, j) in q.iter_mut().zip(&self.joints) {
            *qi = j.lower_rad.max(0.0).min(j.upper_rad);
        }
        self.apply_coupling(&mut q);
        q
    }

    /// Sets every coupled joint from its master.
    pub fn apply_coupling(&self, q: &mut [f64; NQ]) {
        for (i, j) in self.joints.iter().enumerate() {
            if let Some((m, k, off)) = j.mimic {
                q[i] = k * q[m] + off;
            }
        }
    }

    /// The torque an actuated joint `i` carries: its own plus, times their multipliers, those of
    /// the joints coupled to it (what its motor and its torque limit see).
    pub fn coupled_torque(&self, tau: &[f64; NQ], i: usize) -> f64 {
        self.joints.iter().enumerate().fold(tau[i], |sum, (k, j)| match j.mimic {
            Some((m, mult, _)) if m == i => sum + mult * tau[k],
            _ => sum,
        })
    }

    /// Clamps every joint into its limits, then applies the coupling.
    pub fn clamp_to_limits(&self, q: &mut [f64; NQ]) {
        for (qi, j) in q.iter_mut().zip(&self.joints) {
            *qi = qi.clamp(j.lower_rad, j.upper_rad);
        }
        self.apply_coupling(q);
    }

    /// The first joint outside its limits by more than `tol`, as `(wire index, value)`.
    pub fn limit_violation(&self, q: &[f64; NQ], tol: f64) -> Option<(usize, f64)> {
        q.iter().zip(&self.joints).position(|(v, j)| !(*v >= j.lower_rad - tol && *v <= j.upper_rad + tol)).map(|i| (i, q[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, SMatrix};

    fn right() -> HandModel {
        HandModel::from_urdf_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robots/sah_right.urdf"), "right_")
            .expect("shipped model loads")
    }

    #[test]
    fn shipped_model_has_the_papers_structure() {
        let h = right();
        assert_eq!(h.collision_links().len(), 18);
        assert_eq!(h.actuated().len(), 13);
        let count = |g| h.collision_links().iter().filter(|&&l| h.links()[l].group == g).count();
        assert_eq!((count(Group::Palm), count(Group::Thumb), count(Group::Fingers)), (1, 5, 12));
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = right();
        let mut q = h.neutral();
        q[1] = 0.1;
        q[6] = 0.3;
        h.apply_coupling(&mut q);
        let base =
            Isometry3::from_parts(nalgebra::Translation3::new(0.1, -0.2, 0.3), nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 0.5));
        let mut fr = h.new_frames();
        h.forward(&base, &q, &mut fr);
        let link = h.tip_link(Finger::Index);
        let p = h.fingertip(&fr, Finger::Index);
        let mut j = SMatrix::<f64, 3, NX>::zeros();
        h.point_jacobian(&fr, link, &p, &mut j);
        let eps = 1e-6;
        for c in 0..NX {
            let (mut b2, mut q2) = (base, q);
            if c < 6 {
                let mut d = [0.0; 6];
                d[c] = eps;
                b2 = displace_base(&base, &d);
            } else {
                q2[c - 6] += eps;
            }
            let mut f2 = h.new_frames();
            h.forward(&b2, &q2, &mut f2);
            let p2: Point3<f64> = Point3::from(f2.links[link].translation.vector);
            let fd = (p2 - p) / eps;
            assert!((fd - j.column(c)).norm() < 1e-5, "column {c}: fd {fd:?} vs {:?}", j.column(c));
        }
    }
}

//! Building a [`HandModel`] from URDF, and the checks that reject a model the planner cannot use.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use preshape_interfaces::JOINT_NAMES;

use crate::{CollisionBox, Finger, Group, HandModel, JointInfo, Link, LinkJoint, NQ};

/// Why a URDF was rejected; every variant names the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{file}: cannot read: {reason}")]
    Read { file: String, reason: String },
    #[error("{file}: not valid URDF: {reason}")]
    Parse { file: String, reason: String },
    #[error("{file}: link {link:?} has no <collision> box (every link but a fingertip frame needs one)")]
    MissingCollision { file: String, link: String },
    #[error("{file}: link {link:?} has {count} <collision> elements; exactly one <box> is expected")]
    MultipleCollisions { file: String, link: String, count: usize },
    #[error("{file}: link {link:?}: collision geometry is a {geometry}, only <box> is supported")]
    CollisionNotBox { file: String, link: String, geometry: &'static str },
    #[error("{file}: link {link:?}: box size {size:?} must be finite and positive")]
    BadBox { file: String, link: String, size: [f64; 3] },
    #[error("{file}: link {link:?}: inertial mass {mass_kg} kg (and its inertia) must be finite and positive")]
    BadInertial { file: String, link: String, mass_kg: f64 },
    #[error("{file}: joint {joint:?} names parent link {parent:?}, which does not exist")]
    MissingParent { file: String, joint: String, parent: String },
    #[error("{file}: joint {joint:?} names child link {child:?}, which does not exist")]
    MissingChild { file: String, joint: String, child: String },
    #[error("{file}: link {link:?} is the child of more than one joint")]
    NotATree { file: String, link: String },
    #[error("{file}: the links do not form one tree with a single root (roots: {roots:?})")]
    NoSingleRoot { file: String, roots: Vec<String> },
    #[error("{file}: joint {joint:?} has no <limit> (lower, upper, velocity are required)")]
    MissingLimits { file: String, joint: String },
    #[error("{file}: joint {joint:?}: limit {what} = {value} is invalid ({reason})")]
    BadLimit { file: String, joint: String, what: &'static str, value: f64, reason: &'static str },
    #[error("{file}: joint {joint:?} is of type {kind}; only revolute and fixed joints are supported")]
    UnsupportedJoint { file: String, joint: String, kind: String },
    #[error("{file}: joint {joint:?}: axis {axis:?} is not a usable direction")]
    BadAxis { file: String, joint: String, axis: [f64; 3] },
    #[error("{file}: joint {joint:?}: origin {what} {value:?} is not finite")]
    BadOrigin { file: String, joint: String, what: &'static str, value: [f64; 3] },
    #[error("{file}: joint {joint:?} is required by the wire contract but missing")]
    MissingJoint { file: String, joint: String },
    #[error("{file}: revolute joint {joint:?} is not one of the wire contract's joints (prefix {prefix:?})")]
    UnknownJoint { file: String, joint: String, prefix: String },
    #[error("{file}: joint {joint:?} mimics {master:?}, which is {reason}")]
    BadMimic { file: String, joint: String, master: String, reason: &'static str },
    #[error("{file}: fingertip frame link {link:?} is missing")]
    MissingTip { file: String, link: String },
    #[error("{file}: arm link {link:?} does not exist")]
    MissingArmLink { file: String, link: String },
    #[error("{file}: link {flange:?} does not hang below link {base:?}: no chain of joints joins them")]
    NotAChain { file: String, base: String, flange: String },
    #[error("{file}: the chain from {base:?} to {flange:?} has {count} revolute joints; an arm needs 6 or 7")]
    ArmJointCount { file: String, base: String, flange: String, count: usize },
    #[error("{file}: arm link {link:?}: collision <mesh filename={mesh:?}> is not supported; give boxes, cylinders or spheres")]
    ArmMesh { file: String, link: String, mesh: String },
}

fn geometry_name(g: &urdf_rs::Geometry) -> &'static str {
    match g {
        urdf_rs::Geometry::Box { .. } => "box",
        urdf_rs::Geometry::Cylinder { .. } => "cylinder",
        urdf_rs::Geometry::Capsule { .. } => "capsule",
        urdf_rs::Geometry::Sphere { .. } => "sphere",
        urdf_rs::Geometry::Mesh { .. } => "mesh",
    }
}

pub(crate) fn iso(file: &str, joint: &str, pose: &urdf_rs::Pose) -> Result<Isometry3<f64>, ModelError> {
    let xyz = pose.xyz.0;
    let rpy = pose.rpy.0;
    for (what, v) in [("xyz", xyz), ("rpy", rpy)] {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(ModelError::BadOrigin { file: file.into(), joint: joint.into(), what, value: v });
        }
    }
    Ok(Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])))
}

impl HandModel {
    /// Reads and checks a URDF file. `prefix` is prepended to the wire joint names and to the
    /// fingertip link names (`"right_"` for the shipped right hand).
    pub fn from_urdf_file(path: impl AsRef<Path>, prefix: &str) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Read { file: file.clone(), reason: e.to_string() })?;
        Self::from_urdf_str(&text, prefix, &file)
    }

    /// Parses and checks URDF text; `file` names its origin in errors.
    pub fn from_urdf_str(text: &str, prefix: &str, file: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse { file: file.into(), reason: e.to_string() })?;
        build(&robot, prefix, file)
    }
}

/// What a revolute joint's effort limit may be: a hand's joint may give 0 (a coupled joint the
/// motors do not drive); an arm's joint carries the hand and must give its torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Effort {
    MayBeZero,
    Positive,
}

/// A revolute joint's `<limit>` and `<axis>` checked, naming the file, the joint and the bad
/// value; its unit axis.
pub(crate) fn checked_revolute(
    j: &urdf_rs::Joint,
    file: &str,
    effort: Effort,
) -> Result<nalgebra::Unit<nalgebra::Vector3<f64>>, ModelError> {
    let l = &j.limit;
    let bad = |what, value, reason| ModelError::BadLimit { file: file.into(), joint: j.name.clone(), what, value, reason };
    if l.lower == 0.0 && l.upper == 0.0 && l.velocity == 0.0 {
        return Err(ModelError::MissingLimits { file: file.into(), joint: j.name.clone() });
    }
    if !l.lower.is_finite() {
        return Err(bad("lower", l.lower, "must be finite"));
    }
    if !l.upper.is_finite() {
        return Err(bad("upper", l.upper, "must be finite"));
    }
    if l.upper.partial_cmp(&l.lower) != Some(std::cmp::Ordering::Greater) {
        return Err(bad("upper", l.upper, "must exceed lower"));
    }
    if !(l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(bad("velocity", l.velocity, "must be finite and positive"));
    }
    match effort {
        Effort::MayBeZero if !(l.effort.is_finite() && l.effort >= 0.0) => {
            return Err(bad("effort", l.effort, "must be finite and not negative"));
        }
        Effort::Positive if !(l.effort.is_finite() && l.effort > 0.0) => {
            return Err(bad("effort", l.effort, "must be finite and positive (an arm joint carries the hand)"));
        }
        _ => {}
    }
    let a = j.axis.xyz.0;
    let axis = nalgebra::Vector3::new(a[0], a[1], a[2]);
    if !(axis.norm().is_finite() && axis.norm() > 1e-9) {
        return Err(ModelError::BadAxis { file: file.into(), joint: j.name.clone(), axis: a });
    }
    Ok(nalgebra::Unit::new_normalize(axis))
}

fn build(robot: &urdf_rs::Robot, prefix: &str, file: &str) -> Result<HandModel, ModelError> {
    let f = || file.to_owned();
    let link_idx: HashMap<&str, usize> = robot.links.iter().enumerate().map(|(i, l)| (l.name.as_str(), i)).collect();

    // Structure: every joint names existing links, every link has at most one parent.
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    for (ji, j) in robot.joints.iter().enumerate() {
        if !link_idx.contains_key(j.parent.link.as_str()) {
            return Err(ModelError::MissingParent { file: f(), joint: j.name.clone(), parent: j.parent.link.clone() });
        }
        let Some(&c) = link_idx.get(j.child.link.as_str()) else {
            return Err(ModelError::MissingChild { file: f(), joint: j.name.clone(), child: j.child.link.clone() });
        };
        if parent_joint[c].replace(ji).is_some() {
            return Err(ModelError::NotATree { file: f(), link: j.child.link.clone() });
        }
    }
    let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parent_joint[i].is_none()).collect();
    if roots.len() != 1 {
        return Err(ModelError::NoSingleRoot { file: f(), roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect() });
    }

    // Joints: kinds, limits, axes.
    let mut wire_of_joint: HashMap<&str, usize> = HashMap::new();
    for (w, name) in JOINT_NAMES.iter().enumerate() {
        let full = format!("{prefix}{name}");
        let Some(j) = robot.joints.iter().find(|j| j.name == full) else {
            return Err(ModelError::MissingJoint { file: f(), joint: full });
        };
        wire_of_joint.insert(j.name.as_str(), w);
    }
    for j in &robot.joints {
        match j.joint_type {
            urdf_rs::JointType::Fixed => {}
            urdf_rs::JointType::Revolute => {
                if !wire_of_joint.contains_key(j.name.as_str()) {
                    return Err(ModelError::UnknownJoint { file: f(), joint: j.name.clone(), prefix: prefix.into() });
                }
                checked_revolute(j, file, Effort::MayBeZero)?;
            }
            ref other => {
                return Err(ModelError::UnsupportedJoint { file: f(), joint: j.name.clone(), kind: format!("{other:?}").to_lowercase() });
            }
        }
    }

    // Links in breadth-first order from the root.
    let mut order = vec![roots[0]];
    let mut k = 0;
    while k < order.len() {
        let cur = robot.links[order[k]].name.as_str();
        for j in robot.joints.iter().filter(|j| j.parent.link == cur) {
            order.push(link_idx[j.child.link.as_str()]);
        }
        k += 1;
    }
    let mut new_index = vec![usize::MAX; robot.links.len()];
    for (n, &o) in order.iter().enumerate() {
        new_index[o] = n;
    }

    let thumb_root = format!("{prefix}{}", JOINT_NAMES[0]);
    let mut links: Vec<Link> = Vec::with_capacity(order.len());
    let mut joints: Vec<Option<JointInfo>> = vec![None; NQ];
    for &o in &order {
        let ul = &robot.links[o];
        let (parent, origin, joint, group) = match parent_joint[o] {
            None => (None, Isometry3::identity(), LinkJoint::Root, Group::Palm),
            Some(ji) => {
                let j = &robot.joints[ji];
                let p = new_index[link_idx[j.parent.link.as_str()]];
                let origin = iso(file, &j.name, &j.origin)?;
                let parent_group = links[p].group;
                let group = if j.name == thumb_root {
                    Group::Thumb
                } else if parent_group == Group::Palm && j.joint_type != urdf_rs::JointType::Fixed {
                    Group::Fingers
                } else {
                    parent_group
                };
                let lj = match j.joint_type {
                    urdf_rs::JointType::Revolute => {
                        let w = wire_of_joint[j.name.as_str()];
                        let a = j.axis.xyz.0;
                        let axis = Unit::new_normalize(Vector3::new(a[0], a[1], a[2]));
                        joints[w] = Some(JointInfo {
                            name: j.name.clone(),
                            lower_rad: j.limit.lower,
                            upper_rad: j.limit.upper,
                            max_speed_rad_s: j.limit.velocity,
                            max_effort_nm: j.limit.effort,
                            mimic: None,
                            link: links.len(),
                        });
                        LinkJoint::Revolute { joint: w, axis }
                    }
                    _ => LinkJoint::Fixed,
                };
                (Some(p), origin, lj, group)
            }
        };
        // Collision: exactly one box, except for frames (fixed, no geometry, no mass).
        let is_frame =
            matches!(joint, LinkJoint::Fixed) && ul.collision.is_empty() && ul.visual.is_empty() && ul.inertial.mass.value == 0.0;
        let collision = match ul.collision.len() {
            0 if is_frame => None,
            0 => return Err(ModelError::MissingCollision { file: f(), link: ul.name.clone() }),
            1 => {
                let c = &ul.collision[0];
                let urdf_rs::Geometry::Box { size } = &c.geometry else {
                    return Err(ModelError::CollisionNotBox { file: f(), link: ul.name.clone(), geometry: geometry_name(&c.geometry) });
                };
                let s = size.0;
                if !s.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(ModelError::BadBox { file: f(), link: ul.name.clone(), size: s });
                }
                Some(CollisionBox { origin: iso(file, &ul.name, &c.origin)?, half_extents: Vector3::new(s[0], s[1], s[2]) * 0.5 })
            }
            n => return Err(ModelError::MultipleCollisions { file: f(), link: ul.name.clone(), count: n }),
        };
        let inertial = match &ul.inertial {
            i if i.mass.value == 0.0 => None,
            i => {
                let m = i.mass.value;
                let t = &i.inertia;
                let inertia = nalgebra::Matrix3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
                if !(m.is_finite() && m > 0.0 && inertia.iter().all(|v| v.is_finite())) {
                    return Err(ModelError::BadInertial { file: f(), link: ul.name.clone(), mass_kg: m });
                }
                Some(crate::Inertial { origin: iso(file, &ul.name, &i.origin)?, mass_kg: m, inertia })
            }
        };
        links.push(Link { name: ul.name.clone(), parent, origin, joint, collision, group, inertial });
    }

    let mut joints: Vec<JointInfo> = joints.into_iter().map(|j| j.expect("every wire joint was found above")).collect();
    // Mimic (coupled) joints: the master must be an independent wire joint.
    for j in &robot.joints {
        let Some(m) = &j.mimic else { continue };
        let Some(&w) = wire_of_joint.get(j.name.as_str()) else { continue };
        let bad = |reason| ModelError::BadMimic { file: f(), joint: j.name.clone(), master: m.joint.clone(), reason };
        let Some(&mw) = wire_of_joint.get(m.joint.as_str()) else { return Err(bad("not a revolute wire joint")) };
        if robot.joints.iter().any(|x| x.name == m.joint && x.mimic.is_some()) {
            return Err(bad("itself coupled"));
        }
        let k = m.multiplier.unwrap_or(1.0);
        let off = m.offset.unwrap_or(0.0);
        if !(k.is_finite() && off.is_finite()) {
            return Err(bad("given with a non-finite multiplier or offset"));
        }
        joints[w].mimic = Some((mw, k, off));
    }
    let actuated: Vec<usize> = (0..NQ).filter(|&i| joints[i].mimic.is_none()).collect();

    let mut tips = [0usize; 4];
    for fi in Finger::ALL {
        let name = format!("{prefix}{}_tip", fi.name());
        tips[fi as usize] = links.iter().position(|l| l.name == name).ok_or(ModelError::MissingTip { file: f(), link: name })?;
    }
    let collision_links = (0..links.len()).filter(|&i| links[i].collision.is_some()).collect();
    let mut chain_mask = vec![0u32; links.len()];
    for i in 0..links.len() {
        let mut m = links[i].parent.map_or(0, |p| chain_mask[p]);
        if let LinkJoint::Revolute { joint, .. } = links[i].joint {
            m |= 1 << joint;
        }
        chain_mask[i] = m;
    }
    Ok(HandModel { name: robot.name.clone(), links, joints, actuated, tips, collision_links, chain_mask })
}

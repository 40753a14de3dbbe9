//! The MuJoCo scene of a configuration, as MJCF: generated from the same configuration and hand
//! models (URDFs) the planner and the embedded simulator use, so there is one model of the hands,
//! not two. Needs no MuJoCo: `preshape-bridge --write-mjcf FILE` writes it for MuJoCo's own
//! viewer, and the `mujoco` backend compiles it.
//!
//! What it holds:
//! - the table and the obstacles, static;
//! - the box, a free body with its mass and friction from `[bridge.mujoco]` (nothing but contacts
//!   and friction ever holds it), and on its opening area a thin **flap** on a hinge along one
//!   edge ([`preshape_config::OpeningArea::flap`]), locked by a joint equality (`flap_lock`) that
//!   the backend releases once the crushing force has been reached; a weak spring then stands it
//!   `scene.box.crushed_flap_rad` out of the face (the torn card springing back);
//! - each hand as a tree of bodies from its URDF (joint origins, axes and limits, inertials,
//!   collision boxes, a site at each fingertip frame), its root on a free joint that the backend
//!   drives toward the commanded base pose with bounded force (the arm; gravity compensated), a
//!   torque motor per actuated joint (the position servo runs in the backend, clamped to the
//!   URDF's effort and to the command's torque limit), and each coupled joint tied to its master
//!   by a joint equality (the URDF's mimic);
//! - the camera at its configured pose and field of view.
//!
//! A hand never collides with itself (the SAH's links are built not to); the hands collide with
//! each other, the box, the flap, the table and the obstacles.

use std::fmt::Write;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use preshape_config::Setup;
use preshape_model::{HandModel, LinkJoint};

/// Names of the scene's elements the backend looks up.
pub mod names {
    pub const TABLE: &str = "table";
    pub const BOX: &str = "box";
    pub const FLAP: &str = "flap";
    pub const FLAP_HINGE: &str = "flap_hinge";
    pub const FLAP_LOCK: &str = "flap_lock";
    pub const CAMERA: &str = "camera";

    /// The `i`-th obstacle's geom.
    pub fn obstacle(i: usize) -> String {
        format!("obstacle{i}")
    }
}

/// Collision bits: statics, box and flap are 1; the right hand's links 2, the left hand's 4. A
/// pair collides when one's type meets the other's affinity, so neither hand collides with itself.
const HAND_BITS: [(u32, u32); 2] = [(2, 1), (4, 1 | 2)];

/// The colours of a hand's groups in pictures: palm, thumb, other fingers.
const GROUP_RGBA: [&str; 3] = ["0.55 0.55 0.6 1", "0.35 0.5 0.8 1", "0.72 0.72 0.76 1"];

/// How thick the flap is, m (it stands this far out of the box face).
pub const FLAP_THICKNESS_M: f64 = 2e-3;

/// The scene of `setup` as MJCF text.
pub fn scene(setup: &Setup) -> String {
    let c = &setup.config;
    let mj = &c.bridge.mujoco;
    let mut s = String::new();
    let _ = writeln!(s, "<mujoco model=\"preshape\">");
    let _ = writeln!(s, "  <compiler angle=\"radian\" autolimits=\"true\"/>");
    let _ = writeln!(
        s,
        "  <option timestep=\"{}\" integrator=\"implicitfast\" cone=\"{}\" impratio=\"{}\"/>",
        mj.timestep_s,
        mj.friction_cone.mjcf_name(),
        mj.impratio
    );
    // For pictures only (`picture`): the offscreen buffer, a sky and a lit table.
    let _ = writeln!(s, "  <visual><global offwidth=\"1280\" offheight=\"960\"/><headlight ambient=\"0.3 0.3 0.3\"/></visual>");
    let _ = writeln!(
        s,
        "  <asset><texture name=\"sky\" type=\"skybox\" builtin=\"gradient\" rgb1=\"0.93 0.95 1\" rgb2=\"0.62 0.68 0.76\" width=\"64\" height=\"64\"/></asset>"
    );
    // condim 4: torsional friction too, as soft fingertip pads have over their contact patch
    // (a point contact would let a pinched box swing about the line between the fingertips).
    let _ = writeln!(
        s,
        "  <default><geom condim=\"4\" friction=\"{} {} 0.0001\" solref=\"0.004 1\"/></default>",
        mj.friction, mj.torsional_friction_m
    );
    let _ = writeln!(s, "  <worldbody>");
    let _ = writeln!(s, "    <light pos=\"0.5 0 1.5\" dir=\"0 0 -1\" directional=\"true\"/>");
    world_statics(&mut s, setup);
    box_with_flap(&mut s, setup);
    for (h, (_, hand)) in c.hands.iter().into_iter().enumerate() {
        hand_bodies(&mut s, &setup.hands[h], &hand.base_pose.to_isometry(), HAND_BITS[h], mj);
    }
    let _ = writeln!(s, "  </worldbody>");
    let _ = writeln!(s, "  <equality>");
    // The lock as stiff as the time step allows (twice it): the torn card's spring pushes on it.
    let _ = writeln!(
        s,
        "    <joint name=\"{}\" joint1=\"{}\" polycoef=\"0 0 0 0 0\" solref=\"{} 1\"/>",
        names::FLAP_LOCK,
        names::FLAP_HINGE,
        2.0 * mj.timestep_s
    );
    for model in &setup.hands {
        for j in model.joints() {
            if let Some((master, k, offset)) = j.mimic {
                let m = &model.joints()[master].name;
                let _ = writeln!(s, "    <joint joint1=\"{}\" joint2=\"{m}\" polycoef=\"{offset} {k} 0 0 0\"/>", j.name);
            }
        }
    }
    let _ = writeln!(s, "  </equality>");
    let _ = writeln!(s, "  <actuator>");
    for model in &setup.hands {
        for &w in model.actuated() {
            let j = &model.joints()[w];
            let e = j.max_effort_nm;
            let _ = writeln!(s, "    <motor name=\"{0}\" joint=\"{0}\" ctrlrange=\"{1} {e}\"/>", j.name, -e);
        }
    }
    let _ = writeln!(s, "  </actuator>");
    let _ = writeln!(s, "</mujoco>");
    s
}

fn pos(p: &Vector3<f64>) -> String {
    format!("{} {} {}", p.x, p.y, p.z)
}

fn quat(q: &UnitQuaternion<f64>) -> String {
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

fn pose_attrs(iso: &Isometry3<f64>) -> String {
    format!("pos=\"{}\" quat=\"{}\"", pos(&iso.translation.vector), quat(&iso.rotation))
}

/// The table, the obstacles and the camera.
fn world_statics(s: &mut String, setup: &Setup) {
    let c = &setup.config;
    let t = &c.scene.table;
    let half = Vector3::from(t.size_m) * 0.5;
    let _ = writeln!(
        s,
        "    <geom name=\"{}\" type=\"box\" size=\"{}\" {} rgba=\"0.78 0.72 0.62 1\"/>",
        names::TABLE,
        pos(&half),
        pose_attrs(&t.center_pose())
    );
    // The obstacles, then the camera's body (an obstacle like them).
    for (i, (size, pose)) in c.scene.fixed_boxes().iter().enumerate() {
        let half = size * 0.5;
        let _ = writeln!(s, "    <geom name=\"{}\" type=\"box\" size=\"{}\" {}/>", names::obstacle(i), pos(&half), pose_attrs(pose));
    }
    let cam = &c.scene.camera;
    let (at, look) = (Point3::from(cam.position_m), Point3::from(cam.look_at_m));
    let forward = (look - at).normalize();
    // MuJoCo's camera looks along its -z with y up: x = forward x up, y = x x forward.
    let up = if forward.z.abs() > 0.99 { Vector3::y() } else { Vector3::z() };
    let x = forward.cross(&up).normalize();
    let y = x.cross(&forward);
    let _ = writeln!(
        s,
        "    <camera name=\"{}\" pos=\"{}\" xyaxes=\"{} {}\" fovy=\"{}\"/>",
        names::CAMERA,
        pos(&at.coords),
        pos(&x),
        pos(&y),
        cam.fov_deg
    );
}

/// The box, a free body, with the flap on its opening area.
fn box_with_flap(s: &mut String, setup: &Setup) {
    let c = &setup.config;
    let mj = &c.bridge.mujoco;
    let b = &c.scene.box_;
    let half = Vector3::from(b.size_m) * 0.5;
    let _ = writeln!(s, "    <body name=\"{}\" {}>", names::BOX, pose_attrs(&c.scene.box_pose()));
    let _ = writeln!(s, "      <freejoint name=\"{}\"/>", names::BOX);
    let _ = writeln!(
        s,
        "      <geom name=\"{}\" type=\"box\" size=\"{}\" mass=\"{}\" rgba=\"0.8 0.6 0.3 1\"/>",
        names::BOX,
        pos(&half),
        mj.box_mass_kg
    );
    let flap = Flap::of(setup);
    let _ = writeln!(s, "      <body name=\"{}\" pos=\"{}\">", names::FLAP, pos(&flap.hinge));
    let _ = writeln!(
        s,
        "        <joint name=\"{}\" type=\"hinge\" axis=\"{}\" range=\"0 2.5\" damping=\"{}\" stiffness=\"{}\" springref=\"{}\"/>",
        names::FLAP_HINGE,
        pos(&flap.axis),
        mj.flap_damping_nm_s_rad,
        mj.flap_stiffness_nm_rad,
        b.crushed_flap_rad
    );
    let _ = writeln!(
        s,
        "        <geom name=\"{}\" type=\"box\" size=\"{}\" pos=\"{}\" mass=\"{}\" rgba=\"0.9 0.2 0.2 1\"/>",
        names::FLAP,
        pos(&flap.half),
        pos(&flap.center_from_hinge),
        mj.flap_mass_kg
    );
    let _ = writeln!(s, "      </body>");
    let _ = writeln!(s, "    </body>");
}

/// Where the flap lies on the box (box frame): a slab over the opening area, standing
/// [`FLAP_THICKNESS_M`] out of the face, on the hinge of [`preshape_config::OpeningArea::flap`],
/// so that a positive hinge angle lifts it out of the face.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flap {
    /// A point on the hinge's axis, and the axis.
    pub hinge: Vector3<f64>,
    pub axis: Vector3<f64>,
    /// Half edge lengths of the slab (box axes) and its centre seen from `hinge`.
    pub half: Vector3<f64>,
    pub center_from_hinge: Vector3<f64>,
}

impl Flap {
    pub fn of(setup: &Setup) -> Self {
        let area = setup.config.scene.box_.opening_area();
        let edge = area.flap();
        let normal = Vector3::from(area.normal);
        let mut half = Vector3::from(area.half);
        let n_axis = (0..3).find(|&i| area.normal[i] != 0.0).unwrap_or(2);
        half[n_axis] = 0.5 * FLAP_THICKNESS_M;
        let hinge = Vector3::from(edge.hinge);
        let center = Vector3::from(area.center) + normal * (0.5 * FLAP_THICKNESS_M);
        Self { hinge, axis: Vector3::from(edge.axis), half, center_from_hinge: center - hinge }
    }
}

/// One hand's bodies: its root link on a free joint at `base`, each link below it at its joint
/// origin.
fn hand_bodies(s: &mut String, model: &HandModel, base: &Isometry3<f64>, (contype, conaffinity): (u32, u32), mj: &preshape_config::Mujoco) {
    let links = model.links();
    // Depth-first, children in the model's order (parents come first there).
    fn emit(
        s: &mut String,
        model: &HandModel,
        k: usize,
        depth: usize,
        at: &Isometry3<f64>,
        bits: (u32, u32),
        mj: &preshape_config::Mujoco,
    ) {
        let links = model.links();
        let l = &links[k];
        let pad = "  ".repeat(depth);
        let _ = writeln!(s, "{pad}<body name=\"{}\" {} gravcomp=\"1\">", l.name, pose_attrs(at));
        match l.joint {
            LinkJoint::Root => {
                let _ = writeln!(s, "{pad}  <freejoint name=\"{}\"/>", l.name);
            }
            LinkJoint::Revolute { joint, axis } => {
                let j = &model.joints()[joint];
                let _ = writeln!(
                    s,
                    "{pad}  <joint name=\"{}\" type=\"hinge\" axis=\"{}\" range=\"{} {}\" armature=\"{}\" damping=\"{}\"/>",
                    j.name,
                    pos(&axis),
                    j.lower_rad,
                    j.upper_rad,
                    mj.joint_armature_kg_m2,
                    mj.joint_damping_nm_s_rad
                );
            }
            LinkJoint::Fixed => {}
        }
        if let Some(i) = &l.inertial {
            // MJCF's full inertia is in the body frame: turned from the inertial's own frame.
            let r = i.origin.rotation.to_rotation_matrix();
            let t = r.matrix() * i.inertia * r.matrix().transpose();
            let _ = writeln!(
                s,
                "{pad}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
                pos(&i.origin.translation.vector),
                i.mass_kg,
                t[(0, 0)],
                t[(1, 1)],
                t[(2, 2)],
                t[(0, 1)],
                t[(0, 2)],
                t[(1, 2)]
            );
        }
        if let Some(b) = &l.collision {
            let _ = writeln!(
                s,
                "{pad}  <geom name=\"{}\" type=\"box\" size=\"{}\" {} contype=\"{}\" conaffinity=\"{}\" rgba=\"{}\"/>",
                l.name,
                pos(&b.half_extents),
                pose_attrs(&b.origin),
                bits.0,
                bits.1,
                GROUP_RGBA[l.group.index()]
            );
        } else {
            let _ = writeln!(s, "{pad}  <site name=\"{}\"/>", l.name);
        }
        for c in (0..links.len()).filter(|&c| links[c].parent == Some(k)) {
            emit(s, model, c, depth + 1, &links[c].origin, bits, mj);
        }
        let _ = writeln!(s, "{pad}</body>");
    }
    let root = (0..links.len()).find(|&k| links[k].parent.is_none()).unwrap_or(0);
    emit(s, model, root, 2, base, (contype, conaffinity), mj);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_holds_both_hands_the_box_and_its_flap() {
        let setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let xml = scene(&setup);
        // Every link of both hands is a body; every actuated joint has a motor, every coupled one
        // an equality.
        for model in &setup.hands {
            for l in model.links() {
                assert!(xml.contains(&format!("<body name=\"{}\"", l.name)), "{}", l.name);
            }
            let coupled = model.joints().iter().filter(|j| j.mimic.is_some()).count();
            assert_eq!(coupled, 4);
        }
        assert_eq!(xml.matches("<motor ").count(), setup.hands.iter().map(|m| m.actuated().len()).sum::<usize>());
        assert_eq!(xml.matches("<joint joint1=").count(), 8);
        assert!(xml.contains("<joint name=\"flap_lock\" joint1=\"flap_hinge\""));
        assert_eq!(xml.matches("<freejoint").count(), 3);
        assert!(xml.contains("name=\"flap_hinge\"") && xml.contains("name=\"camera\""));
    }

    #[test]
    fn the_flap_lies_on_the_opening_face_and_opens_outward() {
        let setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let f = Flap::of(&setup);
        let area = setup.config.scene.box_.opening_area();
        let n = Vector3::from(area.normal);
        // The slab's inner face is on the box face.
        let center = f.hinge + f.center_from_hinge;
        assert!(((center - Vector3::from(area.center)).dot(&n) - 0.5 * FLAP_THICKNESS_M).abs() < 1e-12);
        // A small positive turn about the hinge moves the slab's free edge out along the normal.
        let turn = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(f.axis), 0.1);
        let edge = f.center_from_hinge * 2.0;
        assert!((turn * edge - edge).dot(&n) > 0.0);
    }
}

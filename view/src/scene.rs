//! The 3D view of one moment of the run, in Foxglove's well-known schemas: the frame tree
//! (`FrameTransforms`: world, each hand's base and links, each arm's joint frames, the box, the
//! camera) and the scene (`SceneUpdate`: both hands' collision boxes coloured by group, red while
//! the group is in contact; each arm's collision shapes, boxes and capsules as the URDF gives
//! them; the box with its opening area coloured by state; the table, the obstacles and the
//! camera's body; the camera's view cone).
//!
//! Everything is built from what the wire carries (joint states, base poses, the object report)
//! and the shared configuration (hand models, table, obstacles, camera), the way the planner
//! builds its own world model.

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, Timestamp, Vector3, line_primitive,
};
use nalgebra::{Isometry3, UnitQuaternion, Vector3 as V3};
use preshape_config::{Face, OpeningArea, Setup};
use preshape_interfaces::{HANDS, HandBasePoses, JointStates, ObjectPoses, opening_state};
use preshape_model::arm::{ArmFrames, ArmGeometry};
use preshape_model::geometry::{HandShapes, from_vector};
use preshape_model::wire::iso_from_pose;
use preshape_model::{Frames, Group, HandModel};

/// The world frame of every entity and the root of the frame tree.
pub const WORLD: &str = "world";
/// Hand names in wire order, the prefix of each hand's frames and entities.
pub const HAND_NAMES: [&str; HANDS] = ["right", "left"];

/// The latest state of the run, as read from the wire.
#[derive(Debug, Clone, Copy, Default)]
pub struct Snapshot {
    pub joints: JointStates,
    pub bases: HandBasePoses,
    pub objects: ObjectPoses,
    /// The joint targets of the last command, per hand.
    pub targets: [[f64; preshape_interfaces::JOINTS_PER_HAND]; HANDS],
}

/// Builds the 3D messages for snapshots (its buffers are made once, from the configuration).
#[derive(Debug)]
pub struct SceneBuilder {
    models: [HandModel; HANDS],
    frames: [Frames; HANDS],
    shapes: [HandShapes; HANDS],
    /// Frame names of each hand's links.
    link_frames: [Vec<String>; HANDS],
    /// What does not move: the table, then the obstacles and the camera's body.
    fixed: Vec<(V3<f64>, Isometry3<f64>)>,
    camera: preshape_config::Camera,
    opening_face: Face,
    /// Each hand's arm, if it has one, with its joint frames where its last usable report put them
    /// (at its start until then).
    arms: [Option<(preshape_config::Arm, ArmFrames)>; HANDS],
}

/// Colour of an arm's shapes.
const ARM_COLOR: Color = rgba(0.6, 0.62, 0.66, 0.7);

fn vector(v: &V3<f64>) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn pose(p: &Isometry3<f64>) -> Pose {
    Pose { position: Some(vector(&p.translation.vector)), orientation: Some(quaternion(&p.rotation)) }
}

fn cube(p: &Isometry3<f64>, size: &V3<f64>, color: Color) -> CubePrimitive {
    CubePrimitive { pose: Some(pose(p)), size: Some(vector(size)), color: Some(color) }
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// Colour of a group's boxes (palm grey-blue, thumb orange, fingers green); red in contact.
pub const fn group_color(g: Group, in_contact: bool) -> Color {
    if in_contact {
        return rgba(0.9, 0.1, 0.1, 0.9);
    }
    match g {
        Group::Palm => rgba(0.45, 0.55, 0.7, 0.8),
        Group::Thumb => rgba(0.95, 0.6, 0.15, 0.8),
        Group::Fingers => rgba(0.3, 0.75, 0.35, 0.8),
    }
}

/// Colour of the opening area by its state: intact yellow, crushed orange, open green.
pub const fn opening_color(state: u32) -> Color {
    match state {
        opening_state::CRUSHED => rgba(0.95, 0.45, 0.1, 0.95),
        opening_state::OPEN => rgba(0.1, 0.8, 0.2, 0.95),
        _ => rgba(0.95, 0.85, 0.1, 0.95),
    }
}

impl SceneBuilder {
    pub fn new(setup: &Setup) -> Self {
        let models = setup.hands.clone();
        let frames = [models[0].new_frames(), models[1].new_frames()];
        let shapes = [HandShapes::new(&models[0]), HandShapes::new(&models[1])];
        let link_frames = [0, 1].map(|h| models[h].links().iter().map(|l| format!("{}/{}", HAND_NAMES[h], l.name)).collect());
        let scene = &setup.config.scene;
        let table = (V3::from(scene.table.size_m), scene.table.center_pose());
        let fixed = std::iter::once(table).chain(scene.fixed_boxes()).collect();
        let arms = [0, 1].map(|h| {
            setup.arms[h].as_ref().map(|a| {
                let mut frames = ArmFrames::default();
                a.model.forward(&a.base, &a.start[..a.model.dof()], &mut frames);
                (a.clone(), frames)
            })
        });
        Self { models, frames, shapes, link_frames, fixed, camera: scene.camera.clone(), opening_face: scene.box_.opening_face, arms }
    }

    /// Places both hands' links for `s` (forward kinematics of the measured joints on the
    /// measured bases) and the arms' frames (of their measured joints). A hand whose base pose is
    /// not a pose, or an arm whose report is not valid for it, keeps its last placement.
    pub fn update(&mut self, s: &Snapshot) {
        for (arm, state) in self.arms.iter_mut().zip(&s.joints.arms) {
            if let Some((arm, frames)) = arm {
                let n = arm.model.dof();
                if state.valid == 1 && state.joints as usize == n && state.position_rad[..n].iter().all(|q| q.is_finite()) {
                    arm.model.forward(&arm.base, &state.position_rad[..n], frames);
                }
            }
        }
        for h in 0..HANDS {
            if let Some(base) = iso_from_pose(&s.bases.poses[h]) {
                self.models[h].forward(&base, &s.joints.hands[h].position_rad, &mut self.frames[h]);
                self.shapes[h].update(&self.models[h], &self.frames[h]);
            }
        }
    }

    /// The frame tree: world -> `<hand>/base` -> each link (relative to its parent link),
    /// world -> `<hand>/arm/base` -> `<hand>/arm/joint1` ... -> `<hand>/arm/flange` (each joint's
    /// frame after it turns, relative to the one before), world -> `box`, world -> `camera`.
    pub fn transforms(&self, s: &Snapshot, t: Timestamp) -> FrameTransforms {
        let mut transforms = Vec::with_capacity(64);
        let mut push = |parent: &str, child: &str, p: &Isometry3<f64>| {
            transforms.push(FrameTransform {
                timestamp: Some(t),
                parent_frame_id: parent.to_owned(),
                child_frame_id: child.to_owned(),
                translation: Some(vector(&p.translation.vector)),
                rotation: Some(quaternion(&p.rotation)),
            });
        };
        for (h, hand) in HAND_NAMES.iter().enumerate() {
            let base_frame = format!("{hand}/base");
            push(WORLD, &base_frame, &self.frames[h].base);
            for (l, link) in self.models[h].links().iter().enumerate() {
                let (parent, parent_pose) = match link.parent {
                    Some(p) => (self.link_frames[h][p].as_str(), self.frames[h].links[p]),
                    None => (base_frame.as_str(), self.frames[h].base),
                };
                push(parent, &self.link_frames[h][l], &(parent_pose.inverse() * self.frames[h].links[l]));
            }
        }
        for (hand, (arm, frames)) in HAND_NAMES.iter().zip(&self.arms).filter_map(|(n, a)| a.as_ref().map(|a| (n, a))) {
            let n = arm.model.dof();
            let names: Vec<String> = std::iter::once(format!("{hand}/arm/base"))
                .chain((1..=n).map(|k| format!("{hand}/arm/joint{k}")))
                .chain(std::iter::once(format!("{hand}/arm/flange")))
                .collect();
            push(WORLD, &names[0], &frames.frames[0]);
            for k in 1..=n {
                push(&names[k - 1], &names[k], &(frames.frames[k - 1].inverse() * frames.frames[k]));
            }
            push(&names[n], &names[n + 1], &(frames.frames[n].inverse() * frames.flange));
        }
        if let Some(b) = iso_from_pose(&s.objects.box_pose) {
            push(WORLD, "box", &b);
        }
        push(WORLD, "camera", &self.camera.body_pose());
        FrameTransforms { transforms }
    }

    /// The scene: one entity per hand (its collision boxes), the box with its opening area, the
    /// table, the obstacles, the camera's view cone.
    pub fn scene(&self, s: &Snapshot, t: Timestamp) -> SceneUpdate {
        let entity = |id: &str, cubes: Vec<CubePrimitive>, lines: Vec<LinePrimitive>| SceneEntity {
            timestamp: Some(t),
            frame_id: WORLD.to_owned(),
            id: id.to_owned(),
            cubes,
            lines,
            ..SceneEntity::default()
        };
        let mut entities = Vec::with_capacity(8);
        for (h, hand) in HAND_NAMES.iter().enumerate() {
            let contacts = s.joints.hands[h].contact_groups;
            let cubes = (0..self.shapes[h].poses.len())
                .map(|k| {
                    let g = self.shapes[h].groups[k];
                    let half = self.shapes[h].cuboids[k].half_extents;
                    let size = V3::new(half.x, half.y, half.z) * 2.0;
                    cube(&self.shapes[h].poses[k], &size, group_color(g, contacts & (1 << g.index()) != 0))
                })
                .collect();
            entities.push(entity(&format!("{hand}/links"), cubes, Vec::new()));
        }
        for (hand, (arm, frames)) in HAND_NAMES.iter().zip(&self.arms).filter_map(|(n, a)| a.as_ref().map(|a| (n, a))) {
            entities.push(arm_entity(entity(&format!("{hand}/arm"), Vec::new(), Vec::new()), arm, frames));
        }
        if let Some(b) = iso_from_pose(&s.objects.box_pose) {
            let size = V3::from(s.objects.box_size_m);
            let mut cubes = vec![cube(&b, &size, rgba(0.72, 0.55, 0.35, 0.6))];
            let face = match s.objects.camera.opening_face {
                f @ 0..=5 => Face::from_index(f as u8),
                _ => self.opening_face,
            };
            let area = OpeningArea::on(&s.objects.box_size_m, face);
            let n = V3::from(area.normal);
            // A thin slab on the face, 2 mm proud of it.
            let centre = b * Isometry3::translation(area.center[0], area.center[1], area.center[2]) * Isometry3::from(n * 0.001);
            let mut slab = V3::from(area.half) * 2.0;
            slab[face.axis()] = 0.002;
            cubes.push(cube(&centre, &slab, opening_color(s.objects.opening_state)));
            entities.push(entity("box", cubes, Vec::new()));
        }
        if let Some((table, rest)) = self.fixed.split_first() {
            entities.push(entity("table", vec![cube(&table.1, &table.0, rgba(0.55, 0.5, 0.45, 1.0))], Vec::new()));
            let obstacles = rest.iter().map(|(size, p)| cube(p, size, rgba(0.35, 0.35, 0.4, 0.9))).collect();
            entities.push(entity("obstacles", obstacles, Vec::new()));
        }
        entities.push(entity("camera", Vec::new(), vec![self.view_cone()]));
        SceneUpdate { deletions: Vec::new(), entities }
    }

    /// The camera's view cone as lines: from the optical centre to a ring at its range.
    fn view_cone(&self) -> LinePrimitive {
        let c = &self.camera;
        let apex = V3::from(c.position_m);
        let axis = (V3::from(c.look_at_m) - apex).try_normalize(1e-12).unwrap_or_else(V3::x);
        let side = axis.cross(&if axis.z.abs() > 0.99 { V3::x() } else { V3::z() }).normalize();
        let up = side.cross(&axis);
        let half = (0.5 * c.fov_deg).to_radians();
        let (r, d) = (c.range_m * half.sin(), c.range_m * half.cos());
        const N: usize = 16;
        let ring: Vec<V3<f64>> = (0..N)
            .map(|k| {
                let a = k as f64 * core::f64::consts::TAU / N as f64;
                apex + axis * d + (side * a.cos() + up * a.sin()) * r
            })
            .collect();
        let point = |v: &V3<f64>| Point3 { x: v.x, y: v.y, z: v.z };
        let mut points = Vec::with_capacity(4 * N);
        for k in 0..N {
            points.extend([point(&ring[k]), point(&ring[(k + 1) % N])]);
            if k % 4 == 0 {
                points.extend([point(&apex), point(&ring[k])]);
            }
        }
        LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: Some(pose(&Isometry3::identity())),
            thickness: 0.004,
            points,
            color: Some(rgba(0.2, 0.6, 1.0, 0.7)),
            ..LinePrimitive::default()
        }
    }
}

/// An arm's collision shapes in `e`: a box as a cube, a capsule as a cylinder between two spheres
/// (a sphere alone when it has no length).
fn arm_entity(mut e: SceneEntity, arm: &preshape_config::Arm, frames: &ArmFrames) -> SceneEntity {
    for shape in arm.model.shapes() {
        let at = frames.frames[shape.frame] * shape.origin;
        match &shape.geometry {
            ArmGeometry::Cuboid(c) => e.cubes.push(cube(&at, &(from_vector(c.half_extents) * 2.0), ARM_COLOR)),
            ArmGeometry::Capsule(c) => {
                let (a, b) = (at * nalgebra::Point3::from(from_vector(c.segment.a)), at * nalgebra::Point3::from(from_vector(c.segment.b)));
                let d = 2.0 * c.radius;
                for end in [a, b] {
                    let p = Isometry3::from(end.coords);
                    e.spheres.push(SpherePrimitive { pose: Some(pose(&p)), size: Some(vector(&V3::new(d, d, d))), color: Some(ARM_COLOR) });
                }
                let axis = b - a;
                if axis.norm() > 1e-9 {
                    let turn = UnitQuaternion::rotation_between(&V3::z(), &axis)
                        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&V3::x_axis(), core::f64::consts::PI));
                    let p = Isometry3::from_parts(nalgebra::center(&a, &b).coords.into(), turn);
                    e.cylinders.push(CylinderPrimitive {
                        pose: Some(pose(&p)),
                        size: Some(vector(&V3::new(d, d, axis.norm()))),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(ARM_COLOR),
                    });
                }
            }
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With hands on arms the frame tree runs from the world down each arm to its flange, where
    /// the measured joints put it (the hand's base the flange times the mount), and the scene
    /// draws every collision shape of each arm; without arms, neither.
    #[test]
    fn the_arms_are_in_the_frame_tree_and_the_scene_where_their_joints_put_them() {
        for (config, joints) in [(preshape_config::UR5_ARMS_CONFIG, 6), (preshape_config::PANDA_ARMS_CONFIG, 7)] {
            let setup = Setup::load(config).expect("the arms' configuration");
            let mut builder = SceneBuilder::new(&setup);
            let mut s = Snapshot::default();
            let arm = setup.arms[0].as_ref().expect("a right arm");
            let mut q = arm.start;
            q[1] += 0.2;
            s.joints.arms[0] = preshape_interfaces::ArmJointState { position_rad: q, joints, valid: 1, ..Default::default() };
            builder.update(&s);
            let tf = builder.transforms(&s, Timestamp::default());
            // Compose the chain from the world to the flange.
            let find = |child: &str| tf.transforms.iter().find(|t| t.child_frame_id == child).unwrap_or_else(|| panic!("{child} in /tf"));
            let mut at = Isometry3::identity();
            let mut frame = "right/arm/flange".to_owned();
            while frame != WORLD {
                let t = find(&frame);
                let (v, r) = (t.translation.expect("translation"), t.rotation.expect("rotation"));
                let local = Isometry3::from_parts(
                    V3::new(v.x, v.y, v.z).into(),
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
                );
                at = local * at;
                frame = t.parent_frame_id.clone();
            }
            let mut frames = ArmFrames::default();
            arm.model.forward(&arm.base, &q[..joints as usize], &mut frames);
            assert!(
                (at.translation.vector - frames.flange.translation.vector).norm() < 1e-9,
                "{config}: the flange where the joints put it"
            );
            assert!(at.rotation.angle_to(&frames.flange.rotation) < 1e-9);
            assert!(tf.transforms.iter().any(|t| t.child_frame_id == format!("right/arm/joint{joints}")));
            // Every shape drawn: a cube per box, a cylinder and two spheres per capsule with length.
            let scene = builder.scene(&s, Timestamp::default());
            let e = scene.entities.iter().find(|e| e.id == "right/arm").expect("the right arm's entity");
            let drawn = e.cubes.len() + e.spheres.len();
            assert!(drawn >= arm.model.shapes().len() && !e.cylinders.is_empty(), "{config}: {drawn} primitives");
            assert!(scene.entities.iter().any(|e| e.id == "left/arm"));
        }
        let plain = SceneBuilder::new(&Setup::load(preshape_config::DEFAULT_CONFIG).expect("default"));
        let s = Snapshot::default();
        assert!(plain.scene(&s, Timestamp::default()).entities.iter().all(|e| !e.id.ends_with("/arm")));
        assert!(plain.transforms(&s, Timestamp::default()).transforms.iter().all(|t| !t.child_frame_id.contains("/arm/")));
    }
}

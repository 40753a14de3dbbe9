//! The embedded simulator: kinematic and quasi-static, deterministic, and needing nothing
//! installed.
//!
//! - Joints follow their targets through a first-order lag (time constant
//!   `bridge.sim.joint_time_constant_s`) within each joint's speed limit; hand bases (floating) likewise
//!   within the base speed limits.
//! - The table and the box are parry cuboids; every link's collision box is checked against both,
//!   and the two hands' links against each other.
//! - The table is rigid: a hand step that would push a link more than 2 mm deep, and deeper than
//!   it was, into it is undone (the joints' step first; the base's too when that is not enough);
//!   a step that takes a link out is never undone. The scene's
//!   obstacles (`[[scene.obstacles]]`, boxes standing on the table) are rigid and touched like the
//!   table (their contacts count in the links' contact groups). The box a hand carries is rigid
//!   against both as well: a step of the holding hand's base that would press the box deeper into
//!   the table or an obstacle is undone.
//! - A joint whose contact torque exceeds its limit (the command's `max_torque_nm`, else the URDF
//!   effort) stops closing, so a hand squeezes a box without crushing it. (A stopped joint is not
//!   back-driven: the reaction torque its neighbours' closing puts on it can exceed its limit.)
//! - The box is held by a hand whose thumb group and palm or finger group touch it from opposing
//!   sides: it then moves rigidly with that hand's base. A box not held is pushed out of any link
//!   that presses into it deeper than a friction threshold (sliding on the table), unless links
//!   press from opposing sides (it is squeezed); released above the table, it is set down on it.
//!
//! - The **opening area** (the middle third of the opening face, [`preshape_config::BoxConfig::
//!   opening_area`]) is intact until the contact force pressing on it reaches `bridge.sim.crush_force_n`:
//!   then it is crushed, and its flap stands `scene.box.crushed_flap_rad` out of the face
//!   ([`preshape_config::OpeningArea::flap`]). The flap is lifted by a thumb tip under it (to
//!   the tip's angle about the hinge), and is open beyond `bridge.sim.open_angle_rad`.
//! - A fixed **camera** (`[scene.camera]`) reports the opening area only while it sees it: the
//!   area's centre inside the view cone and range, the face turned toward the camera, and no hand
//!   link in the line of sight (as the paper's texture-based detector would).
//! - **Sensors**: each joint's torque is what holds its links' contact load (stiffness times
//!   depth, through the link Jacobians), each fingertip sensor the contact force on its distal
//!   link in the fingertip frame; both with `[bridge.sensor_noise]` added
//!   ([`crate::sensing`]). The box is weightless here, as its motion is kinematic. `held_by`,
//!   `on_table` and `contact_groups` are the simulator's truth, for tests.
//!
//! # Real-time
//! After [`Sim::new`], [`Backend::read_state`] and [`Backend::write_command`] do not allocate.
//! Cost per step: forward kinematics of both hands, 2 x 18 x 2 box-box contact queries, and the
//! cross-hand pairs whose bounding spheres overlap.

use nalgebra::Point3;
use nalgebra::{Isometry3, SMatrix, Vector3};
use preshape_config::{FlapEdge, OpeningArea, Setup};
use preshape_interfaces::{BaseKind, Command, CommandMode, FINGERS, HANDS, JOINTS_PER_HAND, opening_state};

use crate::sensing::SensorNoise;
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, from_point, from_vector, lowest_z, segment_blocked, to_pose};
use preshape_model::motion::{lag_joints_toward, lag_pose_toward};
use preshape_model::parry::shape::Cuboid;
use preshape_model::wire::{pose_from_iso, twist};
use preshape_model::{Finger, Frames, Group, HandModel, NQ, NX};

use crate::backend::{Backend, CameraView, StateFrame, StepClock, TimeWentBack, position_target};

/// The simulator never fails after construction; this type exists for the trait.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("simulator: {0}")]
    TimeWentBack(#[from] TimeWentBack),
}

/// Contacts closer than this count (m).
const CONTACT_MARGIN: f64 = 1e-3;
/// A table penetration deeper than this (m) undoes the hand's step.
const TABLE_TOLERANCE: f64 = 2e-3;
/// A link must press deeper than this (m) to slide the box: static friction.
const PUSH_DEPTH: f64 = 5e-4;
/// Longest simulated step (s); a longer gap (a stalled process) is integrated in pieces.
const MAX_STEP_S: f64 = 0.005;

#[derive(Debug, Clone, Copy)]
struct LinkContact {
    /// Signed distance (negative: penetration), m.
    dist: f64,
    /// Unit normal from the link toward the other body (world).
    normal: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct SimHand {
    model: HandModel,
    frames: Frames,
    shapes: HandShapes,
    q: [f64; NQ],
    qd: [f64; NQ],
    base: Isometry3<f64>,
    base_lin: Vector3<f64>,
    base_ang: Vector3<f64>,
    mode: CommandMode,
    q_cmd: [f64; NQ],
    base_cmd: Isometry3<f64>,
    max_torque_nm: f64,
    torque: [f64; NQ],
    contact_groups: u32,
    box_contacts: Vec<Option<LinkContact>>,
    /// Per collision shape, the finger ([`Finger`] index) whose fingertip sensor it carries: the
    /// distal link, parent of the fingertip frame.
    sensor_of: Vec<Option<usize>>,
    /// Contact force on each fingertip (world), N.
    tip_force: [Vector3<f64>; FINGERS],
}

/// State of the opening area (the wire's [`preshape_interfaces::opening_state`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Opening {
    Intact,
    Crushed,
    Open,
}

impl Opening {
    pub const fn wire(self) -> u32 {
        match self {
            Opening::Intact => opening_state::INTACT,
            Opening::Crushed => opening_state::CRUSHED,
            Opening::Open => opening_state::OPEN,
        }
    }
}

/// A thumb tip closer than this to the space under the crushed opening area's flap (between the
/// face and the flap standing `scene.box.crushed_flap_rad` out of it) takes hold of the flap, m.
const FLAP_GRIP: f64 = 5e-3;

/// The simulated world.
#[derive(Debug, Clone)]
pub struct Sim {
    hands: [SimHand; HANDS],
    table: Cuboid,
    table_pose: Isometry3<f64>,
    /// The scene's obstacles: rigid like the table (shape, pose, bounding radius).
    obstacles: Vec<(Cuboid, Isometry3<f64>, f64)>,
    box_shape: Cuboid,
    box_size: Vector3<f64>,
    box_pose: Isometry3<f64>,
    box_lin: Vector3<f64>,
    box_ang: Vector3<f64>,
    held: Option<(usize, Isometry3<f64>)>,
    on_table: bool,
    joint_tau: f64,
    base_tau: f64,
    stiffness: f64,
    base_speed: f64,
    base_ang_speed: f64,
    clock: StepClock,
    jac_scratch: SMatrix<f64, 3, NX>,
    camera: CameraView,
    opening_area: OpeningArea,
    flap: FlapEdge,
    opening_face: i32,
    opening: Opening,
    /// Contact force on the opening area in the last step, N.
    opening_force: f64,
    crush_force: f64,
    open_angle: f64,
    /// The hand whose thumb holds the crushed flap, and where (box frame) it took hold.
    /// How far the crushed flap stands out of its face, rad.
    flap_angle: f64,
    /// What the sensors add to the reported torques and fingertip forces.
    noise: SensorNoise,
}

impl Sim {
    /// A world as the configuration describes it: hands at their start poses with open fingers,
    /// the box resting on the table.
    pub fn new(setup: &Setup) -> Self {
        let c = &setup.config;
        let hand = |i: usize, base: Isometry3<f64>| {
            let model = setup.hands[i].clone();
            let q = model.open();
            let mut frames = model.new_frames();
            model.forward(&base, &q, &mut frames);
            let mut shapes = HandShapes::new(&model);
            shapes.update(&model, &frames);
            let n = shapes.links.len();
            let sensor_of = shapes
                .links
                .iter()
                .map(|&l| Finger::ALL.iter().position(|&f| model.links()[model.tip_link(f)].parent == Some(l)))
                .collect();
            SimHand {
                frames,
                shapes,
                q,
                qd: [0.0; NQ],
                base,
                base_lin: Vector3::zeros(),
                base_ang: Vector3::zeros(),
                mode: CommandMode::Hold,
                q_cmd: q,
                base_cmd: base,
                max_torque_nm: 0.0,
                torque: [0.0; NQ],
                contact_groups: 0,
                box_contacts: vec![None; n],
                sensor_of,
                tip_force: [Vector3::zeros(); FINGERS],
                model,
            }
        };
        let t = &c.scene.table;
        let table_size = Vector3::from(t.size_m);
        let table_pose = t.center_pose();
        let box_size = Vector3::from(c.scene.box_.size_m);
        Self {
            hands: [hand(0, c.hands.right.base_pose.to_isometry()), hand(1, c.hands.left.base_pose.to_isometry())],
            table: cuboid(&table_size),
            table_pose,
            obstacles: c.scene.fixed_boxes().into_iter().map(|(size, pose)| (cuboid(&size), pose, 0.5 * size.norm())).collect(),
            box_shape: cuboid(&box_size),
            box_size,
            box_pose: c.scene.box_pose(),
            box_lin: Vector3::zeros(),
            box_ang: Vector3::zeros(),
            held: None,
            on_table: true,
            joint_tau: c.bridge.sim.joint_time_constant_s,
            base_tau: c.bridge.sim.base_time_constant_s,
            stiffness: c.bridge.sim.contact_stiffness_n_m,
            base_speed: c.limits.base_speed_m_s,
            base_ang_speed: c.limits.base_angular_speed_rad_s,
            clock: StepClock::new(MAX_STEP_S),
            jac_scratch: SMatrix::zeros(),
            camera: CameraView::of(setup),
            opening_area: c.scene.box_.opening_area(),
            flap: c.scene.box_.opening_area().flap(),
            opening_face: c.scene.box_.opening_face.index(),
            opening: Opening::Intact,
            opening_force: 0.0,
            crush_force: c.bridge.sim.crush_force_n,
            open_angle: c.bridge.sim.open_angle_rad,
            flap_angle: c.scene.box_.crushed_flap_rad,
            noise: SensorNoise::new(&c.bridge.sensor_noise),
        }
    }

    /// State of the opening area.
    pub fn opening(&self) -> Opening {
        self.opening
    }

    /// Whether the camera sees the opening area now.
    pub fn opening_visible(&self) -> bool {
        let a = &self.opening_area;
        let c = self.box_pose * Point3::from(a.center);
        let n = self.box_pose.rotation * Vector3::from(a.normal);
        self.camera.in_view(&c, &n) && !segment_blocked(&[&self.hands[0].shapes, &self.hands[1].shapes], &self.camera.position, &c)
    }

    /// Advances the opening area: crushed by enough force, opened by the thumb dragging its flap.
    fn step_opening(&mut self) {
        match self.opening {
            Opening::Intact if self.opening_force >= self.crush_force => self.opening = Opening::Crushed,
            Opening::Crushed => {
                let to_box = self.box_pose.inverse();
                for hand in &self.hands {
                    let tip = (to_box * hand.model.fingertip(&hand.frames, Finger::Thumb)).coords;
                    let tip = [tip.x, tip.y, tip.z];
                    if self.flap.under(&self.opening_area, &tip, self.flap_angle, FLAP_GRIP) {
                        self.flap_angle = self.flap_angle.max(self.flap.angle_of(&self.opening_area, &tip));
                    }
                }
                if self.flap_angle >= self.open_angle {
                    self.opening = Opening::Open;
                }
            }
            _ => {}
        }
    }

    /// Pose of the box centre.
    pub fn box_pose(&self) -> Isometry3<f64> {
        self.box_pose
    }

    /// Which hand holds the box.
    pub fn held_by(&self) -> Option<usize> {
        self.held.map(|(h, _)| h)
    }

    /// Fault injection (tests and the fault benchmark): the box falls out of the hand that holds
    /// it and lands on the table below, as it was turned. No real backend can do this; it stands
    /// for a grasp that slipped.
    pub fn drop_box(&mut self) {
        self.held = None;
        self.settle_flat();
        let (lowest, top) = (self.lowest_corner_z(), self.top_of_table());
        self.box_pose.translation.vector.z += top - lowest;
        self.on_table = true;
    }

    /// Turns the box onto the face nearest to down (a box set down tilted does not rest on an
    /// edge: it tips onto a face).
    fn settle_flat(&mut self) {
        let r = self.box_pose.rotation;
        let down = -Vector3::z();
        let normal = (0..6)
            .map(|i| r * Vector3::ith(i / 2, if i % 2 == 0 { 1.0 } else { -1.0 }))
            .max_by(|a, b| a.dot(&down).total_cmp(&b.dot(&down)))
            .unwrap_or(down);
        if normal.dot(&down) < 1.0 - 1e-12
            && let Some(settle) = nalgebra::UnitQuaternion::rotation_between(&normal, &down)
        {
            self.box_pose.rotation = settle * r;
        }
    }

    /// Fault injection (tests and the fault benchmark): the box is shoved by `by` (world, m), on
    /// the table or in the hand that holds it (it slips in the fingers by as much).
    pub fn shove_box(&mut self, by: &Vector3<f64>) {
        self.box_pose.translation.vector += by;
        if let Some((h, rel)) = &mut self.held {
            *rel = self.hands[*h].base.inverse() * self.box_pose;
        }
    }

    fn top_of_table(&self) -> f64 {
        self.table_pose.translation.vector.z + self.table.half_extents.z
    }

    /// Deepest penetration of a cuboid `shape` at `pose` (bounding radius `radius`) into the table
    /// or an obstacle (0 when none).
    fn fixed_penetration(&self, shape: &Cuboid, pose: &Isometry3<f64>, radius: f64) -> f64 {
        let p = to_pose(pose);
        let depth =
            |other: &Cuboid, at: &Isometry3<f64>| cuboid_contact(&p, shape, &to_pose(at), other, 0.0).map_or(0.0, |c| (-c.dist).max(0.0));
        self.obstacles
            .iter()
            .filter(|(_, at, r)| (at.translation.vector - pose.translation.vector).norm() <= radius + r)
            .fold(depth(&self.table, &self.table_pose), |worst, (other, at, _)| worst.max(depth(other, at)))
    }

    /// Deepest penetration of any link of hand `h` (as it is now) into the table or an obstacle (0
    /// when none).
    fn table_penetration(&self, h: usize) -> f64 {
        let s = &self.hands[h].shapes;
        (0..s.links.len())
            .map(|k| self.fixed_penetration(&s.cuboids[k], &s.poses[k], s.cuboids[k].half_extents.length()))
            .fold(0.0, f64::max)
    }

    /// Deepest penetration of the box at `pose` into the table or an obstacle (0 when none).
    fn box_penetration(&self, pose: &Isometry3<f64>) -> f64 {
        self.fixed_penetration(&self.box_shape, pose, 0.5 * self.box_size.norm())
    }

    fn step_hand(&mut self, h: usize, dt: f64) {
        let pen_before = self.table_penetration(h);
        let hand = &mut self.hands[h];
        let (q_prev, base_prev) = (hand.q, hand.base);
        let (q_des, base_des) = match hand.mode {
            CommandMode::Hold => (hand.q, hand.base),
            CommandMode::Position => (hand.q_cmd, hand.base_cmd),
        };
        lag_joints_toward(&hand.model, &mut hand.q, &q_des, self.joint_tau, dt);
        hand.base = lag_pose_toward(&hand.base, &base_des, self.base_tau, self.base_speed, self.base_ang_speed, dt).0;
        hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
        hand.shapes.update(&hand.model, &hand.frames);
        let mut pen = self.table_penetration(h);
        if pen > TABLE_TOLERANCE && pen > pen_before {
            // The table and the obstacles are rigid: a step that presses a link deeper than the
            // tolerance is undone, the joints' first (fingers closing onto an obstacle), then the
            // base's. A step that leaves an obstacle a link is in is not undone.
            let hand = &mut self.hands[h];
            hand.q = q_prev;
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
            pen = self.table_penetration(h);
        }
        // The box this hand carries is rigid against the table and the obstacles too: a base step
        // that would press it deeper into one is undone.
        let carried = match self.held {
            Some((holder, rel)) if holder == h => {
                let pen_after = self.box_penetration(&(self.hands[h].base * rel));
                pen_after > TABLE_TOLERANCE && pen_after > self.box_penetration(&self.box_pose)
            }
            _ => false,
        };
        let hand = &mut self.hands[h];
        if (pen > TABLE_TOLERANCE && pen > pen_before) || carried {
            hand.base = base_prev;
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
        for ((v, q), p) in hand.qd.iter_mut().zip(&hand.q).zip(&q_prev) {
            *v = (q - p) / dt;
        }
        hand.base_lin = (hand.base.translation.vector - base_prev.translation.vector) / dt;
        hand.base_ang = (hand.base.rotation * base_prev.rotation.inverse()).scaled_axis() / dt;
    }

    /// Contacts of hand `h` with the box and the table; contact torques and contact bits.
    fn contacts(&mut self, h: usize) {
        let bp = to_pose(&self.box_pose);
        let tp = to_pose(&self.table_pose);
        let top = self.top_of_table();
        let stiffness = self.stiffness;
        let jac = &mut self.jac_scratch;
        let to_box = self.box_pose.inverse();
        let opening = self.opening_area;
        let opening_force = &mut self.opening_force;
        let hand = &mut self.hands[h];
        hand.torque = [0.0; NQ];
        hand.tip_force = [Vector3::zeros(); FINGERS];
        hand.contact_groups = 0;
        for k in 0..hand.shapes.links.len() {
            let (pose, shape) = (&hand.shapes.parry_poses[k], &hand.shapes.cuboids[k]);
            let box_c = cuboid_contact(pose, shape, &bp, &self.box_shape, CONTACT_MARGIN);
            // Only links near the table's top need the table query; the nearest obstacle within
            // reach counts like the table.
            let mut table_c = if hand.shapes.poses[k].translation.vector.z - top < 0.1 {
                cuboid_contact(pose, shape, &tp, &self.table, CONTACT_MARGIN)
            } else {
                None
            };
            let r = shape.half_extents.length();
            for (o_shape, o_pose, radius) in &self.obstacles {
                if (hand.shapes.poses[k].translation.vector - o_pose.translation.vector).norm() > r + radius + CONTACT_MARGIN {
                    continue;
                }
                if let Some(c) = cuboid_contact(pose, shape, &to_pose(o_pose), o_shape, CONTACT_MARGIN)
                    && table_c.is_none_or(|t| c.dist < t.dist)
                {
                    table_c = Some(c);
                }
            }
            let link = hand.shapes.links[k];
            let group = hand.shapes.groups[k];
            hand.box_contacts[k] = None;
            for (is_box, c) in [(true, box_c), (false, table_c)] {
                let Some(c) = c else { continue };
                let n = from_vector(c.normal1);
                let p = from_point(c.point1);
                let depth = (-c.dist).max(0.0);
                if depth > 0.0 {
                    if is_box {
                        let on_box = to_box * from_point(c.point2);
                        if opening.contains(&[on_box.x, on_box.y, on_box.z], 3e-3) {
                            *opening_force += stiffness * depth;
                        }
                    }
                    // Force on the link: pushed back along -n.
                    let f = -n * (stiffness * depth);
                    if let Some(finger) = hand.sensor_of[k] {
                        hand.tip_force[finger] += f;
                    }
                    hand.model.point_jacobian(&hand.frames, link, &p, jac);
                    for i in 0..NQ {
                        hand.torque[i] += jac.fixed_view::<3, 1>(0, 6 + i).dot(&f);
                    }
                }
                if is_box {
                    hand.box_contacts[k] = Some(LinkContact { dist: c.dist, normal: n });
                }
                hand.contact_groups |= 1 << group.index();
            }
        }
    }

    /// Contacts between the two hands' links (reported only).
    fn hand_hand_contacts(&mut self) {
        let (r, l) = self.hands.split_at_mut(1);
        let (a, b) = (&mut r[0], &mut l[0]);
        if (a.base.translation.vector - b.base.translation.vector).norm() > 0.8 {
            return;
        }
        for i in 0..a.shapes.links.len() {
            let ri = a.shapes.cuboids[i].half_extents.length();
            for j in 0..b.shapes.links.len() {
                let rj = b.shapes.cuboids[j].half_extents.length();
                let d = (a.shapes.poses[i].translation.vector - b.shapes.poses[j].translation.vector).norm();
                if d > ri + rj + CONTACT_MARGIN {
                    continue;
                }
                if cuboid_contact(
                    &a.shapes.parry_poses[i],
                    &a.shapes.cuboids[i],
                    &b.shapes.parry_poses[j],
                    &b.shapes.cuboids[j],
                    CONTACT_MARGIN,
                )
                .is_some()
                {
                    a.contact_groups |= 1 << a.shapes.groups[i].index();
                    b.contact_groups |= 1 << b.shapes.groups[j].index();
                }
            }
        }
    }

    /// Whether hand `h` holds the box: its thumb and its palm or fingers touch it from opposing
    /// sides.
    fn holds(&self, h: usize) -> bool {
        let hand = &self.hands[h];
        let mut thumb = Vector3::zeros();
        let mut other = Vector3::zeros();
        for (k, c) in hand.box_contacts.iter().enumerate() {
            let Some(c) = c else { continue };
            if c.dist > CONTACT_MARGIN {
                continue;
            }
            match hand.shapes.groups[k] {
                Group::Thumb => thumb += c.normal,
                Group::Fingers | Group::Palm => other += c.normal,
            }
        }
        let (tn, on) = (thumb.norm(), other.norm());
        tn > 0.0 && on > 0.0 && thumb.dot(&other) / (tn * on) < -0.5
    }

    fn step_box(&mut self, dt: f64) {
        let prev = self.box_pose;
        let holding: [bool; HANDS] = [self.holds(0), self.holds(1)];
        self.held = match self.held {
            Some((h, rel)) if holding[h] => Some((h, rel)),
            _ => (0..HANDS).find(|&h| holding[h]).map(|h| (h, self.hands[h].base.inverse() * self.box_pose)),
        };
        if let Some((h, rel)) = self.held {
            self.box_pose = self.hands[h].base * rel;
            let lowest = self.lowest_corner_z();
            self.on_table = lowest <= self.top_of_table() + CONTACT_MARGIN;
        } else {
            // Pushed out of penetrating links (horizontally while on the table), unless links
            // press from opposing sides: then it is squeezed and stays (static friction, quasi-
            // static). Shallow contacts do not overcome friction.
            let mut push = Vector3::<f64>::zeros();
            let mut first: Option<Vector3<f64>> = None;
            let mut opposed = false;
            for hand in &self.hands {
                for c in hand.box_contacts.iter().flatten() {
                    if c.dist < -PUSH_DEPTH {
                        let mut d = c.normal * (-c.dist - PUSH_DEPTH);
                        if self.on_table {
                            d.z = 0.0;
                        }
                        match first {
                            None => first = Some(d),
                            Some(f) if f.dot(&d) < 0.0 => opposed = true,
                            Some(_) => {}
                        }
                        for k in 0..3 {
                            if d[k].abs() > push[k].abs() {
                                push[k] = d[k];
                            }
                        }
                    }
                }
            }
            if opposed {
                push = Vector3::zeros();
            }
            self.box_pose.translation.vector += push;
            // Set down on the table when released above it, on a face.
            self.settle_flat();
            let lowest = self.lowest_corner_z();
            let top = self.top_of_table();
            self.box_pose.translation.vector.z += top - lowest;
            self.on_table = true;
        }
        self.box_lin = (self.box_pose.translation.vector - prev.translation.vector) / dt;
        self.box_ang = (self.box_pose.rotation * prev.rotation.inverse()).scaled_axis() / dt;
    }

    fn lowest_corner_z(&self) -> f64 {
        lowest_z(&self.box_pose, &(self.box_size * 0.5))
    }

    /// Torque limit: a joint whose contact torque exceeds its limit returns to where it was.
    fn enforce_torque_limits(&mut self, h: usize, q_before: &[f64; NQ]) {
        let hand = &mut self.hands[h];
        let mut changed = false;
        for &i in hand.model.actuated() {
            let limit = if hand.max_torque_nm > 0.0 { hand.max_torque_nm } else { hand.model.joints()[i].max_effort_nm };
            let tau = hand.model.coupled_torque(&hand.torque, i);
            // Only motion that increases the pressing torque is stopped.
            let moving_into = (hand.q[i] - q_before[i]) * -tau > 0.0;
            if tau.abs() > limit && moving_into {
                hand.q[i] = q_before[i];
                changed = true;
            }
        }
        if changed {
            hand.model.apply_coupling(&mut hand.q);
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
    }

    /// Advances the world by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        self.opening_force = 0.0;
        for h in 0..HANDS {
            let q_before = self.hands[h].q;
            self.step_hand(h, dt);
            self.contacts(h);
            self.enforce_torque_limits(h, &q_before);
        }
        self.hand_hand_contacts();
        self.step_box(dt);
        self.step_opening();
    }

    fn fill(&self, out: &mut StateFrame) {
        for (h, hand) in self.hands.iter().enumerate() {
            let js = &mut out.joints.hands[h];
            js.position_rad = hand.q;
            js.velocity_rad_s = hand.qd;
            // On the wire, what each joint exerts on its link (closing positive): against the
            // contacts' load.
            js.torque_nm = hand.torque.map(|t| -t);
            // What each fingertip sensor measures, in its fingertip frame.
            for (f, out) in Finger::ALL.iter().zip(&mut js.fingertip_force_n) {
                let to_tip = hand.frames.links[hand.model.tip_link(*f)].rotation.inverse();
                *out = (to_tip * hand.tip_force[*f as usize]).into();
            }
            js.contact_groups = hand.contact_groups;
            js.valid = 1;
            out.bases.poses[h] = pose_from_iso(&hand.base);
            out.bases.twists[h] = twist(&hand.base_lin, &hand.base_ang);
            out.bases.kind[h] = BaseKind::Floating as u32;
        }
        let o = &mut out.objects;
        o.box_pose = pose_from_iso(&self.box_pose);
        o.box_twist = twist(&self.box_lin, &self.box_ang);
        o.box_size_m = [self.box_size.x, self.box_size.y, self.box_size.z];
        o.held_by = self.held.map_or(-1, |(h, _)| h as i32);
        o.on_table = self.on_table as u32;
        // The box pose is ground truth and always reported; the opening area only while seen.
        o.camera.box_visible = 1;
        let seen = self.opening_visible();
        o.camera.opening_visible = u32::from(seen);
        o.camera.opening_face = if seen { self.opening_face } else { -1 };
        o.camera.opening_center_box_m = if seen { self.opening_area.center } else { [0.0; 3] };
        o.camera.opening_state = self.opening.wire();
    }
}

impl Backend for Sim {
    type Error = SimError;

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), SimError> {
        let mut clock = self.clock;
        clock.advance_to(now_ns, |dt| self.step(dt))?;
        self.clock = clock;
        self.fill(out);
        self.noise.apply(&mut out.joints);
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), SimError> {
        for (hand, hc) in self.hands.iter_mut().zip(&cmd.hands) {
            hand.mode = match position_target(&hand.model, hc) {
                Some((base, q)) => {
                    (hand.base_cmd, hand.q_cmd) = (base, q);
                    hand.max_torque_nm = hc.max_torque_nm;
                    CommandMode::Position
                }
                None => CommandMode::Hold,
            };
        }
        Ok(())
    }
}

const _: () = assert!(JOINTS_PER_HAND == NQ);

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;
    use preshape_config::{DEFAULT_CONFIG, Setup};
    use preshape_interfaces::{LEFT, RIGHT};
    use preshape_model::wire::iso_from_pose;

    /// Edits of the default scene: a small box in front of the right hand, the hand placed to
    /// grasp it.
    const GRASP_EDITS: [(&str, &str); 3] = [
        ("size_m = [0.06, 0.16, 0.10]", "size_m = [0.08, 0.06, 0.10]"),
        ("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.45, 0.0]"),
        ("position_m = [0.45, -0.45, 0.30]", "position_m = [0.45, -0.165, 0.155]"),
    ];

    fn grasp_scene() -> Setup {
        scene_with(&GRASP_EDITS)
    }

    /// Closes the right hand (at its start pose) on the box: thumb into opposition, then thumb
    /// and fingers closed fully, stopped on the box by the torque limit. Returns the joints.
    fn close_on_box(sim: &mut Sim, setup: &Setup, t: &mut u64) -> StateFrame {
        let base = setup.config.hands.right.base_pose.to_isometry();
        let mut q = [0.0; NQ];
        q[0] = 1.5;
        setup.hands[RIGHT].clamp_to_limits(&mut q);
        run(sim, &command(RIGHT, &q, &base), t, 1500);
        assert_eq!(sim.held_by(), None);
        q[2] = 1.3;
        q[3] = 0.1;
        for f in [6, 10, 14] {
            q[f] = 1.3;
            q[f + 1] = 1.3;
        }
        setup.hands[RIGHT].clamp_to_limits(&mut q);
        run(sim, &command(RIGHT, &q, &base), t, 3000)
    }

    fn command(hand: usize, q: &[f64; NQ], base: &Isometry3<f64>) -> Command {
        let mut c = Command::default();
        for h in 0..HANDS {
            c.hands[h].mode = CommandMode::Hold as u32;
        }
        c.hands[hand].mode = CommandMode::Position as u32;
        c.hands[hand].joint_position_rad = *q;
        c.hands[hand].base_target = pose_from_iso(base);
        c
    }

    fn run(sim: &mut Sim, cmd: &Command, t: &mut u64, ms: u64) -> StateFrame {
        let mut f = StateFrame::default();
        for _ in 0..ms {
            *t += 1_000_000;
            sim.write_command(cmd).expect("command");
            sim.read_state(*t, &mut f).expect("state");
        }
        f
    }

    #[test]
    fn a_closing_hand_holds_the_box_without_crushing_it_and_carries_it() {
        let setup = grasp_scene();
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let base = setup.config.hands.right.base_pose.to_isometry();
        let box0 = sim.box_pose();
        // Close thumb (at its base joint) and fingers fully: the torque limit stops them on the box.
        let f = close_on_box(&mut sim, &setup, &mut t);
        assert_eq!(sim.held_by(), Some(RIGHT), "opposing contacts hold the box");
        assert_eq!(f.objects.held_by, 0);
        let hand = &f.joints.hands[RIGHT];
        assert!(hand.contact_groups & 0b110 == 0b110, "thumb and fingers touch: {:#b}", hand.contact_groups);
        // Not crushed: the fingers stopped short of their closed targets, torques near the limit.
        assert!(hand.position_rad[6] < 1.25, "index flexion {} went through the box", hand.position_rad[6]);
        let max_tau = hand.torque_nm.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(max_tau > 0.5 && max_tau < 12.0, "contact torque {max_tau}");
        // The wire's sign: a joint that presses a finger closed onto the box exerts a positive torque.
        let model = &setup.hands[RIGHT];
        let strongest = *model
            .actuated()
            .iter()
            .max_by(|&&a, &&b| model.coupled_torque(&hand.torque_nm, a).abs().total_cmp(&model.coupled_torque(&hand.torque_nm, b).abs()))
            .expect("a hand has actuated joints");
        let tau = model.coupled_torque(&hand.torque_nm, strongest);
        assert!(tau > 0.0, "{} presses the box with {tau} N m: closing is positive", model.joints()[strongest].name);
        // The fingertip sensors feel the squeeze: the thumb's and at least one other finger's,
        // in opposite directions (world).
        let mut frames = model.new_frames();
        model.forward(&iso_from_pose(&f.bases.poses[RIGHT]).expect("pose"), &hand.position_rad, &mut frames);
        let world = |k: usize| frames.links[model.tip_link(Finger::ALL[k])].rotation * Vector3::from(hand.fingertip_force_n[k]);
        let thumb = world(0);
        assert!(thumb.norm() > 1.0, "the thumb's fingertip feels {:.2} N", thumb.norm());
        let opposed = (1..FINGERS).map(world).filter(|f| f.norm() > 1.0).any(|f| f.dot(&thumb) < 0.0);
        assert!(opposed, "no finger presses against the thumb: {:?}", hand.fingertip_force_n);
        // Lift: the box follows the hand.
        let lifted = Isometry3::translation(0.0, 0.0, 0.08) * base;
        let f = run(&mut sim, &command(RIGHT, &hand.position_rad, &lifted), &mut t, 2000);
        let rise = sim.box_pose().translation.vector.z - box0.translation.vector.z;
        assert!((rise - 0.08).abs() < 0.005, "the box rose {rise} m");
        assert_eq!(f.objects.on_table, 0);
        // Open the hand: the box is released and set down on the table.
        let mut open = hand.position_rad;
        open[2] = 0.0;
        for k in [6, 10, 14] {
            open[k] = 0.0;
        }
        setup.hands[RIGHT].clamp_to_limits(&mut open);
        let f = run(&mut sim, &command(RIGHT, &open, &lifted), &mut t, 2000);
        assert_eq!(sim.held_by(), None);
        assert_eq!(f.objects.on_table, 1);
        assert!((sim.box_pose().translation.vector.z - box0.translation.vector.z).abs() < 1e-9);
        // Let go: the fingertips feel nothing but their sensors' noise.
        let felt = f.joints.hands[RIGHT].fingertip_force_n.iter().map(|v| Vector3::from(*v).norm()).fold(0.0, f64::max);
        assert!(felt < 0.5, "an open hand's fingertip feels {felt:.2} N");
    }

    #[test]
    fn a_carried_box_is_stopped_by_the_table_and_by_an_obstacle() {
        // A block 10 cm beyond the box along +x, taller than the box.
        let block = "[[scene.obstacles]]\nsize_m = [0.06, 0.20, 0.20]\nposition_xy_m = [0.62, 0.0]";
        let mut edits = GRASP_EDITS.to_vec();
        edits.push(("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", block));
        let setup = scene_with(&edits);
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let base = setup.config.hands.right.base_pose.to_isometry();
        let q = close_on_box(&mut sim, &setup, &mut t).joints.hands[RIGHT].position_rad;
        assert_eq!(sim.held_by(), Some(RIGHT));
        let top = setup.config.scene.table.top_center_m[2];
        // Pushed down: the box stays on the table, the hand stops with it.
        let down = Isometry3::translation(0.0, 0.0, -0.10) * base;
        run(&mut sim, &command(RIGHT, &q, &down), &mut t, 2000);
        assert_eq!(sim.held_by(), Some(RIGHT));
        let bottom = sim.lowest_corner_z();
        assert!(bottom > top - TABLE_TOLERANCE - 1e-4, "the carried box went {} mm into the table", (top - bottom) * 1e3);
        // Carried 20 cm along +x at its height: it stops at the block.
        let lifted = Isometry3::translation(0.0, 0.0, 0.02) * base;
        run(&mut sim, &command(RIGHT, &q, &lifted), &mut t, 1000);
        let across = Isometry3::translation(0.20, 0.0, 0.02) * base;
        run(&mut sim, &command(RIGHT, &q, &across), &mut t, 4000);
        assert_eq!(sim.held_by(), Some(RIGHT), "still held");
        let front = sim.box_pose().translation.vector.x + 0.04;
        assert!(front > 0.56 && front < 0.59 + TABLE_TOLERANCE + 1e-4, "the box's front face stopped at {front} m (block at 0.59 m)");
        assert!(sim.box_penetration(&sim.box_pose()) <= TABLE_TOLERANCE + 1e-4);
    }

    /// The camera's body is rigid like an obstacle: a hand driven up through it stops at it,
    /// touching.
    #[test]
    fn a_hand_is_stopped_by_the_cameras_body() {
        // The camera 20 cm above the right hand's start, looking along +y: its body spans z 0.46
        // to 0.54 around the hand's vertical.
        let setup = scene_with(&[(
            "position_m = [1.3, 0.0, 0.45]\nlook_at_m = [0.5, 0.0, 0.2]",
            "position_m = [0.45, -0.40, 0.50]\nlook_at_m = [0.45, 0.5, 0.50]",
        )]);
        let (size, pose) = setup.config.scene.camera.body().expect("a body");
        let bottom = pose.translation.vector.z - 0.5 * size.z;
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let base = setup.config.hands.right.base_pose.to_isometry();
        let open = setup.hands[RIGHT].open();
        let up = Isometry3::translation(0.0, 0.0, 0.30) * base;
        let f = run(&mut sim, &command(RIGHT, &open, &up), &mut t, 4000);
        let reached = sim.hands[RIGHT].base.translation.vector.z;
        assert!(reached < up.translation.vector.z - 0.05, "the hand went through the camera (base at z {reached})");
        assert_ne!(f.joints.hands[RIGHT].contact_groups, 0, "the hand stopped at the camera without touching it");
        assert!(
            sim.table_penetration(RIGHT) <= TABLE_TOLERANCE + 1e-4,
            "a link is {} mm into the camera",
            sim.table_penetration(RIGHT) * 1e3
        );
        assert!(bottom > base.translation.vector.z, "the camera's body is above the hand's start");
    }

    #[test]
    fn a_hand_pushes_a_box_it_does_not_hold_along_the_table() {
        let setup = grasp_scene();
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let box0 = sim.box_pose();
        // Left hand (palm down, fingers -y) swept in +x through where the box stands, fingers low.
        let start = Isometry3::from_parts(Translation3::new(0.30, 0.20, 0.06), setup.config.hands.left.base_pose.to_isometry().rotation);
        let mut q = setup.hands[LEFT].open();
        run(&mut sim, &command(LEFT, &q, &start), &mut t, 3000);
        assert_eq!(sim.box_pose(), box0, "not touched yet");
        q[0] = 0.0;
        let end = Isometry3::translation(0.25, 0.0, 0.0) * start;
        let f = run(&mut sim, &command(LEFT, &q, &end), &mut t, 3000);
        let moved = sim.box_pose().translation.vector - box0.translation.vector;
        assert!(moved.x > 0.05, "box pushed along +x by {moved:?}");
        assert!(moved.z.abs() < 1e-9, "the box stays on the table");
        assert_eq!(f.objects.on_table, 1);
        assert_eq!(sim.held_by(), None);
    }

    #[test]
    fn the_table_stops_a_hand() {
        let setup = grasp_scene();
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let base = setup.config.hands.left.base_pose.to_isometry();
        let down = Isometry3::translation(0.0, 0.0, -0.5) * base;
        let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 4000);
        let z = f.bases.poses[LEFT].position_m[2];
        assert!(z > 0.0 && z < 0.1, "hand base stopped above the table at {z}");
        assert!(f.joints.hands[LEFT].contact_groups != 0, "the hand touches the table");
    }

    #[test]
    fn an_obstacle_stops_a_hand_like_the_table() {
        // A wide block under the left hand's start, 10 cm tall, away from the box.
        let base = grasp_scene().config.hands.left.base_pose.to_isometry();
        let [x, y, _] = base.translation.vector.into();
        let setup = scene_with(&[(
            "# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]",
            &format!("[[scene.obstacles]]\nsize_m = [0.30, 0.30, 0.10]\nposition_xy_m = [{x}, {y}]"),
        )]);
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let down = Isometry3::translation(0.0, 0.0, -0.5) * base;
        let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 4000);
        let z = f.bases.poses[LEFT].position_m[2];
        assert!(z > 0.1, "hand base stopped above the 10 cm block, at {z}");
        assert!(f.joints.hands[LEFT].contact_groups != 0, "the hand touches the block");
    }

    #[test]
    fn a_hand_inside_an_obstacle_may_leave_it_but_not_go_deeper() {
        // A block whose top is 1 cm above the left hand's lowest link: the hand starts inside it.
        let setup = grasp_scene();
        let base = setup.config.hands.left.base_pose.to_isometry();
        let sim = Sim::new(&setup);
        let s = &sim.hands[LEFT].shapes;
        let low = (0..s.links.len()).map(|k| lowest_z(&s.poses[k], &from_vector(s.cuboids[k].half_extents))).fold(f64::INFINITY, f64::min);
        let [x, y, _] = base.translation.vector.into();
        let block = format!("[[scene.obstacles]]\nsize_m = [0.30, 0.30, {:.4}]\nposition_xy_m = [{x}, {y}]", low + 0.01);
        let mut edits = GRASP_EDITS.to_vec();
        edits.push(("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", &block));
        let setup = scene_with(&edits);
        let mut sim = Sim::new(&setup);
        let mut t = 0;
        let inside = sim.table_penetration(LEFT);
        assert!(inside > TABLE_TOLERANCE, "the hand starts {inside} m inside the block");
        // Down: nothing moves deeper.
        let down = Isometry3::translation(0.0, 0.0, -0.05) * base;
        run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 500);
        assert!(sim.table_penetration(LEFT) <= inside + 1e-9, "went deeper: {}", sim.table_penetration(LEFT));
        // Up: the hand leaves the block.
        let up = Isometry3::translation(0.0, 0.0, 0.05) * base;
        let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &up), &mut t, 2000);
        assert!((f.bases.poses[LEFT].position_m[2] - up.translation.vector.z).abs() < 0.005, "the hand rose out of the block");
        assert_eq!(sim.table_penetration(LEFT), 0.0);
    }

    fn scene_with(edits: &[(&str, &str)]) -> Setup {
        let mut text = std::fs::read_to_string(DEFAULT_CONFIG).expect("default config");
        for (a, b) in edits {
            assert!(text.contains(a), "edit {a:?}");
            text = text.replacen(a, b, 1);
        }
        Setup::from_str(&text, std::path::Path::new(DEFAULT_CONFIG)).expect("scene")
    }

    /// The right hand's base pose that puts `finger`'s tip (joints `q`) at `target`, pointing
    /// along `dir`, turned from its start orientation.
    fn place_tip(setup: &Setup, q: &[f64; NQ], finger: Finger, target: &Point3<f64>, dir: &Vector3<f64>) -> Isometry3<f64> {
        let model = &setup.hands[RIGHT];
        let r0 = setup.config.hands.right.base_pose.to_isometry().rotation;
        model.place_fingertip(&mut model.new_frames(), &r0, q, finger, target, dir)
    }

    #[test]
    fn the_camera_sees_the_opening_area_only_when_it_can() {
        let mut f = StateFrame::default();
        // The default scene: the opening face +x looks at the camera in front of the table.
        let setup = scene_with(&[]);
        let mut sim = Sim::new(&setup);
        sim.read_state(1, &mut f).expect("state");
        assert_eq!((f.objects.camera.opening_visible, f.objects.camera.opening_face), (1, 0));
        let a = setup.config.scene.box_.opening_area();
        assert_eq!(f.objects.camera.opening_center_box_m, a.center);
        assert_eq!(f.objects.camera.opening_state, opening_state::INTACT);
        // The opening area on the face turned away from the camera.
        let mut sim = Sim::new(&scene_with(&[("opening_face = \"+x\"", "opening_face = \"-x\"")]));
        sim.read_state(1, &mut f).expect("state");
        assert_eq!((f.objects.camera.opening_visible, f.objects.camera.opening_face), (0, -1));
        // Out of range.
        let mut sim = Sim::new(&scene_with(&[("range_m = 1.5", "range_m = 0.5")]));
        sim.read_state(1, &mut f).expect("state");
        assert_eq!(f.objects.camera.opening_visible, 0);
        // Outside the view cone.
        let mut sim = Sim::new(&scene_with(&[("look_at_m = [0.5, 0.0, 0.2]", "look_at_m = [0.5, 1.0, 0.2]")]));
        sim.read_state(1, &mut f).expect("state");
        assert_eq!(f.objects.camera.opening_visible, 0);
        // A hand in the line of sight.
        let setup = scene_with(&[]);
        let mut sim = Sim::new(&setup);
        let (cam, area) = (Point3::from(setup.config.scene.camera.position_m), setup.config.scene.box_pose() * Point3::from(a.center));
        let mid = Point3::from((cam.coords + area.coords) * 0.5);
        let base = Isometry3::from_parts(Translation3::from(mid.coords), setup.config.hands.right.base_pose.to_isometry().rotation);
        let mut t = 1;
        let f = run(&mut sim, &command(RIGHT, &setup.hands[RIGHT].open(), &base), &mut t, 4000);
        assert_eq!(f.objects.camera.opening_visible, 0, "the right hand's palm blocks the view");
    }

    /// Pressing on the opening area crushes it, pressing elsewhere does not; the thumb then drags
    /// the crushed area's flap open.
    #[test]
    fn the_opening_area_is_crushed_by_force_and_opened_by_the_thumb() {
        // On the top face, so that the hand works on it from above.
        let setup = scene_with(&[("opening_face = \"+x\"", "opening_face = \"+z\"")]);
        let a = setup.config.scene.box_.opening_area();
        let n = Vector3::from(a.normal);
        let world = |p: Vector3<f64>| setup.config.scene.box_pose() * Point3::from(p);
        let model = &setup.hands[RIGHT];
        let open = model.open();
        let mut t = 1;
        // The middle fingertip pressing 6 mm into the face beside the opening area: no crush.
        let mut sim = Sim::new(&setup);
        // Beyond the area along the face, by more than the spread of the fingers.
        let beside = Vector3::from(a.center) + Vector3::new(0.0, a.half[1] + 0.045, 0.0);
        let away = place_tip(&setup, &open, Finger::Middle, &world(beside + n * 0.05), &-n);
        let press = place_tip(&setup, &open, Finger::Middle, &world(beside - n * 0.006), &-n);
        // Over the box first, then down in front of the face.
        let above = |p: &Isometry3<f64>| Isometry3::translation(0.0, 0.0, 0.3) * p;
        run(&mut sim, &command(RIGHT, &open, &above(&away)), &mut t, 4000);
        run(&mut sim, &command(RIGHT, &open, &away), &mut t, 3000);
        assert_eq!(sim.opening(), Opening::Intact, "not touched yet");
        run(&mut sim, &command(RIGHT, &open, &press), &mut t, 1500);
        assert_eq!(sim.opening(), Opening::Intact, "pressed beside the area");
        // The same on the opening area: crushed.
        let mut sim = Sim::new(&setup);
        let centre = Vector3::from(a.center);
        let away = place_tip(&setup, &open, Finger::Middle, &world(centre + n * 0.05), &-n);
        let press = place_tip(&setup, &open, Finger::Middle, &world(centre - n * 0.006), &-n);
        run(&mut sim, &command(RIGHT, &open, &above(&away)), &mut t, 4000);
        run(&mut sim, &command(RIGHT, &open, &away), &mut t, 3000);
        assert_eq!(sim.opening(), Opening::Intact, "not touched yet");
        let f = run(&mut sim, &command(RIGHT, &open, &press), &mut t, 1500);
        assert_eq!(sim.opening(), Opening::Crushed);
        assert_eq!(f.objects.camera.opening_state, opening_state::CRUSHED);
        // Back off; lay the thumb tip along the face under the crushed flap (placed there: how a
        // hand gets there is the planner's business): not open yet. Then turn the hand about the
        // flap's hinge: the tip lifts the flap, open.
        run(&mut sim, &command(RIGHT, &open, &away), &mut t, 1500);
        let flap = a.flap();
        let box_pose = sim.box_pose();
        let (b, hinge) = (box_pose.rotation * Vector3::from(flap.along), box_pose * Point3::from(flap.hinge));
        let n_now = box_pose.rotation * n;
        let under = hinge + b * (flap.width_m - 0.025) + n_now * 0.011;
        let mut frames = model.new_frames();
        let hook = model.align_fingertip(
            &mut frames,
            &setup.config.hands.right.base_pose.to_isometry().rotation,
            &open,
            Finger::Thumb,
            &under,
            &-b,
        );
        {
            let hand = &mut sim.hands[RIGHT];
            (hand.base, hand.base_cmd, hand.q, hand.q_cmd) = (hook, hook, open, open);
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
        run(&mut sim, &command(RIGHT, &open, &hook), &mut t, 5);
        assert_eq!(sim.opening(), Opening::Crushed, "a thumb under the flap alone does not open it");
        let axis = nalgebra::Unit::new_normalize(box_pose.rotation * Vector3::from(flap.axis));
        let mut f = StateFrame::default();
        for k in 1..=40 {
            // The tip on its circle about the hinge, the hand moved with it (not turned).
            let turn = nalgebra::UnitQuaternion::from_axis_angle(&axis, 0.03 * f64::from(k));
            let tip = hinge + turn * (under - hinge);
            f = run(&mut sim, &command(RIGHT, &open, &(Translation3::from(tip - under) * hook)), &mut t, 60);
        }
        assert_eq!(sim.opening(), Opening::Open);
        assert_eq!(f.objects.camera.opening_state, opening_state::OPEN);
    }
}

//! The embedded simulator: kinematic and quasi-static, deterministic, and needing nothing
//! installed.
//!
//! - Joints follow their targets through a first-order lag (time constant
//!   `bridge.sim.joint_time_constant_s`) within each joint's speed limit; hand bases (floating) likewise
//!   within the base speed limits. A hand on an arm (`[hands.<side>.arm]`) has its base where the
//!   arm's joints put it, the joints following the arm's command like the hand's ([`crate::arm`]).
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
use preshape_interfaces::{Command, CommandMode, FINGERS, HANDS, JOINTS_PER_HAND, opening_state};

use crate::sensing::SensorNoise;
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, from_point, from_vector, lowest_z, segment_blocked, to_pose};
use preshape_model::motion::{lag_joints_toward, lag_pose_toward};
use preshape_model::parry::shape::Cuboid;
use preshape_model::wire::{pose_from_iso, twist};
use preshape_model::{Finger, Frames, Group, HandModel, NQ, NX};

use crate::arm::ArmDrive;
use crate::backend::{Backend, StateFrame, StepClock, TimeWentBack, position_target};
use crate::camera::{Camera, Sight};

mod contact;
mod motion;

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
    /// The arm the hand is mounted on (its base then goes where the arm puts it).
    arm: Option<ArmDrive>,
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
    camera: Camera,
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
            let arm = ArmDrive::of(setup, i, c.bridge.sim.joint_time_constant_s);
            let base = arm.as_ref().map_or(base, ArmDrive::hand_base);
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
                arm,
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
            camera: Camera::of(setup),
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
        self.camera.view().in_view(&c, &n) && !self.hides(&c)
    }

    /// Whether a hand stands between the camera and `point`.
    fn hides(&self, point: &Point3<f64>) -> bool {
        segment_blocked(&[&self.hands[0].shapes, &self.hands[1].shapes], &self.camera.view().position, point)
    }

    /// The camera's image of now, when one is due.
    fn look(&mut self, now_ns: u64) {
        if !self.camera.image_due(now_ns) {
            return;
        }
        let seen = self.opening_visible();
        let sight = Sight {
            box_pose: self.box_pose,
            box_size: self.box_size,
            opening_seen: seen,
            opening_face: self.opening_face,
            opening_center_box_m: self.opening_area.center,
            opening_state: self.opening.wire(),
        };
        let (hands, from) = (&self.hands, self.camera.view().position);
        self.camera.take_image(now_ns, &sight, |p| segment_blocked(&[&hands[0].shapes, &hands[1].shapes], &from, p));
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

    /// Fault injection (tests and the fault benchmark): the box is shoved by `by` (world, m), on
    /// the table or in the hand that holds it (it slips in the fingers by as much).
    pub fn shove_box(&mut self, by: &Vector3<f64>) {
        self.box_pose.translation.vector += by;
        if let Some((h, rel)) = &mut self.held {
            *rel = self.hands[*h].base.inverse() * self.box_pose;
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

    fn fill(&mut self, now_ns: u64, out: &mut StateFrame) {
        self.look(now_ns);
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
            crate::arm::report_base(hand.arm.as_ref(), h, out);
        }
        let o = &mut out.objects;
        o.box_pose = pose_from_iso(&self.box_pose);
        o.box_twist = twist(&self.box_lin, &self.box_ang);
        o.box_size_m = [self.box_size.x, self.box_size.y, self.box_size.z];
        o.held_by = self.held.map_or(-1, |(h, _)| h as i32);
        o.on_table = self.on_table as u32;
        // The box's pose and the opening's state are the truth; the camera reports what its
        // latest image showed.
        o.opening_state = self.opening.wire();
        o.camera = self.camera.report(now_ns);
    }
}

impl Backend for Sim {
    type Error = SimError;

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), SimError> {
        let mut clock = self.clock;
        clock.advance_to(now_ns, |dt| self.step(dt))?;
        self.clock = clock;
        self.fill(now_ns, out);
        self.noise.apply(&mut out.joints);
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), SimError> {
        crate::arm::command_each(self.hands.iter_mut().map(|h| h.arm.as_mut()), cmd);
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
mod tests;

//! The MuJoCo backend (`backend = "mujoco"`, cargo feature `mujoco`): the planner's hands, the
//! box and the opening area with real contact physics.
//!
//! The scene is [`crate::mjcf::scene`]: one model, from the configuration and the URDFs. Each
//! cycle the backend runs, per MuJoCo step of `[bridge.mujoco] timestep_s` until the simulation
//! has reached the cycle's time:
//! - each hand's **joint servo**: `kp (q_target - q) + kv (qdot_target - qdot)` on every actuated
//!   joint, clamped to the URDF's effort and to the command's `max_torque_nm` (the coupled distal
//!   joints follow through their equalities, as the SAH's linkage does);
//! - each hand's **arm**: a spring-damper wrench toward the commanded base pose (and twist), its
//!   force and torque bounded by `base_max_force_n` and `base_max_torque_nm`, applied to the hand's
//!   root body (the hands' weight is compensated, as an arm's controller does);
//! - the **opening area**: the flap's lock (an equality) holds until the hands' normal force on the
//!   flap reaches `crush_force_n`; then the flap turns on its hinge, its torn card springing
//!   back toward `scene.box.crushed_flap_rad` (weakly: a thumb under it lifts it further), and is
//!   open beyond `open_angle_rad`.
//!
//! On a hold (or an unknown mode) a hand keeps the joint angles and base pose it had when the hold
//! began. Nothing but contacts and friction holds the box.
//!
//! It reports joint angles and speeds, the servo's torque at each actuated joint (the coupled
//! joints report 0: the SAH measures torque at its three actuated joints per finger), each
//! fingertip sensor's force (the contact forces on the finger's distal link, in its fingertip
//! site's frame), both with `[bridge.sensor_noise]` added ([`crate::sensing`]), the bases'
//! poses and twists, the box's pose and twist, and, as a simulator's truth for tests: the contact
//! groups of each hand's links in contact, which hand holds the box (its thumb and its other
//! links push on the box from opposing sides), whether the box touches the table, and what the
//! camera sees (the opening area inside the view cone, facing the camera, and the first geom a ray
//! from the camera to its centre meets is the flap or the box: `mj_ray`).

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_data::MjData;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{BaseKind, Command, FINGERS, HANDS};
use preshape_model::wire::{pose_from_iso, twist};
use preshape_model::{Finger, Group, HandModel, LinkJoint, NQ};

/// The references move at this fraction of the speed limits (the servo's tracking stays within
/// them).
const REFERENCE_SPEED: f64 = 0.8;

use crate::backend::{Backend, StateFrame, position_target};
use crate::camera::{Camera, Sight};
use crate::mjcf::{self, names};
use crate::sensing::SensorNoise;
use crate::sim::Opening;

/// What the MuJoCo backend can fail with.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    #[error("MuJoCo rejected the generated scene: {0}")]
    Model(String),
    #[error("the generated scene has no {kind} named {name:?}")]
    Missing { kind: &'static str, name: String },
    #[error("time went backwards: {now_ns} ns after {last_ns} ns")]
    TimeWentBack { now_ns: u64, last_ns: u64 },
    #[error("the simulation diverged at t = {time_s:.3} s ({what})")]
    Diverged { time_s: f64, what: &'static str },
}

/// Who a geom belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Owner {
    Static,
    Table,
    Box,
    Flap,
    Hand(usize, Group),
}

/// One hand in the MuJoCo model.
#[derive(Debug)]
struct MjHand {
    model: HandModel,
    /// Its root body, free joint, and per wire joint its qpos, dof and motor.
    slots: HandSlots,
    /// What the hand is driven toward: joint angles and speeds, base pose and twist (world), the
    /// torque limit (0: the URDF's efforts).
    q_target: [f64; NQ],
    qd_target: [f64; NQ],
    base_target: Isometry3<f64>,
    base_twist: [f64; 6],
    max_torque_nm: f64,
    /// The servo's and the arm's references: moving toward the targets at 80% of the speed
    /// limits (what the SAH's controller and an arm's trajectory generator do), with their speeds.
    q_ref: [f64; NQ],
    qd_ref: [f64; NQ],
    base_ref: Isometry3<f64>,
    base_ref_twist: [f64; 6],
    /// The root body's centre of mass in its frame.
    com_local: Vector3<f64>,
    /// The configured start pose of the base.
    start_base: Isometry3<f64>,
    holding: bool,
    /// Last step's servo torques (wire order) and the groups in contact.
    torque: [f64; NQ],
    contact_groups: u32,
    /// The site of each fingertip frame, and the contact force on each fingertip (world), N.
    tip_site: [usize; FINGERS],
    tip_force: [Vector3<f64>; FINGERS],
}

/// The MuJoCo world.
pub struct Mujoco {
    data: MjData<Box<MjModel>>,
    settings: preshape_config::Mujoco,
    hands: [MjHand; HANDS],
    owners: Vec<Owner>,
    /// Per geom: the hand and finger whose fingertip sensor it carries (its distal link).
    sensor_of: Vec<Option<(usize, usize)>>,
    box_body: usize,
    box_qpos: usize,
    box_dof: usize,
    box_size: [f64; 3],
    flap_qpos: usize,
    flap_lock: usize,
    opening: Opening,
    /// The opening area in the box frame: centre, outward normal; the configured face's index.
    opening_center: Point3<f64>,
    opening_normal: Vector3<f64>,
    opening_area: preshape_config::OpeningArea,
    opening_face: i32,
    camera: Camera,
    /// `[limits]` base speed and angular speed.
    speed_limits: (f64, f64),
    /// The wire time of the first `read_state`, and of the last.
    t0_ns: Option<u64>,
    last_ns: u64,
    held_by: i32,
    on_table: bool,
    noise: SensorNoise,
}

impl std::fmt::Debug for Mujoco {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mujoco").field("time_s", &self.data.time()).field("opening", &self.opening).finish_non_exhaustive()
    }
}

fn id(model: &MjModel, kind: MjtObjBase, what: &'static str, name: &str) -> Result<usize, MujocoError> {
    model.name_to_id(kind, name).ok_or_else(|| MujocoError::Missing { kind: what, name: name.to_owned() })
}

/// Where a hand lives in the compiled scene: its root body and free joint, and per wire joint its
/// qpos, its dof and (actuated joints) its motor.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HandSlots {
    pub root_body: usize,
    pub base_qpos: usize,
    pub base_dof: usize,
    pub qpos: [usize; NQ],
    pub dof: [usize; NQ],
    pub motor: [Option<usize>; NQ],
}

impl HandSlots {
    /// Looks `model`'s links and joints up by name in the scene generated for it.
    pub(crate) fn find(m: &MjModel, model: &HandModel) -> Result<Self, MujocoError> {
        let jnt = |name: &str| id(m, MjtObjBase::mjOBJ_JOINT, "joint", name);
        let (qposadr, dofadr) = (m.jnt_qposadr(), m.jnt_dofadr());
        let links = model.links();
        let root = links.iter().position(|l| matches!(l.joint, LinkJoint::Root)).unwrap_or(0);
        let free = jnt(&links[root].name)?;
        let (mut qpos, mut dof, mut motor) = ([0; NQ], [0; NQ], [None; NQ]);
        for (w, j) in model.joints().iter().enumerate() {
            let k = jnt(&j.name)?;
            (qpos[w], dof[w]) = (qposadr[k] as usize, dofadr[k] as usize);
            if j.mimic.is_none() {
                motor[w] = Some(id(m, MjtObjBase::mjOBJ_ACTUATOR, "actuator", &j.name)?);
            }
        }
        Ok(Self {
            root_body: id(m, MjtObjBase::mjOBJ_BODY, "body", &links[root].name)?,
            base_qpos: qposadr[free] as usize,
            base_dof: dofadr[free] as usize,
            qpos,
            dof,
            motor,
        })
    }
}

/// Where the box and its flap live in the compiled scene.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BoxSlots {
    pub box_qpos: usize,
    pub box_dof: usize,
    pub flap_qpos: usize,
    pub flap_lock: usize,
}

impl BoxSlots {
    pub(crate) fn find(m: &MjModel) -> Result<Self, MujocoError> {
        let jnt = |name: &str| id(m, MjtObjBase::mjOBJ_JOINT, "joint", name);
        let (box_joint, flap_joint) = (jnt(names::BOX)?, jnt(names::FLAP_HINGE)?);
        Ok(Self {
            box_qpos: m.jnt_qposadr()[box_joint] as usize,
            box_dof: m.jnt_dofadr()[box_joint] as usize,
            flap_qpos: m.jnt_qposadr()[flap_joint] as usize,
            flap_lock: id(m, MjtObjBase::mjOBJ_EQUALITY, "equality", names::FLAP_LOCK)?,
        })
    }
}

impl MjHand {
    /// Hand `h` of `setup` in the compiled model `m`: its slots, its links' geoms marked as its
    /// own in `owners` (and the fingertip sensors' in `sensor_of`), at its start pose, open.
    fn find(
        m: &MjModel,
        setup: &Setup,
        h: usize,
        owners: &mut [Owner],
        sensor_of: &mut [Option<(usize, usize)>],
    ) -> Result<Self, MujocoError> {
        let model = setup.hands[h].clone();
        let slots = HandSlots::find(m, &model)?;
        let links = model.links();
        for &k in model.collision_links() {
            let g = id(m, MjtObjBase::mjOBJ_GEOM, "geom", &links[k].name)?;
            owners[g] = Owner::Hand(h, links[k].group);
            sensor_of[g] = Finger::ALL.iter().position(|&f| links[model.tip_link(f)].parent == Some(k)).map(|f| (h, f));
        }
        let mut tip_site = [0; FINGERS];
        for (f, site) in Finger::ALL.iter().zip(&mut tip_site) {
            *site = id(m, MjtObjBase::mjOBJ_SITE, "site", &links[model.tip_link(*f)].name)?;
        }
        let base = setup.config.hands.iter()[h].1.base_pose.to_isometry();
        let q = model.open();
        let com = m.body_ipos()[slots.root_body];
        Ok(MjHand {
            com_local: Vector3::new(com[0], com[1], com[2]),
            slots,
            q_target: q,
            qd_target: [0.0; NQ],
            base_target: base,
            q_ref: q,
            qd_ref: [0.0; NQ],
            base_ref: base,
            base_ref_twist: [0.0; 6],
            start_base: base,
            base_twist: [0.0; 6],
            max_torque_nm: 0.0,
            holding: true,
            torque: [0.0; NQ],
            contact_groups: 0,
            tip_site,
            tip_force: [Vector3::zeros(); FINGERS],
            model,
        })
    }
}

impl Mujoco {
    /// Compiles the scene of `setup` (allocates; setup only).
    pub fn new(setup: &Setup) -> Result<Self, MujocoError> {
        let xml = mjcf::scene(setup);
        let model = MjModel::from_xml_string(&xml).map_err(|e| MujocoError::Model(e.to_string()))?;
        let m = &model;
        let mut owners = vec![Owner::Static; m.ffi().ngeom as usize];
        owners[id(m, MjtObjBase::mjOBJ_GEOM, "geom", names::TABLE)?] = Owner::Table;
        let box_geom = id(m, MjtObjBase::mjOBJ_GEOM, "geom", names::BOX)?;
        let flap_geom = id(m, MjtObjBase::mjOBJ_GEOM, "geom", names::FLAP)?;
        owners[box_geom] = Owner::Box;
        owners[flap_geom] = Owner::Flap;
        let mut sensor_of = vec![None; m.ffi().ngeom as usize];
        let hands = [MjHand::find(m, setup, 0, &mut owners, &mut sensor_of)?, MjHand::find(m, setup, 1, &mut owners, &mut sensor_of)?];
        let BoxSlots { box_qpos, box_dof, flap_qpos, flap_lock } = BoxSlots::find(m)?;
        let box_body = id(m, MjtObjBase::mjOBJ_BODY, "body", names::BOX)?;
        let area = setup.config.scene.box_.opening_area();
        let data = MjData::new(Box::new(model));
        let mut me = Self {
            data,
            settings: setup.config.bridge.mujoco,
            hands,
            owners,
            sensor_of,
            box_body,
            box_qpos,
            box_dof,
            box_size: setup.config.scene.box_.size_m,
            flap_qpos,
            flap_lock,
            opening: Opening::Intact,
            opening_center: Point3::from(area.center),
            opening_normal: Vector3::from(area.normal),
            opening_area: area,
            opening_face: setup.config.scene.box_.opening_face.index(),
            camera: Camera::of(setup),
            speed_limits: (setup.config.limits.base_speed_m_s, setup.config.limits.base_angular_speed_rad_s),
            t0_ns: None,
            last_ns: 0,
            held_by: -1,
            on_table: true,
            noise: SensorNoise::new(&setup.config.bridge.sensor_noise),
        };
        me.reset();
        Ok(me)
    }

    /// Back to the configured start: the model's initial state (the box on the table, the flap
    /// locked), the hands at their start poses with open fingers, holding.
    fn reset(&mut self) {
        self.data.reset();
        for hand in &mut self.hands {
            let q = hand.model.open();
            let qpos = self.data.qpos_mut();
            for w in 0..NQ {
                qpos[hand.slots.qpos[w]] = q[w];
            }
            (hand.q_target, hand.qd_target, hand.base_twist, hand.holding) = (q, [0.0; NQ], [0.0; 6], true);
            (hand.q_ref, hand.qd_ref, hand.base_ref_twist) = (q, [0.0; NQ], [0.0; 6]);
            (hand.base_target, hand.base_ref) = (hand.start_base, hand.start_base);
        }
        self.data.eq_active_mut()[self.flap_lock] = true;
        self.opening = Opening::Intact;
        self.data.forward();
    }

    /// The simulation's time, s.
    pub fn time_s(&self) -> f64 {
        self.data.time()
    }

    /// State of the opening area.
    pub fn opening(&self) -> Opening {
        self.opening
    }

    /// The flap's hinge angle, rad (0: closed).
    pub fn flap_angle_rad(&self) -> f64 {
        self.data.qpos()[self.flap_qpos]
    }

    /// The box's pose (centre, world).
    pub fn box_pose(&self) -> Isometry3<f64> {
        pose_at(self.data.qpos(), self.box_qpos)
    }

    /// Pushes on the box's centre of mass with `force` (world, N) from now on, until pushed
    /// otherwise (zero: no push). For tests of the contact physics: nothing on the wire does this.
    pub fn push_box(&mut self, force: Vector3<f64>) {
        self.data.xfrc_applied_mut()[self.box_body] = [force.x, force.y, force.z, 0.0, 0.0, 0.0];
    }

    /// The box's mass with its flap's, kg.
    pub fn box_mass_kg(&self) -> f64 {
        self.settings.box_mass_kg + self.settings.flap_mass_kg
    }

    /// A hand's base pose (world).
    pub fn base_pose(&self, h: usize) -> Isometry3<f64> {
        pose_at(self.data.qpos(), self.hands[h].slots.base_qpos)
    }

    /// One MuJoCo step: the servos and the arms, then the step, then the opening area.
    ///
    /// # Real-time
    /// No allocation.
    fn step(&mut self) -> Result<(), MujocoError> {
        for h in 0..HANDS {
            self.advance_references(h);
            self.servo(h);
            self.arm(h);
        }
        self.data.step();
        let time_s = self.data.time();
        if !self.data.qpos().iter().all(|v| v.is_finite()) {
            return Err(MujocoError::Diverged { time_s, what: "a position is not finite" });
        }
        self.step_opening();
        Ok(())
    }

    /// Hand `h`'s references one step on toward its targets: at most 80% of the speed limits and
    /// the configured accelerations, braking in time to stop at the target.
    fn advance_references(&mut self, h: usize) {
        let s = self.settings;
        let dt = s.timestep_s;
        let (v, w) = self.speed_limits;
        let hand = &mut self.hands[h];
        for &i in hand.model.actuated() {
            let vmax = REFERENCE_SPEED * hand.model.joints()[i].max_speed_rad_s;
            let e = hand.q_target[i] - hand.q_ref[i];
            let wanted = e.signum() * vmax.min((2.0 * s.joint_accel_rad_s2 * e.abs()).sqrt()).min(e.abs() / dt);
            let dv = (wanted - hand.qd_ref[i]).clamp(-s.joint_accel_rad_s2 * dt, s.joint_accel_rad_s2 * dt);
            hand.qd_ref[i] += dv;
            hand.q_ref[i] += hand.qd_ref[i] * dt;
        }
        hand.model.clamp_to_limits(&mut hand.q_ref);
        for (i, j) in hand.model.joints().iter().enumerate() {
            if let Some((m, k, _)) = j.mimic {
                hand.qd_ref[i] = k * hand.qd_ref[m];
            }
        }
        let t = &mut hand.base_ref_twist;
        let e = hand.base_target.translation.vector - hand.base_ref.translation.vector;
        let lin = ramp(Vector3::new(t[0], t[1], t[2]), e, REFERENCE_SPEED * v, s.base_accel_m_s2, dt);
        let er = (hand.base_target.rotation * hand.base_ref.rotation.inverse()).scaled_axis();
        let ang = ramp(Vector3::new(t[3], t[4], t[5]), er, REFERENCE_SPEED * w, s.base_angular_accel_rad_s2, dt);
        *t = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z];
        let p = hand.base_ref.translation.vector + lin * dt;
        hand.base_ref = Isometry3::from_parts(Translation3::from(p), UnitQuaternion::from_scaled_axis(ang * dt) * hand.base_ref.rotation);
    }

    /// Hand `h`'s joint servo: the motors' torques for this step.
    fn servo(&mut self, h: usize) {
        let s = self.settings;
        let hand = &mut self.hands[h];
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let mut ctrl = [0.0; NQ];
        for w in 0..NQ {
            let Some(_) = hand.slots.motor[w] else { continue };
            let j = &hand.model.joints()[w];
            let limit = if hand.max_torque_nm > 0.0 { hand.max_torque_nm.min(j.max_effort_nm) } else { j.max_effort_nm };
            let tau = s.joint_kp_nm_rad * (hand.q_ref[w] - qpos[hand.slots.qpos[w]])
                + s.joint_kv_nm_s_rad * (hand.qd_ref[w] - qvel[hand.slots.dof[w]]);
            ctrl[w] = tau.clamp(-limit, limit);
        }
        hand.torque = ctrl;
        let c = self.data.ctrl_mut();
        for (motor, tau) in hand.slots.motor.iter().zip(ctrl) {
            if let Some(a) = motor {
                c[*a] = tau;
            }
        }
    }

    /// Hand `h`'s arm: a bounded spring-damper wrench on its root toward the base target.
    fn arm(&mut self, h: usize) {
        let s = self.settings;
        let hand = &self.hands[h];
        let pose = pose_at(self.data.qpos(), hand.slots.base_qpos);
        let v = &self.data.qvel()[hand.slots.base_dof..hand.slots.base_dof + 6];
        // A free joint's angular velocity is in the body frame.
        let omega = pose.rotation * Vector3::new(v[3], v[4], v[5]);
        let lin = Vector3::new(v[0], v[1], v[2]);
        let t = &hand.base_ref_twist;
        let omega_ref = Vector3::new(t[3], t[4], t[5]);
        // The spring acts on the centre of mass (where the wrench is applied), so that its force
        // translates and its torque turns the hand without the one disturbing the other.
        let (arm, arm_ref) = (pose.rotation * hand.com_local, hand.base_ref.rotation * hand.com_local);
        let e = (hand.base_ref.translation.vector + arm_ref) - (pose.translation.vector + arm);
        let v_err = (Vector3::new(t[0], t[1], t[2]) + omega_ref.cross(&arm_ref)) - (lin + omega.cross(&arm));
        let force = clamp_norm(e * s.base_kp_n_m + v_err * s.base_kv_n_s_m, s.base_max_force_n);
        let er = (hand.base_ref.rotation * pose.rotation.inverse()).scaled_axis();
        let torque = clamp_norm(er * s.base_kp_nm_rad + (omega_ref - omega) * s.base_kv_nm_s_rad, s.base_max_torque_nm);
        let body = hand.slots.root_body;
        self.data.xfrc_applied_mut()[body] = [force.x, force.y, force.z, torque.x, torque.y, torque.z];
    }

    /// The flap: released once the hands press on it with the crushing force, open beyond the
    /// opening angle.
    fn step_opening(&mut self) {
        match self.opening {
            Opening::Intact => {
                let to_box = self.box_pose().inverse();
                let mut pressed = 0.0;
                for i in 0..self.data.ncon() as usize {
                    let c = &self.data.contact()[i];
                    let (a, b) = (c.geom[0] as usize, c.geom[1] as usize);
                    let (oa, ob) = (self.owners[a], self.owners[b]);
                    let on = |o: Owner| matches!(o, Owner::Flap | Owner::Box);
                    let hand_on_box = (on(oa) && matches!(ob, Owner::Hand(..))) || (on(ob) && matches!(oa, Owner::Hand(..)));
                    // A hand's push on the flap, or on the box within the opening area (the
                    // perforation gives where it is pressed, as in the embedded simulator).
                    let at = to_box * Point3::new(c.pos[0], c.pos[1], c.pos[2]);
                    if hand_on_box && (oa == Owner::Flap || ob == Owner::Flap || self.opening_area.contains(&at.coords.into(), 3e-3)) {
                        pressed += self.data.contact_force(i)[0].abs();
                    }
                }
                if pressed >= self.settings.crush_force_n {
                    self.data.eq_active_mut()[self.flap_lock] = false;
                    self.opening = Opening::Crushed;
                }
            }
            Opening::Crushed if self.flap_angle_rad() >= self.settings.open_angle_rad => self.opening = Opening::Open,
            _ => {}
        }
    }

    /// Contacts after the cycle's last step: each hand's groups in contact, who holds the box,
    /// whether it touches the table.
    fn contacts(&mut self) {
        let mut groups = [0u32; HANDS];
        // Per hand: the summed unit normals (into the box) of its thumb's and its other links'
        // contacts with the box or the flap.
        let mut push = [[Vector3::zeros(); 2]; HANDS];
        let mut on_table = false;
        for hand in &mut self.hands {
            hand.tip_force = [Vector3::zeros(); FINGERS];
        }
        for i in 0..self.data.ncon() as usize {
            let c = &self.data.contact()[i];
            let (a, b) = (self.owners[c.geom[0] as usize], self.owners[c.geom[1] as usize]);
            let n = Vector3::new(c.frame[0], c.frame[1], c.frame[2]);
            let f6 = self.data.contact_force(i);
            let force = f6[0];
            // The force geom 1 exerts on geom 2 (the normal points from 1 to 2), world.
            let on_second = n * f6[0]
                + Vector3::new(c.frame[3], c.frame[4], c.frame[5]) * f6[1]
                + Vector3::new(c.frame[6], c.frame[7], c.frame[8]) * f6[2];
            for (geom, sign) in [(c.geom[0] as usize, -1.0), (c.geom[1] as usize, 1.0)] {
                if let Some((h, f)) = self.sensor_of[geom] {
                    self.hands[h].tip_force[f] += on_second * sign;
                }
            }
            for (me, other, sign) in [(a, b, 1.0), (b, a, -1.0)] {
                match (me, other) {
                    (Owner::Hand(h, g), other) => {
                        groups[h] |= 1 << g.index();
                        if matches!(other, Owner::Box | Owner::Flap) && force > 1e-3 {
                            push[h][usize::from(g != Group::Thumb)] += n * sign;
                        }
                    }
                    (Owner::Box, Owner::Table) => on_table = true,
                    _ => {}
                }
            }
        }
        self.held_by = -1;
        for h in 0..HANDS {
            self.hands[h].contact_groups = groups[h];
            let [thumb, other] = push[h];
            if self.held_by < 0
                && let (Some(t), Some(o)) = (thumb.try_normalize(1e-9), other.try_normalize(1e-9))
                && t.dot(&o) < -0.3
            {
                self.held_by = h as i32;
            }
        }
        self.on_table = on_table;
    }

    /// Whether the camera sees the opening area: in view, and the first thing a ray from the
    /// camera to its centre meets is the flap or the box.
    fn opening_seen(&mut self) -> bool {
        let pose = self.box_pose();
        let center = pose * (self.opening_center + self.opening_normal * mjcf::FLAP_THICKNESS_M);
        let normal = pose.rotation * self.opening_normal;
        if !self.camera.view().in_view(&center, &normal) {
            return false;
        }
        let from = self.camera.view().position;
        let dir = center - from;
        let (hit, _) = self.data.ray(&[from.x, from.y, from.z], &[dir.x, dir.y, dir.z], None, true, None, None);
        hit.is_some_and(|g| matches!(self.owners[g], Owner::Flap | Owner::Box))
    }

    /// The camera's image of now, when one is due: the box hidden where a ray from the camera
    /// to a point of its surface first meets something else (a hand).
    fn look(&mut self, now_ns: u64) {
        if !self.camera.image_due(now_ns) {
            return;
        }
        let seen = self.opening_seen();
        let sight = Sight {
            box_pose: self.box_pose(),
            box_size: Vector3::from(self.box_size),
            opening_seen: seen,
            opening_face: self.opening_face,
            opening_center_box_m: self.opening_center.coords.into(),
            opening_state: self.opening.wire(),
        };
        let (data, owners, from) = (&mut self.data, &self.owners, self.camera.view().position);
        self.camera.take_image(now_ns, &sight, |p| {
            let dir = p - from;
            let (hit, _) = data.ray(&[from.x, from.y, from.z], &[dir.x, dir.y, dir.z], None, true, None, None);
            hit.is_some_and(|g| !matches!(owners[g], Owner::Flap | Owner::Box))
        });
    }

    fn fill(&mut self, now_ns: u64, out: &mut StateFrame) {
        self.contacts();
        self.look(now_ns);
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        for (h, hand) in self.hands.iter().enumerate() {
            let js = &mut out.joints.hands[h];
            for w in 0..NQ {
                js.position_rad[w] = qpos[hand.slots.qpos[w]];
                js.velocity_rad_s[w] = qvel[hand.slots.dof[w]];
            }
            // The SAH measures its actuated joints; the coupled ones follow (as its API reports).
            hand.model.apply_coupling(&mut js.position_rad);
            for (i, j) in hand.model.joints().iter().enumerate() {
                if let Some((m, k, _)) = j.mimic {
                    js.velocity_rad_s[i] = k * js.velocity_rad_s[m];
                }
            }
            js.torque_nm = hand.torque;
            let sites = self.data.site_xmat();
            for ((site, f), out) in hand.tip_site.iter().zip(&hand.tip_force).zip(&mut js.fingertip_force_n) {
                // Row-major: world = R local.
                let r = nalgebra::Matrix3::from_row_slice(&sites[*site]);
                *out = (r.transpose() * f).into();
            }
            js.contact_groups = hand.contact_groups;
            js.valid = 1;
            let pose = pose_at(qpos, hand.slots.base_qpos);
            let v = &qvel[hand.slots.base_dof..hand.slots.base_dof + 6];
            let omega = pose.rotation * Vector3::new(v[3], v[4], v[5]);
            out.bases.poses[h] = pose_from_iso(&pose);
            out.bases.twists[h] = twist(&Vector3::new(v[0], v[1], v[2]), &omega);
            out.bases.kind[h] = BaseKind::Floating as u32;
        }
        let o = &mut out.objects;
        let pose = pose_at(qpos, self.box_qpos);
        let v = &qvel[self.box_dof..self.box_dof + 6];
        o.box_pose = pose_from_iso(&pose);
        o.box_twist = twist(&Vector3::new(v[0], v[1], v[2]), &(pose.rotation * Vector3::new(v[3], v[4], v[5])));
        o.box_size_m = self.box_size;
        o.held_by = self.held_by;
        o.on_table = u32::from(self.on_table);
        o.opening_state = self.opening.wire();
        o.camera = self.camera.report(now_ns);
    }
}

/// The pose a free joint's qpos (position, then quaternion w x y z) at `adr` holds.
fn pose_at(qpos: &[f64], adr: usize) -> Isometry3<f64> {
    let p = &qpos[adr..adr + 7];
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6])))
}

/// The next velocity of a reference `error` away from its target, now at `velocity`: toward the
/// target at most at `max_speed`, slow enough to stop there at `accel`, changed by at most
/// `accel dt`.
fn ramp(velocity: Vector3<f64>, error: Vector3<f64>, max_speed: f64, accel: f64, dt: f64) -> Vector3<f64> {
    let d = error.norm();
    let wanted = if d > 1e-12 { error * (max_speed.min((2.0 * accel * d).sqrt()).min(d / dt) / d) } else { Vector3::zeros() };
    velocity + clamp_norm(wanted - velocity, accel * dt)
}

fn clamp_norm(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max { v * (max / n) } else { v }
}

impl Backend for Mujoco {
    type Error = MujocoError;

    fn start(&mut self) -> Result<(), MujocoError> {
        // A restart reports where the world was stopped; the clock starts anew.
        self.t0_ns = None;
        Ok(())
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), MujocoError> {
        let t0 = match self.t0_ns {
            Some(t0) => {
                if now_ns < self.last_ns {
                    return Err(MujocoError::TimeWentBack { now_ns, last_ns: self.last_ns });
                }
                t0
            }
            None => {
                // The simulation's clock continues from where it is (after a restart too).
                let t0 = now_ns.saturating_sub((self.data.time() * 1e9) as u64);
                self.t0_ns = Some(t0);
                t0
            }
        };
        self.last_ns = now_ns;
        let target_s = (now_ns - t0) as f64 * 1e-9;
        let dt = self.settings.timestep_s;
        while self.data.time() + 0.5 * dt < target_s {
            self.step()?;
        }
        self.fill(now_ns, out);
        self.noise.apply(&mut out.joints);
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), MujocoError> {
        for (h, hc) in cmd.hands.iter().enumerate() {
            let target = position_target(&self.hands[h].model, hc);
            let hand = &mut self.hands[h];
            match target {
                Some((base, q)) => {
                    (hand.base_target, hand.q_target, hand.holding) = (base, q, false);
                    hand.qd_target = hc.joint_velocity_rad_s;
                    hand.base_twist = [
                        hc.base_twist.linear_m_s[0],
                        hc.base_twist.linear_m_s[1],
                        hc.base_twist.linear_m_s[2],
                        hc.base_twist.angular_rad_s[0],
                        hc.base_twist.angular_rad_s[1],
                        hc.base_twist.angular_rad_s[2],
                    ];
                    hand.max_torque_nm = hc.max_torque_nm;
                }
                None if !hand.holding => {
                    // Hold where the hand is now.
                    let qpos = self.data.qpos();
                    for w in 0..NQ {
                        hand.q_target[w] = qpos[hand.slots.qpos[w]];
                    }
                    hand.base_target = pose_at(qpos, hand.slots.base_qpos);
                    (hand.qd_target, hand.base_twist, hand.holding) = ([0.0; NQ], [0.0; 6], true);
                    (hand.q_ref, hand.base_ref) = (hand.q_target, hand.base_target);
                    (hand.qd_ref, hand.base_ref_twist) = ([0.0; NQ], [0.0; 6]);
                }
                None => {}
            }
        }
        Ok(())
    }
}

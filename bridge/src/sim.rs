//! The embedded simulator: kinematic and quasi-static, deterministic, and needing nothing
//! installed.
//!
//! - Joints follow their targets through a first-order lag (time constant
//!   `sim.joint_time_constant_s`) within each joint's speed limit; hand bases (floating) likewise
//!   within the base speed limits.
//! - The table and the box are parry cuboids; every link's collision box is checked against both,
//!   and the two hands' links against each other.
//! - The table is rigid: a hand step that would push a link deeper into it is undone.
//! - A joint whose contact torque exceeds its limit (the command's `max_torque_nm`, else the URDF
//!   effort) stops closing, so a hand squeezes a box without crushing it.
//! - The box is held by a hand whose thumb group and palm or finger group touch it from opposing
//!   sides: it then moves rigidly with that hand's base. A box not held is pushed out of any link
//!   that penetrates it (sliding on the table) and, when released above the table, set down on it.
//!
//! # Real-time
//! After [`Sim::new`], [`Backend::read_state`] and [`Backend::write_command`] do not allocate.
//! Cost per step: forward kinematics of both hands, 2 x 18 x 2 box-box contact queries, and the
//! cross-hand pairs whose bounding spheres overlap.

use nalgebra::{Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{BaseKind, Command, CommandMode, HANDS, JOINTS_PER_HAND};
use preshape_model::geometry::{HandShapes, cuboid, from_point, from_vector, to_pose};
use preshape_model::parry::query;
use preshape_model::parry::shape::Cuboid;
use preshape_model::wire::{iso_from_pose, pose_from_iso, twist};
use preshape_model::{Frames, Group, HandModel, NQ, NX};

use crate::backend::{Backend, StateFrame};

/// The simulator never fails after construction; this type exists for the trait.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("simulator time went backwards: {now_ns} ns after {last_ns} ns")]
    TimeWentBack { now_ns: u64, last_ns: u64 },
}

/// Contacts closer than this count (m).
const CONTACT_MARGIN: f64 = 1e-3;
/// A table penetration deeper than this (m) undoes the hand's step.
const TABLE_TOLERANCE: f64 = 2e-3;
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
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct Sim {
    hands: [SimHand; HANDS],
    table: Cuboid,
    table_pose: Isometry3<f64>,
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
    last_ns: Option<u64>,
    jac_scratch: SMatrix<f64, 3, NX>,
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
                model,
            }
        };
        let t = &c.scene.table;
        let table_size = Vector3::from(t.size_m);
        let table_pose = Isometry3::translation(t.top_center_m[0], t.top_center_m[1], t.top_center_m[2] - 0.5 * t.size_m[2]);
        let box_size = Vector3::from(c.scene.box_.size_m);
        Self {
            hands: [hand(0, c.hands.right.base_pose.to_isometry()), hand(1, c.hands.left.base_pose.to_isometry())],
            table: cuboid(&table_size),
            table_pose,
            box_shape: cuboid(&box_size),
            box_size,
            box_pose: c.scene.box_pose(),
            box_lin: Vector3::zeros(),
            box_ang: Vector3::zeros(),
            held: None,
            on_table: true,
            joint_tau: c.sim.joint_time_constant_s,
            base_tau: c.sim.base_time_constant_s,
            stiffness: c.sim.contact_stiffness_n_m,
            base_speed: c.limits.base_speed_m_s,
            base_ang_speed: c.limits.base_angular_speed_rad_s,
            last_ns: None,
            jac_scratch: SMatrix::zeros(),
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

    fn top_of_table(&self) -> f64 {
        self.table_pose.translation.vector.z + self.table.half_extents.z
    }

    /// Deepest penetration of any link of hand `h` into the table (0 when none).
    fn table_penetration(&self, h: usize) -> f64 {
        let s = &self.hands[h].shapes;
        let tp = to_pose(&self.table_pose);
        let mut worst = 0.0f64;
        for k in 0..s.links.len() {
            if let Ok(Some(c)) = query::contact(&s.parry_poses[k], &s.cuboids[k], &tp, &self.table, 0.0) {
                worst = worst.max(-c.dist);
            }
        }
        worst
    }

    fn step_hand(&mut self, h: usize, dt: f64) {
        let hand = &mut self.hands[h];
        let (q_prev, base_prev) = (hand.q, hand.base);
        let (q_des, base_des) = match hand.mode {
            CommandMode::Hold => (hand.q, hand.base),
            CommandMode::Position => (hand.q_cmd, hand.base_cmd),
        };
        for &i in hand.model.actuated() {
            let j = &hand.model.joints()[i];
            let v = ((q_des[i] - hand.q[i]) / self.joint_tau).clamp(-j.max_speed_rad_s, j.max_speed_rad_s);
            hand.q[i] = (hand.q[i] + v * dt).clamp(j.lower_rad, j.upper_rad);
        }
        hand.model.apply_coupling(&mut hand.q);
        let e = base_des.translation.vector - hand.base.translation.vector;
        let mut v = e / self.base_tau;
        if v.norm() > self.base_speed {
            v *= self.base_speed / v.norm();
        }
        let rv = (base_des.rotation * hand.base.rotation.inverse()).scaled_axis();
        let mut w = rv / self.base_tau;
        if w.norm() > self.base_ang_speed {
            w *= self.base_ang_speed / w.norm();
        }
        hand.base = Isometry3::from_parts(
            Translation3::from(hand.base.translation.vector + v * dt),
            UnitQuaternion::from_scaled_axis(w * dt) * hand.base.rotation,
        );
        hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
        hand.shapes.update(&hand.model, &hand.frames);
        let pen = self.table_penetration(h);
        let hand = &mut self.hands[h];
        if pen > TABLE_TOLERANCE {
            // The table is rigid: undo the step.
            hand.q = q_prev;
            hand.base = base_prev;
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
        for i in 0..NQ {
            hand.qd[i] = (hand.q[i] - q_prev[i]) / dt;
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
        let hand = &mut self.hands[h];
        hand.torque = [0.0; NQ];
        hand.contact_groups = 0;
        for k in 0..hand.shapes.links.len() {
            let (pose, shape) = (&hand.shapes.parry_poses[k], &hand.shapes.cuboids[k]);
            let box_c = query::contact(pose, shape, &bp, &self.box_shape, CONTACT_MARGIN).ok().flatten();
            // Only links near the table's top need the table query.
            let table_c = if hand.shapes.poses[k].translation.vector.z - top < 0.1 {
                query::contact(pose, shape, &tp, &self.table, CONTACT_MARGIN).ok().flatten()
            } else {
                None
            };
            let link = hand.shapes.links[k];
            let group = hand.shapes.groups[k];
            hand.box_contacts[k] = None;
            for (is_box, c) in [(true, box_c), (false, table_c)] {
                let Some(c) = c else { continue };
                let n = from_vector(c.normal1);
                let p = from_point(c.point1);
                let depth = (-c.dist).max(0.0);
                if depth > 0.0 {
                    // Force on the link: pushed back along -n.
                    let f = -n * (stiffness * depth);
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
                if let Ok(Some(_)) = query::contact(&a.shapes.parry_poses[i], &a.shapes.cuboids[i], &b.shapes.parry_poses[j], &b.shapes.cuboids[j], CONTACT_MARGIN) {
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
            // Pushed out of penetrating links (horizontally while on the table).
            let mut push = Vector3::<f64>::zeros();
            for hand in &self.hands {
                for c in hand.box_contacts.iter().flatten() {
                    if c.dist < 0.0 {
                        let mut d = c.normal * (-c.dist);
                        if self.on_table {
                            d.z = 0.0;
                        }
                        for k in 0..3 {
                            if d[k].abs() > push[k].abs() {
                                push[k] = d[k];
                            }
                        }
                    }
                }
            }
            self.box_pose.translation.vector += push;
            // Set down on the table when released above it.
            let lowest = self.lowest_corner_z();
            let top = self.top_of_table();
            self.box_pose.translation.vector.z += top - lowest;
            self.on_table = true;
        }
        self.box_lin = (self.box_pose.translation.vector - prev.translation.vector) / dt;
        self.box_ang = (self.box_pose.rotation * prev.rotation.inverse()).scaled_axis() / dt;
    }

    fn lowest_corner_z(&self) -> f64 {
        let h = self.box_size * 0.5;
        let r = self.box_pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        // z of the lowest corner: centre z minus the extent of the box along world z.
        self.box_pose.translation.vector.z - (m[(2, 0)].abs() * h.x + m[(2, 1)].abs() * h.y + m[(2, 2)].abs() * h.z)
    }

    /// Torque limit: a joint whose contact torque exceeds its limit returns to where it was.
    fn enforce_torque_limits(&mut self, h: usize, q_before: &[f64; NQ]) {
        let hand = &mut self.hands[h];
        let mut changed = false;
        for &i in hand.model.actuated() {
            let limit = if hand.max_torque_nm > 0.0 { hand.max_torque_nm } else { hand.model.joints()[i].max_effort_nm };
            // Sum over the joint and those coupled to it.
            let mut tau = hand.torque[i];
            for (k, j) in hand.model.joints().iter().enumerate() {
                if let Some((m, mult, _)) = j.mimic
                    && m == i
                {
                    tau += mult * hand.torque[k];
                }
            }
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
        for h in 0..HANDS {
            let q_before = self.hands[h].q;
            self.step_hand(h, dt);
            self.contacts(h);
            self.enforce_torque_limits(h, &q_before);
        }
        self.hand_hand_contacts();
        self.step_box(dt);
    }

    fn fill(&self, out: &mut StateFrame) {
        for (h, hand) in self.hands.iter().enumerate() {
            let js = &mut out.joints.hands[h];
            js.position_rad = hand.q;
            js.velocity_rad_s = hand.qd;
            js.torque_nm = hand.torque;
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
        // No camera model yet: the box pose is ground truth and always "seen"; the opening area
        // is never reported.
        o.camera.box_visible = 1;
        o.camera.opening_visible = 0;
        o.camera.opening_face = -1;
    }
}

impl Backend for Sim {
    type Error = SimError;

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), SimError> {
        if let Some(last) = self.last_ns {
            if now_ns < last {
                return Err(SimError::TimeWentBack { now_ns, last_ns: last });
            }
            let mut remaining = (now_ns - last) as f64 * 1e-9;
            while remaining > 1e-12 {
                let dt = remaining.min(MAX_STEP_S);
                self.step(dt);
                remaining -= dt;
            }
        }
        self.last_ns = Some(now_ns);
        self.fill(out);
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), SimError> {
        for (hand, hc) in self.hands.iter_mut().zip(&cmd.hands) {
            hand.mode = CommandMode::from_wire(hc.mode).unwrap_or(CommandMode::Hold);
            if hand.mode == CommandMode::Position {
                match iso_from_pose(&hc.base_target) {
                    Some(b) => {
                        hand.base_cmd = b;
                        hand.q_cmd = hc.joint_position_rad;
                        hand.model.clamp_to_limits(&mut hand.q_cmd);
                        hand.max_torque_nm = hc.max_torque_nm;
                    }
                    None => hand.mode = CommandMode::Hold,
                }
            }
        }
        Ok(())
    }
}

const _: () = assert!(JOINTS_PER_HAND == NQ);

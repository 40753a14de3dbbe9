//! An emulator of `preshape_sah.h` (`bridge/sah/`), the C ABI between preshape and the SCHUNK
//! Anthropomorphic Hand's vendor library: what the bridge's `sah` backend drives when no hand is
//! attached, through the same calls it makes to the vendor's shim.
//!
//! One card with two ports, each with the hand the configuration puts there (the `sah` backend
//! tells it in `psah_open`'s settings: [`preshape_config::sah::EmulatorSettings`]):
//! - the life cycle of the vendor's API: `psah_init` first; per port finger enables, a
//!   controller mode, an emergency stop (on at start), a thumb brake (on at start);
//! - position control: each enabled finger's three angles (abduction, MCP flexion, PIP; the DIP
//!   follows the PIP 1:1) move toward their targets at the commanded speed, at most
//!   `max_speed_rad_s`, within the joint limits; the thumb base turns toward its angle while its
//!   brake is off. Nothing moves before `psah_init`, outside the position controller, or during
//!   an emergency stop;
//! - contact with a box held in the hand (`[bridge.sah.emulator] right_box` / `left_box`, in the
//!   hand base's frame): a finger stops where its fingertip meets a face; its servo then presses
//!   with `grip_stiffness_nm_rad` per radian its target lies beyond, up to `max_torque_nm`; the
//!   fingertip sensor reports the face's reaction in the fingertip's frame and the joint torque
//!   sensors that force through the finger's Jacobian (as the embedded simulator reports them);
//! - a counter per port at the card's cycle (`cycle_us`), temperatures;
//! - injected faults (`[[bridge.sah.emulator.faults]]`), each from `after_ms` after the card was
//!   opened: a call that returns an error code, a finger that stops following, frozen data (every
//!   reading and the counter stop changing while the calls succeed), a port that disconnects
//!   (every call on it fails).
//!
//! Time is real time since `psah_open`, as a device's: the hand moves between calls whatever
//! clock the bridge runs. The angles' order and unit are the emulated hand's own settings
//! (`angle_order`, `angle_unit`), so a test can show what a wrong mapping in `[bridge.sah]` does.
//!
//! The card is driven from one thread (the backend's driver thread), like the vendor's.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, SMatrix, Vector3};
use preshape_config::sah::{AngleUnit, EmulatorSettings, HeldBox, SahEmulator, SahFault, SahFaultKind};
use preshape_model::{Finger, Frames, HandModel, NQ, NX};

mod ffi;

/// `preshape_sah.h`'s constants.
pub mod abi {
    pub const ABI_VERSION: u32 = 1;
    pub const FINGERS: usize = 4;
    pub const ANGLES: usize = 3;
    pub const TEMPERATURES: usize = 9;
    pub const CONTROLLER_RESET: i32 = 0;
    pub const CONTROLLER_POSITION: i32 = 2;
    pub const CONTROLLER_IMPEDANCE: i32 = 3;
    pub const E_NULL: i16 = -1000;
    pub const E_ARGUMENT: i16 = -1001;
    pub const E_EXCEPTION: i16 = -1002;
    pub const E_NOT_INIT: i16 = -1003;
}

/// Wire index of a finger's first joint (its abduction); the thumb's base is wire joint 0.
const fn first_joint(finger: usize) -> usize {
    1 + 4 * finger
}

/// A fingertip this far into a face counts as touching it, m.
const TOUCH_M: f64 = 5e-4;
/// The longest step the hands are moved in, s, and the most steps one call integrates.
const MAX_STEP_S: f64 = 1e-3;
const MAX_STEPS: f64 = 2000.0;
/// The most a fingertip sensor reports, N.
const MAX_TIP_FORCE_N: f64 = 30.0;

/// What a port reports; frozen data is a copy of it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reading {
    counter: u32,
    /// Per finger, in the semantic order (abduction, flexion, PIP): rad, rad/s, N m.
    q: [[f64; 3]; 4],
    qd: [[f64; 3]; 4],
    torque: [[f64; 3]; 4],
    /// Per fingertip: force (N) then torque (N m), in the fingertip's frame.
    tip: [[f64; 6]; 4],
    thumb: f64,
}

#[derive(Debug, Clone)]
struct Port {
    number: i32,
    model: HandModel,
    frames: Frames,
    lower: [f64; NQ],
    upper: [f64; NQ],
    max_speed: [f64; NQ],
    held_box: Option<HeldBox>,
    enabled: [bool; 4],
    controller: i32,
    estop: bool,
    brake: bool,
    thumb_target: f64,
    target: [[f64; 3]; 4],
    /// Commanded speed per angle, rad/s (0: the fastest).
    speed: [[f64; 3]; 4],
    now: Reading,
    last_s: f64,
    frozen: Option<Reading>,
    jac: SMatrix<f64, 3, NX>,
}

/// The emulated card.
#[derive(Debug)]
pub struct Card {
    settings: SahEmulator,
    opened: Instant,
    initialised: bool,
    ports: Vec<Port>,
}

impl Card {
    /// A card from `psah_open`'s settings ([`EmulatorSettings`] as TOML).
    pub fn open(settings: &str) -> Result<Self, String> {
        let s: EmulatorSettings = toml::from_str(settings).map_err(|e| format!("the emulator's settings: {}", e.message().trim()))?;
        let mut ports = Vec::new();
        for p in &s.ports {
            if !(1..=2).contains(&p.port) || ports.iter().any(|q: &Port| q.number == p.port) {
                return Err(format!("the emulator's settings: port {} is not 1 or 2, or given twice", p.port));
            }
            let model = HandModel::from_urdf_file(&p.urdf, &p.prefix).map_err(|e| format!("the hand on port {}: {e}", p.port))?;
            let limits = |v: &[f64], name: &str| -> Result<[f64; NQ], String> {
                v.try_into().map_err(|_| format!("port {}: {name} has {} values, not {NQ}", p.port, v.len()))
            };
            let (lower, upper) = (limits(&p.lower_rad, "lower_rad")?, limits(&p.upper_rad, "upper_rad")?);
            let max_speed = limits(&p.max_speed_rad_s, "max_speed_rad_s")?;
            let open = model.open();
            let mut q = [[0.0; 3]; 4];
            for (f, qf) in q.iter_mut().enumerate() {
                for (a, v) in qf.iter_mut().enumerate() {
                    let w = first_joint(f) + a;
                    *v = open[w].clamp(lower[w], upper[w]);
                }
            }
            let thumb = open[0].clamp(lower[0], upper[0]);
            let frames = model.new_frames();
            ports.push(Port {
                number: p.port,
                frames,
                model,
                lower,
                upper,
                max_speed,
                held_box: p.held_box,
                enabled: [false; 4],
                controller: abi::CONTROLLER_RESET,
                estop: true,
                brake: true,
                thumb_target: thumb,
                target: q,
                speed: [[0.0; 3]; 4],
                now: Reading { counter: 0, q, qd: [[0.0; 3]; 4], torque: [[0.0; 3]; 4], tip: [[0.0; 6]; 4], thumb },
                last_s: 0.0,
                frozen: None,
                jac: SMatrix::zeros(),
            });
        }
        Ok(Self { settings: s.emulator, opened: Instant::now(), initialised: false, ports })
    }

    fn elapsed_s(&self) -> f64 {
        self.opened.elapsed().as_secs_f64()
    }

    /// The code an injected fault makes `call` return now, if one does; a slow call's delay is
    /// waited out here.
    fn injected(&self, now_s: f64, call: &str, port: i32, finger: Option<i32>) -> Option<i16> {
        let active = self.settings.faults.iter().filter(|f| now_s * 1e3 >= f.after_ms && f.port == port);
        let this_call = |f: &SahFault| f.call.as_deref() == Some(call) && (f.finger.is_none() || finger.is_none() || f.finger == finger);
        for f in active.clone().filter(|f| f.kind == SahFaultKind::Slow && this_call(f)) {
            std::thread::sleep(std::time::Duration::from_secs_f64(f.delay_ms * 1e-3));
        }
        active.clone().find_map(|f| match f.kind {
            SahFaultKind::Disconnect => Some(f.code),
            SahFaultKind::Error if this_call(f) => Some(f.code),
            _ => None,
        })
    }

    /// The port a call works on, brought up to now: checks the card, the port, the finger and the
    /// injected faults.
    fn enter(&mut self, call: &str, port: i32, finger: Option<i32>) -> Result<&mut Port, i16> {
        if !self.initialised {
            return Err(abi::E_NOT_INIT);
        }
        if finger.is_some_and(|f| !(0..abi::FINGERS as i32).contains(&f)) {
            return Err(abi::E_ARGUMENT);
        }
        let now_s = self.elapsed_s();
        if let Some(code) = self.injected(now_s, call, port, finger) {
            return Err(code);
        }
        let settings = &self.settings;
        let Some(p) = self.ports.iter_mut().find(|p| p.number == port) else { return Err(abi::E_ARGUMENT) };
        p.advance(settings, now_s);
        Ok(p)
    }

    fn unit(&self) -> f64 {
        match self.settings.angle_unit {
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
            AngleUnit::Rad => 1.0,
        }
    }

    /// Semantic index (abduction 0, flexion 1, PIP 2) of the vendor array's entry `i`.
    fn semantic(&self, i: usize) -> usize {
        self.settings.angle_order[i].wire_offset()
    }

    /// `psah_init`.
    pub fn init(&mut self) -> i16 {
        let now_s = self.elapsed_s();
        if let Some(p) = self.ports.first().map(|p| p.number)
            && let Some(code) = self.injected(now_s, "psah_init", p, None)
        {
            return code;
        }
        self.initialised = true;
        0
    }

    /// `psah_board_info`.
    pub fn board_info(&self) -> String {
        let ports: Vec<String> = self.ports.iter().map(|p| format!("port {}: {}", p.number, p.model.name())).collect();
        format!("preshape SAH emulator {} ({})", env!("CARGO_PKG_VERSION"), ports.join(", "))
    }

    /// `psah_get_counter`.
    pub fn counter(&mut self, port: i32) -> Result<u32, i16> {
        Ok(self.enter("psah_get_counter", port, None)?.reading().counter)
    }

    /// `psah_set_finger_enable`.
    pub fn set_finger_enable(&mut self, port: i32, finger: i32, on: bool) -> Result<(), i16> {
        let p = self.enter("psah_set_finger_enable", port, Some(finger))?;
        p.enabled[finger as usize] = on;
        Ok(())
    }

    /// `psah_get_finger_enable`.
    pub fn finger_enable(&mut self, port: i32, finger: i32) -> Result<bool, i16> {
        Ok(self.enter("psah_get_finger_enable", port, Some(finger))?.enabled[finger as usize])
    }

    /// `psah_set_controller`.
    pub fn set_controller(&mut self, port: i32, mode: i32) -> Result<(), i16> {
        if !(abi::CONTROLLER_RESET..=abi::CONTROLLER_IMPEDANCE).contains(&mode) {
            return Err(abi::E_ARGUMENT);
        }
        let p = self.enter("psah_set_controller", port, None)?;
        p.controller = mode;
        if mode != abi::CONTROLLER_POSITION {
            p.hold();
        }
        Ok(())
    }

    /// `psah_get_controller`.
    pub fn controller(&mut self, port: i32) -> Result<i32, i16> {
        Ok(self.enter("psah_get_controller", port, None)?.controller)
    }

    /// `psah_set_emergency_stop`.
    pub fn set_emergency_stop(&mut self, port: i32, stop: bool) -> Result<(), i16> {
        let p = self.enter("psah_set_emergency_stop", port, None)?;
        p.estop = stop;
        if stop {
            p.hold();
        }
        Ok(())
    }

    /// `psah_get_emergency_stop`.
    pub fn emergency_stop(&mut self, port: i32) -> Result<bool, i16> {
        Ok(self.enter("psah_get_emergency_stop", port, None)?.estop)
    }

    /// `psah_set_thumb_angle` (the vendor's integer, in the emulated unit).
    pub fn set_thumb_angle(&mut self, port: i32, angle: i32) -> Result<(), i16> {
        let unit = self.unit();
        let p = self.enter("psah_set_thumb_angle", port, None)?;
        p.thumb_target = (f64::from(angle) * unit).clamp(p.lower[0], p.upper[0]);
        Ok(())
    }

    /// `psah_get_thumb_angle`.
    pub fn thumb_angle(&mut self, port: i32) -> Result<i32, i16> {
        let unit = self.unit();
        let thumb = self.enter("psah_get_thumb_angle", port, None)?.reading().thumb;
        Ok((thumb / unit).round() as i32)
    }

    /// `psah_set_thumb_brake`.
    pub fn set_thumb_brake(&mut self, port: i32, brake: bool) -> Result<(), i16> {
        let p = self.enter("psah_set_thumb_brake", port, None)?;
        p.brake = brake;
        if brake {
            p.thumb_target = p.now.thumb;
        }
        Ok(())
    }

    /// `psah_move_finger`: targets and speeds in the vendor's order and unit.
    pub fn move_finger(&mut self, call: &str, port: i32, finger: i32, angle: &[f32; 3], speed: &[f32; 3]) -> Result<(), i16> {
        if angle.iter().chain(speed).any(|v| !v.is_finite()) {
            return Err(abi::E_ARGUMENT);
        }
        let unit = self.unit();
        let order: [usize; 3] = std::array::from_fn(|i| self.semantic(i));
        let p = self.enter(call, port, Some(finger))?;
        let f = finger as usize;
        for (i, &a) in order.iter().enumerate() {
            let w = first_joint(f) + a;
            p.target[f][a] = (f64::from(angle[i]) * unit).clamp(p.lower[w], p.upper[w]);
            p.speed[f][a] = (f64::from(speed[i]) * unit).abs();
        }
        Ok(())
    }

    /// `psah_move_hand`.
    pub fn move_hand(&mut self, port: i32, angle: &[f32; 12], speed: &[f32; 12]) -> Result<(), i16> {
        self.enter("psah_move_hand", port, None)?;
        for f in 0..abi::FINGERS {
            let a: [f32; 3] = std::array::from_fn(|i| angle[3 * f + i]);
            let s: [f32; 3] = std::array::from_fn(|i| speed[3 * f + i]);
            self.move_finger("psah_move_hand", port, f as i32, &a, &s)?;
        }
        Ok(())
    }

    /// `psah_set_position_limits`: narrows a finger's ranges (within the model's).
    pub fn set_position_limits(&mut self, port: i32, finger: i32, min: &[f32; 3], max: &[f32; 3]) -> Result<(), i16> {
        if min.iter().chain(max).any(|v| !v.is_finite()) || min.iter().zip(max).any(|(a, b)| a > b) {
            return Err(abi::E_ARGUMENT);
        }
        let unit = self.unit();
        let order: [usize; 3] = std::array::from_fn(|i| self.semantic(i));
        let p = self.enter("psah_set_position_limits", port, Some(finger))?;
        for (i, &a) in order.iter().enumerate() {
            let w = first_joint(finger as usize) + a;
            p.lower[w] = p.lower[w].max(f64::from(min[i]) * unit);
            p.upper[w] = p.upper[w].min(f64::from(max[i]) * unit).max(p.lower[w]);
        }
        Ok(())
    }

    /// `psah_set_velocity_limits`: accepted (the emulator keeps `max_speed_rad_s`).
    pub fn set_velocity_limits(&mut self, port: i32, finger: i32, max: &[f32; 3]) -> Result<(), i16> {
        if max.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(abi::E_ARGUMENT);
        }
        self.enter("psah_set_velocity_limits", port, Some(finger)).map(|_| ())
    }

    /// One of a finger's readings (`which`: 0 angles, 1 speeds, 2 torques), in the vendor's order
    /// and unit (torques in N m).
    pub fn finger_reading(&mut self, call: &str, port: i32, finger: i32, which: usize) -> Result<[f32; 3], i16> {
        let unit = if which == 2 { 1.0 } else { self.unit() };
        let order: [usize; 3] = std::array::from_fn(|i| self.semantic(i));
        let r = self.enter(call, port, Some(finger))?.reading();
        let v = [r.q, r.qd, r.torque][which][finger as usize];
        Ok(std::array::from_fn(|i| (v[order[i]] / unit) as f32))
    }

    /// `psah_get_finger_tip_ft`.
    pub fn finger_tip_ft(&mut self, port: i32, finger: i32) -> Result<[f32; 6], i16> {
        let r = self.enter("psah_get_finger_tip_ft", port, Some(finger))?.reading();
        Ok(r.tip[finger as usize].map(|v| v as f32))
    }

    /// `psah_get_temperatures`.
    pub fn temperatures(&mut self, port: i32) -> Result<[f32; abi::TEMPERATURES], i16> {
        let t = self.settings.temperature_c as f32;
        self.enter("psah_get_temperatures", port, None).map(|_| [t; abi::TEMPERATURES])
    }
}

impl Port {
    /// What the port reports now (frozen data once a `frozen` fault began).
    fn reading(&self) -> Reading {
        self.frozen.unwrap_or(self.now)
    }

    /// Targets where the joints are.
    fn hold(&mut self) {
        self.target = self.now.q;
        self.thumb_target = self.now.thumb;
    }

    fn wire_q(&self, q: &[[f64; 3]; 4], thumb: f64) -> [f64; NQ] {
        let mut w = [0.0; NQ];
        w[0] = thumb;
        for (f, qf) in q.iter().enumerate() {
            w[first_joint(f)..first_joint(f) + 3].copy_from_slice(qf);
        }
        self.model.apply_coupling(&mut w);
        w
    }

    /// The fingertip's signed distance to the held box (negative inside) and the face's outward
    /// normal, in the hand base's frame.
    fn to_box(&self, finger: Finger) -> Option<(f64, Vector3<f64>)> {
        let b = self.held_box?;
        let turn = nalgebra::UnitQuaternion::from_euler_angles(b.rpy_rad[0], b.rpy_rad[1], b.rpy_rad[2]);
        // In the box's frame.
        let d = turn.inverse() * (self.model.fingertip(&self.frames, finger) - Point3::from(b.center_m));
        let over: Vector3<f64> = Vector3::from_fn(|i, _| d[i].abs() - b.half_m[i]);
        let out = over.map(|v| v.max(0.0));
        if out.norm() > 0.0 {
            let n = Vector3::from_fn(|i, _| out[i] * d[i].signum());
            return Some((out.norm(), turn * n.normalize()));
        }
        let i = over.imax();
        Some((over[i], turn * Vector3::ith(i, d[i].signum())))
    }

    /// Moves the hand from `last_s` to `now_s` in steps of at most [`MAX_STEP_S`] (so that a
    /// fingertip cannot pass through a face between two calls), at most [`MAX_STEPS`] of them.
    fn advance(&mut self, s: &SahEmulator, now_s: f64) {
        let gap = now_s - self.last_s;
        if gap <= 0.0 {
            return;
        }
        let steps = (gap / MAX_STEP_S).ceil().min(MAX_STEPS);
        let dt = gap / steps;
        for _ in 0..steps as usize {
            self.step(s, self.last_s + dt, dt);
            self.last_s += dt;
        }
        self.last_s = now_s;
    }

    /// One step of `dt` ending at `now_s`.
    fn step(&mut self, s: &SahEmulator, now_s: f64, dt: f64) {
        let number = self.number;
        let active = move |kind: SahFaultKind, finger: Option<i32>| {
            s.faults
                .iter()
                .any(|f| f.port == number && now_s * 1e3 >= f.after_ms && f.kind == kind && (finger.is_none() || f.finger == finger))
        };
        let stuck = |finger: usize| active(SahFaultKind::StuckFinger, Some(finger as i32));
        let moving = self.controller == abi::CONTROLLER_POSITION && !self.estop;
        let before = self.now;
        if moving && !self.brake && self.enabled[0] && !stuck(0) {
            let step = s.max_speed_rad_s.min(self.max_speed[0]) * dt;
            self.now.thumb += (self.thumb_target - self.now.thumb).clamp(-step, step);
        }
        for (f, finger) in Finger::ALL.into_iter().enumerate() {
            if !moving || !self.enabled[f] || stuck(f) {
                continue;
            }
            let was = self.now.q[f];
            for a in 0..3 {
                let fastest = s.max_speed_rad_s.min(self.max_speed[first_joint(f) + a]);
                let v = if self.speed[f][a] > 0.0 { self.speed[f][a].min(fastest) } else { fastest };
                let step = v * dt;
                self.now.q[f][a] += (self.target[f][a] - self.now.q[f][a]).clamp(-step, step);
            }
            // A finger stops where its fingertip meets the held box.
            let depth_before = {
                let q = self.wire_q(&before.q, before.thumb);
                self.model.forward(&Isometry3::identity(), &q, &mut self.frames);
                self.to_box(finger).map_or(f64::INFINITY, |(d, _)| d)
            };
            let q = self.wire_q(&self.now.q, self.now.thumb);
            self.model.forward(&Isometry3::identity(), &q, &mut self.frames);
            if let Some((d, _)) = self.to_box(finger)
                && d < -TOUCH_M
                && d < depth_before
            {
                self.now.q[f] = was;
            }
        }
        for f in 0..4 {
            for a in 0..3 {
                self.now.qd[f][a] = (self.now.q[f][a] - before.q[f][a]) / dt;
            }
        }
        self.sense(s);
        self.now.counter = (now_s * 1e6 / s.cycle_us) as u32;
        if self.frozen.is_none() && active(SahFaultKind::Frozen, None) {
            self.frozen = Some(before);
        }
    }

    /// Joint torques and fingertip forces from the fingertips' contacts with the held box.
    fn sense(&mut self, s: &SahEmulator) {
        let q = self.wire_q(&self.now.q, self.now.thumb);
        self.model.forward(&Isometry3::identity(), &q, &mut self.frames);
        for (f, finger) in Finger::ALL.into_iter().enumerate() {
            self.now.torque[f] = [0.0; 3];
            self.now.tip[f] = [0.0; 6];
            let Some((d, n)) = self.to_box(finger) else { continue };
            if d > TOUCH_M || !self.enabled[f] {
                continue;
            }
            let tip_link = self.model.tip_link(finger);
            let tip = self.model.fingertip(&self.frames, finger);
            self.model.point_jacobian(&self.frames, tip_link, &tip, &mut self.jac);
            // Each angle's tip motion per radian (the PIP's with its coupled DIP's).
            let col = |a: usize| -> Vector3<f64> {
                let w = first_joint(f) + a;
                let mut c: Vector3<f64> = self.jac.fixed_view::<3, 1>(0, 6 + w).into();
                if a == 2 {
                    c += self.jac.fixed_view::<3, 1>(0, 6 + w + 1);
                }
                c
            };
            // The servo presses the tip into the face with what its position error asks.
            let (mut num, mut den) = (0.0, 0.0);
            for a in 0..3 {
                let into = col(a).dot(&-n);
                let tau = (s.grip_stiffness_nm_rad * (self.target[f][a] - self.now.q[f][a])).clamp(-s.max_torque_nm, s.max_torque_nm);
                num += tau * into;
                den += into * into;
            }
            let push = if den > 1e-12 { (num / den).clamp(0.0, MAX_TIP_FORCE_N) } else { 0.0 };
            // The face's reaction on the fingertip, and the joint torques that hold it.
            let on_tip = n * push;
            for a in 0..3 {
                self.now.torque[f][a] = col(a).dot(&on_tip);
            }
            let local = self.frames.links[tip_link].rotation.inverse() * on_tip;
            self.now.tip[f][..3].copy_from_slice(local.as_slice());
        }
    }
}

#[cfg(test)]
mod tests;

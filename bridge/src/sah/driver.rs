//! The driver's thread: the vendor's calls at `[bridge.sah] rate_hz`, the newest command out and
//! the newest readings back through triple buffers, and the watch over each hand that declares it
//! lost.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use preshape_interfaces::{FINGERS, HANDS};
use preshape_model::{HandModel, NQ};
use preshape_runtime::clock::monotonic_ns;
use triple_buffer::{Input, Output};

use super::SahError;
use super::api::{CONTROLLER_POSITION, CONTROLLER_RESET, Card};
use super::faults::{Asking, Fault, FaultKind};
use super::mapping::{Mapping, first_joint};

/// What the loop asks of a hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct HandOrder {
    pub(super) position: bool,
    pub(super) q: [f64; NQ],
}

/// Loop -> driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Orders {
    pub(super) hands: [HandOrder; HANDS],
}

/// One hand as the driver last read it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    pub q: [f64; NQ],
    pub qd: [f64; NQ],
    pub torque: [f64; NQ],
    /// Fingertip forces, N, in the fingertip's frame.
    pub tip_force: [[f64; 3]; FINGERS],
    /// `monotonic_ns` of the last complete reading (0: none yet).
    pub answered_ns: u64,
    /// Set once the hand is lost (until the next start).
    pub lost: Option<Fault>,
    /// Temperatures, deg C: 4 fingertips, 4 fingers, the palm.
    pub temperature_c: [f32; 9],
}

/// Driver -> loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Readings {
    pub(super) hands: [Reading; HANDS],
    pub(super) cycle: u64,
}

/// The driver's knowledge of one hand.
#[derive(Debug, Clone)]
pub(super) struct DriverHand {
    pub(super) map: Mapping,
    pub(super) model: HandModel,
    pub(super) reading: Reading,
    pub(super) counter: Option<u32>,
    /// Cycles the counter has not moved, and since which cycle.
    pub(super) still: u32,
    pub(super) still_since: u64,
    /// Per finger: since when (`monotonic_ns`) it has been off its command, standing, pressing
    /// nothing.
    pub(super) off_since: [Option<u64>; FINGERS],
    pub(super) off_first_cycle: [u64; FINGERS],
    pub(super) thumb_sent: Option<i32>,
    /// The angles last commanded (wire order), for the follow check.
    pub(super) commanded: Option<[f64; NQ]>,
    /// Where a hold keeps the hand (set when the hold begins).
    pub(super) held_at: Option<[f64; NQ]>,
    pub(super) speed: [f32; 12],
}

/// The driver thread's state: the card, the hands, its ends of the buffers.
pub(super) struct Driver {
    pub(super) card: Card,
    pub(super) hands: [Option<DriverHand>; HANDS],
    pub(super) orders: Output<Orders>,
    pub(super) readings: Input<Readings>,
    pub(super) period: Duration,
    pub(super) frozen_cycles: u32,
    pub(super) follow_tolerance_rad: f64,
    pub(super) follow_timeout_ns: u64,
    /// A call answering later than this loses its hand.
    pub(super) answer_timeout_ns: u64,
    pub(super) cycle: u64,
    pub(super) scratch: [f32; 12],
}

/// A finger presses something when its fingertip feels this, N, or a joint this, N m.
pub(super) const PRESS_FORCE_N: f64 = 0.5;
pub(super) const PRESS_TORQUE_NM: f64 = 0.3;
/// A finger standing still moves slower than this, rad/s.
pub(super) const STILL_RAD_S: f64 = 0.05;

impl Driver {
    /// `psah_init`, then each hand enabled, in position control, released.
    pub(super) fn bring_up(&mut self) -> Result<(), SahError> {
        self.card.init().map_err(|code| SahError::Call { call: "psah_init", port: 0, finger: None, code })?;
        match self.card.board_info() {
            Ok(info) => tracing::info!(library = %self.card.api.path.display(), "SAH card: {info}"),
            Err(code) => tracing::warn!("psah_board_info returned {code}"),
        }
        self.cycle = 0;
        for hand in self.hands.iter_mut().flatten() {
            let port = hand.map.port;
            let call = |call, finger, r: Result<(), i16>| r.map_err(|code| SahError::Call { call, port, finger, code });
            for f in 0..FINGERS as i32 {
                call("psah_set_finger_enable", Some(f), self.card.set_finger_enable(port, f, true))?;
            }
            call("psah_set_controller", None, self.card.set_controller(port, CONTROLLER_POSITION))?;
            call("psah_set_emergency_stop", None, self.card.set_emergency_stop(port, false))?;
            call("psah_set_thumb_brake", None, self.card.set_thumb_brake(port, false))?;
            hand.reading = Reading::default();
            hand.counter = None;
            hand.still = 0;
            hand.off_since = [None; FINGERS];
            hand.thumb_sent = None;
            hand.commanded = None;
            hand.held_at = None;
        }
        for h in 0..HANDS {
            if let Some(Err(f)) = self.hands[h].as_mut().map(|hand| Self::read(&self.card, hand, 0, u64::MAX)) {
                return Err(SahError::Call { call: f.call, port: f.port, finger: f.finger, code: f.code() });
            }
        }
        self.publish();
        Ok(())
    }

    pub(super) fn publish(&mut self) {
        let mut r = Readings { cycle: self.cycle, ..Readings::default() };
        for (out, hand) in r.hands.iter_mut().zip(&self.hands) {
            if let Some(hand) = hand {
                *out = hand.reading;
            }
        }
        self.readings.write(r);
    }

    /// Every reading of one hand; the first failing call is the fault.
    pub(super) fn read(card: &Card, hand: &mut DriverHand, cycle: u64, limit_ns: u64) -> Result<(), Fault> {
        let port = hand.map.port;
        let ask = Asking { port, cycle, limit_ns };
        let counter = ask.answer(monotonic_ns(), "psah_get_counter", None, card.counter(port))?;
        let r = &mut hand.reading;
        let m = hand.map;
        for f in 0..FINGERS {
            let fi = Some(f as i32);
            let a: [f32; 3] =
                ask.answer(monotonic_ns(), "psah_get_joint_angle", fi, card.finger(card.api.get_joint_angle, port, f as i32))?;
            m.finger_to_wire(f, &a, m.unit, true, &mut r.q);
            let s: [f32; 3] =
                ask.answer(monotonic_ns(), "psah_get_joint_speed", fi, card.finger(card.api.get_joint_speed, port, f as i32))?;
            m.finger_to_wire(f, &s, m.unit, false, &mut r.qd);
            let t: [f32; 3] =
                ask.answer(monotonic_ns(), "psah_get_joint_torque", fi, card.finger(card.api.get_joint_torque, port, f as i32))?;
            m.finger_to_wire(f, &t, m.torque_scale, false, &mut r.torque);
            let ft: [f32; 6] =
                ask.answer(monotonic_ns(), "psah_get_finger_tip_ft", fi, card.finger(card.api.get_finger_tip_ft, port, f as i32))?;
            r.tip_force[f] = [0, 1, 2].map(|k| f64::from(ft[k]) * m.force_scale);
        }
        let thumb = ask.answer(monotonic_ns(), "psah_get_thumb_angle", Some(0), card.thumb_angle(port))?;
        r.q[0] = m.thumb_to_wire(thumb);
        r.qd[0] = 0.0;
        // Coupled joints: reported as their masters (position, speed); their torque is the
        // master's drive's.
        hand.model.apply_coupling(&mut r.q);
        for (i, j) in hand.model.joints().iter().enumerate() {
            if let Some((master, k, _)) = j.mimic {
                r.qd[i] = k * r.qd[master];
                r.torque[i] = 0.0;
            }
        }
        // The temperatures are informative: a failure here is a fault like any other call's.
        r.temperature_c = ask.answer(monotonic_ns(), "psah_get_temperatures", None, card.temperatures(port))?;
        // Frozen data: the counter stands still.
        if hand.counter == Some(counter) {
            if hand.still == 0 {
                hand.still_since = cycle;
            }
            hand.still += 1;
        } else {
            hand.still = 0;
        }
        hand.counter = Some(counter);
        r.answered_ns = monotonic_ns();
        Ok(())
    }

    /// Sends one hand's order.
    pub(super) fn command(card: &Card, hand: &mut DriverHand, order: &HandOrder, angles: &mut [f32; 12], ask: Asking) -> Result<(), Fault> {
        let port = hand.map.port;
        // A hold keeps the hand where it was when the hold began.
        let q = match (order.position, hand.held_at) {
            (true, _) => {
                hand.held_at = None;
                order.q
            }
            (false, Some(q)) => q,
            (false, None) => *hand.held_at.insert(hand.reading.q),
        };
        hand.map.angles_to_vendor(&q, angles);
        ask.answer(monotonic_ns(), "psah_move_hand", None, card.move_hand(port, angles, &hand.speed))?;
        let thumb = hand.map.thumb_to_vendor(q[0]);
        if hand.thumb_sent != Some(thumb) {
            ask.answer(monotonic_ns(), "psah_set_thumb_angle", Some(0), card.set_thumb_angle(port, thumb))?;
            hand.thumb_sent = Some(thumb);
        }
        hand.commanded = Some(q);
        Ok(())
    }

    /// The follow and frozen checks on a fresh reading.
    pub(super) fn judge(&self, hand: &mut DriverHand, now_ns: u64) -> Option<Fault> {
        let port = hand.map.port;
        if hand.still >= self.frozen_cycles {
            let since = hand.still_since;
            return Some(Fault {
                kind: FaultKind::Frozen,
                call: "psah_get_counter",
                port,
                finger: None,
                first_bad_cycle: since,
                declared_cycle: self.cycle,
            });
        }
        let goal = hand.commanded?;
        let r = &hand.reading;
        for f in 0..FINGERS {
            let joints = first_joint(f)..first_joint(f) + 3;
            let off = joints.clone().map(|w| (goal[w] - r.q[w]).abs()).fold(0.0, f64::max);
            let standing = joints.clone().all(|w| r.qd[w].abs() < STILL_RAD_S);
            let pressing = nalgebra::Vector3::from(r.tip_force[f]).norm() > PRESS_FORCE_N
                || joints.clone().any(|w| r.torque[w].abs() > PRESS_TORQUE_NM);
            if off > self.follow_tolerance_rad && standing && !pressing {
                let since = match hand.off_since[f] {
                    Some(since) => since,
                    None => {
                        hand.off_since[f] = Some(now_ns);
                        hand.off_first_cycle[f] = self.cycle;
                        now_ns
                    }
                };
                if now_ns - since >= self.follow_timeout_ns {
                    return Some(Fault {
                        kind: FaultKind::NotFollowing,
                        call: "psah_move_hand",
                        port,
                        finger: Some(f as i32),
                        first_bad_cycle: hand.off_first_cycle[f],
                        declared_cycle: self.cycle,
                    });
                }
            } else {
                hand.off_since[f] = None;
            }
        }
        None
    }

    /// Holds a hand where it is, then brings it to the safe state; every call is tried (a
    /// disconnected hand fails them all: each failure is logged).
    pub(super) fn hold_and_secure(card: &Card, hand: &mut DriverHand, angles: &mut [f32; 12]) {
        let port = hand.map.port;
        hand.map.angles_to_vendor(&hand.reading.q, angles);
        let steps: [(&str, Result<(), i16>); 2] = [
            ("psah_move_hand (hold)", card.move_hand(port, angles, &hand.speed)),
            ("psah_set_thumb_brake", card.set_thumb_brake(port, true)),
        ];
        for (call, r) in steps {
            if let Err(code) = r {
                tracing::warn!(port, "holding the hand: {call} returned {code}");
            }
        }
        let mut secure = vec![("psah_set_controller (reset)", card.set_controller(port, CONTROLLER_RESET))];
        for f in 0..FINGERS as i32 {
            secure.push(("psah_set_finger_enable (off)", card.set_finger_enable(port, f, false)));
        }
        secure.push(("psah_set_emergency_stop (on)", card.set_emergency_stop(port, true)));
        for (call, r) in secure {
            if let Err(code) = r {
                tracing::warn!(port, "bringing the hand to its safe state: {call} returned {code}");
            }
        }
    }

    /// One cycle: the newest orders out, every reading in, the checks, the readings published.
    pub(super) fn step(&mut self) {
        self.cycle += 1;
        let orders = *self.orders.read();
        let now_ns = monotonic_ns();
        for h in 0..HANDS {
            let Some(mut hand) = self.hands[h].take() else { continue };
            if hand.reading.lost.is_none() {
                let ask = Asking { port: hand.map.port, cycle: self.cycle, limit_ns: self.answer_timeout_ns };
                let result = Self::command(&self.card, &mut hand, &orders.hands[h], &mut self.scratch, ask)
                    .and_then(|()| Self::read(&self.card, &mut hand, self.cycle, self.answer_timeout_ns));
                let fault = result.err().or_else(|| self.judge(&mut hand, now_ns));
                if let Some(fault) = fault {
                    tracing::error!(
                        port = fault.port,
                        finger = fault.finger.map_or(-1, |f| f),
                        call = fault.call,
                        "SAH hand {} lost: {fault}; holding it, then its safe state",
                        ["right", "left"][h]
                    );
                    hand.reading.lost = Some(fault);
                    Self::hold_and_secure(&self.card, &mut hand, &mut self.scratch);
                }
            }
            self.hands[h] = Some(hand);
        }
        self.publish();
    }

    /// The driver thread: cycles at its rate until `stop`, then holds every hand still answering
    /// and brings it to the safe state.
    pub(super) fn run(mut self, stop: &AtomicBool) -> Self {
        let mut next = Instant::now();
        while !stop.load(Ordering::Acquire) {
            self.step();
            next += self.period;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            } else {
                next = now;
            }
        }
        for hand in self.hands.iter_mut().flatten() {
            if hand.reading.lost.is_none() {
                Self::hold_and_secure(&self.card, hand, &mut self.scratch);
            }
        }
        self
    }
}

//! How the wire's joints map to the vendor's arrays: a finger's three angles in the configured
//! order and unit, vendor = sign * (wire - offset), the thumb base likewise; torques and fingertip
//! forces in the vendor's units times their scale.

use preshape_config::sah::SahHand;

use preshape_interfaces::FINGERS;
use preshape_model::NQ;

/// Wire index of a finger's first joint (its abduction); the thumb's base is wire joint 0.
pub(super) const fn first_joint(finger: usize) -> usize {
    1 + 4 * finger
}

/// `[bridge.sah.<side>]`, ready to convert: `vendor = sign (wire - offset) / unit`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Mapping {
    pub(super) port: i32,
    /// Offset from the finger's first wire joint of the vendor array's entry `i`.
    pub(super) order: [usize; 3],
    pub(super) unit: f64,
    pub(super) sign: [f64; 3],
    pub(super) offset: [f64; 3],
    pub(super) thumb_unit: f64,
    pub(super) thumb_sign: f64,
    pub(super) thumb_offset: f64,
    pub(super) torque_scale: f64,
    pub(super) force_scale: f64,
}

impl Mapping {
    pub(super) fn of(h: &SahHand) -> Self {
        Self {
            port: h.port,
            order: h.angle_order.map(|a| a.wire_offset()),
            unit: h.angle_unit.rad(),
            sign: h.angle_sign,
            offset: h.angle_offset_rad,
            thumb_unit: h.thumb_unit.rad(),
            thumb_sign: h.thumb_sign,
            thumb_offset: h.thumb_offset_rad,
            torque_scale: h.torque_scale,
            force_scale: h.force_scale,
        }
    }

    /// Wire joints to the vendor's 12 angles (finger-major).
    pub(super) fn angles_to_vendor(&self, q: &[f64; NQ], out: &mut [f32; 12]) {
        for f in 0..FINGERS {
            for i in 0..3 {
                let w = first_joint(f) + self.order[i];
                out[3 * f + i] = (self.sign[i] * (q[w] - self.offset[i]) / self.unit) as f32;
            }
        }
    }

    /// Per-joint speeds (rad/s, wire order) to the vendor's 12 speeds.
    pub(super) fn speeds_to_vendor(&self, qd: &[f64; NQ], out: &mut [f32; 12]) {
        for f in 0..FINGERS {
            for i in 0..3 {
                out[3 * f + i] = (qd[first_joint(f) + self.order[i]] / self.unit) as f32;
            }
        }
    }

    /// One finger's three vendor values to wire entries: angles (with offsets), or speeds and
    /// torques (`scale` per vendor unit, no offset).
    pub(super) fn finger_to_wire(&self, f: usize, v: &[f32; 3], scale: f64, with_offset: bool, out: &mut [f64; NQ]) {
        for i in 0..3 {
            let off = if with_offset { self.offset[i] } else { 0.0 };
            out[first_joint(f) + self.order[i]] = self.sign[i] * f64::from(v[i]) * scale + off;
        }
    }

    pub(super) fn thumb_to_vendor(&self, q0: f64) -> i32 {
        (self.thumb_sign * (q0 - self.thumb_offset) / self.thumb_unit).round() as i32
    }

    pub(super) fn thumb_to_wire(&self, v: i32) -> f64 {
        self.thumb_sign * f64::from(v) * self.thumb_unit + self.thumb_offset
    }
}

//! `[bridge.sah]`: the SCHUNK Anthropomorphic Hand through its vendor library (or the emulator of
//! it), and `[bridge.sah.emulator]`, the emulator's own settings.
//!
//! The mapping of the wire's 17 joints to the vendor's calls is configuration, not code: each
//! finger's three angles (abduction, MCP flexion, PIP; the DIP follows the PIP) in an order, a
//! unit, signs and offsets, and the thumb base's angle. The shipped defaults are assumptions to
//! check on a real hand (docs/hardware.md, "The SAH hand"): the vendor's documentation leaves the order and
//! the units open.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// One of a finger's three actuated angles as the vendor's calls carry them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SahAngle {
    /// MCP abduction (sideways).
    Abduction,
    /// MCP flexion.
    Flexion,
    /// PIP flexion (the DIP is coupled to it 1:1).
    Pip,
}

impl SahAngle {
    /// Offset of this angle's joint from the finger's first wire joint (abduction, flexion, PIP,
    /// DIP in wire order).
    pub const fn wire_offset(self) -> usize {
        match self {
            SahAngle::Abduction => 0,
            SahAngle::Flexion => 1,
            SahAngle::Pip => 2,
        }
    }
}

/// A unit of angle in the vendor's calls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleUnit {
    Deg,
    Rad,
}

impl AngleUnit {
    /// Radians per unit.
    pub fn rad(self) -> f64 {
        match self {
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
            AngleUnit::Rad => 1.0,
        }
    }
}

/// Where the hand bases' poses come from: the SAH alone does not move its base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SahBases {
    /// Fixed where each hand is mounted (`[hands.<side>] base_pose`); base targets are ignored.
    Mount,
    /// From the mirror backend (`[bridge.mirror]`): the bases follow their targets as if an arm
    /// carried them (until an arm's backend exists).
    Mirror,
}

/// `[bridge.sah.right]` / `[bridge.sah.left]`: one hand on the card.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SahHand {
    /// The card's port the hand is on (1 or 2); 0: no SAH on this side (reported `valid = 0`).
    pub port: i32,
    /// The order of a finger's three angles in the vendor's arrays.
    pub angle_order: [SahAngle; 3],
    /// Unit of the angles and speeds (speeds: per second).
    pub angle_unit: AngleUnit,
    /// `vendor = sign * (wire - offset)` per angle, in the vendor's order (a left hand may need
    /// the abduction's sign turned).
    pub angle_sign: [f64; 3],
    pub angle_offset_rad: [f64; 3],
    /// The thumb base (`SetThumbAngle`, an integer): unit, sign and offset the same way.
    pub thumb_unit: AngleUnit,
    pub thumb_sign: f64,
    pub thumb_offset_rad: f64,
    /// Vendor torque × this = N m (1: N m; 0.001: N mm).
    pub torque_scale: f64,
    /// Vendor fingertip force × this = N.
    pub force_scale: f64,
}

impl Default for SahHand {
    fn default() -> Self {
        Self {
            port: 1,
            angle_order: [SahAngle::Abduction, SahAngle::Flexion, SahAngle::Pip],
            angle_unit: AngleUnit::Deg,
            angle_sign: [1.0; 3],
            angle_offset_rad: [0.0; 3],
            thumb_unit: AngleUnit::Deg,
            thumb_sign: 1.0,
            thumb_offset_rad: 0.0,
            torque_scale: 1.0,
            force_scale: 1.0,
        }
    }
}

/// `[bridge.sah]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sah {
    /// The library implementing `preshape_sah.h`: the shim over the vendor's library, or the
    /// emulator; relative to the configuration file's folder. Empty: the emulator built beside
    /// the bridge's executable (`libpreshape_sah_emulator.so`).
    pub library: PathBuf,
    /// Rate of the driver's own thread, which makes the vendor calls, Hz.
    pub rate_hz: f64,
    /// A hand whose answers are older than this is lost (reported `valid = 0`, held), ms.
    pub answer_timeout_ms: f64,
    /// A hand whose card counter has not moved for this many of the driver's cycles sends frozen
    /// data: lost.
    pub frozen_cycles: u32,
    /// A finger that stays farther than this from where it was commanded for longer than
    /// `follow_timeout_ms`, while not pressing anything, no longer follows: lost. rad, ms.
    pub follow_tolerance_rad: f64,
    pub follow_timeout_ms: f64,
    /// Speed sent with each move, as a fraction of each joint's speed limit (the URDF's).
    pub speed_fraction: f64,
    /// Where the bases' poses come from.
    pub bases: SahBases,
    pub right: SahHand,
    pub left: SahHand,
    /// The emulator's settings (read only by the emulator; the vendor's shim ignores them).
    pub emulator: SahEmulator,
}

impl Default for Sah {
    fn default() -> Self {
        Self {
            library: PathBuf::new(),
            rate_hz: 1000.0,
            answer_timeout_ms: 50.0,
            frozen_cycles: 3,
            follow_tolerance_rad: 0.3,
            follow_timeout_ms: 300.0,
            speed_fraction: 0.8,
            bases: SahBases::Mirror,
            right: SahHand { port: 1, ..SahHand::default() },
            left: SahHand { port: 2, ..SahHand::default() },
            emulator: SahEmulator::default(),
        }
    }
}

/// What goes wrong, on purpose, in the emulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SahFaultKind {
    /// `call` (a `psah_*` name) on `port` (and `finger`, for a finger's call) returns `code`.
    Error,
    /// `finger` of `port` stops moving (its servo no longer follows).
    StuckFinger,
    /// `port`'s data stops changing and its counter stops (the calls still succeed).
    Frozen,
    /// Every call on `port` returns `code` (the hand's cable is pulled).
    Disconnect,
    /// `call` on `port` (and `finger`) answers only after `delay_ms` (the card hangs in it).
    Slow,
}

/// `[[bridge.sah.emulator.faults]]`: one fault, from `after_ms` after the card was opened on.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SahFault {
    pub kind: SahFaultKind,
    pub port: i32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finger: Option<i32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub call: Option<String>,
    #[serde(default)]
    pub after_ms: f64,
    #[serde(default = "SahFault::default_code")]
    pub code: i16,
    /// How long a `slow` call takes, ms.
    #[serde(default)]
    pub delay_ms: f64,
}

impl SahFault {
    fn default_code() -> i16 {
        -1
    }
}

/// A box held in an emulated hand, in the hand base's frame: the fingers stop on its faces and
/// their fingertips feel it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HeldBox {
    pub center_m: [f64; 3],
    pub half_m: [f64; 3],
    /// Its orientation in the hand base's frame, roll, pitch, yaw (rad; none: aligned with it).
    #[serde(default)]
    pub rpy_rad: [f64; 3],
}

/// `[bridge.sah.emulator]`: the emulated hands.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SahEmulator {
    /// The card's internal cycle (its counter's tick), us.
    pub cycle_us: f64,
    /// Fastest joint speed, rad/s (each joint also within its URDF limit).
    pub max_speed_rad_s: f64,
    /// The emulated hand's angle order and unit (a hand that differs from `[bridge.sah.<side>]`
    /// shows what a wrong mapping does).
    pub angle_order: [SahAngle; 3],
    pub angle_unit: AngleUnit,
    /// A blocked finger's servo torque per radian its target lies beyond it, N m/rad, up to
    /// `max_torque_nm`.
    pub grip_stiffness_nm_rad: f64,
    pub max_torque_nm: f64,
    /// Every temperature sensor's reading, deg C.
    pub temperature_c: f64,
    /// A box in each hand (none: the fingers close on air).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub right_box: Option<HeldBox>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub left_box: Option<HeldBox>,
    pub faults: Vec<SahFault>,
}

impl Default for SahEmulator {
    fn default() -> Self {
        Self {
            cycle_us: 200.0,
            max_speed_rad_s: 2.0 * std::f64::consts::PI,
            angle_order: [SahAngle::Abduction, SahAngle::Flexion, SahAngle::Pip],
            angle_unit: AngleUnit::Deg,
            grip_stiffness_nm_rad: 3.0,
            max_torque_nm: 1.5,
            temperature_c: 35.0,
            right_box: None,
            left_box: None,
            faults: Vec::new(),
        }
    }
}

/// One emulated port: which hand model it carries.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatedPort {
    pub port: i32,
    /// The hand's URDF (absolute) and its link prefix.
    pub urdf: PathBuf,
    pub prefix: String,
    /// Its joints' limits from the configuration, rad, wire order.
    pub lower_rad: Vec<f64>,
    pub upper_rad: Vec<f64>,
    /// Its joints' speed limits, rad/s, wire order.
    pub max_speed_rad_s: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_box: Option<HeldBox>,
}

/// What the `sah` backend hands the emulator in `psah_open`'s settings (a TOML document).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorSettings {
    pub emulator: SahEmulator,
    pub ports: Vec<EmulatedPort>,
}

/// The C ABI's calls (`preshape_sah.h`), by name: what an injected `error` fault may name.
pub const SAH_CALLS: [&str; 21] = [
    "psah_init",
    "psah_board_info",
    "psah_get_counter",
    "psah_set_finger_enable",
    "psah_get_finger_enable",
    "psah_set_controller",
    "psah_get_controller",
    "psah_set_emergency_stop",
    "psah_get_emergency_stop",
    "psah_set_thumb_angle",
    "psah_get_thumb_angle",
    "psah_set_thumb_brake",
    "psah_move_finger",
    "psah_move_hand",
    "psah_set_velocity_limits",
    "psah_set_position_limits",
    "psah_get_joint_angle",
    "psah_get_joint_speed",
    "psah_get_joint_torque",
    "psah_get_finger_tip_ft",
    "psah_get_temperatures",
];

impl crate::Setup {
    /// What the `sah` backend hands the emulator: its settings and, per configured port, the
    /// hand's URDF (absolute), prefix and limits (the configuration's), and the box it holds.
    pub fn sah_emulator_settings(&self) -> EmulatorSettings {
        let c = &self.config;
        let s = &c.bridge.sah;
        let dir = self.file.parent().unwrap_or(std::path::Path::new("."));
        let dir = std::path::absolute(dir).unwrap_or_else(|_| dir.to_path_buf());
        let mut ports = Vec::new();
        for (h, ((_, hand), (side, held_box))) in
            c.hands.iter().into_iter().zip([(&s.right, s.emulator.right_box), (&s.left, s.emulator.left_box)]).enumerate()
        {
            if side.port == 0 {
                continue;
            }
            let joints = self.hands[h].joints();
            ports.push(EmulatedPort {
                port: side.port,
                urdf: dir.join(&hand.urdf),
                prefix: hand.prefix.clone(),
                lower_rad: joints.iter().map(|j| j.lower_rad).collect(),
                upper_rad: joints.iter().map(|j| j.upper_rad).collect(),
                max_speed_rad_s: joints.iter().map(|j| j.max_speed_rad_s).collect(),
                held_box,
            });
        }
        EmulatorSettings { emulator: s.emulator.clone(), ports }
    }

    /// The SAH library to load: `[bridge.sah] library` (relative to the configuration file), or
    /// when it is empty the emulator beside `exe_dir` (the bridge's own folder, or the folder
    /// above it for a test binary in `deps/`).
    pub fn sah_library(&self, exe_dir: &std::path::Path) -> PathBuf {
        let lib = &self.config.bridge.sah.library;
        if !lib.as_os_str().is_empty() {
            return self.file.parent().unwrap_or(std::path::Path::new(".")).join(lib);
        }
        let name = "libpreshape_sah_emulator.so";
        let here = exe_dir.join(name);
        match exe_dir.parent() {
            Some(up) if !here.exists() && exe_dir.ends_with("deps") => up.join(name),
            _ => here,
        }
    }
}

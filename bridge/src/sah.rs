//! The SCHUNK Anthropomorphic Hand (feature `sah`, `backend = "sah"`): both hands on the vendor's
//! card, through `preshape_sah.h` (`bridge/sah/`), the C ABI we own.
//!
//! The library behind the ABI is loaded at run time from `[bridge.sah] library`: the shim over the
//! vendor's `CSAHandCtrlApi` (crate `preshape-sah-shim`, built where the SDK is) or the emulator
//! (crate `preshape-sah-emulator`, the default when `library` is empty), so one bridge binary runs
//! against either.
//!
//! # Two threads
//! The vendor's calls are slow and may block, so they run in the driver's own thread at
//! `[bridge.sah] rate_hz`: each cycle it sends the newest command (`psah_move_hand`, and
//! `psah_set_thumb_angle` when the thumb base's integer changes), reads the counter, every
//! finger's angles, speeds, torques and fingertip force, and the thumb base. It exchanges the
//! newest values with the bridge loop through two triple buffers (`triple_buffer`: no lock, no
//! allocation, nothing waits); [`Backend::read_state`] and [`Backend::write_command`] only copy.
//!
//! # Start, stop and faults
//! `start`: `psah_init`, then per hand the four fingers enabled, the position controller, the
//! emergency stop released and the thumb brake released; one first reading. `stop` (and the
//! end of the driver thread): each hand held where it is, then the safe state (controller reset,
//! fingers disabled, emergency stop on, thumb brake on).
//!
//! A hand is **lost**, reported `valid = 0` from the next cycle on, held (commanded where it is)
//! and brought to the safe state, as soon as the driver sees any of:
//! - a vendor call failing ([`FaultKind::Error`]: the call, port, finger and code);
//! - the card's counter not moving for `frozen_cycles` cycles ([`FaultKind::Frozen`]);
//! - a finger farther than `follow_tolerance_rad` from its command, not moving and not pressing
//!   anything, for `follow_timeout_ms` ([`FaultKind::NotFollowing`]);
//! - a call that answers later than `answer_timeout_ms` ([`FaultKind::Late`]);
//!
//! and the bridge loop reports a hand `valid = 0` whose newest reading is older than
//! `answer_timeout_ms` (the driver is still stuck in a call: the late call is named once it
//! returns). The driver logs each fault once, naming the
//! call, the port and the finger. A lost hand stays lost until the next `start`.
//!
//! # The mapping
//! The vendor's arrays carry three angles per finger (abduction, MCP flexion, PIP; the DIP is
//! coupled to the PIP and reported equal to it) and the thumb base as an integer. Their order,
//! unit, signs and offsets, and the torque and force units, are `[bridge.sah.right]` /
//! `[bridge.sah.left]`; the shipped values are assumptions to check on a real hand (README).
//!
//! # Bases
//! The SAH does not move its base. `[bridge.sah] bases = "mount"`: each base stays at
//! `[hands.<side>] base_pose`; `"mirror"`: the bases follow their targets as the mirror backend
//! moves them (until an arm's backend exists). The SAH has no camera: no box is reported.

use std::ffi::{CString, c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use preshape_config::Setup;
use preshape_config::sah::{Sah as SahConfig, SahBases, SahHand};
use preshape_interfaces::{BaseKind, Command, FINGERS, HANDS, ObjectPoses};
use preshape_model::wire::pose_from_iso;
use preshape_model::{HandModel, NQ};
use preshape_runtime::clock::monotonic_ns;
use triple_buffer::{Input, Output, triple_buffer};

use crate::backend::{Backend, StateFrame, position_target};
use crate::mirror::{Mirror, MirrorError};

/// `PSAH_ABI_VERSION` this bridge was written for.
pub const ABI_VERSION: u32 = 1;
const CONTROLLER_RESET: i32 = 0;
const CONTROLLER_POSITION: i32 = 2;

/// The C ABI's functions the backend resolves (each declared in `preshape_sah.h`).
pub const SYMBOLS: [&str; 18] = [
    "psah_abi_version",
    "psah_open",
    "psah_close",
    "psah_init",
    "psah_board_info",
    "psah_get_counter",
    "psah_set_finger_enable",
    "psah_set_controller",
    "psah_set_emergency_stop",
    "psah_set_thumb_angle",
    "psah_get_thumb_angle",
    "psah_set_thumb_brake",
    "psah_move_hand",
    "psah_get_joint_angle",
    "psah_get_joint_speed",
    "psah_get_joint_torque",
    "psah_get_finger_tip_ft",
    "psah_get_temperatures",
];

/// Why the SAH backend could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum SahError {
    #[error("sah backend: loading {path}: {reason}{hint}")]
    Load { path: PathBuf, reason: String, hint: &'static str },
    #[error("sah backend: {path} has no {symbol} ({reason}): it does not implement preshape_sah.h")]
    Symbol { path: PathBuf, symbol: &'static str, reason: String },
    #[error("sah backend: {path} implements preshape_sah.h version {found}; this bridge speaks version {ABI_VERSION}")]
    Abi { path: PathBuf, found: u32 },
    #[error("sah backend: opening the card with {path}: {message}")]
    Open { path: PathBuf, message: String },
    #[error("sah backend: {call} on port {port}{} returned {code}", finger_text(*finger))]
    Call { call: &'static str, port: i32, finger: Option<i32>, code: i16 },
    #[error("sah backend: starting the driver thread: {0}")]
    Thread(std::io::Error),
    #[error("sah backend: the driver thread panicked")]
    Panicked,
    #[error("sah backend, the bases: {0}")]
    Bases(#[from] MirrorError),
}

const FINGER_NAMES: [&str; FINGERS] = preshape_interfaces::FINGER_NAMES;

fn finger_text(finger: Option<i32>) -> String {
    match finger {
        Some(f) => format!(" finger {f} ({})", FINGER_NAMES.get(f as usize).unwrap_or(&"?")),
        None => String::new(),
    }
}

/// What made a hand lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// A vendor call returned this (negative) code.
    Error { code: i16 },
    /// The card's counter stopped: the data is frozen.
    Frozen,
    /// A finger does not follow its command.
    NotFollowing,
    /// A vendor call answered only after this long (more than `answer_timeout_ms`), us.
    Late { took_us: u64 },
}

/// A lost hand's fault, as the driver saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    /// The call that failed or showed it.
    pub call: &'static str,
    pub port: i32,
    pub finger: Option<i32>,
    /// The driver's cycle of the first bad answer, and the cycle it declared the hand lost (and
    /// commanded the hold) in.
    pub first_bad_cycle: u64,
    pub declared_cycle: u64,
}

impl Fault {
    /// A vendor call `call` on `port` (and `finger`) that returned `code` in driver cycle `cycle`.
    fn error(call: &'static str, port: i32, finger: Option<i32>, code: i16, cycle: u64) -> Self {
        Fault { kind: FaultKind::Error { code }, call, port, finger, first_bad_cycle: cycle, declared_cycle: cycle }
    }
}

/// One hand's vendor calls in one driver cycle: each answer is checked for an error code and for
/// coming later than the answer timeout (a card that hung in the call).
#[derive(Debug, Clone, Copy)]
struct Asking {
    port: i32,
    cycle: u64,
    limit_ns: u64,
}

impl Asking {
    /// The answer `r` of `call`, asked at `asked_ns` (write `monotonic_ns()` as the first
    /// argument: it is evaluated before the call).
    fn answer<T>(self, asked_ns: u64, call: &'static str, finger: Option<i32>, r: Result<T, i16>) -> Result<T, Fault> {
        let took_ns = monotonic_ns().saturating_sub(asked_ns);
        match r {
            Err(code) => Err(Fault::error(call, self.port, finger, code, self.cycle)),
            Ok(_) if took_ns > self.limit_ns => Err(Fault {
                kind: FaultKind::Late { took_us: took_ns / 1000 },
                call,
                port: self.port,
                finger,
                first_bad_cycle: self.cycle,
                declared_cycle: self.cycle,
            }),
            Ok(v) => Ok(v),
        }
    }
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let where_ = format!("port {}{}", self.port, finger_text(self.finger));
        match self.kind {
            FaultKind::Error { code } => write!(f, "{} on {where_} returned {code}", self.call),
            FaultKind::Frozen => write!(f, "frozen data on {where_}: {} has not moved", self.call),
            FaultKind::NotFollowing => write!(f, "{where_} does not follow {}", self.call),
            FaultKind::Late { took_us } => write!(f, "{} on {where_} answered after {:.1} ms", self.call, took_us as f64 / 1e3),
        }
    }
}

type OpenFn = unsafe extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void;
type CardFn = unsafe extern "C" fn(*mut c_void) -> i16;
type PortI32Fn = unsafe extern "C" fn(*mut c_void, i32, i32) -> i16;
type PortI32OutFn = unsafe extern "C" fn(*mut c_void, i32, *mut i32) -> i16;
type FingerI32Fn = unsafe extern "C" fn(*mut c_void, i32, i32, i32) -> i16;
type FingerOutFn = unsafe extern "C" fn(*mut c_void, i32, i32, *mut f32) -> i16;

/// The loaded library's functions.
struct Api {
    path: PathBuf,
    abi_version: unsafe extern "C" fn() -> u32,
    open: OpenFn,
    close: unsafe extern "C" fn(*mut c_void),
    init: CardFn,
    board_info: unsafe extern "C" fn(*mut c_void, *mut c_char, usize) -> i16,
    get_counter: unsafe extern "C" fn(*mut c_void, i32, *mut u32) -> i16,
    set_finger_enable: FingerI32Fn,
    set_controller: PortI32Fn,
    set_emergency_stop: PortI32Fn,
    set_thumb_angle: PortI32Fn,
    get_thumb_angle: PortI32OutFn,
    set_thumb_brake: PortI32Fn,
    move_hand: unsafe extern "C" fn(*mut c_void, i32, *const f32, *const f32) -> i16,
    get_joint_angle: FingerOutFn,
    get_joint_speed: FingerOutFn,
    get_joint_torque: FingerOutFn,
    get_finger_tip_ft: FingerOutFn,
    get_temperatures: unsafe extern "C" fn(*mut c_void, i32, *mut f32) -> i16,
    /// Kept last: the functions above point into it.
    _library: libloading::Library,
}

impl Api {
    fn load(path: &Path) -> Result<Self, SahError> {
        if !path.exists() {
            let hint = if path.ends_with("libpreshape_sah_emulator.so") {
                " (no such file: build the emulator with `cargo build --release -p preshape-sah-emulator`, or set [bridge.sah] library)"
            } else {
                " (no such file: [bridge.sah] library names it, relative to the configuration file)"
            };
            return Err(SahError::Load { path: path.into(), reason: "not found".into(), hint });
        }
        // SAFETY: loading a library runs its initialisers; the library is ours (the shim or the
        // emulator) or one the configuration names as implementing preshape_sah.h.
        let library =
            unsafe { libloading::Library::new(path) }.map_err(|e| SahError::Load { path: path.into(), reason: e.to_string(), hint: "" })?;
        macro_rules! sym {
            ($name:literal) => {{
                // SAFETY: the symbol's type is its declaration in preshape_sah.h; the pointer is
                // used only while `library` lives (it is kept in the same struct, dropped last).
                let s = unsafe { library.get::<_>(concat!($name, "\0").as_bytes()) }.map_err(|e| SahError::Symbol {
                    path: path.into(),
                    symbol: $name,
                    reason: e.to_string(),
                })?;
                *s
            }};
        }
        let api = Api {
            path: path.into(),
            abi_version: sym!("psah_abi_version"),
            open: sym!("psah_open"),
            close: sym!("psah_close"),
            init: sym!("psah_init"),
            board_info: sym!("psah_board_info"),
            get_counter: sym!("psah_get_counter"),
            set_finger_enable: sym!("psah_set_finger_enable"),
            set_controller: sym!("psah_set_controller"),
            set_emergency_stop: sym!("psah_set_emergency_stop"),
            set_thumb_angle: sym!("psah_set_thumb_angle"),
            get_thumb_angle: sym!("psah_get_thumb_angle"),
            set_thumb_brake: sym!("psah_set_thumb_brake"),
            move_hand: sym!("psah_move_hand"),
            get_joint_angle: sym!("psah_get_joint_angle"),
            get_joint_speed: sym!("psah_get_joint_speed"),
            get_joint_torque: sym!("psah_get_joint_torque"),
            get_finger_tip_ft: sym!("psah_get_finger_tip_ft"),
            get_temperatures: sym!("psah_get_temperatures"),
            _library: library,
        };
        // SAFETY: a function of no arguments, declared `uint32_t psah_abi_version(void)`.
        let found = unsafe { (api.abi_version)() };
        if found != ABI_VERSION {
            return Err(SahError::Abi { path: path.into(), found });
        }
        Ok(api)
    }
}

/// An open card: closed when dropped.
struct Card {
    api: Arc<Api>,
    ptr: *mut c_void,
}

// SAFETY: the card is used by one thread at a time (the backend's until start, then the driver's
// until it is joined), as preshape_sah.h asks.
unsafe impl Send for Card {}

impl Drop for Card {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from psah_open and is closed once.
        unsafe { (self.api.close)(self.ptr) };
    }
}

/// Result of one call: `Err` carries the code.
fn check(code: i16) -> Result<(), i16> {
    if code < 0 { Err(code) } else { Ok(()) }
}

impl Card {
    fn open(api: Arc<Api>, settings: &str) -> Result<Self, SahError> {
        let text = CString::new(settings).map_err(|e| SahError::Open { path: api.path.clone(), message: e.to_string() })?;
        let mut error = [0 as c_char; 512];
        // SAFETY: a NUL-terminated string and a buffer of error.len() bytes.
        let ptr = unsafe { (api.open)(text.as_ptr(), error.as_mut_ptr(), error.len()) };
        if ptr.is_null() {
            error[error.len() - 1] = 0;
            // SAFETY: NUL-terminated above at the latest.
            let message = unsafe { std::ffi::CStr::from_ptr(error.as_ptr()) }.to_string_lossy().into_owned();
            return Err(SahError::Open { path: api.path.clone(), message });
        }
        Ok(Self { api, ptr })
    }

    // Each wrapper: one call of the ABI on this card (pointers to locals of the right size).
    fn init(&self) -> Result<(), i16> {
        // SAFETY: see the type's Send comment; the card is open.
        check(unsafe { (self.api.init)(self.ptr) })
    }
    fn board_info(&self) -> Result<String, i16> {
        let mut buf = [0 as c_char; 256];
        // SAFETY: a buffer of buf.len() bytes.
        check(unsafe { (self.api.board_info)(self.ptr, buf.as_mut_ptr(), buf.len()) })?;
        buf[buf.len() - 1] = 0;
        // SAFETY: NUL-terminated.
        Ok(unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned())
    }
    fn counter(&self, port: i32) -> Result<u32, i16> {
        let mut c = 0u32;
        // SAFETY: a pointer to a u32.
        check(unsafe { (self.api.get_counter)(self.ptr, port, &mut c) }).map(|()| c)
    }
    fn set_finger_enable(&self, port: i32, finger: i32, on: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_finger_enable)(self.ptr, port, finger, i32::from(on)) })
    }
    fn set_controller(&self, port: i32, mode: i32) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_controller)(self.ptr, port, mode) })
    }
    fn set_emergency_stop(&self, port: i32, stop: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_emergency_stop)(self.ptr, port, i32::from(stop)) })
    }
    fn set_thumb_angle(&self, port: i32, angle: i32) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_thumb_angle)(self.ptr, port, angle) })
    }
    fn thumb_angle(&self, port: i32) -> Result<i32, i16> {
        let mut a = 0i32;
        // SAFETY: a pointer to an i32.
        check(unsafe { (self.api.get_thumb_angle)(self.ptr, port, &mut a) }).map(|()| a)
    }
    fn set_thumb_brake(&self, port: i32, brake: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_thumb_brake)(self.ptr, port, i32::from(brake)) })
    }
    fn move_hand(&self, port: i32, angle: &[f32; 12], speed: &[f32; 12]) -> Result<(), i16> {
        // SAFETY: two arrays of 12 floats, as declared.
        check(unsafe { (self.api.move_hand)(self.ptr, port, angle.as_ptr(), speed.as_ptr()) })
    }
    fn finger<const N: usize>(&self, f: FingerOutFn, port: i32, finger: i32) -> Result<[f32; N], i16> {
        let mut out = [0f32; N];
        // SAFETY: an array of N floats, N as declared for `f` (3, or 6 for the fingertip).
        check(unsafe { f(self.ptr, port, finger, out.as_mut_ptr()) }).map(|()| out)
    }
    fn temperatures(&self, port: i32) -> Result<[f32; 9], i16> {
        let mut out = [0f32; 9];
        // SAFETY: an array of PSAH_TEMPERATURES floats.
        check(unsafe { (self.api.get_temperatures)(self.ptr, port, out.as_mut_ptr()) }).map(|()| out)
    }
}

/// Wire index of a finger's first joint (its abduction); the thumb's base is wire joint 0.
const fn first_joint(finger: usize) -> usize {
    1 + 4 * finger
}

/// `[bridge.sah.<side>]`, ready to convert: `vendor = sign (wire - offset) / unit`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mapping {
    port: i32,
    /// Offset from the finger's first wire joint of the vendor array's entry `i`.
    order: [usize; 3],
    unit: f64,
    sign: [f64; 3],
    offset: [f64; 3],
    thumb_unit: f64,
    thumb_sign: f64,
    thumb_offset: f64,
    torque_scale: f64,
    force_scale: f64,
}

impl Mapping {
    fn of(h: &SahHand) -> Self {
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
    fn angles_to_vendor(&self, q: &[f64; NQ], out: &mut [f32; 12]) {
        for f in 0..FINGERS {
            for i in 0..3 {
                let w = first_joint(f) + self.order[i];
                out[3 * f + i] = (self.sign[i] * (q[w] - self.offset[i]) / self.unit) as f32;
            }
        }
    }

    /// Per-joint speeds (rad/s, wire order) to the vendor's 12 speeds.
    fn speeds_to_vendor(&self, qd: &[f64; NQ], out: &mut [f32; 12]) {
        for f in 0..FINGERS {
            for i in 0..3 {
                out[3 * f + i] = (qd[first_joint(f) + self.order[i]] / self.unit) as f32;
            }
        }
    }

    /// One finger's three vendor values to wire entries: angles (with offsets), or speeds and
    /// torques (`scale` per vendor unit, no offset).
    fn finger_to_wire(&self, f: usize, v: &[f32; 3], scale: f64, with_offset: bool, out: &mut [f64; NQ]) {
        for i in 0..3 {
            let off = if with_offset { self.offset[i] } else { 0.0 };
            out[first_joint(f) + self.order[i]] = self.sign[i] * f64::from(v[i]) * scale + off;
        }
    }

    fn thumb_to_vendor(&self, q0: f64) -> i32 {
        (self.thumb_sign * (q0 - self.thumb_offset) / self.thumb_unit).round() as i32
    }

    fn thumb_to_wire(&self, v: i32) -> f64 {
        self.thumb_sign * f64::from(v) * self.thumb_unit + self.thumb_offset
    }
}

/// What the loop asks of a hand.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HandOrder {
    position: bool,
    q: [f64; NQ],
}

/// Loop -> driver.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Orders {
    hands: [HandOrder; HANDS],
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
struct Readings {
    hands: [Reading; HANDS],
    cycle: u64,
}

/// The driver's knowledge of one hand.
#[derive(Debug, Clone)]
struct DriverHand {
    map: Mapping,
    model: HandModel,
    reading: Reading,
    counter: Option<u32>,
    /// Cycles the counter has not moved, and since which cycle.
    still: u32,
    still_since: u64,
    /// Per finger: since when (`monotonic_ns`) it has been off its command, standing, pressing
    /// nothing.
    off_since: [Option<u64>; FINGERS],
    off_first_cycle: [u64; FINGERS],
    thumb_sent: Option<i32>,
    /// The angles last commanded (wire order), for the follow check.
    commanded: Option<[f64; NQ]>,
    /// Where a hold keeps the hand (set when the hold begins).
    held_at: Option<[f64; NQ]>,
    speed: [f32; 12],
}

/// The driver thread's state: the card, the hands, its ends of the buffers.
struct Driver {
    card: Card,
    hands: [Option<DriverHand>; HANDS],
    orders: Output<Orders>,
    readings: Input<Readings>,
    period: Duration,
    frozen_cycles: u32,
    follow_tolerance_rad: f64,
    follow_timeout_ns: u64,
    /// A call answering later than this loses its hand.
    answer_timeout_ns: u64,
    cycle: u64,
    scratch: [f32; 12],
}

/// A finger presses something when its fingertip feels this, N, or a joint this, N m.
const PRESS_FORCE_N: f64 = 0.5;
const PRESS_TORQUE_NM: f64 = 0.3;
/// A finger standing still moves slower than this, rad/s.
const STILL_RAD_S: f64 = 0.05;

impl Driver {
    /// `psah_init`, then each hand enabled, in position control, released.
    fn bring_up(&mut self) -> Result<(), SahError> {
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

    fn publish(&mut self) {
        let mut r = Readings { cycle: self.cycle, ..Readings::default() };
        for (out, hand) in r.hands.iter_mut().zip(&self.hands) {
            if let Some(hand) = hand {
                *out = hand.reading;
            }
        }
        self.readings.write(r);
    }

    /// Every reading of one hand; the first failing call is the fault.
    fn read(card: &Card, hand: &mut DriverHand, cycle: u64, limit_ns: u64) -> Result<(), Fault> {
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
    fn command(card: &Card, hand: &mut DriverHand, order: &HandOrder, angles: &mut [f32; 12], ask: Asking) -> Result<(), Fault> {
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
    fn judge(&self, hand: &mut DriverHand, now_ns: u64) -> Option<Fault> {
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
    fn hold_and_secure(card: &Card, hand: &mut DriverHand, angles: &mut [f32; 12]) {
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
    fn step(&mut self) {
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
    fn run(mut self, stop: &AtomicBool) -> Self {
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

/// Where the bases come from.
#[derive(Debug)]
enum Bases {
    Mount([Isometry3<f64>; HANDS]),
    Mirror(Box<Mirror>, Box<StateFrame>),
}

/// The SAH backend; see the module docs.
pub struct Sah {
    models: [HandModel; HANDS],
    present: [bool; HANDS],
    orders: Input<Orders>,
    readings: Output<Readings>,
    /// The driver while no thread runs it.
    idle: Option<Driver>,
    thread: Option<JoinHandle<Driver>>,
    stop: Arc<AtomicBool>,
    bases: Bases,
    answer_timeout_ns: u64,
    start: StateFrame,
}

impl std::fmt::Debug for Sah {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sah").field("present", &self.present).field("running", &self.thread.is_some()).finish_non_exhaustive()
    }
}

impl Sah {
    /// Loads the library (`[bridge.sah] library`, or the emulator beside this executable) and
    /// opens the card; nothing is sent to the hands before `start`.
    pub fn new(setup: &Setup) -> Result<Self, SahError> {
        let exe_dir = std::env::current_exe().ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_default();
        Self::with_library(setup, &setup.sah_library(&exe_dir))
    }

    /// Like [`Self::new`] with the library at `path`.
    pub fn with_library(setup: &Setup, path: &Path) -> Result<Self, SahError> {
        let s: &SahConfig = &setup.config.bridge.sah;
        let api = Arc::new(Api::load(path)?);
        let settings = toml::to_string(&setup.sah_emulator_settings())
            .map_err(|e| SahError::Open { path: path.into(), message: format!("writing the emulator's settings: {e}") })?;
        let card = Card::open(api, &settings)?;
        let sides = [&s.right, &s.left];
        let hands: [Option<DriverHand>; HANDS] = std::array::from_fn(|h| {
            let side = sides[h];
            (side.port != 0).then(|| {
                let map = Mapping::of(side);
                let model = setup.hands[h].clone();
                let mut max = [0.0; NQ];
                for (m, j) in max.iter_mut().zip(model.joints()) {
                    *m = j.max_speed_rad_s * s.speed_fraction;
                }
                let mut speed = [0f32; 12];
                map.speeds_to_vendor(&max, &mut speed);
                DriverHand {
                    map,
                    model,
                    reading: Reading::default(),
                    counter: None,
                    still: 0,
                    still_since: 0,
                    off_since: [None; FINGERS],
                    off_first_cycle: [0; FINGERS],
                    thumb_sent: None,
                    commanded: None,
                    held_at: None,
                    speed: speed.map(f32::abs),
                }
            })
        });
        let present = [hands[0].is_some(), hands[1].is_some()];
        let start = StateFrame::at_start(setup);
        let hold = Orders { hands: std::array::from_fn(|h| HandOrder { position: false, q: start.joints.hands[h].position_rad }) };
        let (orders, orders_out) = triple_buffer(&hold);
        let (readings_in, readings) = triple_buffer(&Readings::default());
        let driver = Driver {
            card,
            hands,
            orders: orders_out,
            readings: readings_in,
            period: Duration::from_secs_f64(1.0 / s.rate_hz),
            frozen_cycles: s.frozen_cycles,
            follow_tolerance_rad: s.follow_tolerance_rad,
            follow_timeout_ns: (s.follow_timeout_ms * 1e6) as u64,
            answer_timeout_ns: (s.answer_timeout_ms * 1e6) as u64,
            cycle: 0,
            scratch: [0.0; 12],
        };
        let c = &setup.config;
        let bases = match s.bases {
            SahBases::Mount => Bases::Mount([c.hands.right.base_pose.to_isometry(), c.hands.left.base_pose.to_isometry()]),
            SahBases::Mirror => Bases::Mirror(Box::new(Mirror::new(setup)), Box::new(start)),
        };
        Ok(Self {
            models: setup.hands.clone(),
            present,
            orders,
            readings,
            idle: Some(driver),
            thread: None,
            stop: Arc::new(AtomicBool::new(false)),
            bases,
            answer_timeout_ns: (s.answer_timeout_ms * 1e6) as u64,
            start,
        })
    }

    /// Which sides have a hand on the card (`[bridge.sah.<side>] port` not 0).
    pub fn present(&self) -> [bool; HANDS] {
        self.present
    }

    /// Each hand as the driver last read it (its fault, once lost); `None` for a side without
    /// a hand.
    pub fn reading(&mut self, hand: usize) -> Option<Reading> {
        let r = self.readings.read().hands[hand];
        self.present[hand].then_some(r)
    }

    /// The driver's cycles so far (since the last start).
    pub fn driver_cycle(&mut self) -> u64 {
        self.readings.read().cycle
    }

    fn join(&mut self) -> Result<(), SahError> {
        if let Some(t) = self.thread.take() {
            self.stop.store(true, Ordering::Release);
            self.idle = Some(t.join().map_err(|_| SahError::Panicked)?);
        }
        Ok(())
    }
}

impl Drop for Sah {
    fn drop(&mut self) {
        // The driver holds and secures the hands as it ends; the card closes with it.
        let _ = self.join();
    }
}

impl Backend for Sah {
    type Error = SahError;

    fn start(&mut self) -> Result<(), SahError> {
        if self.thread.is_some() {
            return Ok(());
        }
        let mut driver = self.idle.take().ok_or(SahError::Panicked)?;
        if let Err(e) = driver.bring_up() {
            for hand in driver.hands.iter_mut().flatten() {
                Driver::hold_and_secure(&driver.card, hand, &mut driver.scratch);
            }
            self.idle = Some(driver);
            return Err(e);
        }
        self.stop.store(false, Ordering::Release);
        let stop = Arc::clone(&self.stop);
        let thread = std::thread::Builder::new().name("sah-driver".into()).spawn(move || driver.run(&stop)).map_err(SahError::Thread)?;
        self.thread = Some(thread);
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SahError> {
        self.join()
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), SahError> {
        match &mut self.bases {
            Bases::Mount(poses) => {
                for (h, p) in poses.iter().enumerate() {
                    out.bases.poses[h] = pose_from_iso(p);
                    out.bases.twists[h] = Default::default();
                    out.bases.kind[h] = BaseKind::ArmFlange as u32;
                }
            }
            Bases::Mirror(mirror, scratch) => {
                mirror.read_state(now_ns, scratch)?;
                out.bases = scratch.bases;
            }
        }
        let fresh_after = monotonic_ns().saturating_sub(self.answer_timeout_ns);
        let readings = self.readings.read();
        for h in 0..HANDS {
            let js = &mut out.joints.hands[h];
            if !self.present[h] {
                *js = self.start.joints.hands[h];
                js.valid = 0;
                continue;
            }
            let r = &readings.hands[h];
            js.position_rad = r.q;
            js.velocity_rad_s = r.qd;
            js.torque_nm = r.torque;
            js.fingertip_force_n = r.tip_force;
            js.contact_groups = 0;
            js.valid = u32::from(r.lost.is_none() && r.answered_ns != 0 && (self.thread.is_none() || r.answered_ns >= fresh_after));
        }
        // No camera: nothing seen, nothing held, nothing on the table.
        let header = out.objects.header;
        out.objects = ObjectPoses { header, held_by: -1, ..ObjectPoses::default() };
        out.objects.camera.opening_face = -1;
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), SahError> {
        if let Bases::Mirror(mirror, _) = &mut self.bases {
            mirror.write_command(cmd)?;
        }
        let mut orders = Orders { hands: [HandOrder { position: false, q: [0.0; NQ] }; HANDS] };
        for (h, (o, hc)) in orders.hands.iter_mut().zip(&cmd.hands).enumerate() {
            if let Some((_, q)) = position_target(&self.models[h], hc) {
                *o = HandOrder { position: true, q };
            }
        }
        self.orders.write(orders);
        Ok(())
    }
}

impl Fault {
    fn code(&self) -> i16 {
        match self.kind {
            FaultKind::Error { code } => code,
            _ => -1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_config::DEFAULT_CONFIG;
    use preshape_config::sah::{AngleUnit, SahAngle};

    #[test]
    fn the_mapping_turns_wire_joints_into_the_vendors_angles_and_back() {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let mut side = setup.config.bridge.sah.right.clone();
        side.angle_order = [SahAngle::Pip, SahAngle::Abduction, SahAngle::Flexion];
        side.angle_sign = [1.0, -1.0, 1.0];
        side.angle_offset_rad = [0.1, 0.0, -0.05];
        side.angle_unit = AngleUnit::Deg;
        let m = Mapping::of(&side);
        let mut q = [0.0; NQ];
        for (i, v) in q.iter_mut().enumerate() {
            *v = 0.01 * i as f64;
        }
        let mut vendor = [0f32; 12];
        m.angles_to_vendor(&q, &mut vendor);
        // The index finger (wire 5 abduction, 6 flexion, 7 pip) in vendor order pip, abd, flex.
        assert!((f64::from(vendor[3]) - (0.07 - 0.1f64).to_degrees()).abs() < 1e-4, "pip first: {}", vendor[3]);
        assert!((f64::from(vendor[4]) + 0.05f64.to_degrees()).abs() < 1e-4, "abduction turned: {}", vendor[4]);
        assert!((f64::from(vendor[5]) - 0.11f64.to_degrees()).abs() < 1e-4, "flexion with its offset: {}", vendor[5]);
        let mut back = [0.0; NQ];
        for f in 0..FINGERS {
            let v = [vendor[3 * f], vendor[3 * f + 1], vendor[3 * f + 2]];
            m.finger_to_wire(f, &v, m.unit, true, &mut back);
        }
        for f in 0..FINGERS {
            for k in 0..3 {
                let w = first_joint(f) + k;
                assert!((back[w] - q[w]).abs() < 1e-6, "joint {w}: {} back as {}", q[w], back[w]);
            }
        }
        assert!((m.thumb_to_wire(m.thumb_to_vendor(0.5)) - 0.5).abs() < 0.5f64.to_radians() + 1e-9, "the thumb base within a degree");
    }

    #[test]
    fn every_symbol_the_backend_resolves_is_declared_in_the_header() {
        let header = include_str!("../sah/preshape_sah.h");
        for s in SYMBOLS {
            assert!(header.contains(&format!(" {s}(")) || header.contains(&format!("*{s}(")), "{s} is not declared in preshape_sah.h");
        }
    }
}

//! The vendor's library behind `preshape_sah.h`, loaded at run time (`libloading`), and the card
//! it opens: every call of the C ABI, each answering a vendor code.

use std::ffi::{CString, c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::SahError;

/// `PSAH_ABI_VERSION` this bridge was written for.
pub const ABI_VERSION: u32 = 1;
pub(super) const CONTROLLER_RESET: i32 = 0;
pub(super) const CONTROLLER_POSITION: i32 = 2;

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

pub(super) type OpenFn = unsafe extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void;
pub(super) type CardFn = unsafe extern "C" fn(*mut c_void) -> i16;
pub(super) type PortI32Fn = unsafe extern "C" fn(*mut c_void, i32, i32) -> i16;
pub(super) type PortI32OutFn = unsafe extern "C" fn(*mut c_void, i32, *mut i32) -> i16;
pub(super) type FingerI32Fn = unsafe extern "C" fn(*mut c_void, i32, i32, i32) -> i16;
pub(super) type FingerOutFn = unsafe extern "C" fn(*mut c_void, i32, i32, *mut f32) -> i16;

/// The loaded library's functions.
pub(super) struct Api {
    pub(super) path: PathBuf,
    pub(super) abi_version: unsafe extern "C" fn() -> u32,
    pub(super) open: OpenFn,
    pub(super) close: unsafe extern "C" fn(*mut c_void),
    pub(super) init: CardFn,
    pub(super) board_info: unsafe extern "C" fn(*mut c_void, *mut c_char, usize) -> i16,
    pub(super) get_counter: unsafe extern "C" fn(*mut c_void, i32, *mut u32) -> i16,
    pub(super) set_finger_enable: FingerI32Fn,
    pub(super) set_controller: PortI32Fn,
    pub(super) set_emergency_stop: PortI32Fn,
    pub(super) set_thumb_angle: PortI32Fn,
    pub(super) get_thumb_angle: PortI32OutFn,
    pub(super) set_thumb_brake: PortI32Fn,
    pub(super) move_hand: unsafe extern "C" fn(*mut c_void, i32, *const f32, *const f32) -> i16,
    pub(super) get_joint_angle: FingerOutFn,
    pub(super) get_joint_speed: FingerOutFn,
    pub(super) get_joint_torque: FingerOutFn,
    pub(super) get_finger_tip_ft: FingerOutFn,
    pub(super) get_temperatures: unsafe extern "C" fn(*mut c_void, i32, *mut f32) -> i16,
    /// Kept last: the functions above point into it.
    pub(super) _library: libloading::Library,
}

impl Api {
    pub(super) fn load(path: &Path) -> Result<Self, SahError> {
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
pub(super) struct Card {
    pub(super) api: Arc<Api>,
    pub(super) ptr: *mut c_void,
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
pub(super) fn check(code: i16) -> Result<(), i16> {
    if code < 0 { Err(code) } else { Ok(()) }
}

impl Card {
    pub(super) fn open(api: Arc<Api>, settings: &str) -> Result<Self, SahError> {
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
    pub(super) fn init(&self) -> Result<(), i16> {
        // SAFETY: see the type's Send comment; the card is open.
        check(unsafe { (self.api.init)(self.ptr) })
    }
    pub(super) fn board_info(&self) -> Result<String, i16> {
        let mut buf = [0 as c_char; 256];
        // SAFETY: a buffer of buf.len() bytes.
        check(unsafe { (self.api.board_info)(self.ptr, buf.as_mut_ptr(), buf.len()) })?;
        buf[buf.len() - 1] = 0;
        // SAFETY: NUL-terminated.
        Ok(unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned())
    }
    pub(super) fn counter(&self, port: i32) -> Result<u32, i16> {
        let mut c = 0u32;
        // SAFETY: a pointer to a u32.
        check(unsafe { (self.api.get_counter)(self.ptr, port, &mut c) }).map(|()| c)
    }
    pub(super) fn set_finger_enable(&self, port: i32, finger: i32, on: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_finger_enable)(self.ptr, port, finger, i32::from(on)) })
    }
    pub(super) fn set_controller(&self, port: i32, mode: i32) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_controller)(self.ptr, port, mode) })
    }
    pub(super) fn set_emergency_stop(&self, port: i32, stop: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_emergency_stop)(self.ptr, port, i32::from(stop)) })
    }
    pub(super) fn set_thumb_angle(&self, port: i32, angle: i32) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_thumb_angle)(self.ptr, port, angle) })
    }
    pub(super) fn thumb_angle(&self, port: i32) -> Result<i32, i16> {
        let mut a = 0i32;
        // SAFETY: a pointer to an i32.
        check(unsafe { (self.api.get_thumb_angle)(self.ptr, port, &mut a) }).map(|()| a)
    }
    pub(super) fn set_thumb_brake(&self, port: i32, brake: bool) -> Result<(), i16> {
        // SAFETY: plain values.
        check(unsafe { (self.api.set_thumb_brake)(self.ptr, port, i32::from(brake)) })
    }
    pub(super) fn move_hand(&self, port: i32, angle: &[f32; 12], speed: &[f32; 12]) -> Result<(), i16> {
        // SAFETY: two arrays of 12 floats, as declared.
        check(unsafe { (self.api.move_hand)(self.ptr, port, angle.as_ptr(), speed.as_ptr()) })
    }
    pub(super) fn finger<const N: usize>(&self, f: FingerOutFn, port: i32, finger: i32) -> Result<[f32; N], i16> {
        let mut out = [0f32; N];
        // SAFETY: an array of N floats, N as declared for `f` (3, or 6 for the fingertip).
        check(unsafe { f(self.ptr, port, finger, out.as_mut_ptr()) }).map(|()| out)
    }
    pub(super) fn temperatures(&self, port: i32) -> Result<[f32; 9], i16> {
        let mut out = [0f32; 9];
        // SAFETY: an array of PSAH_TEMPERATURES floats.
        check(unsafe { (self.api.get_temperatures)(self.ptr, port, out.as_mut_ptr()) }).map(|()| out)
    }
}

//! The C ABI of `preshape_sah.h` over [`Card`]: pointer checks, the vendor's units in `f32`, and no
//! unwinding across the boundary (a panic becomes `PSAH_E_EXCEPTION`).

use std::ffi::{CStr, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::{Card, abi};

/// The opaque `psah_card` of the header.
type PsahCard = Card;

/// Runs `f` on the card: a null card is `E_NULL`, a panic `E_EXCEPTION`.
fn with_card(card: *mut PsahCard, f: impl FnOnce(&mut Card) -> Result<i16, i16>) -> i16 {
    // SAFETY: a non-null card is one psah_open returned and psah_close has not freed; the header
    // says the card is driven from one thread.
    let Some(card) = (unsafe { card.as_mut() }) else { return abi::E_NULL };
    catch_unwind(AssertUnwindSafe(|| f(card).unwrap_or_else(|code| code))).unwrap_or(abi::E_EXCEPTION)
}

/// Writes `v` through `out`; `E_NULL` for a null pointer.
fn put<T: Copy>(out: *mut T, v: T) -> Result<i16, i16> {
    if out.is_null() {
        return Err(abi::E_NULL);
    }
    // SAFETY: the caller passes a pointer to a writable T (the header's contract).
    unsafe { out.write(v) };
    Ok(0)
}

/// Reads `N` values from `p`; `E_NULL` for a null pointer.
fn get<const N: usize>(p: *const f32) -> Result<[f32; N], i16> {
    if p.is_null() {
        return Err(abi::E_NULL);
    }
    // SAFETY: the header's contract: `p` points at N readable floats.
    Ok(unsafe { p.cast::<[f32; N]>().read_unaligned() })
}

fn put_array<const N: usize>(out: *mut f32, v: [f32; N]) -> Result<i16, i16> {
    put(out.cast::<[f32; N]>(), v)
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_abi_version() -> u32 {
    abi::ABI_VERSION
}

/// # Safety
/// `settings` is null or a NUL-terminated string; `error` is null or `error_len` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn psah_open(settings: *const c_char, error: *mut c_char, error_len: usize) -> *mut PsahCard {
    let text = if settings.is_null() {
        Ok(String::new())
    } else {
        // SAFETY: the caller passes a NUL-terminated string.
        unsafe { CStr::from_ptr(settings) }.to_str().map(str::to_owned).map_err(|e| format!("the settings are not UTF-8: {e}"))
    };
    let card = catch_unwind(|| text.and_then(|t| Card::open(&t))).unwrap_or_else(|_| Err("the emulator panicked while opening".into()));
    match card {
        Ok(card) => Box::into_raw(Box::new(card)),
        Err(message) => {
            if !error.is_null() && error_len > 0 {
                let bytes = message.as_bytes();
                let n = bytes.len().min(error_len - 1);
                // SAFETY: `error` has error_len writable bytes; n + 1 <= error_len.
                unsafe {
                    std::ptr::copy_nonoverlapping(bytes.as_ptr(), error.cast::<u8>(), n);
                    error.add(n).write(0);
                }
            }
            std::ptr::null_mut()
        }
    }
}

/// # Safety
/// `card` is null or a card from `psah_open`, not used afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn psah_close(card: *mut PsahCard) {
    if !card.is_null() {
        // SAFETY: the card came from Box::into_raw in psah_open and is freed once.
        drop(unsafe { Box::from_raw(card) });
    }
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_init(card: *mut PsahCard) -> i16 {
    with_card(card, |c| Ok(c.init()))
}

/// # Safety
/// `info` is null or `len` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn psah_board_info(card: *mut PsahCard, info: *mut c_char, len: usize) -> i16 {
    with_card(card, |c| {
        if info.is_null() || len == 0 {
            return Err(abi::E_NULL);
        }
        if !c.initialised {
            return Err(abi::E_NOT_INIT);
        }
        let text = c.board_info();
        let n = text.len().min(len - 1);
        // SAFETY: `info` has len writable bytes; n + 1 <= len.
        unsafe {
            std::ptr::copy_nonoverlapping(text.as_ptr(), info.cast::<u8>(), n);
            info.add(n).write(0);
        }
        Ok(0)
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_counter(card: *mut PsahCard, port: i32, counter: *mut u32) -> i16 {
    with_card(card, |c| put(counter, c.counter(port)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_finger_enable(card: *mut PsahCard, port: i32, finger: i32, enable: i32) -> i16 {
    with_card(card, |c| c.set_finger_enable(port, finger, enable != 0).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_finger_enable(card: *mut PsahCard, port: i32, finger: i32, enable: *mut i32) -> i16 {
    with_card(card, |c| put(enable, i32::from(c.finger_enable(port, finger)?)))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_controller(card: *mut PsahCard, port: i32, mode: i32) -> i16 {
    with_card(card, |c| c.set_controller(port, mode).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_controller(card: *mut PsahCard, port: i32, mode: *mut i32) -> i16 {
    with_card(card, |c| put(mode, c.controller(port)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_emergency_stop(card: *mut PsahCard, port: i32, stop: i32) -> i16 {
    with_card(card, |c| c.set_emergency_stop(port, stop != 0).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_emergency_stop(card: *mut PsahCard, port: i32, stop: *mut i32) -> i16 {
    with_card(card, |c| put(stop, i32::from(c.emergency_stop(port)?)))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_thumb_angle(card: *mut PsahCard, port: i32, angle: i32) -> i16 {
    with_card(card, |c| c.set_thumb_angle(port, angle).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_thumb_angle(card: *mut PsahCard, port: i32, angle: *mut i32) -> i16 {
    with_card(card, |c| put(angle, c.thumb_angle(port)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_thumb_brake(card: *mut PsahCard, port: i32, brake: i32) -> i16 {
    with_card(card, |c| c.set_thumb_brake(port, brake != 0).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_move_finger(card: *mut PsahCard, port: i32, finger: i32, angle: *const f32, speed: *const f32) -> i16 {
    with_card(card, |c| c.move_finger("psah_move_finger", port, finger, &get(angle)?, &get(speed)?).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_move_hand(card: *mut PsahCard, port: i32, angle: *const f32, speed: *const f32) -> i16 {
    with_card(card, |c| c.move_hand(port, &get(angle)?, &get(speed)?).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_velocity_limits(card: *mut PsahCard, port: i32, finger: i32, max: *const f32) -> i16 {
    with_card(card, |c| c.set_velocity_limits(port, finger, &get(max)?).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_set_position_limits(card: *mut PsahCard, port: i32, finger: i32, min: *const f32, max: *const f32) -> i16 {
    with_card(card, |c| c.set_position_limits(port, finger, &get(min)?, &get(max)?).map(|()| 0))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_joint_angle(card: *mut PsahCard, port: i32, finger: i32, angle: *mut f32) -> i16 {
    with_card(card, |c| put_array(angle, c.finger_reading("psah_get_joint_angle", port, finger, 0)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_joint_speed(card: *mut PsahCard, port: i32, finger: i32, speed: *mut f32) -> i16 {
    with_card(card, |c| put_array(speed, c.finger_reading("psah_get_joint_speed", port, finger, 1)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_joint_torque(card: *mut PsahCard, port: i32, finger: i32, torque: *mut f32) -> i16 {
    with_card(card, |c| put_array(torque, c.finger_reading("psah_get_joint_torque", port, finger, 2)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_finger_tip_ft(card: *mut PsahCard, port: i32, finger: i32, ft: *mut f32) -> i16 {
    with_card(card, |c| put_array(ft, c.finger_tip_ft(port, finger)?))
}

#[unsafe(no_mangle)]
pub extern "C" fn psah_get_temperatures(card: *mut PsahCard, port: i32, temperature: *mut f32) -> i16 {
    with_card(card, |c| put_array(temperature, c.temperatures(port)?))
}

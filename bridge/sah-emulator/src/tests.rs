use std::thread::sleep;
use std::time::Duration;

use preshape_config::sah::{HeldBox, SahFault, SahFaultKind};
use preshape_config::{DEFAULT_CONFIG, Setup};
use preshape_model::{Finger, NQ};

use super::*;

fn setup() -> Setup {
    Setup::load(DEFAULT_CONFIG).expect("default config")
}

fn card_with(setup: &Setup) -> Card {
    let text = toml::to_string(&setup.sah_emulator_settings()).expect("settings serialize");
    Card::open(&text).expect("card opens")
}

/// Init, the four fingers enabled, the position controller, the emergency stop and the thumb
/// brake released: what the backend's start does.
fn started(card: &mut Card, port: i32) {
    assert_eq!(card.init(), 0);
    for f in 0..4 {
        card.set_finger_enable(port, f, true).expect("enable");
    }
    card.set_controller(port, abi::CONTROLLER_POSITION).expect("controller");
    card.set_emergency_stop(port, false).expect("estop off");
    card.set_thumb_brake(port, false).expect("brake off");
}

const MS: Duration = Duration::from_millis(1);

#[test]
fn nothing_moves_before_the_start_sequence_and_a_finger_then_follows_within_its_speed() {
    let s = setup();
    let mut card = card_with(&s);
    assert_eq!(card.counter(1), Err(abi::E_NOT_INIT), "calls before psah_init are refused");
    assert_eq!(card.init(), 0);
    let start = card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles");
    // Targets before the controller and the emergency stop allow motion: nothing moves.
    let target = [5.0f32, 40.0, 30.0];
    card.move_finger("psah_move_finger", 1, 2, &target, &[0.0; 3]).expect("move");
    sleep(50 * MS);
    assert_eq!(card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles"), start, "moved in reset, estop on");
    started(&mut card, 1);
    card.move_finger("psah_move_finger", 1, 2, &target, &[20.0; 3]).expect("move");
    let t0 = Instant::now();
    sleep(100 * MS);
    let mid = card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles");
    let limit = 20.0 * (t0.elapsed().as_secs_f64() + 0.01);
    assert!((mid[1] - start[1]).abs() as f64 <= limit, "flexion moved {} deg faster than 20 deg/s", mid[1] - start[1]);
    assert!(mid[1] > start[1], "the flexion does not move toward its target");
    card.move_finger("psah_move_finger", 1, 2, &target, &[0.0; 3]).expect("move at full speed");
    sleep(400 * MS);
    let end = card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles");
    for (a, t) in end.iter().zip(target) {
        assert!((a - t).abs() < 1e-3, "angle {a} did not reach {t}");
    }
    let c1 = card.counter(1).expect("counter");
    sleep(5 * MS);
    assert!(card.counter(1).expect("counter") > c1, "the counter runs");
    // The other port's hand was never started.
    assert_eq!(card.controller(2), Ok(abi::CONTROLLER_RESET));
    assert_eq!(card.emergency_stop(2), Ok(true));
}

#[test]
fn a_finger_closing_on_the_held_box_stops_at_its_face_and_its_fingertip_feels_the_grip() {
    let mut s = setup();
    let model = &s.hands[0];
    let (open, mut half, mut closed) = (model.open(), model.open(), model.open());
    let (flex, pip) = (first_joint(1) + 1, first_joint(1) + 2);
    let j = model.joints();
    half[flex] = 0.5 * (j[flex].lower_rad + j[flex].upper_rad);
    half[pip] = 0.5 * (j[pip].lower_rad + j[pip].upper_rad);
    closed[flex] = j[flex].upper_rad;
    closed[pip] = j[pip].upper_rad;
    let tip = |q: &[f64; NQ]| {
        let mut q = *q;
        model.apply_coupling(&mut q);
        let mut frames = model.new_frames();
        model.forward(&Isometry3::identity(), &q, &mut frames);
        model.fingertip(&frames, Finger::Index)
    };
    let (t_open, t_half, t_closed) = (tip(&open), tip(&half), tip(&closed));
    let dir = (t_closed - t_half).normalize();
    let center = t_half + dir * 0.02;
    assert!((t_open - center).abs().max() > 0.02, "the open fingertip starts outside the box");
    s.config.bridge.sah.emulator.right_box = Some(HeldBox { center_m: center.coords.into(), half_m: [0.02; 3], rpy_rad: [0.0; 3] });
    let mut card = card_with(&s);
    started(&mut card, 1);
    let deg = |r: f64| r.to_degrees() as f32;
    let target = [deg(open[first_joint(1)]), deg(closed[flex]), deg(closed[pip])];
    card.move_finger("psah_move_finger", 1, 1, &target, &[0.0; 3]).expect("close the index");
    card.move_finger("psah_move_finger", 1, 3, &target, &[0.0; 3]).expect("close the ring finger");
    sleep(600 * MS);
    let got = card.finger_reading("psah_get_joint_angle", 1, 1, 0).expect("angles");
    assert!(got[1] < target[1] - 5.0, "the index went through the box to {} deg (target {})", got[1], target[1]);
    let ft = card.finger_tip_ft(1, 1).expect("fingertip");
    let force = Vector3::new(ft[0], ft[1], ft[2]).norm();
    assert!(force > 1.0, "the index's fingertip feels {force} N pressing the box");
    let torque = card.finger_reading("psah_get_joint_torque", 1, 1, 2).expect("torques");
    assert!(torque.iter().any(|t| t.abs() > 0.05), "the index's joints feel nothing: {torque:?}");
    // The ring finger closes beside the box, on air.
    let ring = card.finger_reading("psah_get_joint_angle", 1, 3, 0).expect("angles");
    assert!((ring[1] - target[1]).abs() < 1e-3, "the ring finger stopped at {} deg on nothing", ring[1]);
    let ft = card.finger_tip_ft(1, 3).expect("fingertip");
    assert_eq!(ft, [0.0; 6], "the ring finger's fingertip feels nothing");
}

fn with_fault(kind: SahFaultKind, finger: Option<i32>, call: Option<&str>) -> Card {
    let mut s = setup();
    s.config.bridge.sah.emulator.faults =
        vec![SahFault { kind, port: 1, finger, call: call.map(str::to_owned), after_ms: 100.0, code: -7, delay_ms: 0.0 }];
    let mut card = card_with(&s);
    started(&mut card, 1);
    started_port2(&mut card);
    card
}

fn started_port2(card: &mut Card) {
    for f in 0..4 {
        card.set_finger_enable(2, f, true).expect("enable");
    }
    card.set_controller(2, abi::CONTROLLER_POSITION).expect("controller");
    card.set_emergency_stop(2, false).expect("estop off");
}

#[test]
fn an_injected_error_fails_its_call_on_its_port_and_finger_from_its_time_on() {
    let mut card = with_fault(SahFaultKind::Error, Some(2), Some("psah_get_joint_angle"));
    assert!(card.finger_reading("psah_get_joint_angle", 1, 2, 0).is_ok(), "before after_ms");
    sleep(120 * MS);
    assert_eq!(card.finger_reading("psah_get_joint_angle", 1, 2, 0), Err(-7));
    assert!(card.finger_reading("psah_get_joint_angle", 1, 1, 0).is_ok(), "another finger");
    assert!(card.finger_reading("psah_get_joint_angle", 2, 2, 0).is_ok(), "the other port");
    assert!(card.finger_reading("psah_get_joint_speed", 1, 2, 1).is_ok(), "another call");
}

#[test]
fn a_disconnected_port_fails_every_call_and_the_other_port_goes_on() {
    let mut card = with_fault(SahFaultKind::Disconnect, None, None);
    sleep(120 * MS);
    assert_eq!(card.counter(1), Err(-7));
    assert_eq!(card.move_hand(1, &[0.0; 12], &[0.0; 12]), Err(-7));
    assert_eq!(card.temperatures(1), Err(-7));
    assert!(card.counter(2).is_ok());
}

#[test]
fn frozen_data_stops_the_counter_and_every_reading_while_the_calls_succeed() {
    let mut card = with_fault(SahFaultKind::Frozen, None, None);
    sleep(120 * MS);
    let (c, a) = (card.counter(1).expect("counter"), card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles"));
    card.move_finger("psah_move_finger", 1, 2, &[5.0, 40.0, 30.0], &[0.0; 3]).expect("the move is accepted");
    sleep(100 * MS);
    assert_eq!(card.counter(1), Ok(c), "the counter stopped");
    assert_eq!(card.finger_reading("psah_get_joint_angle", 1, 2, 0), Ok(a), "the angles stopped");
    let c2 = card.counter(2).expect("counter");
    sleep(5 * MS);
    assert!(card.counter(2).expect("counter") > c2, "the other port's counter runs");
}

#[test]
fn a_stuck_finger_stops_following_while_the_others_do() {
    let mut card = with_fault(SahFaultKind::StuckFinger, Some(2), None);
    sleep(120 * MS);
    let stuck = card.finger_reading("psah_get_joint_angle", 1, 2, 0).expect("angles");
    let target = [5.0f32, 40.0, 30.0];
    for f in [1, 2] {
        card.move_finger("psah_move_finger", 1, f, &target, &[0.0; 3]).expect("move");
    }
    sleep(400 * MS);
    assert_eq!(card.finger_reading("psah_get_joint_angle", 1, 2, 0), Ok(stuck), "the stuck finger moved");
    let free = card.finger_reading("psah_get_joint_angle", 1, 1, 0).expect("angles");
    assert!((free[1] - target[1]).abs() < 1e-3, "the free finger did not follow: {free:?}");
}

#[test]
fn the_c_abi_refuses_bad_pointers_and_reports_bad_settings() {
    use std::ffi::CString;
    let mut error = [0 as std::ffi::c_char; 256];
    let bad = CString::new("ports = 3").expect("no NUL");
    // SAFETY: valid strings and buffer.
    let card = unsafe { ffi::psah_open(bad.as_ptr(), error.as_mut_ptr(), error.len()) };
    assert!(card.is_null());
    // SAFETY: psah_open NUL-terminated the buffer.
    let message = unsafe { std::ffi::CStr::from_ptr(error.as_ptr()) }.to_string_lossy().into_owned();
    assert!(message.contains("the emulator's settings"), "{message}");
    assert_eq!(ffi::psah_init(std::ptr::null_mut()), abi::E_NULL);
    let text = CString::new(toml::to_string(&setup().sah_emulator_settings()).expect("toml")).expect("no NUL");
    // SAFETY: valid strings and buffer.
    let card = unsafe { ffi::psah_open(text.as_ptr(), error.as_mut_ptr(), error.len()) };
    assert!(!card.is_null());
    assert_eq!(ffi::psah_init(card), 0);
    assert_eq!(ffi::psah_get_joint_angle(card, 1, 0, std::ptr::null_mut()), abi::E_NULL);
    assert_eq!(ffi::psah_get_joint_angle(card, 3, 0, [0.0f32; 3].as_mut_ptr()), abi::E_ARGUMENT, "port 3");
    assert_eq!(ffi::psah_get_joint_angle(card, 1, 4, [0.0f32; 3].as_mut_ptr()), abi::E_ARGUMENT, "finger 4");
    let mut angles = [f32::NAN; 3];
    assert_eq!(ffi::psah_get_joint_angle(card, 1, 0, angles.as_mut_ptr()), 0);
    assert!(angles.iter().all(|a| a.is_finite()));
    // SAFETY: the card came from psah_open.
    unsafe { ffi::psah_close(card) };
}

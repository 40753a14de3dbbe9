//! The SAH backend against the emulator of the vendor's API: the conformance suite every backend
//! passes, a wrong angle order seen for what it is, and each injected fault ending in a hold.
//!
//! The emulator (`libpreshape_sah_emulator.so`) is found beside the test binary's folder, where
//! `cargo build --workspace --lib` (README, "Test") puts it.

use std::time::{Duration, Instant};

use preshape_bridge::conformance::{self, CountingAllocator, Options};
use preshape_bridge::sah::{FaultKind, Sah};
use preshape_bridge::{Backend, StateFrame};
use preshape_config::sah::{SahAngle, SahFault, SahFaultKind};
use preshape_config::{DEFAULT_CONFIG, Setup};
use preshape_interfaces::{Command, CommandMode, HANDS};
use preshape_model::wire::pose_from_iso;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn setup() -> Setup {
    Setup::load(DEFAULT_CONFIG).expect("default config")
}

fn sah(setup: &Setup) -> Sah {
    Sah::new(setup).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_sah_backend_on_the_emulator_conforms() {
    // A device: real time, and the thumb base reports whole degrees.
    let options = Options { virtual_time: false, resolution_rad: 1f64.to_radians(), ..Options::default() };
    let report = conformance::run("sah", &setup(), &options, sah);
    println!("{report}");
    report.assert_passed();
}

/// A position command for both hands: the middle finger of each flexed (PIP 0.8 rad), at the
/// hands' start bases.
fn flex_middle(setup: &Setup) -> Command {
    let mut cmd = Command::default();
    for (h, (_, hand)) in setup.config.hands.iter().into_iter().enumerate().take(HANDS) {
        let hc = &mut cmd.hands[h];
        hc.mode = CommandMode::Position as u32;
        hc.joint_position_rad = setup.hands[h].open();
        hc.joint_position_rad[10] = 0.6;
        hc.joint_position_rad[11] = 0.8;
        hc.base_target = pose_from_iso(&hand.base_pose.to_isometry());
    }
    cmd
}

/// Runs the backend in real time at 1 kHz for `s` seconds with `cmd`; calls `each` per cycle
/// with the frame and the driver's cycle.
fn run(b: &mut Sah, cmd: &Command, s: f64, mut each: impl FnMut(&StateFrame, u64)) -> StateFrame {
    let mut f = StateFrame::default();
    let t0 = Instant::now();
    let mut k = 0u64;
    while t0.elapsed().as_secs_f64() < s {
        b.write_command(cmd).expect("command");
        b.read_state(k * 1_000_000, &mut f).expect("state");
        let cycle = b.driver_cycle();
        each(&f, cycle);
        k += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    f
}

#[test]
fn a_hand_whose_angles_come_in_another_order_than_configured_goes_elsewhere() {
    // The emulated hand sends (flexion, abduction, pip); the bridge is told (abduction, flexion,
    // pip): the commanded flexion lands on the abduction, which its range clamps.
    let mut s = setup();
    s.config.bridge.sah.emulator.angle_order = [SahAngle::Flexion, SahAngle::Abduction, SahAngle::Pip];
    let cmd = flex_middle(&s);
    let mut b = sah(&s);
    b.start().expect("start");
    let f = run(&mut b, &cmd, 0.8, |_, _| {});
    b.stop().expect("stop");
    let q = f.joints.hands[0].position_rad;
    assert!((q[10] - 0.6).abs() > 0.2, "the middle flexion reached {} with a wrong order", q[10]);
    let mut s = setup();
    s.config.bridge.sah.right.angle_order = [SahAngle::Flexion, SahAngle::Abduction, SahAngle::Pip];
    s.config.bridge.sah.emulator.angle_order = s.config.bridge.sah.right.angle_order;
    s.config.bridge.sah.left.angle_order = s.config.bridge.sah.right.angle_order;
    let mut b = sah(&s);
    b.start().expect("start");
    let f = run(&mut b, &cmd, 0.8, |_, _| {});
    b.stop().expect("stop");
    let q = f.joints.hands[0].position_rad;
    assert!((q[10] - 0.6).abs() < 0.01 && (q[11] - 0.8).abs() < 0.01, "with the order configured: flexion {}, pip {}", q[10], q[11]);
    assert!((q[12] - q[11]).abs() < 1e-9, "the DIP is reported as its PIP");
}

/// Injects `fault` on the right hand (port 1) and checks that the hand is declared lost within
/// three of the driver's cycles of its first bad answer (`NotFollowing`: of its timeout), that
/// the bridge reports it `valid = 0` from the first cycle that knows, and that the left hand goes
/// on.
fn fault_ends_in_a_hold(
    kind: SahFaultKind,
    finger: Option<i32>,
    call: Option<&str>,
    after_ms: f64,
    expect: impl Fn(&preshape_bridge::sah::Fault),
) {
    let mut s = setup();
    s.config.bridge.sah.emulator.faults =
        vec![SahFault { kind, port: 1, finger, call: call.map(str::to_owned), after_ms, code: -7, delay_ms: 0.0 }];
    let cmd = flex_middle(&s);
    let mut b = sah(&s);
    b.start().expect("start");
    let mut seen: Vec<(u64, u32, u32)> = Vec::with_capacity(4000);
    run(&mut b, &cmd, 1.2, |f, cycle| seen.push((cycle, f.joints.hands[0].valid, f.joints.hands[1].valid)));
    let fault = b.reading(0).and_then(|r| r.lost).unwrap_or_else(|| panic!("{kind:?}: the right hand was never lost"));
    b.stop().expect("stop");
    println!("{kind:?}: {fault} (first bad answer in driver cycle {}, declared in {})", fault.first_bad_cycle, fault.declared_cycle);
    assert_eq!((fault.port, fault.finger), (1, finger.or(fault.finger)), "{fault}");
    expect(&fault);
    if fault.kind != FaultKind::NotFollowing {
        let late = fault.declared_cycle - fault.first_bad_cycle;
        assert!(late <= 3, "{kind:?}: declared {late} driver cycles after the first bad answer");
    }
    let first_known = seen.iter().position(|(c, _, _)| *c >= fault.declared_cycle).expect("the loop saw the declaring cycle");
    assert!(seen[first_known..].iter().all(|(_, v, _)| *v == 0), "{kind:?}: the right hand reported valid after its fault");
    assert!(seen[..first_known].iter().filter(|(c, _, _)| *c > 2).all(|(_, v, _)| *v == 1), "{kind:?}: invalid before the fault");
    assert!(seen.iter().filter(|(c, _, _)| *c > 2).all(|(_, _, v)| *v == 1), "{kind:?}: the left hand was lost too");
}

#[test]
fn a_failing_call_loses_its_hand_with_the_call_port_and_finger() {
    fault_ends_in_a_hold(SahFaultKind::Error, Some(2), Some("psah_get_joint_angle"), 300.0, |f| {
        assert_eq!((f.kind, f.call), (FaultKind::Error { code: -7 }, "psah_get_joint_angle"));
        assert_eq!(f.to_string(), "psah_get_joint_angle on port 1 finger 2 (middle) returned -7");
    });
}

#[test]
fn a_disconnected_port_loses_its_hand() {
    fault_ends_in_a_hold(SahFaultKind::Disconnect, None, None, 300.0, |f| {
        assert_eq!(f.kind, FaultKind::Error { code: -7 });
    });
}

#[test]
fn frozen_data_loses_its_hand() {
    fault_ends_in_a_hold(SahFaultKind::Frozen, None, None, 300.0, |f| {
        assert_eq!((f.kind, f.call), (FaultKind::Frozen, "psah_get_counter"));
    });
}

#[test]
fn a_finger_that_stops_following_loses_its_hand() {
    // The middle finger sticks 10 ms after the card opened, before the start has moved it: it
    // stands off its command.
    fault_ends_in_a_hold(SahFaultKind::StuckFinger, Some(2), None, 10.0, |f| {
        assert_eq!((f.kind, f.finger), (FaultKind::NotFollowing, Some(2)));
    });
}

#[test]
fn a_missing_library_is_named_with_how_to_build_it() {
    let mut s = setup();
    s.config.bridge.sah.library = "no/such/libpreshape_sah_emulator.so".into();
    let e = Sah::new(&s).expect_err("no library");
    let text = e.to_string();
    assert!(text.contains("no/such/libpreshape_sah_emulator.so") && text.contains("cargo build"), "{text}");
}

/// A call the card hangs in (80 ms, beyond the 50 ms answer timeout): while the driver waits,
/// the loop reports the hand `valid = 0` (its reading grows old); once the call returns, the
/// driver declares the hand lost naming the late call, port and finger, and holds it; the left
/// hand, whose calls waited behind the hung one, comes back.
#[test]
fn a_call_that_answers_too_late_loses_its_hand_naming_the_call() {
    let mut s = setup();
    s.config.bridge.sah.emulator.faults = vec![SahFault {
        kind: SahFaultKind::Slow,
        port: 1,
        finger: Some(1),
        call: Some("psah_get_joint_speed".into()),
        after_ms: 300.0,
        code: -7,
        delay_ms: 80.0,
    }];
    let cmd = flex_middle(&s);
    let mut b = sah(&s);
    b.start().expect("start");
    let mut seen: Vec<(u32, u32)> = Vec::with_capacity(4000);
    let f = run(&mut b, &cmd, 1.0, |f, _| seen.push((f.joints.hands[0].valid, f.joints.hands[1].valid)));
    let fault = b.reading(0).and_then(|r| r.lost).expect("the right hand was lost");
    b.stop().expect("stop");
    assert!(matches!(fault.kind, FaultKind::Late { took_us } if took_us >= 80_000), "{fault}");
    assert_eq!((fault.call, fault.port, fault.finger), ("psah_get_joint_speed", 1, Some(1)));
    assert!(fault.to_string().starts_with("psah_get_joint_speed on port 1 finger 1 (index) answered after 8"), "{fault}");
    // (The first cycles come before the first reading.)
    let first_invalid = seen.iter().skip(10).position(|(r, _)| *r == 0).map(|i| i + 10).expect("the right hand went invalid");
    assert!(seen[first_invalid..].iter().all(|(r, _)| *r == 0), "the right hand came back after its late call");
    assert_eq!(f.joints.hands[1].valid, 1, "the left hand is back once the hung call returned");
}

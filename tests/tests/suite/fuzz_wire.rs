//! Property-based fuzzing of the message readers: random bytes in every field of every payload.
//!
//! Three readers, as they run:
//! - every payload's [`Check`]: never a panic, and a refusal names a field the payload has;
//! - the planner's loop (task mode), fed states through a real iceoryx2 domain: a state with a
//!   bad field is dropped, counted and named, and no tick runs on it; a state that passes runs a
//!   tick without a panic, and the command the planner sends for it passes the bridge's check;
//! - the bridge's safety layer in front of the embedded simulator, fed commands: a hand whose
//!   command fails its check holds and the refusal names that hand's field; a hand whose command
//!   passes moves within its joint limits.
//!
//! The messages are a valid message with random edits (a byte anywhere; a float field set to NaN,
//! an infinity or a huge value; a 32-bit field set to 0, 1, 2, 7 or all ones), or wholly random
//! bytes.

use std::cell::RefCell;

use preshape_bridge::Safety;
use preshape_bridge::backend::{Backend, StateFrame};
use preshape_bridge::sim::Sim;
use preshape_config::{DEFAULT_CONFIG, PlannerMode, Setup};
use preshape_interfaces::transport::{Endpoint, Publisher, Subscriber};
use preshape_interfaces::{
    Check, Command, CommandMode, HANDS, HandBasePoses, Header, Heartbeat, Invalid, JointStates, LifeState, ObjectPoses, PlannerStatus,
    Role, services, status_flags,
};
use preshape_planner::PlannerLoop;
use preshape_runtime::clock::monotonic_ns;
use preshape_tests::unique_domain;
use proptest::prelude::*;

/// One edit of a message's bytes.
#[derive(Debug, Clone)]
enum Edit {
    Byte(usize, u8),
    Float(usize, f64),
    Word(usize, u32),
}

fn edits(size: usize) -> impl Strategy<Value = Vec<Edit>> {
    let float = prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e300),
        Just(1e6),
        Just(-0.0),
        Just(0.0),
        any::<f64>(),
    ];
    let word = prop_oneof![Just(0u32), Just(1), Just(2), Just(7), Just(u32::MAX), any::<u32>()];
    let edit = prop_oneof![
        (0..size, any::<u8>()).prop_map(|(at, b)| Edit::Byte(at, b)),
        (0..size / 8, float).prop_map(|(k, v)| Edit::Float(k * 8, v)),
        (0..size / 4, word).prop_map(|(k, v)| Edit::Word(k * 4, v)),
    ];
    prop::collection::vec(edit, 1..6)
}

/// Bytes for a message: `valid`'s as they are (four cases in nine), with edits (four in nine), or
/// wholly random (one in nine).
#[derive(Debug, Clone)]
enum Bytes {
    Edited(Vec<Edit>),
    Random(Vec<u8>),
}

fn bytes<T>() -> impl Strategy<Value = Bytes> {
    let size = size_of::<T>();
    prop_oneof![
        4 => Just(Bytes::Edited(Vec::new())),
        4 => edits(size).prop_map(Bytes::Edited),
        1 => prop::collection::vec(any::<u8>(), size).prop_map(Bytes::Random),
    ]
}

/// `valid` with `bytes` applied.
fn message<T: Copy>(valid: &T, bytes: &Bytes) -> T {
    let mut raw = vec![0u8; size_of::<T>()];
    // SAFETY: `T` is one of the `#[repr(C)]` payloads, made of integers and floats only (every
    // bit pattern is a value of each field); the buffer is exactly its size.
    unsafe { std::ptr::copy_nonoverlapping(std::ptr::from_ref(valid).cast::<u8>(), raw.as_mut_ptr(), raw.len()) };
    match bytes {
        Bytes::Random(r) => raw.copy_from_slice(r),
        Bytes::Edited(edits) => {
            for e in edits {
                match *e {
                    Edit::Byte(at, b) => raw[at] = b,
                    Edit::Float(at, v) => raw[at..at + 8].copy_from_slice(&v.to_ne_bytes()),
                    Edit::Word(at, v) => raw[at..at + 4].copy_from_slice(&v.to_ne_bytes()),
                }
            }
        }
    }
    // SAFETY: as above; `read_unaligned` because a `Vec<u8>` is byte-aligned.
    unsafe { std::ptr::read_unaligned(raw.as_ptr().cast::<T>()) }
}

/// The refusal names a field of the message: its last path segment is one of the names its
/// `Debug` prints.
fn names_a_field_of<T: std::fmt::Debug>(msg: &T, why: &Invalid) -> Result<(), TestCaseError> {
    let shown = why.to_string();
    let path = shown.split(" = ").next().unwrap_or("");
    let last = path.rsplit('.').next().unwrap_or("").split('[').next().unwrap_or("");
    prop_assert!(!last.is_empty(), "the refusal {shown:?} names no field");
    prop_assert!(format!("{msg:?}").contains(&format!("{last}: ")), "the refusal {shown:?} names no field of the message");
    Ok(())
}

fn checks_name_their_field<T: Check + std::fmt::Debug + Copy>(valid: &T, b: &Bytes) -> Result<(), TestCaseError> {
    let msg = message(valid, b);
    if let Err(why) = msg.check() {
        names_a_field_of(&msg, &why)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    /// Every payload's check, on random bytes: no panic, and a refusal names a field the payload
    /// has.
    #[test]
    fn every_payload_check_names_the_field_it_refuses(
        j in bytes::<JointStates>(),
        b in bytes::<HandBasePoses>(),
        o in bytes::<ObjectPoses>(),
        c in bytes::<Command>(),
        s in bytes::<PlannerStatus>(),
        h in bytes::<Heartbeat>(),
    ) {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let start = first_state(&setup);
        checks_name_their_field(&start.joints, &j)?;
        checks_name_their_field(&start.bases, &b)?;
        checks_name_their_field(&start.objects, &o)?;
        checks_name_their_field(&Command::default(), &c)?;
        checks_name_their_field(&PlannerStatus::default(), &s)?;
        let hb = Heartbeat { role: 1, state: 1, ..Heartbeat::default() };
        checks_name_their_field(&hb, &h)?;
    }
}

/// The embedded simulator's state of the configuration's scene once the camera's first image is
/// reported (the camera sees the box).
fn first_state(setup: &Setup) -> StateFrame {
    let mut sim = Sim::new(setup);
    let mut frame = StateFrame::default();
    sim.start().expect("start");
    sim.read_state(1_000_000, &mut frame).expect("state");
    sim.read_state(100_000_000, &mut frame).expect("state");
    assert_eq!(frame.objects.camera.box_visible, 1, "the camera does not see the box at start");
    frame
}

/// The planner's loop in task mode with a stand-in bridge that writes fuzzed states.
struct PlannerRig {
    planner: PlannerLoop,
    joints: Publisher<JointStates>,
    bases: Publisher<HandBasePoses>,
    objects: Publisher<ObjectPoses>,
    commands: Subscriber<Command>,
    heartbeat: Publisher<Heartbeat>,
    start: StateFrame,
    seq: u64,
    /// Refusals of earlier states' joints or bases that the planner has not read yet.
    unread: Vec<Invalid>,
}

impl PlannerRig {
    fn new() -> Self {
        let mut setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        setup.config.planner.mode = PlannerMode::Task;
        let domain = unique_domain("fuzz-wire");
        let wire = Endpoint::new(&domain, "fuzz-bridge").expect("endpoint");
        let joints = wire.publisher::<JointStates>(services::JOINT_STATES).expect("publisher");
        let bases = wire.publisher::<HandBasePoses>(services::HAND_BASE_POSES).expect("publisher");
        let objects = wire.publisher::<ObjectPoses>(services::OBJECT_POSES).expect("publisher");
        let heartbeat = wire.publisher::<Heartbeat>(services::HEARTBEAT_BRIDGE).expect("publisher");
        let commands = wire.subscriber::<Command>(services::COMMAND, std::time::Duration::from_secs(1)).expect("subscriber");
        let mut planner = PlannerLoop::new(Endpoint::new(&domain, "fuzz-planner").expect("endpoint"), &setup).expect("planner");
        planner.start().expect("start");
        let start = first_state(&setup);
        // The endpoint must outlive its ports: it is leaked with the rig (one per test process).
        std::mem::forget(wire);
        let mut rig = Self { planner, joints, bases, objects, commands, heartbeat, start, seq: 0, unread: Vec::new() };
        // Until the planner's subscribers found the publishers (they look every 10 ms) and it
        // sees the bridge alive.
        let connected = preshape_tests::wait_until(std::time::Duration::from_secs(5), || {
            rig.beat();
            rig.seq += 1;
            let start = rig.start;
            rig.joints.send_with_seq(&start.joints, rig.seq).expect("send");
            rig.bases.send_with_seq(&start.bases, rig.seq).expect("send");
            rig.objects.send_with_seq(&start.objects, rig.seq).expect("send");
            rig.planner.poll().expect("poll") && rig.planner.stats().bridge_alive
        });
        assert!(connected, "the planner never read a state");
        rig
    }

    /// The stand-in bridge's heartbeat (the planner holds both hands without a live bridge).
    fn beat(&mut self) {
        let hb = Heartbeat {
            header: Header::new(0, monotonic_ns()),
            role: Role::Bridge as u32,
            state: LifeState::Running as u32,
            pid: std::process::id(),
            ..Heartbeat::default()
        };
        self.heartbeat.send(&hb).expect("heartbeat");
    }
}

thread_local! {
    static PLANNER: RefCell<Option<PlannerRig>> = const { RefCell::new(None) };
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, failure_persistence: None, ..ProptestConfig::default() })]

    /// The planner's loop, fed states with random fields: a bad one is dropped, counted and named
    /// (no tick runs); a good one runs a tick, and the command it answers with passes the check.
    #[test]
    fn the_planner_drops_a_bad_state_and_answers_a_good_one_with_a_good_command(
        j in bytes::<JointStates>(),
        b in bytes::<HandBasePoses>(),
        o in bytes::<ObjectPoses>(),
    ) {
        PLANNER.with_borrow_mut(|rig| -> Result<(), TestCaseError> {
            // A planner that latched a lost hand or a failed task only holds from then on: the
            // next cases get a new one.
            let latched = status_flags::HAND_LOST | status_flags::TASK_FAILED;
            if rig.as_ref().is_some_and(|r| r.planner.status().flags & latched != 0) {
                *rig = None;
            }
            let rig = rig.get_or_insert_with(PlannerRig::new);
            let (js, bs, os) = (message(&rig.start.joints, &j), message(&rig.start.bases, &b), message(&rig.start.objects, &o));
            let bad = [js.check().err(), bs.check().err(), os.check().err()];
            let before = rig.planner.stats().invalid_states;
            rig.beat();
            rig.seq += 1;
            rig.joints.send_with_seq(&js, rig.seq).expect("send");
            rig.bases.send_with_seq(&bs, rig.seq).expect("send");
            rig.objects.send_with_seq(&os, rig.seq).expect("send");
            let ticked = rig.planner.poll().expect("poll");
            let stats = rig.planner.stats();
            if bad.iter().any(Option::is_some) {
                prop_assert!(!ticked, "a tick ran on a state with a bad field ({bad:?})");
                prop_assert!(stats.invalid_states > before, "a bad state was not counted ({bad:?})");
                let last = stats.last_invalid.expect("the last refusal");
                // The newest refusal is this state's, or one of an earlier state's part that was
                // not read before (the planner reads the joints and the bases only when the
                // objects of the same state arrive).
                let named = bad.iter().flatten().chain(&rig.unread).any(|b| b.to_string() == last.to_string());
                prop_assert!(named, "the planner names {last} for a state whose bad fields are {bad:?}");
                if os.check().is_err() {
                    rig.unread.extend(bad.iter().flatten());
                } else {
                    rig.unread.clear();
                }
            } else {
                rig.unread.clear();
                prop_assert!(ticked, "no tick ran on a good state: {stats:?}");
                let mut cmd = Command::default();
                prop_assert!(rig.commands.take_newest(&mut cmd).expect("read"), "no command answered the state");
                prop_assert_eq!(cmd.state_seq, rig.seq);
                if let Err(why) = cmd.check() {
                    return Err(TestCaseError::fail(format!("the planner sent a command with {why} for {js:?} {bs:?} {os:?}")));
                }
            }
            Ok(())
        })?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    /// The bridge's safety layer in front of the embedded simulator, fed commands with random
    /// fields: a bad hand holds, and the refusal names that hand's field; a good hand's joints stay
    /// within their limits.
    #[test]
    fn the_bridge_holds_a_hand_whose_command_is_bad_and_names_the_field(c in bytes::<Command>(), right_position in any::<bool>()) {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let mut safety = Safety::from_setup(Sim::new(&setup), &setup);
        let mut frame = StateFrame::default();
        safety.start().expect("start");
        safety.read_state(0, &mut frame).expect("state");
        // A command that moves both hands (position mode at their start), then the edits.
        let mut valid = Command::default();
        for h in 0..HANDS {
            let hc = &mut valid.hands[h];
            hc.mode = if right_position || h == 1 { CommandMode::Position as u32 } else { CommandMode::Hold as u32 };
            hc.base_target = frame.bases.poses[h];
            hc.joint_position_rad = frame.joints.hands[h].position_rad;
        }
        let cmd = message(&valid, &c);
        let before = safety.counters();
        safety.write_command(&cmd).expect("write");
        let after = safety.counters();
        let refused = (after.rejected_mode + after.rejected_non_finite) - (before.rejected_mode + before.rejected_non_finite);
        let bad: Vec<usize> = (0..HANDS).filter(|&h| cmd.hands[h].check().is_err()).collect();
        prop_assert_eq!(refused as usize, bad.len());
        if let Some(&h) = bad.last() {
            let last = after.last_rejected.expect("the last refusal");
            // (As words: a NaN value is not equal to itself.)
            prop_assert_eq!(Some(last.to_string()), cmd.hands[h].check().err().map(|e| e.under_hand(h).to_string()));
            prop_assert!(last.to_string().starts_with(&format!("hands[{h}].")), "{last}");
            names_a_field_of(&cmd, &last)?;
        }
        for _ in 0..3 {
            safety.read_state(1_000_000, &mut frame).expect("state");
        }
        for h in 0..HANDS {
            let q = &frame.joints.hands[h].position_rad;
            prop_assert!(q.iter().all(|x| x.is_finite()), "hand {h}: joints {q:?}");
            if let Some((i, v)) = setup.hands[h].limit_violation(q, 1e-6) {
                return Err(TestCaseError::fail(format!("hand {h} joint {i} at {v} outside its limits")));
            }
        }
    }
}

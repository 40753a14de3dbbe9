//! The conformance suite (`preshape_bridge::conformance`) on every built-in backend: the same
//! checks, with the suite binary's counting allocator for `no_allocation`.

use preshape_bridge::conformance::{self, Options, Outcome};
use preshape_config::{DEFAULT_CONFIG, Setup};

fn conforms<B: preshape_bridge::Backend>(name: &str, make: impl FnMut(&Setup) -> B) {
    conforms_with(DEFAULT_CONFIG, name, make);
}

fn conforms_with<B: preshape_bridge::Backend>(config: &str, name: &str, make: impl FnMut(&Setup) -> B) {
    let setup = Setup::load(config).expect("shipped config");
    let report = conformance::run(name, &setup, &Options::default(), make);
    // Printed for the record (the call time is a measurement, not a verdict, on a shared machine).
    println!("{report}");
    report.assert_passed();
    let ran: Vec<&str> = report.checks.iter().map(|c| c.name).collect();
    assert_eq!(ran, CHECKS, "every check ran, in order");
}

/// The suite's checks, each of which a backend broken in its way fails
/// ([`each_check_fails_on_a_backend_broken_in_its_way`]).
const CHECKS: [&str; 10] = [
    "start_stop",
    "complete_frame",
    "finite_values",
    "valid_hands",
    "follows_position_command",
    "coupled_joints",
    "hold_keeps_pose",
    "stop_holds",
    "no_allocation",
    "call_time",
];

/// One way to break the contract, on the mirror.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Breach {
    /// `start` after a `stop` fails.
    NoRestart,
    /// A torque is not a number.
    NotFinite,
    /// The left hand reports itself absent.
    LosesAHand,
    /// Each joint runs ahead of its (rate-limited) target by twice the last step: faster than
    /// the commands allow.
    Overshoots,
    /// Holding, the joints creep on.
    Creeps,
    /// Started again after a stop, the joints jump (a homing the contract does not allow).
    JumpsOnRestart,
    /// Every read takes 1 ms (five times the budget).
    Slow,
}

/// The mirror broken in one way ([`Breach`]).
#[derive(Debug)]
struct Breached {
    inner: preshape_bridge::mirror::Mirror,
    breach: Breach,
    stopped: bool,
    holding: bool,
    creep: f64,
    jump: f64,
    last_target: Option<[f64; preshape_model::NQ]>,
    lead: [f64; preshape_model::NQ],
}

impl preshape_bridge::Backend for Breached {
    type Error = std::io::Error;
    fn start(&mut self) -> Result<(), std::io::Error> {
        if self.stopped && self.breach == Breach::NoRestart {
            return Err(std::io::Error::other("the device did not come back"));
        }
        if self.stopped && self.breach == Breach::JumpsOnRestart {
            self.jump = 0.2;
        }
        self.inner.start().map_err(|e| std::io::Error::other(e.to_string()))
    }
    fn stop(&mut self) -> Result<(), std::io::Error> {
        self.stopped = true;
        self.inner.stop().map_err(|e| std::io::Error::other(e.to_string()))
    }
    fn read_state(&mut self, now_ns: u64, out: &mut preshape_bridge::StateFrame) -> Result<(), std::io::Error> {
        self.inner.read_state(now_ns, out).map_err(|e| std::io::Error::other(e.to_string()))?;
        let right = &mut out.joints.hands[0];
        match self.breach {
            Breach::NotFinite => right.torque_nm[3] = f64::NAN,
            Breach::LosesAHand => out.joints.hands[1].valid = 0,
            Breach::Overshoots => right.position_rad[6] += self.lead[6],
            Breach::Creeps if self.holding => {
                self.creep += 1e-3;
                right.position_rad[6] += self.creep;
            }
            Breach::JumpsOnRestart => right.position_rad[6] += self.jump,
            Breach::Slow => std::thread::sleep(std::time::Duration::from_millis(1)),
            _ => {}
        }
        Ok(())
    }
    fn write_command(&mut self, cmd: &preshape_interfaces::Command) -> Result<(), std::io::Error> {
        let hc = &cmd.hands[0];
        self.holding = hc.mode == preshape_interfaces::CommandMode::Hold as u32;
        if !self.holding {
            let q = hc.joint_position_rad;
            if let Some(last) = self.last_target {
                self.lead = std::array::from_fn(|i| 2.0 * (q[i] - last[i]));
            }
            self.last_target = Some(q);
        }
        self.inner.write_command(cmd).map_err(|e| std::io::Error::other(e.to_string()))
    }
}

/// Every check of the suite fails on a backend broken in just its way, saying why; the other
/// checks that backend passes are not blamed for it.
#[test]
fn each_check_fails_on_a_backend_broken_in_its_way() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let cases = [
        (Breach::NoRestart, "start_stop", "start after stop failed"),
        (Breach::NotFinite, "finite_values", "torque_nm[3]"),
        (Breach::LosesAHand, "valid_hands", "hand 1 is present but reported valid = 0"),
        (Breach::Overshoots, "follows_position_command", "moved at"),
        (Breach::Creeps, "hold_keeps_pose", "in 0.5 s of hold the joints moved"),
        (Breach::JumpsOnRestart, "stop_holds", "stopped in mid-motion, then 0.3 s later"),
        (Breach::Slow, "call_time", "p99"),
    ];
    let strict = Options { strict_timing: true, ..Options::default() };
    for (breach, check, why) in cases {
        let make = |s: &Setup| Breached {
            inner: preshape_bridge::mirror::Mirror::new(s),
            breach,
            stopped: false,
            holding: false,
            creep: 0.0,
            jump: 0.0,
            last_target: None,
            lead: [0.0; preshape_model::NQ],
        };
        let report = conformance::run(&format!("{breach:?}"), &setup, &strict, make);
        let failed = report.checks.iter().find(|c| c.name == check).expect("the check ran");
        match &failed.outcome {
            Outcome::Fail(text) => assert!(text.contains(why), "{breach:?}: {check} fails, but says {text:?}, not {why:?}"),
            other => panic!("{breach:?} should fail {check}, got {other:?}:\n{report}"),
        }
    }
    // The ways the contract broken in the older test below: an unwritten field, uncoupled
    // joints, an allocation (complete_frame, coupled_joints, no_allocation).
}

#[test]
fn the_embedded_simulator_conforms() {
    conforms("sim", preshape_bridge::sim::Sim::new);
}

#[test]
fn the_mirror_conforms() {
    conforms("mirror", preshape_bridge::mirror::Mirror::new);
}

/// With both hands on arms the same checks hold, the arms' joints judged like the hands' (within
/// their ranges and speeds, at their targets, still in a hold, still across a stop) and the hands'
/// bases where the arms put them.
#[test]
fn the_embedded_simulator_and_the_mirror_conform_with_arms() {
    conforms_with(preshape_config::UR5_ARMS_CONFIG, "sim with arms", preshape_bridge::sim::Sim::new);
    conforms_with(preshape_config::UR5_ARMS_CONFIG, "mirror with arms", preshape_bridge::mirror::Mirror::new);
}

/// The suite is not a rubber stamp: a backend that breaks the contract fails the checks it
/// breaks, each saying how.
#[test]
fn a_backend_that_breaks_the_contract_fails_the_checks_it_breaks() {
    use preshape_bridge::mirror::Mirror;
    use preshape_bridge::{Backend, StateFrame};
    use preshape_interfaces::Command;

    /// Jumps its joints at once past the speed limits, leaves the left hand's torques unwritten,
    /// reports the right dip joints uncoupled, and allocates on every read.
    #[derive(Debug)]
    struct Broken {
        inner: Mirror,
        last: Command,
    }
    impl Backend for Broken {
        type Error = std::convert::Infallible;
        fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), Self::Error> {
            let torques = out.joints.hands[1].torque_nm;
            let _ = self.inner.read_state(now_ns, out);
            out.joints.hands[1].torque_nm = torques;
            let hc = &self.last.hands[0];
            if hc.mode == preshape_interfaces::CommandMode::Position as u32 {
                out.joints.hands[0].position_rad = hc.joint_position_rad;
                out.joints.hands[0].position_rad[8] = -0.2;
            }
            std::hint::black_box(vec![0u8; 16]);
            Ok(())
        }
        fn write_command(&mut self, cmd: &Command) -> Result<(), Self::Error> {
            self.last = *cmd;
            let _ = self.inner.write_command(cmd);
            Ok(())
        }
    }
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let report = conformance::run("broken", &setup, &Options::default(), |s| Broken { inner: Mirror::new(s), last: Command::default() });
    let failed: Vec<&str> = report.failures().map(|c| c.name).collect();
    for check in ["complete_frame", "follows_position_command", "coupled_joints", "no_allocation"] {
        assert!(failed.contains(&check), "{check} should fail:\n{report}");
    }
    for check in ["start_stop", "valid_hands"] {
        assert!(!failed.contains(&check), "{check} should pass:\n{report}");
    }
    let text = report.to_string();
    assert!(text.contains("joints.hands[1].torque_nm[0]"), "names the field left unwritten:\n{text}");
    assert!(!report.passed());
}

/// The command watchdog, seen from the wire: while commands arrive the mirror follows them; once
/// they stop, after `bridge.command_timeout_ms` the bridge holds (the joints it publishes stop
/// changing, mid-motion) and counts the held cycles; when commands come back, it follows again.
#[test]
fn the_bridge_holds_when_commands_stop_and_follows_when_they_return() {
    use preshape_bridge::mirror::Mirror;
    use preshape_bridge::{BridgeLoop, BridgeOptions, Safety};
    use preshape_interfaces::transport::Endpoint;
    use preshape_interfaces::{Command, CommandMode, Header, Heartbeat, JointStates, LifeState, RIGHT, Role, services};
    use preshape_model::wire::pose_from_iso;

    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let domain = preshape_tests::unique_domain("watchdog");
    // The planner's side first, so the bridge's command reader finds its writer at once (it
    // would otherwise look again only after 10 ms of real time, and these cycles take less).
    let wire = Endpoint::new(&domain, "watchdog-planner").expect("endpoint");
    let mut commands = wire.publisher::<Command>(services::COMMAND).expect("publisher");
    // The planner's heartbeat names this process: the bridge takes its commands (authority).
    let mut heartbeat = wire.publisher::<Heartbeat>(services::HEARTBEAT_PLANNER).expect("publisher");
    let mut bridge = BridgeLoop::new(
        Endpoint::new(&domain, "watchdog-bridge").expect("endpoint"),
        Safety::from_setup(Mirror::new(&setup), &setup),
        BridgeOptions::from_setup(&setup),
    )
    .expect("bridge");
    let mut states = wire.subscriber::<JointStates>(services::JOINT_STATES, services::stale_after(setup.period_ns())).expect("subscriber");
    let period = setup.period_ns();
    let timeout_cycles = (setup.config.bridge.command_timeout_ms * 1e6 / period as f64) as u64;
    let mut cmd = Command::default();
    cmd.hands[RIGHT].mode = CommandMode::Position as u32;
    cmd.hands[RIGHT].joint_position_rad = setup.hands[RIGHT].open();
    cmd.hands[RIGHT].joint_position_rad[6] = 1.4; // index flex: a long way at the speed limit
    cmd.hands[RIGHT].base_target = pose_from_iso(&setup.config.hands.right.base_pose.to_isometry());
    let (mut now, mut js) = (1_000_000_000u64, JointStates::default());
    bridge.start(now).expect("start");
    let mut tick = |send: bool, bridge: &mut BridgeLoop<_>, js: &mut JointStates| {
        let hb = Heartbeat {
            header: Header::new(0, now),
            role: Role::Planner as u32,
            state: LifeState::Running as u32,
            pid: std::process::id(),
            ..Heartbeat::default()
        };
        heartbeat.send(&hb).expect("send");
        if send {
            cmd.state_seq = bridge.stats().cycles;
            commands.send(&cmd).expect("send");
        }
        now += period;
        bridge.tick(now).expect("tick");
        assert!(states.take_newest(js).expect("receive"), "a state every cycle");
        js.hands[RIGHT].position_rad[6]
    };
    let flex0 = tick(true, &mut bridge, &mut js);
    let flex = (0..100).map(|_| tick(true, &mut bridge, &mut js)).last().expect("ticks");
    assert!(flex > flex0 + 0.05, "follows the commands: index flex {flex0} -> {flex}");
    assert_eq!(bridge.stats().watchdog_holds, 0);

    // Commands stop: the last one still counts for the timeout, then the hand holds mid-motion.
    let during: Vec<f64> = (0..timeout_cycles + 100).map(|_| tick(false, &mut bridge, &mut js)).collect();
    let held = &during[timeout_cycles as usize + 2..];
    assert!(held[0] < 1.39, "stopped short of the target: {}", held[0]);
    assert!(held.iter().all(|f| *f == held[0]), "the published joints stay put while holding");
    assert!(during[timeout_cycles as usize / 2] > flex, "still following within the timeout");
    let holds = bridge.stats().watchdog_holds;
    assert!((97..=101).contains(&holds), "{holds} held cycles of {} without a fresh command", timeout_cycles + 100);

    // They come back: it follows again.
    let again = (0..50).map(|_| tick(true, &mut bridge, &mut js)).last().expect("ticks");
    assert!(again > held[0] + 0.02, "follows again: {} -> {again}", held[0]);
    assert_eq!(bridge.stats().watchdog_holds, holds);
}

/// Command authority, seen from the wire: the bridge applies a command only while the planner's
/// heartbeat is fresh, only from the process that heartbeat names, and only when it answers a
/// state the bridge sent within the command timeout. Everything else is refused, counted by
/// reason, and the hand holds where it is.
#[test]
fn the_bridge_takes_commands_only_from_the_live_planner_its_heartbeat_names() {
    use preshape_bridge::mirror::Mirror;
    use preshape_bridge::{BridgeLoop, BridgeOptions, Refusal, Safety};
    use preshape_interfaces::transport::Endpoint;
    use preshape_interfaces::{Command, CommandMode, Header, Heartbeat, JointStates, LifeState, RIGHT, Role, services};
    use preshape_model::wire::pose_from_iso;

    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let domain = preshape_tests::unique_domain("authority");
    let wire = Endpoint::new(&domain, "authority-writer").expect("endpoint");
    let mut commands = wire.publisher::<Command>(services::COMMAND).expect("publisher");
    let mut heartbeat = wire.publisher::<Heartbeat>(services::HEARTBEAT_PLANNER).expect("publisher");
    let mut bridge = BridgeLoop::new(
        Endpoint::new(&domain, "authority-bridge").expect("endpoint"),
        Safety::from_setup(Mirror::new(&setup), &setup),
        BridgeOptions::from_setup(&setup),
    )
    .expect("bridge");
    let mut states = wire.subscriber::<JointStates>(services::JOINT_STATES, services::stale_after(setup.period_ns())).expect("subscriber");
    let period = setup.period_ns();
    let mut cmd = Command::default();
    cmd.hands[RIGHT].mode = CommandMode::Position as u32;
    cmd.hands[RIGHT].joint_position_rad = setup.hands[RIGHT].open();
    cmd.hands[RIGHT].joint_position_rad[6] = 1.4; // index flex: a long way at the speed limit
    cmd.hands[RIGHT].base_target = pose_from_iso(&setup.config.hands.right.base_pose.to_isometry());
    let me = std::process::id();
    let (mut now, mut js) = (1_000_000_000u64, JointStates::default());
    bridge.start(now).expect("start");
    // Each run: `cycles` cycles with a heartbeat naming `named` (none: no heartbeat), commands
    // answering the state `lag` cycles back (negative: one never sent). Returns how far the
    // index finger moved.
    let mut run = |cycles: usize, named: Option<(u32, LifeState)>, lag: i64, bridge: &mut BridgeLoop<_>, js: &mut JointStates| {
        let mut first = None;
        for _ in 0..cycles {
            if let Some((pid, state)) = named {
                let hb =
                    Heartbeat { header: Header::new(0, now), role: Role::Planner as u32, state: state as u32, pid, ..Heartbeat::default() };
                heartbeat.send(&hb).expect("send");
            }
            cmd.state_seq = (bridge.stats().cycles as i64 - lag).max(0) as u64;
            commands.send(&cmd).expect("send");
            now += period;
            bridge.tick(now).expect("tick");
            assert!(states.take_newest(js).expect("receive"), "a state every cycle");
            first.get_or_insert(js.hands[RIGHT].position_rad[6]);
        }
        js.hands[RIGHT].position_rad[6] - first.unwrap_or(0.0)
    };

    // No planner heartbeat: nobody has authority.
    let moved = run(200, None, 0, &mut bridge, &mut js);
    assert_eq!(moved, 0.0, "no heartbeat: the hand holds");
    let s = bridge.stats();
    assert!(s.refused.of(Refusal::NoLivePlanner) >= 199, "{s:?}");
    assert_eq!(s.commands, 0);

    // A heartbeat naming another process: these commands are not the planner's.
    let moved = run(200, Some((me + 1, LifeState::Running)), 0, &mut bridge, &mut js);
    assert_eq!(moved, 0.0, "another writer: the hand holds");
    assert!(bridge.stats().refused.of(Refusal::OtherWriter) >= 199, "{:?}", bridge.stats());
    assert_eq!(bridge.stats().commands, 0);

    // The named planner, but answering a state this bridge never sent (from before a restart),
    // then one far older than the command timeout.
    let timeout_cycles = (setup.config.bridge.command_timeout_ms * 1e6 / period as f64) as i64;
    assert_eq!(run(100, Some((me, LifeState::Running)), -1000, &mut bridge, &mut js), 0.0);
    assert_eq!(run(100, Some((me, LifeState::Running)), timeout_cycles + 10, &mut bridge, &mut js), 0.0);
    assert!(bridge.stats().refused.of(Refusal::Stale) >= 198, "{:?}", bridge.stats());
    assert_eq!(bridge.stats().commands, 0);

    // The live planner its heartbeat names, answering the last state: followed.
    let moved = run(100, Some((me, LifeState::Running)), 0, &mut bridge, &mut js);
    assert!(moved > 0.05, "the planner's commands drive the hand: moved {moved}");
    assert!(bridge.stats().commands >= 99);
    let refused = bridge.stats().refused;

    // The planner says it stops: from then on its commands are refused too.
    let moved = run(200, Some((me, LifeState::Stopping)), 0, &mut bridge, &mut js);
    let s = bridge.stats();
    assert_eq!(moved, 0.0, "a stopping planner does not drive the hands");
    assert!(s.refused.of(Refusal::NoLivePlanner) >= refused.of(Refusal::NoLivePlanner) + 199, "{s:?}");
    assert!(s.watchdog_holds > 0);
}

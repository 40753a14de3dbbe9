//! The conformance suite (`preshape_bridge::conformance`) on every built-in backend: the same
//! checks, with the suite binary's counting allocator for `no_allocation`.

use preshape_bridge::conformance::{self, Options, Outcome};
use preshape_config::{DEFAULT_CONFIG, Setup};

fn conforms<B: preshape_bridge::Backend>(name: &str, make: impl FnMut(&Setup) -> B) {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let report = conformance::run(name, &setup, &Options::default(), make);
    // Printed for the record (the call time is a measurement, not a verdict, on a shared machine).
    println!("{report}");
    report.assert_passed();
    assert_eq!(report.checks.len(), 10, "every check ran");
    assert!(report.checks.iter().all(|c| !matches!(&c.outcome, Outcome::Fail(_))));
}

#[test]
fn the_embedded_simulator_conforms() {
    conforms("sim", preshape_bridge::sim::Sim::new);
}

#[test]
fn the_mirror_conforms() {
    conforms("mirror", preshape_bridge::mirror::Mirror::new);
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
    use preshape_interfaces::{Command, CommandMode, JointStates, RIGHT, services};
    use preshape_model::wire::pose_from_iso;

    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let domain = preshape_tests::unique_domain("watchdog");
    // The planner's side first, so the bridge's command reader finds its writer at once (it
    // would otherwise look again only after 10 ms of real time, and these cycles take less).
    let wire = Endpoint::new(&domain, "watchdog-planner").expect("endpoint");
    let mut commands = wire.publisher::<Command>(services::COMMAND).expect("publisher");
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
        if send {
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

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

//! The SAH backend (`backend = "sah"`) through both processes, on the emulator of the vendor's
//! API that `cargo build --workspace --lib` builds beside the bridge: the reach, grasp mode with a
//! box only the fingertips feel (the SAH has no camera: the planner is told where the box is),
//! and an injected fault seen from the wire: the hand reported lost, the bridge's log naming the
//! call, port and finger, the planner's status saying which hand is lost while it holds both.

use std::time::Duration;

use preshape_config::Setup;
use preshape_interfaces::status_flags::{GRASPED, HAND_LOST, TARGET_REACHED};
use preshape_interfaces::{CommandMode, LEFT, RIGHT};
use preshape_planner::grasp::plan::{GraspPlanner, Scene, plan};
use preshape_planner::grasp::priority::{Actor, Procedure};
use preshape_tests::{Monitor, config_with, start_daemons_with, unique_domain, wait_until};

use crate::processes::reach_through;

#[test]
fn the_planner_reaches_its_targets_through_the_sah_backend() {
    let m = reach_through("preshape-bridge", &["--backend", "sah"], "sah");
    // No camera on the SAH: no box is reported; both hands present.
    assert_eq!((m.objects.camera.box_visible, m.objects.held_by), (0, -1));
    assert_eq!((m.joints.hands[RIGHT].valid, m.joints.hands[LEFT].valid), (1, 1));
    assert_eq!(m.status.flags & HAND_LOST, 0);
}

/// The emulated right hand holds, in its base's frame, the box of the configuration where the
/// planned grasp will bring the hand: the box as the fingertips will meet it.
fn box_in_the_planned_grasp(setup: &Setup) -> String {
    let procedure = Procedure::load(setup.procedure_file()).expect("procedure");
    let p = plan(&procedure, &Scene::from_setup(setup), &GraspPlanner::new(setup));
    let pre = p
        .grasps
        .iter()
        .zip(&p.preshapes)
        .find_map(|(g, c)| (g.actor == Actor::Right).then_some(c.as_ref()).flatten())
        .map(|(_, pre)| pre.base)
        .expect("the right hand's first grasp");
    let in_hand = pre.inverse() * setup.config.scene.box_pose();
    let (r, pch, y) = in_hand.rotation.euler_angles();
    let c = in_hand.translation.vector;
    let h = setup.config.scene.box_.size_m.map(|s| 0.5 * s);
    format!(
        "[bridge.sah.emulator]\nright_box = {{ center_m = [{}, {}, {}], half_m = [{}, {}, {}], rpy_rad = [{r}, {pch}, {y}] }}\n",
        c.x, c.y, c.z, h[0], h[1], h[2]
    )
}

/// Grasp mode on the SAH: the hand goes to its planned preshape (the bases carried by the
/// mirror) and closes along the internal forces; the fingertips stop on the emulated box and
/// feel it, and the planner's estimate, from those forces and the configured box, says it holds.
#[test]
fn the_planner_grasps_a_box_its_fingertips_feel_through_the_sah_backend() {
    let (_dir, path) = config_with(&[("mode = \"reach\"", "mode = \"grasp\""), ("backend = \"sim\"", "backend = \"sah\"")]);
    let setup = Setup::load(&path).expect("config");
    let text = std::fs::read_to_string(&path).expect("config").replacen("[bridge.sah.emulator]\n", &box_in_the_planned_grasp(&setup), 1);
    std::fs::write(&path, text).expect("config");
    let domain = unique_domain("grasp-sah");
    let (mut bridge, mut planner) = start_daemons_with(&path, &domain);
    let mut m = Monitor::new(&domain);
    let reached = wait_until(Duration::from_secs(60), || {
        m.poll();
        m.status.flags & TARGET_REACHED != 0
    });
    assert!(
        reached,
        "not at the preshape: stage {}, errors {:?} m; planner stderr:\n{}",
        m.status.motion_stage,
        m.status.base_error_m,
        planner.stderr()
    );
    let grasped = wait_until(Duration::from_secs(20), || {
        m.poll();
        m.status.flags & GRASPED != 0
    });
    let felt: Vec<f64> = m.joints.hands[RIGHT].fingertip_force_n.iter().map(|f| nalgebra::Vector3::from(*f).norm()).collect();
    assert!(
        grasped,
        "not grasped: stage {}, flags {:#b}, fingertip forces {felt:.2?} N; planner stderr:\n{}",
        m.status.motion_stage,
        m.status.flags,
        planner.stderr()
    );
    assert!(felt[0] > 0.5 && felt[1..].iter().any(|&f| f > 0.5), "the thumb and a finger press on the box: {felt:.2?} N");
    assert_eq!(m.status.flags & HAND_LOST, 0);
    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    assert!(bridge.terminate().success(), "bridge stderr:\n{}", bridge.stderr());
}

/// A vendor call failing on the right hand's middle finger two seconds in, while the planner
/// reaches: the bridge reports the hand lost and holds it, its log names the call, the port and
/// the finger; the planner's status says the right hand is lost and it commands both hands to
/// hold; the left hand stays present.
#[test]
fn a_fault_on_the_sah_ends_in_a_hold_a_log_line_naming_it_and_a_lost_hand_status() {
    let fault = "[[bridge.sah.emulator.faults]]\nkind = \"error\"\nport = 1\nfinger = 2\ncall = \"psah_get_joint_angle\"\nafter_ms = 2000.0\ncode = -7\n\n# What the simulating backends";
    let (_dir, path) = config_with(&[("backend = \"sim\"", "backend = \"sah\""), ("# What the simulating backends", fault)]);
    let domain = unique_domain("sah-fault");
    let (mut bridge, mut planner) = start_daemons_with(&path, &domain);
    let mut m = Monitor::new(&domain);
    let present = wait_until(Duration::from_secs(30), || {
        m.poll();
        m.joints.hands[RIGHT].valid == 1 && m.status.state_seq > 0
    });
    assert!(present, "the right hand never came up; bridge stderr:\n{}", bridge.stderr());
    let lost = wait_until(Duration::from_secs(30), || {
        m.poll();
        m.status.flags & HAND_LOST != 0
    });
    assert!(lost, "no lost hand in the status (flags {:#x}); bridge stderr:\n{}", m.status.flags, bridge.stderr());
    assert_eq!(m.status.lost_hands, 1 << RIGHT, "the right hand, only");
    assert_eq!(m.joints.hands[RIGHT].valid, 0);
    assert_eq!(m.joints.hands[LEFT].valid, 1, "the left hand goes on");
    // The planner holds both hands from then on.
    wait_until(Duration::from_millis(200), || {
        m.poll();
        false
    });
    assert!(m.command.hands.iter().all(|h| h.mode == CommandMode::Hold as u32), "modes {:?}", m.command.hands.map(|h| h.mode));
    let err = bridge.stderr();
    assert!(
        err.contains("psah_get_joint_angle on port 1 finger 2 (middle) returned -7"),
        "the bridge's log names the call, port and finger:\n{err}"
    );
    assert!(planner.stderr().contains("right hand lost"), "the planner says so:\n{}", planner.stderr());
    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    assert!(bridge.terminate().success(), "bridge stderr:\n{}", bridge.stderr());
    assert_eq!(planner.summary_u64("lost_hands"), 1);
    for d in [&planner, &bridge] {
        assert!(!d.stderr().contains("panicked"), "{} panicked:\n{}", d.name, d.stderr());
    }
}

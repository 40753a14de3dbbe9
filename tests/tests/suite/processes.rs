//! The real daemons as separate processes: the live loop, clean stops, restarts after SIGKILL,
//! and bad input.

use std::time::Duration;

use preshape_config::Setup;
use preshape_model::wire::iso_from_pose;
use preshape_tests::{Daemon, Monitor, config_with, default_config, start_daemons, start_daemons_with, unique_domain, wait_until};

fn start(domain: &str, wake: &str) -> (Daemon, Daemon) {
    start_daemons("preshape-bridge", &[], domain, wake)
}

/// The hand state the monitor sees is at the configured reach target.
pub(crate) fn assert_at_target(m: &Monitor) {
    let setup = Setup::load(default_config()).expect("default config");
    for (h, (side, target)) in setup.config.planner.reach.iter().into_iter().enumerate() {
        let target = target.expect("default config has both targets");
        let base = iso_from_pose(&m.bases.poses[h]).expect("valid base pose");
        let goal = target.base_pose.to_isometry();
        let err = (base.translation.vector - goal.translation.vector).norm();
        assert!(err < 0.003, "{side} base is {err} m from its target");
        assert!((base.rotation * goal.rotation.inverse()).angle() < 0.02, "{side} base orientation off target");
        for (name, want) in &target.joints_rad {
            let i = preshape_interfaces::JOINT_NAMES.iter().position(|n| n == name).expect("wire joint");
            let got = m.joints.hands[h].position_rad[i];
            assert!((got - want).abs() < 0.02, "{side} {name} is at {got}, target {want}");
        }
        let model = &setup.hands[h];
        assert_eq!(model.limit_violation(&m.joints.hands[h].position_rad, 1e-9), None, "{side} hand outside its joint limits");
    }
}

fn live_loop(wake: &str, cycles: u64) {
    let domain = unique_domain(&format!("live-{wake}"));
    let (mut bridge, mut planner) = start(&domain, wake);
    let mut m = Monitor::new(&domain);
    let ran = wait_until(Duration::from_secs(60), || {
        m.poll();
        m.joints.header.seq >= cycles && m.status.flags & preshape_interfaces::status_flags::TARGET_REACHED != 0
    });
    assert!(ran, "after 60 s: {} cycles, status flags {:#x}; planner stderr:\n{}", m.joints.header.seq, m.status.flags, planner.stderr());
    assert_at_target(&m);
    assert!(m.box_moved_m() < 1e-9, "the box moved {} m", m.box_moved_m());
    assert_eq!(m.objects.held_by, -1, "nobody holds the box");
    assert_eq!(m.objects.on_table, 1, "the box stays on the table");
    assert_eq!(m.joints.hands.iter().map(|h| h.contact_groups).sum::<u32>(), 0, "no hand touches anything");

    let ps = planner.terminate();
    let bs = bridge.terminate();
    assert!(ps.success(), "planner exit {ps}; stderr:\n{}", planner.stderr());
    assert!(bs.success(), "bridge exit {bs}; stderr:\n{}", bridge.stderr());
    assert!(bridge.summary_u64("cycles") >= cycles);
    // Every state reached the planner (a starved planner takes several in one tick: no gap).
    assert!(planner.summary_u64("ticks") > 0);
    assert_eq!(planner.summary_u64("missed_states"), 0, "gaps in the state sequence");
    assert_eq!(bridge.summary_u64("missed_commands"), 0, "gaps in the command sequence");
    assert_eq!(planner.summary_value("reached").as_deref(), Some("true"));
    for d in [&planner, &bridge] {
        assert!(!d.stderr().contains("panicked"), "{} panicked:\n{}", d.name, d.stderr());
    }
}

#[test]
fn live_loop_event_driven() {
    live_loop("event", 3000);
}

#[test]
fn live_loop_busy_poll() {
    live_loop("spin", 2000);
}

#[test]
fn sigint_stops_both_cleanly() {
    let domain = unique_domain("sigint");
    let (mut bridge, mut planner) = start(&domain, "event");
    let mut m = Monitor::new(&domain);
    assert!(wait_until(Duration::from_secs(20), || {
        m.poll();
        m.commands() > 100
    }));
    for d in [&planner, &bridge] {
        d.signal(libc::SIGINT);
    }
    for d in [&mut planner, &mut bridge] {
        let s = d.wait_timeout(Duration::from_secs(5)).unwrap_or_else(|| panic!("{} ignored SIGINT", d.name));
        assert!(s.success(), "{} exit {s}", d.name);
        assert!(d.stdout().contains("summary:"), "{} printed no summary", d.name);
    }
}

/// A restarted process joins the same domain again with no manual clean-up.
#[test]
fn restart_after_sigkill_of_either_process() {
    let domain = unique_domain("sigkill");
    let cfg = default_config();
    let cfg = cfg.to_str().expect("utf-8 path");
    let args = ["--config", cfg, "--domain", domain.as_str()];
    let (mut bridge, mut planner) = start(&domain, "event");
    let mut m = Monitor::new(&domain);
    assert!(wait_until(Duration::from_secs(20), || {
        m.poll();
        m.commands() > 200
    }));

    // Kill the planner: the bridge holds (the watchdog, asserted from the wire by
    // `conformance::the_bridge_holds_when_commands_stop_and_follows_when_they_return`), a new
    // planner takes over.
    planner.kill();
    let before = m.commands();
    let mut planner = Daemon::spawn("preshape-planner", &args);
    assert!(
        wait_until(Duration::from_secs(20), || {
            m.poll();
            m.commands() > before + 500
        }),
        "no commands from the restarted planner; its stderr:\n{}",
        planner.stderr()
    );

    // Kill the bridge: a new bridge starts its sequence afresh and the planner follows it.
    m.poll();
    let old_seq = m.joints.header.seq;
    bridge.kill();
    let mut bridge = Daemon::spawn("preshape-bridge", &args);
    assert!(
        wait_until(Duration::from_secs(20), || {
            m.poll();
            m.joints.header.seq < old_seq
        }),
        "no states from the restarted bridge; its stderr:\n{}",
        bridge.stderr()
    );
    let statuses = m.statuses();
    assert!(
        wait_until(Duration::from_secs(20), || {
            m.poll();
            // The planner answers the restarted bridge's states (numbered from 1 again), not the
            // old ones.
            m.statuses() > statuses + 500 && m.status.state_seq <= m.joints.header.seq && m.joints.header.seq - m.status.state_seq < 50
        }),
        "planner did not follow the restarted bridge; bridge stderr:\n{}",
        bridge.stderr()
    );
    assert!(planner.terminate().success());
    assert!(bridge.terminate().success());
    assert_eq!(bridge.summary_u64("missed_commands"), 0);
    // The restarted bridge started before the planner had seen it: it held for lack of commands.
    assert!(bridge.summary_u64("watchdog_holds") > 0, "the bridge held while no command came");
}

#[test]
fn bad_configuration_exits_non_zero_naming_file_key_and_value() {
    let (_dir, path) = config_with(&[("rate_hz = 1000.0", "rate_hz = nan")]);
    let p = path.to_str().expect("utf-8 path");
    for bin in ["preshape-bridge", "preshape-planner"] {
        let mut d = Daemon::spawn(bin, &["--config", p]);
        let s = d.wait_timeout(Duration::from_secs(10)).expect("exits");
        assert_eq!(s.code(), Some(1), "{bin} exit {s}");
        let err = d.stderr();
        assert!(err.contains(p) && err.contains("loop.rate_hz") && err.contains("NaN"), "{bin} stderr:\n{err}");
        assert!(!err.contains("panicked"), "{bin} panicked:\n{err}");
    }
    let mut d = Daemon::spawn("preshape-planner", &["--config", "/nonexistent/preshape.toml"]);
    assert_eq!(d.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(1));
    assert!(d.stderr().contains("/nonexistent/preshape.toml"), "stderr:\n{}", d.stderr());
}

#[test]
fn bad_urdf_exits_non_zero_naming_the_element() {
    let dir = tempfile::tempdir().expect("temp dir");
    let robots = std::path::Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("dir").join("robots");
    let urdf = std::fs::read_to_string(robots.join("sah_right.urdf")).expect("urdf");
    let broken = urdf.replacen("<parent link=\"right_index_proximal\"/>", "<parent link=\"right_index_phalanx\"/>", 1);
    assert_ne!(broken, urdf);
    let bad = dir.path().join("bad.urdf");
    std::fs::write(&bad, broken).expect("write");
    let shipped = robots.join("sah_right.urdf");
    let (_cdir, path) = config_with(&[(shipped.to_str().expect("utf-8"), bad.to_str().expect("utf-8"))]);
    let mut d = Daemon::spawn("preshape-bridge", &["--config", path.to_str().expect("utf-8")]);
    assert_eq!(d.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(1));
    let err = d.stderr();
    assert!(
        err.contains("hands.right.urdf") && err.contains("right_index_pip_joint") && err.contains("right_index_phalanx"),
        "stderr:\n{err}"
    );
}

/// Grasp mode: the planner plans the first grasp (section III), moves the right hand to its
/// preshape with the vector field (section IV) and closes it along the internal forces until the
/// torque limit holds the box, through the two processes.
#[test]
fn the_planner_moves_the_hand_to_its_planned_preshape_and_grasps_the_box() {
    grasp_through("sim", 1e-9);
}

/// The same grasp against MuJoCo's contact physics: nothing but the fingers' contacts and their
/// friction hold the box (the box settles on the table by micrometres first).
#[cfg(feature = "mujoco")]
#[test]
fn the_planner_grasps_the_box_in_mujoco_through_both_processes() {
    grasp_through("mujoco", 1e-4);
}

#[cfg(feature = "mujoco")]
#[test]
fn the_planner_reaches_its_targets_through_the_mujoco_backend() {
    let m = reach_through("preshape-bridge", &["--backend", "mujoco"], "mujoco");
    // The box rests where it was (the simulator's truth) and the camera reports images of it.
    assert_eq!((m.objects.held_by, m.objects.on_table), (-1, 1));
    assert!(m.objects.camera.stamp_ns > 0, "the camera reported no image");
}

fn grasp_through(backend: &str, box_settles_m: f64) {
    use preshape_interfaces::status_flags::{GRASPED, HAVE_STATE, TARGET_REACHED};
    let domain = unique_domain(&format!("grasp-{backend}"));
    let backend_line = format!("backend = \"{backend}\"");
    let (_dir, path) = config_with(&[("mode = \"reach\"", "mode = \"grasp\""), ("backend = \"sim\"", &backend_line)]);
    let (mut bridge, mut planner) = start_daemons_with(&path, &domain);
    let mut m = Monitor::new(&domain);
    let mut touched = 0u32;
    let mut closest = [f64::INFINITY; 3];
    let reached = wait_until(Duration::from_secs(60), || {
        m.poll();
        if m.status.flags & (HAVE_STATE | TARGET_REACHED) == HAVE_STATE {
            touched |= m.joints.hands[0].contact_groups;
            for (c, d) in closest.iter_mut().zip(m.status.min_distance_m[0]) {
                *c = c.min(d);
            }
        }
        m.status.flags & TARGET_REACHED != 0
    });
    assert!(
        reached,
        "not at the preshape: stage {}, errors {:?} m; planner stderr:\n{}",
        m.status.motion_stage,
        m.status.base_error_m,
        planner.stderr()
    );
    assert_eq!(touched, 0, "the hand touched something on its way: groups {touched:#b}");
    assert!(m.box_moved_m() < box_settles_m, "the box moved {} m before the grasp", m.box_moved_m());
    assert!(closest.iter().all(|d| *d > 2e-3), "closest per group on the way: {closest:?} m");
    let grasped = wait_until(Duration::from_secs(20), || {
        m.poll();
        m.status.flags & GRASPED != 0 && m.objects.held_by == 0
    });
    assert!(grasped, "not grasped: stage {}, flags {:#b}, held by {}", m.status.motion_stage, m.status.flags, m.objects.held_by);
    assert_eq!(m.status.motion_stage, preshape_interfaces::MotionStage::Grasp as u32);
    // Pressing on the box: the fingers go on closing until the torque limit stops them on it.
    wait_until(Duration::from_secs(1), || {
        m.poll();
        false
    });
    assert_ne!(m.status.flags & GRASPED, 0, "the grasp still holds");
    let setup = preshape_config::Setup::load(&path).expect("config");
    let tau = preshape_tests::motor_torque(&setup.hands[0], &m.joints.hands[0].torque_nm);
    let limit = setup.config.planner.grasp_torque_nm;
    assert!(tau > 0.5 * limit, "largest joint torque {tau} N m (closing limit {limit})");
    assert!(planner.terminate().success());
    assert!(bridge.terminate().success());
    assert_eq!(planner.summary_u64("missed_states"), 0);
}

/// Task mode through the two real processes: the planner's sequencer opens the paper's box in the
/// bridge's simulator (grasp, camera search, regrasp, release, crush, open) and exits 0.
#[test]
fn the_planner_opens_the_box_through_both_processes() {
    let domain = unique_domain("task");
    let cfg = default_config();
    let cfg = cfg.to_str().expect("utf-8");
    let mut bridge = Daemon::spawn("preshape-bridge", &["--config", cfg, "--domain", &domain]);
    let mut planner = Daemon::spawn(
        "preshape-planner",
        &["--config", cfg, "--domain", &domain, "--mode", "task", "--exit-when-reached", "--timeout-s", "150"],
    );
    let mut m = Monitor::new(&domain);
    assert_task_opens_the_box(&mut m, &mut planner, &mut bridge, Duration::from_secs(170), || {});
}

/// Watches a task from the bridge's domain (`m`), calling `also` at every poll, until it is done or
/// failed; asserts that every step ran in order and the box is open in the left hand, that the
/// planner exits 0 and the bridge stops cleanly.
pub(crate) fn assert_task_opens_the_box(
    m: &mut Monitor,
    planner: &mut Daemon,
    bridge: &mut Daemon,
    timeout: Duration,
    mut also: impl FnMut(),
) {
    use preshape_interfaces::status_flags::{TARGET_REACHED, TASK_FAILED};
    let mut steps: Vec<u32> = Vec::new();
    let done = wait_until(timeout, || {
        m.poll();
        also();
        if steps.last() != Some(&m.status.task_step) && m.status.task_step != 0 {
            steps.push(m.status.task_step);
        }
        m.status.flags & (TARGET_REACHED | TASK_FAILED) != 0
    });
    assert!(done, "no result: step {}; planner stderr:\n{}", m.status.task_step, planner.stderr());
    assert_eq!(m.status.flags & TASK_FAILED, 0, "the task failed; planner stderr:\n{}", planner.stderr());
    assert_eq!(steps, vec![1, 2, 3, 4, 5, 6, 7], "every step in order");
    assert_eq!(m.objects.opening_state, preshape_interfaces::opening_state::OPEN, "the box is open (the simulator's truth)");
    assert_eq!(m.objects.held_by, 1, "the left hand holds the box");
    assert!(planner.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "the planner exits 0 when done");
    assert!(bridge.terminate().success());
}

/// Any bridge through the one runner: the real planner in reach mode drives the hands to their
/// targets, both stop cleanly on SIGTERM, and the bridge's summary names its backend.
pub(crate) fn reach_through(bridge_bin: &str, extra: &[&str], backend: &str) -> Monitor {
    let domain = unique_domain(&format!("reach-{backend}"));
    let (mut bridge, mut planner) = start_daemons(bridge_bin, extra, &domain, "event");
    let mut m = Monitor::new(&domain);
    let reached = wait_until(Duration::from_secs(60), || {
        m.poll();
        m.status.flags & preshape_interfaces::status_flags::TARGET_REACHED != 0
    });
    assert!(reached, "{backend}: not reached, status flags {:#x}; bridge stderr:\n{}", m.status.flags, bridge.stderr());
    assert_at_target(&m);
    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    assert!(bridge.terminate().success(), "bridge stderr:\n{}", bridge.stderr());
    assert_eq!(bridge.summary_value("backend").as_deref(), Some(backend));
    assert_eq!(bridge.summary_u64("missed_commands"), 0);
    assert!(bridge.stderr().contains(&format!("backend=\"{backend}\"")), "the log names the backend:\n{}", bridge.stderr());
    m
}

#[test]
fn the_planner_reaches_its_targets_through_the_mirror_backend() {
    let m = reach_through("preshape-bridge", &["--backend", "mirror"], "mirror");
    // No box: the camera sees none, nobody holds one.
    assert_eq!((m.objects.camera.box_visible, m.objects.held_by, m.objects.camera.opening_face), (0, -1, -1));
}

/// `examples/custom-bridge`: a backend of its own, built only on the public API, in its own
/// binary.
#[test]
fn the_planner_reaches_its_targets_through_the_example_custom_bridge() {
    reach_through("custom-bridge", &[], "delayed");
}

#[test]
fn an_unknown_backend_or_an_old_key_exits_non_zero_saying_what_to_write() {
    let cfg = default_config();
    let mut d = Daemon::spawn("preshape-bridge", &["--config", cfg.to_str().expect("utf-8"), "--backend", "gazebo"]);
    assert_eq!(d.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(2), "clap's usage error");
    let err = d.stderr();
    assert!(err.contains("gazebo") && err.contains("sim") && err.contains("mirror"), "lists the known backends:\n{err}");

    let (_dir, path) = config_with(&[("backend = \"sim\"", "backend = \"gazebo\"")]);
    let p = path.to_str().expect("utf-8");
    let mut d = Daemon::spawn("preshape-bridge", &["--config", p]);
    assert_eq!(d.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(1));
    let err = d.stderr();
    assert!(err.contains(p) && err.contains("gazebo") && err.contains("`sim`") && err.contains("`mirror`"), "stderr:\n{err}");

    let (_dir, path) = config_with(&[("[bridge.sim]", "[sim]")]);
    let p = path.to_str().expect("utf-8");
    let mut d = Daemon::spawn("preshape-bridge", &["--config", p]);
    assert_eq!(d.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(1));
    let err = d.stderr();
    assert!(err.contains(p) && err.contains("[bridge.sim]") && err.contains("moved"), "says where the key went:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// `preshape-demo --backend NAME` (the reach demo: both daemons, watched) exits 0 with both hands
/// at their targets, on the embedded simulator, the mirror backend and the SAH backend (on the
/// emulator of the vendor's API) alike.
#[test]
fn the_reach_demo_runs_on_the_simulator_the_mirror_and_the_sah() {
    for backend in ["sim", "mirror", "sah"] {
        let mut demo = Daemon::spawn("preshape-demo", &["--backend", backend, "--no-plots", "--timeout-s", "30"]);
        let status = demo.wait_timeout(Duration::from_secs(60)).unwrap_or_else(|| panic!("the demo on {backend} did not finish"));
        let out = demo.stdout();
        assert!(status.success(), "demo on {backend}: {status}\n{out}\n{}", demo.stderr());
        assert!(out.contains("demo done: both hands reached their targets"), "{out}");
        assert!(out.contains(&format!("bridge summary: backend={backend} ")), "the bridge ran {backend}:\n{out}");
    }
}

/// A peer of another release: states stamped with another wire layout version reach the
/// planner, which drops them (it never acts on them), logs once which version it saw and which it
/// reads, and counts them in its summary.
#[test]
fn the_planner_drops_states_of_another_wire_layout_counting_and_saying_why() {
    use preshape_interfaces::transport::Endpoint;
    use preshape_interfaces::{JointStates, ObjectPoses, services};
    let domain = unique_domain("foreign-layout");
    let cfg = default_config();
    let mut planner = Daemon::spawn("preshape-planner", &["--config", cfg.to_str().expect("utf-8"), "--domain", &domain]);
    let e = Endpoint::new(&domain, "old-bridge").expect("endpoint");
    let mut joints = e.publisher::<JointStates>(services::JOINT_STATES).expect("publisher");
    let mut objects = e.publisher::<ObjectPoses>(services::OBJECT_POSES).expect("publisher");
    let mut js = JointStates::default();
    js.hands[0].valid = 1;
    let seen = wait_until(Duration::from_secs(20), || {
        joints.send_as_layout(&js, 1).expect("send");
        objects.send_as_layout(&ObjectPoses::default(), 1).expect("send");
        planner.stderr().contains("dropping states written in wire layout version 1")
    });
    assert!(seen, "no log line for the foreign layout; planner stderr:\n{}", planner.stderr());
    let err = planner.stderr();
    assert!(err.contains(&format!("this planner reads version {}", preshape_interfaces::LAYOUT_VERSION)), "{err}");
    assert!(!err.contains("first state received"), "the planner took a foreign state:\n{err}");
    assert_eq!(err.matches("dropping states").count(), 1, "logged once:\n{err}");
    assert!(planner.terminate().success());
    assert!(planner.summary_u64("foreign_layout") > 0, "{}", planner.stdout());
}

/// The same on the bridge's side: commands of another wire layout are dropped (the watchdog
/// holds the hands), logged once and counted.
#[test]
fn the_bridge_drops_commands_of_another_wire_layout_counting_and_saying_why() {
    use preshape_interfaces::transport::Endpoint;
    use preshape_interfaces::{Command, services};
    let domain = unique_domain("foreign-command");
    let cfg = default_config();
    let mut bridge = Daemon::spawn("preshape-bridge", &["--config", cfg.to_str().expect("utf-8"), "--domain", &domain]);
    let e = Endpoint::new(&domain, "old-planner").expect("endpoint");
    let mut commands = e.publisher::<Command>(services::COMMAND).expect("publisher");
    let seen = wait_until(Duration::from_secs(20), || {
        commands.send_as_layout(&Command::default(), preshape_interfaces::LAYOUT_VERSION + 1).expect("send");
        bridge.stderr().contains(&format!("dropping commands written in wire layout version {}", preshape_interfaces::LAYOUT_VERSION + 1))
    });
    assert!(seen, "no log line for the foreign layout; bridge stderr:\n{}", bridge.stderr());
    assert!(bridge.terminate().success());
    assert!(bridge.summary_u64("foreign_layout") > 0, "{}", bridge.stdout());
    assert_eq!(bridge.summary_u64("commands"), 0, "none was taken");
    assert_eq!(bridge.stderr().matches("dropping commands").count(), 1, "logged once:\n{}", bridge.stderr());
}

/// A rogue writer: once the planner has stopped, a process that opens the command service and
/// writes position commands (answering the newest state, as a planner would) does not move the
/// hands. The bridge refuses every one ("no live planner"), counts them in its summary, and logs
/// them one line a second, not one per message.
#[test]
fn after_the_planner_stops_a_rogue_command_writer_moves_nothing() {
    use preshape_interfaces::transport::Endpoint;
    use preshape_interfaces::{Command, CommandMode, JointStates, RIGHT, services};
    let domain = unique_domain("rogue");
    let (mut bridge, mut planner) = start(&domain, "event");
    let mut m = Monitor::new(&domain);
    assert!(wait_until(Duration::from_secs(20), || {
        m.poll();
        m.commands() > 300
    }));
    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    std::thread::sleep(Duration::from_millis(100));
    m.poll();
    let before = m.joints.hands[RIGHT].position_rad;

    let e = Endpoint::new(&domain, "rogue").expect("endpoint");
    let mut commands = e.publisher::<Command>(services::COMMAND).expect("publisher");
    let mut states = e.subscriber::<JointStates>(services::JOINT_STATES, services::stale_after(1_000_000)).expect("subscriber");
    let mut cmd = Command::default();
    let mut js = JointStates::default();
    let started = std::time::Instant::now();
    let mut sent = 0u64;
    while started.elapsed() < Duration::from_millis(2500) {
        states.take_newest(&mut js).expect("receive");
        cmd.state_seq = js.header.seq;
        cmd.hands[RIGHT].mode = CommandMode::Position as u32;
        cmd.hands[RIGHT].joint_position_rad = before;
        cmd.hands[RIGHT].joint_position_rad[6] = before[6] + 0.5; // index flex
        cmd.hands[RIGHT].base_target = m.bases.poses[RIGHT];
        commands.send(&cmd).expect("send");
        sent += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    m.poll();
    let after = m.joints.hands[RIGHT].position_rad;
    assert!((after[6] - before[6]).abs() < 1e-9, "the rogue moved the index finger: {} -> {}", before[6], after[6]);
    assert!(bridge.terminate().success(), "bridge stderr:\n{}", bridge.stderr());
    let refused = bridge.summary_u64("refused_no_planner");
    assert!(refused > sent / 2, "{refused} of {sent} rogue commands counted as refused:\n{}", bridge.stdout());
    let err = bridge.stderr();
    let lines = err.matches("no live planner").count();
    assert!((1..=4).contains(&lines), "{lines} log lines for 2.5 s of refusals (one a second):\n{err}");
    assert!(err.contains("refused"), "{err}");
}

/// Task-level recovery from a bridge restart: the bridge is killed (SIGKILL) in the regrasp (step
/// 3) and started again, its simulated world starting over (the box back on the table, the hands
/// at their start). The planner sees the new writer, holds both hands, and starts the task over
/// from what is observed; the box is opened. The log says what was detected and what was done.
#[test]
fn a_bridge_restarted_mid_task_is_seen_and_the_task_starts_over_from_what_is_observed() {
    use preshape_interfaces::status_flags::{RECOVERING, TARGET_REACHED, TASK_FAILED};
    let domain = unique_domain("task-restart");
    let cfg = default_config();
    let cfg = cfg.to_str().expect("utf-8");
    let args = ["--config", cfg, "--domain", domain.as_str()];
    let mut bridge = Daemon::spawn("preshape-bridge", &args);
    let mut planner = Daemon::spawn(
        "preshape-planner",
        &["--config", cfg, "--domain", &domain, "--mode", "task", "--exit-when-reached", "--timeout-s", "240"],
    );
    let mut m = Monitor::new(&domain);
    let in_regrasp = wait_until(Duration::from_secs(120), || {
        m.poll();
        m.status.task_step == 3 || m.status.flags & TASK_FAILED != 0
    });
    assert!(in_regrasp && m.status.flags & TASK_FAILED == 0, "never reached the regrasp; planner stderr:\n{}", planner.stderr());
    std::thread::sleep(Duration::from_millis(500));
    bridge.kill();
    std::thread::sleep(Duration::from_millis(200));
    let mut bridge = Daemon::spawn("preshape-bridge", &args);
    let mut steps: Vec<u32> = Vec::new();
    let mut recovering = false;
    let done = wait_until(Duration::from_secs(200), || {
        m.poll();
        recovering |= m.status.flags & RECOVERING != 0;
        if steps.last() != Some(&m.status.task_step) && m.status.task_step != 0 {
            steps.push(m.status.task_step);
        }
        m.status.flags & (TARGET_REACHED | TASK_FAILED) != 0
    });
    let err = planner.stderr();
    assert!(done, "no result: step {}; planner stderr:\n{err}", m.status.task_step);
    assert_eq!(m.status.flags & TASK_FAILED, 0, "the task failed; planner stderr:\n{err}");
    assert!(recovering, "the status never said it was recovering");
    assert!(err.contains("the bridge restarted"), "{err}");
    assert!(err.contains("starts over from step 1"), "{err}");
    // After the restart the task ran again from the grasp to the end.
    let from = steps.iter().position(|&s| s == 1).unwrap_or_else(|| panic!("never back at step 1: {steps:?}"));
    assert_eq!(&steps[from..], &[1, 2, 3, 4, 5, 6, 7], "every step in order after the restart: {steps:?}");
    assert_eq!(m.objects.opening_state, preshape_interfaces::opening_state::OPEN, "the box is open (the simulator's truth)");
    assert!(planner.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "the planner exits 0 when done:\n{err}");
    assert!(bridge.terminate().success());
    assert_eq!(planner.summary_u64("task_restarts"), 1, "{}", planner.stdout());
    assert!(planner.summary_u64("bridge_restarts") >= 1, "{}", planner.stdout());
}

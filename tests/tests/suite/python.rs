//! The Python side of the wire (`python/preshape_wire`, `examples/python-bridge`): the same layout
//! as the Rust types, a Python bridge driving the real planner, a Python client reading the Rust
//! daemons, and a crashed Python writer's restart on the next generation.

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;
use preshape_interfaces::*;
use preshape_tests::{Daemon, Monitor, default_config, python, start_daemons, unique_domain, wait_until, workspace_dir};

/// Size, alignment, field offsets and (for payloads) the iceoryx2 type name of a Rust type.
struct Layout {
    size: usize,
    align: usize,
    fields: BTreeMap<&'static str, usize>,
    type_name: Option<&'static str>,
}

macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {
        (stringify!($t), Layout {
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: [$((stringify!($f), offset_of!($t, $f))),*].into_iter().collect(),
            type_name: None,
        })
    };
    (payload $t:ident { $($f:ident),* $(,)? }) => {{
        let (name, mut l) = layout!($t { $($f),* });
        // SAFETY: reads the type name iceoryx2 uses; no precondition.
        l.type_name = Some(unsafe { <$t as ZeroCopySend>::type_name() });
        (name, l)
    }};
}

fn rust_layouts() -> Vec<(&'static str, Layout)> {
    vec![
        layout!(Header { seq, stamp_ns, layout_version, writer_pid }),
        layout!(Pose { position_m, orientation_xyzw }),
        layout!(Twist { linear_m_s, angular_rad_s }),
        layout!(HandJointState { position_rad, velocity_rad_s, torque_nm, fingertip_force_n, contact_groups, valid }),
        layout!(ArmJointState { position_rad, velocity_rad_s, effort_nm, joints, valid }),
        layout!(CameraReport { box_visible, opening_visible, opening_face, opening_state, opening_center_box_m, box_pose, stamp_ns }),
        layout!(HandCommand { joint_position_rad, joint_velocity_rad_s, base_target, base_twist, max_torque_nm, mode, reserved }),
        layout!(ArmCommand { position_rad, velocity_rad_s, joints, mode }),
        layout!(payload JointStates { header, hands, arms }),
        layout!(payload HandBasePoses { header, poses, twists, kind }),
        layout!(payload ObjectPoses { header, box_pose, box_twist, box_size_m, held_by, on_table, camera, opening_state, reserved }),
        layout!(payload Command { header, state_seq, hands, task_step, motion_stage, arms }),
        layout!(payload PlannerStatus {
            header, state_seq, min_distance_m, base_error_m, joint_error_rad, overruns, missed_states, compute_ns, task_step,
            motion_stage, flags, lost_hands,
        }),
        layout!(payload Heartbeat { header, role, state, pid, reserved, cycles, overruns, missed }),
    ]
}

fn python_run(args: &[&str]) -> String {
    let out =
        std::process::Command::new(python()).args(args).env("PYTHONPATH", workspace_dir().join("python")).output().expect("run python");
    assert!(out.status.success(), "python {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8")
}

#[test]
fn the_python_structures_match_the_rust_types_field_by_field() {
    let json: serde_json::Value = serde_json::from_str(&python_run(&["-m", "preshape_wire.layout"])).expect("layout JSON");
    assert_eq!(json["layout_version"], LAYOUT_VERSION);
    let names: Vec<&str> = json["joint_names"].as_array().expect("names").iter().map(|n| n.as_str().expect("name")).collect();
    assert_eq!(names, JOINT_NAMES);
    let types = json["types"].as_object().expect("types");
    let rust = rust_layouts();
    assert_eq!(types.len(), rust.len(), "the same structures on both sides: {:?}", types.keys().collect::<Vec<_>>());
    for (name, l) in &rust {
        let py = &types.get(*name).unwrap_or_else(|| panic!("python/preshape_wire/msg.py has no {name}"));
        assert_eq!(py["size"], l.size, "{name}: size");
        assert_eq!(py["align"], l.align, "{name}: alignment");
        let fields = py["fields"].as_object().expect("fields");
        assert_eq!(fields.len(), l.fields.len(), "{name}: fields {:?}", fields.keys().collect::<Vec<_>>());
        for (field, offset) in &l.fields {
            assert_eq!(fields.get(*field).and_then(|v| v.as_u64()), Some(*offset as u64), "{name}.{field}: offset");
        }
        assert_eq!(py.get("type_name").and_then(|v| v.as_str()), l.type_name, "{name}: iceoryx2 type name");
    }
}

fn python_bridge(domain: &str) -> Daemon {
    let script = workspace_dir().join("examples/python-bridge/bridge.py");
    let cfg = default_config();
    Daemon::spawn_program(
        "python-bridge",
        &python(),
        &[script.to_str().expect("utf-8"), "--config", cfg.to_str().expect("utf-8"), "--domain", domain],
    )
}

/// The Python mirror bridge at 1 kHz (the configuration's rate) and the real planner in reach
/// mode: the planner drives both hands to their targets through it. Then the bridge is killed
/// with SIGKILL and restarted: the new one takes the next generation of each service (the crashed
/// writer still holds the first), numbers afresh from 1, and the planner follows it.
#[test]
fn the_planner_reaches_its_targets_through_the_python_bridge_and_follows_its_restart() {
    use preshape_interfaces::status_flags::TARGET_REACHED;
    let domain = unique_domain("py-bridge");
    let mut bridge = python_bridge(&domain);
    let cfg = default_config();
    let mut planner = Daemon::spawn("preshape-planner", &["--config", cfg.to_str().expect("utf-8"), "--domain", &domain]);
    let mut m = Monitor::new(&domain);
    let reached = wait_until(Duration::from_secs(60), || {
        m.poll();
        m.status.flags & TARGET_REACHED != 0
    });
    assert!(
        reached,
        "not reached: flags {:#x}; python stderr:\n{}\nplanner stderr:\n{}",
        m.status.flags,
        bridge.stderr(),
        planner.stderr()
    );
    let setup = preshape_config::Setup::load(default_config()).expect("config");
    for (h, (side, target)) in setup.config.planner.reach.iter().into_iter().enumerate() {
        let goal = target.expect("target").base_pose.position_m;
        let got = m.bases.poses[h].position_m;
        let err = (0..3).map(|k| (got[k] - goal[k]).powi(2)).sum::<f64>().sqrt();
        assert!(err < 0.003, "{side} base {err} m from its target");
        assert_eq!(setup.hands[h].limit_violation(&m.joints.hands[h].position_rad, 1e-9), None, "{side} within its limits");
    }
    assert!(bridge.stderr().contains("planner connected"), "the Python bridge saw the planner's heartbeat:\n{}", bridge.stderr());

    // SIGKILL: the Python writer's blackboard entries stay taken; the restart moves on.
    let old_seq = m.joints.header.seq;
    bridge.kill();
    let mut bridge = python_bridge(&domain);
    let statuses = m.statuses();
    let followed = wait_until(Duration::from_secs(30), || {
        m.poll();
        m.joints.header.seq < old_seq && m.statuses() > statuses + 200 && m.status.state_seq < old_seq
    });
    assert!(
        followed,
        "the planner did not follow the restarted Python bridge (state seq {}, status state_seq {}); python stderr:\n{}",
        m.joints.header.seq,
        m.status.state_seq,
        bridge.stderr()
    );
    assert!(
        bridge.stderr().contains("state generation=1"),
        "the restart took the next generation (the killed writer holds the first):\n{}",
        bridge.stderr()
    );
    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    assert!(bridge.terminate().success(), "python stderr:\n{}", bridge.stderr());
    assert!(bridge.summary_u64("cycles") > 200);
    assert_eq!(bridge.summary_u64("missed_commands"), 0);
}

/// A Python client (`python -m preshape_wire.status`) reads the planner's status while the Rust
/// daemons run: consecutive, fresh statuses with the state received.
#[test]
fn a_python_client_reads_the_status_of_the_rust_daemons() {
    let domain = unique_domain("py-status");
    let (mut bridge, mut planner) = start_daemons("preshape-bridge", &[], &domain, "event");
    let mut m = Monitor::new(&domain);
    assert!(wait_until(Duration::from_secs(20), || {
        m.poll();
        m.statuses() > 100
    }));
    let out = python_run(&["-m", "preshape_wire.status", "--domain", &domain, "--count", "50", "--timeout-s", "20"]);
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    assert_eq!(lines.len(), 50);
    let seqs: Vec<u64> = lines.iter().map(|l| l["seq"].as_u64().expect("seq")).collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "statuses in order: {seqs:?}");
    assert!(lines.iter().all(|l| l["flags"].as_u64().expect("flags") & u64::from(status_flags::HAVE_STATE) != 0));
    assert!(lines.iter().all(|l| l["missed"] == 0), "the reader kept up");
    m.poll();
    assert!(m.status.header.seq >= *seqs.last().expect("a status"), "the Python client read the planner's live sequence");
    assert!(planner.terminate().success());
    assert!(bridge.terminate().success());
}

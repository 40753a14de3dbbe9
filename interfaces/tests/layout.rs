//! Field offsets of every payload, as docs/wire.md states them. A failure here means
//! the layout changed: bump `LAYOUT_VERSION`, the type names' `::vN`, and the table in docs/wire.md.

use core::mem::{align_of, offset_of, size_of};

use preshape_interfaces::*;

#[test]
fn header_pose_twist() {
    assert_eq!(
        (offset_of!(Header, seq), offset_of!(Header, stamp_ns), offset_of!(Header, layout_version), offset_of!(Header, writer_pid)),
        (0, 8, 16, 20)
    );
    assert_eq!((offset_of!(Pose, position_m), offset_of!(Pose, orientation_xyzw)), (0, 24));
    assert_eq!((offset_of!(Twist, linear_m_s), offset_of!(Twist, angular_rad_s)), (0, 24));
}

#[test]
fn joint_states() {
    assert_eq!(offset_of!(HandJointState, position_rad), 0);
    assert_eq!(offset_of!(HandJointState, velocity_rad_s), 136);
    assert_eq!(offset_of!(HandJointState, torque_nm), 272);
    assert_eq!(offset_of!(HandJointState, fingertip_force_n), 408);
    assert_eq!(offset_of!(HandJointState, contact_groups), 504);
    assert_eq!(offset_of!(HandJointState, valid), 508);
    assert_eq!(size_of::<HandJointState>(), 512);
    assert_eq!((offset_of!(JointStates, header), offset_of!(JointStates, hands), offset_of!(JointStates, arms)), (0, 24, 1048));
    assert_eq!(offset_of!(ArmJointState, position_rad), 0);
    assert_eq!(offset_of!(ArmJointState, velocity_rad_s), 56);
    assert_eq!(offset_of!(ArmJointState, effort_nm), 112);
    assert_eq!(offset_of!(ArmJointState, joints), 168);
    assert_eq!(offset_of!(ArmJointState, valid), 172);
    assert_eq!(size_of::<ArmJointState>(), 176);
    assert_eq!((size_of::<JointStates>(), align_of::<JointStates>()), (1400, 8));
}

#[test]
fn hand_base_poses() {
    assert_eq!(offset_of!(HandBasePoses, poses), 24);
    assert_eq!(offset_of!(HandBasePoses, twists), 136);
    assert_eq!(offset_of!(HandBasePoses, kind), 232);
    assert_eq!(size_of::<HandBasePoses>(), 240);
}

#[test]
fn object_poses() {
    assert_eq!(offset_of!(ObjectPoses, box_pose), 24);
    assert_eq!(offset_of!(ObjectPoses, box_twist), 80);
    assert_eq!(offset_of!(ObjectPoses, box_size_m), 128);
    assert_eq!(offset_of!(ObjectPoses, held_by), 152);
    assert_eq!(offset_of!(ObjectPoses, on_table), 156);
    assert_eq!(offset_of!(ObjectPoses, camera), 160);
    assert_eq!(offset_of!(CameraReport, box_visible), 0);
    assert_eq!(offset_of!(CameraReport, opening_visible), 4);
    assert_eq!(offset_of!(CameraReport, opening_face), 8);
    assert_eq!(offset_of!(CameraReport, opening_state), 12);
    assert_eq!(offset_of!(CameraReport, opening_center_box_m), 16);
    assert_eq!(offset_of!(CameraReport, box_pose), 40);
    assert_eq!(offset_of!(CameraReport, stamp_ns), 96);
    assert_eq!(size_of::<CameraReport>(), 104);
    assert_eq!(offset_of!(ObjectPoses, opening_state), 264);
    assert_eq!(offset_of!(ObjectPoses, reserved), 268);
    assert_eq!(size_of::<ObjectPoses>(), 272);
}

#[test]
fn command() {
    assert_eq!(offset_of!(HandCommand, joint_position_rad), 0);
    assert_eq!(offset_of!(HandCommand, joint_velocity_rad_s), 136);
    assert_eq!(offset_of!(HandCommand, base_target), 272);
    assert_eq!(offset_of!(HandCommand, base_twist), 328);
    assert_eq!(offset_of!(HandCommand, max_torque_nm), 376);
    assert_eq!(offset_of!(HandCommand, mode), 384);
    assert_eq!(size_of::<HandCommand>(), 392);
    assert_eq!(offset_of!(Command, state_seq), 24);
    assert_eq!(offset_of!(Command, hands), 32);
    assert_eq!(offset_of!(Command, task_step), 816);
    assert_eq!(offset_of!(Command, motion_stage), 820);
    assert_eq!(offset_of!(Command, arms), 824);
    assert_eq!(offset_of!(ArmCommand, position_rad), 0);
    assert_eq!(offset_of!(ArmCommand, velocity_rad_s), 56);
    assert_eq!(offset_of!(ArmCommand, joints), 112);
    assert_eq!(offset_of!(ArmCommand, mode), 116);
    assert_eq!(size_of::<ArmCommand>(), 120);
    assert_eq!(size_of::<Command>(), 1064);
}

#[test]
fn status_and_heartbeat() {
    assert_eq!(offset_of!(PlannerStatus, state_seq), 24);
    assert_eq!(offset_of!(PlannerStatus, min_distance_m), 32);
    assert_eq!(offset_of!(PlannerStatus, base_error_m), 80);
    assert_eq!(offset_of!(PlannerStatus, joint_error_rad), 96);
    assert_eq!(offset_of!(PlannerStatus, overruns), 112);
    assert_eq!(offset_of!(PlannerStatus, missed_states), 120);
    assert_eq!(offset_of!(PlannerStatus, compute_ns), 128);
    assert_eq!(offset_of!(PlannerStatus, task_step), 136);
    assert_eq!(offset_of!(PlannerStatus, motion_stage), 140);
    assert_eq!(offset_of!(PlannerStatus, flags), 144);
    assert_eq!(offset_of!(PlannerStatus, lost_hands), 148);
    assert_eq!(size_of::<PlannerStatus>(), 152);
    assert_eq!(offset_of!(Heartbeat, role), 24);
    assert_eq!(offset_of!(Heartbeat, state), 28);
    assert_eq!(offset_of!(Heartbeat, pid), 32);
    assert_eq!(offset_of!(Heartbeat, cycles), 40);
    assert_eq!(offset_of!(Heartbeat, overruns), 48);
    assert_eq!(offset_of!(Heartbeat, missed), 56);
    assert_eq!(size_of::<Heartbeat>(), 64);
}

#[test]
fn type_names_are_explicit_and_versioned() {
    use iceoryx2::prelude::ZeroCopySend;
    // SAFETY: type_name only reads the name the derive generated.
    let names = unsafe {
        [
            JointStates::type_name(),
            HandBasePoses::type_name(),
            ObjectPoses::type_name(),
            Command::type_name(),
            PlannerStatus::type_name(),
            Heartbeat::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "preshape::JointStates::v3",
            "preshape::HandBasePoses::v1",
            "preshape::ObjectPoses::v1",
            "preshape::Command::v2",
            "preshape::PlannerStatus::v1",
            "preshape::Heartbeat::v1"
        ]
    );
}

//! Conversions between the wire types of `preshape-interfaces` and nalgebra.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use preshape_interfaces::{Command, CommandMode, HandCommand, ObjectPoses, Pose, Twist};

use crate::NQ;

/// A wire pose as an isometry; `None` when a value is not finite or the quaternion is far from
/// unit length (more than 1e-3 off), so a bad pose is never silently "fixed".
pub fn iso_from_pose(p: &Pose) -> Option<Isometry3<f64>> {
    let [x, y, z] = p.position_m;
    let [qx, qy, qz, qw] = p.orientation_xyzw;
    if ![x, y, z, qx, qy, qz, qw].iter().all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(qw, qx, qy, qz);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return None;
    }
    Some(Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_quaternion(q)))
}

/// The box where the camera's latest image measured it: `None` when that image did not show
/// the box (then `camera.box_pose` is not a measurement) or when the pose is not one. The
/// planner's box estimate reads the camera through here; `ObjectPoses::box_pose` is a
/// simulator's truth, never the planner's.
pub fn seen_box(objects: &ObjectPoses) -> Option<Isometry3<f64>> {
    if objects.camera.box_visible == 1 { iso_from_pose(&objects.camera.box_pose) } else { None }
}

/// An isometry as a wire pose.
pub fn pose_from_iso(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose { position_m: [t.x, t.y, t.z], orientation_xyzw: [q.i, q.j, q.k, q.w] }
}

/// Linear and angular velocity as a wire twist.
pub fn twist(linear: &Vector3<f64>, angular: &Vector3<f64>) -> Twist {
    Twist { linear_m_s: [linear.x, linear.y, linear.z], angular_rad_s: [angular.x, angular.y, angular.z] }
}

/// Writes one hand's position command: its base toward `base`, its joints toward `q`, closing with
/// at most `max_torque_nm` (0: the bridge's default). The one writer of a moving hand's command.
pub fn command_position(hc: &mut HandCommand, base: &Isometry3<f64>, q: &[f64; NQ], max_torque_nm: f64) {
    hc.mode = CommandMode::Position as u32;
    hc.base_target = pose_from_iso(base);
    hc.joint_position_rad = *q;
    hc.max_torque_nm = max_torque_nm;
}

/// Both hands and their arms hold where they are (the bridge keeps each hand's last safe
/// targets).
pub fn command_hold(cmd: &mut Command) {
    for hc in &mut cmd.hands {
        hc.mode = CommandMode::Hold as u32;
    }
    for ac in &mut cmd.arms {
        ac.mode = CommandMode::Hold as u32;
    }
}

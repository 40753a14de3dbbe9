//! Conversions between the wire types of `preshape-interfaces` and nalgebra.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use preshape_interfaces::{Pose, Twist};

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

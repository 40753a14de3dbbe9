//! Speed-limited steps toward a target, shared by the planner's setpoint generator and the
//! bridge's rate limiter so both agree on what "within the speed limits" means.
//!
//! # Real-time
//! Neither function allocates.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::{HandModel, NQ};

/// Moves every actuated joint of `q` toward `goal` by at most its speed limit times `dt`, then
/// sets the coupled joints. Returns whether any joint was limited.
pub fn step_joints_toward(model: &HandModel, q: &mut [f64; NQ], goal: &[f64; NQ], dt: f64) -> bool {
    let mut limited = false;
    for &i in model.actuated() {
        let step = model.joints()[i].max_speed_rad_s * dt;
        let d = goal[i] - q[i];
        if d.abs() > step {
            q[i] += step.copysign(d);
            limited = true;
        } else {
            q[i] = goal[i];
        }
    }
    model.apply_coupling(q);
    limited
}

/// Moves `from` toward `goal` by at most `max_m` in translation and `max_rad` in rotation.
/// Returns the new pose and whether it was limited.
pub fn step_pose_toward(from: &Isometry3<f64>, goal: &Isometry3<f64>, max_m: f64, max_rad: f64) -> (Isometry3<f64>, bool) {
    let dp = goal.translation.vector - from.translation.vector;
    let (p, lp) =
        if dp.norm() > max_m { (from.translation.vector + dp * (max_m / dp.norm()), true) } else { (goal.translation.vector, false) };
    let dr = goal.rotation * from.rotation.inverse();
    let (r, lr) = if dr.angle() > max_rad {
        (UnitQuaternion::from_scaled_axis(dr.scaled_axis() * (max_rad / dr.angle())) * from.rotation, true)
    } else {
        (goal.rotation, false)
    };
    (Isometry3::from_parts(Translation3::from(p), r), lp || lr)
}

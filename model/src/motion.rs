//! Speed-limited steps toward a target, shared by the planner's setpoint generator and the
//! bridge's rate limiter so both agree on what "within the speed limits" means.
//!
//! # Real-time
//! Neither function allocates.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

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

/// One step of a first-order lag of the actuated joints of `q` toward `goal` with time constant
/// `tau_s` (0: at once), each joint's speed capped at its limit and its angle kept within its
/// range; then the coupled joints follow their masters. What a position-controlled joint does in
/// the embedded simulator and the mirror backend.
pub fn lag_joints_toward(model: &HandModel, q: &mut [f64; NQ], goal: &[f64; NQ], tau_s: f64, dt: f64) {
    for &i in model.actuated() {
        let j = &model.joints()[i];
        let d = goal[i] - q[i];
        let v = if tau_s > 0.0 { d / tau_s } else { d / dt.max(1e-12) };
        let v = v.clamp(-j.max_speed_rad_s, j.max_speed_rad_s);
        let next = q[i] + v * dt;
        // A lag never overshoots its goal.
        let next = if (goal[i] - next) * d < 0.0 { goal[i] } else { next };
        q[i] = next.clamp(j.lower_rad, j.upper_rad);
    }
    model.apply_coupling(q);
}

/// One step of a first-order lag of the pose `from` toward `goal` with time constant `tau_s` (0:
/// at once), its linear speed capped at `max_m_s` and its angular speed at `max_rad_s`. Returns
/// the new pose and the linear and angular velocity of the step (world frame).
pub fn lag_pose_toward(
    from: &Isometry3<f64>,
    goal: &Isometry3<f64>,
    tau_s: f64,
    max_m_s: f64,
    max_rad_s: f64,
    dt: f64,
) -> (Isometry3<f64>, Vector3<f64>, Vector3<f64>) {
    let tau = if tau_s > 0.0 { tau_s } else { dt.max(1e-12) };
    let cap = |mut v: Vector3<f64>, max: f64| {
        if v.norm() > max {
            v *= max / v.norm();
        }
        v
    };
    let e = goal.translation.vector - from.translation.vector;
    let v = cap(e / tau, max_m_s);
    let v = if v.norm() * dt > e.norm() { e / dt.max(1e-12) } else { v };
    let rv = (goal.rotation * from.rotation.inverse()).scaled_axis();
    let w = cap(rv / tau, max_rad_s);
    let w = if w.norm() * dt > rv.norm() { rv / dt.max(1e-12) } else { w };
    let pose = Isometry3::from_parts(
        Translation3::from(from.translation.vector + v * dt),
        UnitQuaternion::from_scaled_axis(w * dt) * from.rotation,
    );
    (pose, v, w)
}

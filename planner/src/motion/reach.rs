//! The plain reach: each hand's base and fingers driven to a configured target along a
//! speed-limited setpoint, within the joint limits. The paper's planning (section III) and vector
//! field (section IV) replace the targets and the setpoint generator; the loop around them stays.
//!
//! # Real-time
//! [`Reach::update`] does not allocate.

use nalgebra::Isometry3;
use preshape_config::{ReachTarget, Setup};
use preshape_interfaces::{Command, CommandMode, HANDS, HandBasePoses, JointStates};
use preshape_model::motion::{step_joints_toward, step_pose_toward};
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_model::{HandModel, NQ};

#[derive(Debug, Clone)]
struct Goal {
    base: Isometry3<f64>,
    /// `Some(angle)` for the joints the target names; the rest keep their first measured angle.
    joints: [Option<f64>; NQ],
}

/// How far each hand still is from its target.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReachProgress {
    pub base_error_m: [f64; HANDS],
    pub joint_error_rad: [f64; HANDS],
    /// Every hand with a target is within tolerance.
    pub reached: bool,
}

/// The reach controller.
#[derive(Debug, Clone)]
pub struct Reach {
    models: [HandModel; HANDS],
    goals: [Option<Goal>; HANDS],
    /// Goal joint angles, resolved at the first state.
    goal_q: [[f64; NQ]; HANDS],
    setpoint: [Option<([f64; NQ], Isometry3<f64>)>; HANDS],
    dt: f64,
    base_speed: f64,
    base_ang_speed: f64,
    pos_tol: f64,
    joint_tol: f64,
}

fn goal(t: &ReachTarget) -> Goal {
    let mut joints = [None; NQ];
    for (name, v) in &t.joints_rad {
        if let Some(i) = preshape_interfaces::JOINT_NAMES.iter().position(|n| n == name) {
            joints[i] = Some(*v);
        }
    }
    Goal { base: t.base_pose.to_isometry(), joints }
}

impl Reach {
    pub fn new(setup: &Setup) -> Self {
        let c = &setup.config;
        let r = &c.planner.reach;
        Self {
            models: setup.hands.clone(),
            goals: [r.right.as_ref().map(goal), r.left.as_ref().map(goal)],
            goal_q: [[0.0; NQ]; HANDS],
            setpoint: [None; HANDS],
            dt: setup.period_ns() as f64 * 1e-9,
            base_speed: c.limits.base_speed_m_s,
            base_ang_speed: c.limits.base_angular_speed_rad_s,
            pos_tol: r.position_tolerance_m,
            joint_tol: r.joint_tolerance_rad,
        }
    }

    /// Whether any hand has a target.
    pub fn has_targets(&self) -> bool {
        self.goals.iter().any(Option::is_some)
    }

    /// One step: the next setpoint of each hand from the measured state, into `cmd`.
    pub fn update(&mut self, joints: &JointStates, bases: &HandBasePoses, cmd: &mut Command) -> ReachProgress {
        let mut progress = ReachProgress { reached: true, ..Default::default() };
        for h in 0..HANDS {
            let hc = &mut cmd.hands[h];
            let js = &joints.hands[h];
            let measured_base = iso_from_pose(&bases.poses[h]);
            let (Some(goal), Some(base_now), 1) = (&self.goals[h], measured_base, js.valid) else {
                hc.mode = CommandMode::Hold as u32;
                progress.reached &= self.goals[h].is_none();
                continue;
            };
            let model = &self.models[h];
            let (mut q, mut base) = match self.setpoint[h] {
                Some(s) => s,
                None => {
                    // First state: resolve the goal's unnamed joints to the measured angles.
                    let mut g = js.position_rad;
                    for (i, v) in goal.joints.iter().enumerate() {
                        if let Some(v) = v {
                            g[i] = *v;
                        }
                    }
                    model.clamp_to_limits(&mut g);
                    self.goal_q[h] = g;
                    let mut q0 = js.position_rad;
                    model.clamp_to_limits(&mut q0);
                    (q0, base_now)
                }
            };
            step_joints_toward(model, &mut q, &self.goal_q[h], self.dt);
            (base, _) = step_pose_toward(&base, &goal.base, self.base_speed * self.dt, self.base_ang_speed * self.dt);
            self.setpoint[h] = Some((q, base));
            hc.mode = CommandMode::Position as u32;
            hc.joint_position_rad = q;
            hc.joint_velocity_rad_s = [0.0; NQ];
            hc.base_target = pose_from_iso(&base);
            hc.base_twist = Default::default();
            hc.max_torque_nm = 0.0;
            let be = (goal.base.translation.vector - base_now.translation.vector).norm();
            let mut je = 0.0f64;
            for &i in model.actuated() {
                je = je.max((self.goal_q[h][i] - js.position_rad[i]).abs());
            }
            progress.base_error_m[h] = be;
            progress.joint_error_rad[h] = je;
            let re = (goal.base.rotation * base_now.rotation.inverse()).angle();
            progress.reached &= be <= self.pos_tol && je <= self.joint_tol && re <= self.joint_tol;
        }
        progress
    }
}

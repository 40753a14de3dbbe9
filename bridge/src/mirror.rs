//! The mirror backend, like ros2_control's mock hardware: what is commanded is what is measured.
//!
//! - In position mode each actuated joint follows its target through a first-order lag
//!   (`bridge.mirror.joint_time_constant_s`) within its speed limit and range; coupled joints
//!   follow their masters; each hand base follows its target likewise
//!   (`bridge.mirror.base_time_constant_s`, within `[limits]`' base speeds). Hold keeps the pose.
//!   A hand on an arm has its base where the arm's joints put it, the joints lagging the arm's
//!   command ([`crate::arm`]).
//! - No physics: no contacts, no torques, nothing held. No box: the objects report none
//!   (`camera.box_visible = 0`, `held_by = -1`, an identity pose and zero size).
//!
//! For bring-up (does the planner command what I expect?) and for testing a planner against
//! nothing.
//!
//! # Real-time
//! After [`Mirror::new`], [`Backend::read_state`] and [`Backend::write_command`] do not allocate.

use nalgebra::{Isometry3, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{Command, CommandMode, HANDS, ObjectPoses};
use preshape_model::motion::{lag_joints_toward, lag_pose_toward};
use preshape_model::wire::{pose_from_iso, twist};
use preshape_model::{HandModel, NQ};

use crate::arm::ArmDrive;
use crate::backend::{Backend, StateFrame, StepClock, TimeWentBack, position_target};

/// Why the mirror refused a call.
#[derive(Debug, thiserror::Error)]
pub enum MirrorError {
    #[error("mirror backend: {0}")]
    TimeWentBack(#[from] TimeWentBack),
}

#[derive(Debug, Clone)]
struct MirrorHand {
    model: HandModel,
    q: [f64; NQ],
    qd: [f64; NQ],
    base: Isometry3<f64>,
    lin: Vector3<f64>,
    ang: Vector3<f64>,
    mode: CommandMode,
    q_cmd: [f64; NQ],
    base_cmd: Isometry3<f64>,
    /// The arm the hand is mounted on (its base then goes where the arm puts it).
    arm: Option<ArmDrive>,
}

/// Commanded joints and bases become measured ones after a lag; see the module docs.
#[derive(Debug, Clone)]
pub struct Mirror {
    hands: [MirrorHand; HANDS],
    joint_tau_s: f64,
    base_tau_s: f64,
    base_speed_m_s: f64,
    base_angular_speed_rad_s: f64,
    clock: StepClock,
}

/// Longest step integrated at once (s): a longer gap (a stalled process) is taken in pieces.
const MAX_STEP_S: f64 = 0.005;

impl Mirror {
    /// Both hands at their configured start poses with open fingers (the start angles clamped
    /// into the joint limits), as `[bridge.mirror]` and `[limits]` say.
    pub fn new(setup: &Setup) -> Self {
        let c = &setup.config;
        let hand = |i: usize, base: Isometry3<f64>| {
            let model = setup.hands[i].clone();
            let q = model.open();
            let arm = ArmDrive::of(setup, i, c.bridge.mirror.joint_time_constant_s);
            let base = arm.as_ref().map_or(base, ArmDrive::hand_base);
            MirrorHand {
                arm,
                q,
                qd: [0.0; NQ],
                base,
                lin: Vector3::zeros(),
                ang: Vector3::zeros(),
                mode: CommandMode::Hold,
                q_cmd: q,
                base_cmd: base,
                model,
            }
        };
        Self {
            hands: [hand(0, c.hands.right.base_pose.to_isometry()), hand(1, c.hands.left.base_pose.to_isometry())],
            joint_tau_s: c.bridge.mirror.joint_time_constant_s,
            base_tau_s: c.bridge.mirror.base_time_constant_s,
            base_speed_m_s: c.limits.base_speed_m_s,
            base_angular_speed_rad_s: c.limits.base_angular_speed_rad_s,
            clock: StepClock::new(MAX_STEP_S),
        }
    }

    fn step(&mut self, dt: f64) {
        for hand in &mut self.hands {
            let q_prev = hand.q;
            if let Some(arm) = &mut hand.arm {
                let before = hand.base;
                hand.base = arm.step(dt);
                hand.lin = (hand.base.translation.vector - before.translation.vector) / dt;
                hand.ang = (hand.base.rotation * before.rotation.inverse()).scaled_axis() / dt;
                if hand.mode == CommandMode::Position {
                    lag_joints_toward(&hand.model, &mut hand.q, &hand.q_cmd, self.joint_tau_s, dt);
                }
            } else if hand.mode == CommandMode::Position {
                lag_joints_toward(&hand.model, &mut hand.q, &hand.q_cmd, self.joint_tau_s, dt);
                let (base, lin, ang) =
                    lag_pose_toward(&hand.base, &hand.base_cmd, self.base_tau_s, self.base_speed_m_s, self.base_angular_speed_rad_s, dt);
                hand.base = base;
                (hand.lin, hand.ang) = (lin, ang);
            } else {
                (hand.lin, hand.ang) = (Vector3::zeros(), Vector3::zeros());
            }
            for ((v, q), p) in hand.qd.iter_mut().zip(&hand.q).zip(&q_prev) {
                *v = (q - p) / dt;
            }
        }
    }
}

impl Backend for Mirror {
    type Error = MirrorError;

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), MirrorError> {
        let mut clock = self.clock;
        clock.advance_to(now_ns, |dt| self.step(dt))?;
        self.clock = clock;
        for (h, hand) in self.hands.iter().enumerate() {
            let js = &mut out.joints.hands[h];
            js.position_rad = hand.q;
            js.velocity_rad_s = hand.qd;
            js.torque_nm = [0.0; NQ];
            js.fingertip_force_n = [[0.0; 3]; preshape_interfaces::FINGERS];
            js.contact_groups = 0;
            js.valid = 1;
            out.bases.poses[h] = pose_from_iso(&hand.base);
            out.bases.twists[h] = twist(&hand.lin, &hand.ang);
            crate::arm::report_base(hand.arm.as_ref(), h, out);
        }
        // No box: nothing seen, nothing held, nothing on the table.
        let header = out.objects.header;
        out.objects = ObjectPoses { header, held_by: -1, ..ObjectPoses::default() };
        out.objects.camera.opening_face = -1;
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), MirrorError> {
        crate::arm::command_each(self.hands.iter_mut().map(|h| h.arm.as_mut()), cmd);
        for (hand, hc) in self.hands.iter_mut().zip(&cmd.hands) {
            hand.mode = match position_target(&hand.model, hc) {
                Some((base, q)) => {
                    (hand.base_cmd, hand.q_cmd) = (base, q);
                    CommandMode::Position
                }
                None => CommandMode::Hold,
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_config::DEFAULT_CONFIG;
    use preshape_model::wire::iso_from_pose;

    #[test]
    fn commanded_joints_become_measured_ones_and_coupled_joints_follow() {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let mut m = Mirror::new(&setup);
        let mut f = StateFrame::default();
        m.read_state(0, &mut f).expect("state");
        let mut cmd = Command::default();
        let model = &setup.hands[0];
        let mut q = model.open();
        q[6] = 0.8; // index flex
        q[7] = 0.5; // index pip, master of the dip
        let base = setup.config.hands.right.base_pose.to_isometry();
        let target = Isometry3::from_parts((base.translation.vector + Vector3::new(0.0, 0.05, 0.0)).into(), base.rotation);
        cmd.hands[0].mode = CommandMode::Position as u32;
        cmd.hands[0].joint_position_rad = q;
        cmd.hands[0].base_target = pose_from_iso(&target);
        for k in 1..=2000u64 {
            m.write_command(&cmd).expect("command");
            m.read_state(k * 1_000_000, &mut f).expect("state");
        }
        let js = &f.joints.hands[0];
        assert!((js.position_rad[6] - 0.8).abs() < 1e-6 && (js.position_rad[7] - 0.5).abs() < 1e-6);
        assert!((js.position_rad[8] - js.position_rad[7]).abs() < 1e-12, "the dip follows the pip");
        let got = iso_from_pose(&f.bases.poses[0]).expect("pose");
        assert!((got.translation.vector - target.translation.vector).norm() < 1e-6);
        assert_eq!((f.objects.camera.box_visible, f.objects.held_by, f.objects.camera.opening_face), (0, -1, -1));
        // The left hand was held: it has not moved.
        assert_eq!(f.joints.hands[1].position_rad, setup.hands[1].open());
    }
}

//! An arm under a hand, as the kinematic backends move it: the joints follow the arm's command,
//! the hand's base goes where the arm's forward kinematics puts it.
//!
//! Each joint follows its target through a first-order lag, within the joint's speed limit and
//! range (the command's feed-forward speeds are for drivers that take them; the planner's targets
//! already lead the measured joints by its own integration). Hold keeps the joints where they are. The
//! hand's base is the flange's pose times the configured mount ([`preshape_config::Arm::hand_base`]),
//! reported with [`preshape_interfaces::BaseKind::ArmFlange`].
//!
//! The embedded simulator and the mirror carry one per arm-mounted hand; a backend of a real arm
//! reports its driver's joints instead (`examples/` shows the seam).
//!
//! # Real-time
//! After [`ArmDrive::of`], nothing allocates.

use nalgebra::Isometry3;
use preshape_config::{Arm, Setup};
use preshape_interfaces::{ARM_JOINTS, ArmCommand, ArmJointState, CommandMode};
use preshape_model::arm::{ArmFrames, MAX_ARM_JOINTS};

const _: () = assert!(ARM_JOINTS == MAX_ARM_JOINTS);

/// One arm's joints, following its command.
#[derive(Debug, Clone)]
pub struct ArmDrive {
    arm: Arm,
    frames: ArmFrames,
    q: [f64; MAX_ARM_JOINTS],
    qd: [f64; MAX_ARM_JOINTS],
    q_cmd: [f64; MAX_ARM_JOINTS],
    mode: CommandMode,
    tau_s: f64,
    hand_base: Isometry3<f64>,
}

impl ArmDrive {
    /// The arm of hand `h` in `setup` at its start (the joint angles that put the hand at its
    /// configured base pose), following with time constant `tau_s`; `None` for a floating hand.
    pub fn of(setup: &Setup, h: usize, tau_s: f64) -> Option<Self> {
        let arm = setup.arms[h].clone()?;
        let mut frames = ArmFrames::default();
        let hand_base = arm.hand_base(&arm.start, &mut frames);
        Some(Self { q: arm.start, qd: [0.0; MAX_ARM_JOINTS], q_cmd: arm.start, mode: CommandMode::Hold, tau_s, hand_base, frames, arm })
    }

    /// Takes the arm's command: a position command's targets clamped into the joints' ranges;
    /// a hold, an unknown mode or a command for another number of joints holds.
    pub fn command(&mut self, ac: &ArmCommand) {
        let n = self.arm.model.dof();
        self.mode = match CommandMode::from_wire(ac.mode) {
            Some(CommandMode::Position) if ac.joints as usize == n => {
                for (k, j) in self.arm.model.joints().iter().enumerate() {
                    self.q_cmd[k] = ac.position_rad[k].clamp(j.lower_rad, j.upper_rad);
                }
                CommandMode::Position
            }
            _ => CommandMode::Hold,
        };
    }

    /// Advances the joints by `dt` and returns the hand's base where they put it.
    pub fn step(&mut self, dt: f64) -> Isometry3<f64> {
        let follow = if self.tau_s > 0.0 { 1.0 - (-dt / self.tau_s).exp() } else { 1.0 };
        for (k, j) in self.arm.model.joints().iter().enumerate() {
            let before = self.q[k];
            if self.mode == CommandMode::Position {
                let step = ((self.q_cmd[k] - before) * follow).clamp(-j.max_speed_rad_s * dt, j.max_speed_rad_s * dt);
                self.q[k] = (before + step).clamp(j.lower_rad, j.upper_rad);
            }
            self.qd[k] = if dt > 0.0 { (self.q[k] - before) / dt } else { 0.0 };
        }
        self.place()
    }

    /// Puts the joints back at `q` (a step the world refused) and returns the hand's base there.
    pub fn restore(&mut self, q: &[f64; MAX_ARM_JOINTS]) -> Isometry3<f64> {
        self.q = *q;
        self.qd = [0.0; MAX_ARM_JOINTS];
        self.place()
    }

    fn place(&mut self) -> Isometry3<f64> {
        self.hand_base = self.arm.hand_base(&self.q, &mut self.frames);
        self.hand_base
    }

    /// The joint angles now.
    pub fn q(&self) -> &[f64; MAX_ARM_JOINTS] {
        &self.q
    }

    /// The hand's base now.
    pub fn hand_base(&self) -> Isometry3<f64> {
        self.hand_base
    }

    /// The arm's frames now.
    pub fn frames(&self) -> &ArmFrames {
        &self.frames
    }

    /// The arm as configured.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The arm's joint state on the wire (no torque sensing: efforts 0).
    pub fn report(&self, out: &mut ArmJointState) {
        out.position_rad = self.q;
        out.velocity_rad_s = self.qd;
        out.effort_nm = [0.0; ARM_JOINTS];
        out.joints = self.arm.model.dof() as u32;
        out.valid = 1;
    }
}

/// Hand `h`'s arm state and base kind in `out`: the arm's joints and an arm flange, or a floating
/// base for a hand with no arm.
pub fn report_base(arm: Option<&ArmDrive>, h: usize, out: &mut crate::backend::StateFrame) {
    out.bases.kind[h] = match arm {
        Some(arm) => {
            arm.report(&mut out.joints.arms[h]);
            preshape_interfaces::BaseKind::ArmFlange as u32
        }
        None => preshape_interfaces::BaseKind::Floating as u32,
    };
}

/// Each arm its command of `cmd`, in wire order (a hand with no arm has `None`).
pub fn command_each<'a>(arms: impl Iterator<Item = Option<&'a mut ArmDrive>>, cmd: &preshape_interfaces::Command) {
    for (arm, ac) in arms.zip(&cmd.arms) {
        if let Some(arm) = arm {
            arm.command(ac);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> Setup {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arms-ur5.toml");
        Setup::load(file).expect("the shipped arm configuration")
    }

    #[test]
    fn the_arm_starts_with_the_hand_at_its_configured_base_and_follows_within_its_limits() {
        let setup = setup();
        let mut drive = ArmDrive::of(&setup, 0, 0.02).expect("the right hand has an arm");
        let start = setup.config.hands.right.base_pose.to_isometry();
        assert!((drive.hand_base().translation.vector - start.translation.vector).norm() < 1e-3, "starts at base_pose");
        let n = drive.arm().model.dof();
        let mut ac = ArmCommand { joints: n as u32, mode: CommandMode::Position as u32, ..ArmCommand::default() };
        ac.position_rad = *drive.q();
        ac.position_rad[0] += 1.0;
        drive.command(&ac);
        let vmax = drive.arm().model.joints()[0].max_speed_rad_s;
        let mut last = drive.q()[0];
        for _ in 0..2000 {
            drive.step(1e-3);
            assert!(drive.q()[0] - last <= vmax * 1e-3 + 1e-12, "within the speed limit");
            last = drive.q()[0];
        }
        assert!((drive.q()[0] - ac.position_rad[0]).abs() < 1e-6, "reached its target");
        // A command for another arm (a wrong joint count) holds.
        ac.joints = 7;
        ac.position_rad[0] = 0.0;
        drive.command(&ac);
        drive.step(1e-3);
        assert!((drive.q()[0] - last).abs() < 1e-12, "held");
        let mut out = ArmJointState::default();
        drive.report(&mut out);
        assert_eq!((out.joints, out.valid), (6, 1));
    }
}

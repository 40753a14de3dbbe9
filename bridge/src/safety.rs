//! Safety wrappers: generic around any [`Backend`], so no backend has to repeat them.
//!
//! [`Safety`] checks every command before the backend sees it:
//! - an unknown mode, or a non-finite value or non-unit quaternion in a hand's targets, turns that
//!   hand's command into a hold (counted in [`SafetyCounters`]);
//! - joint targets are clamped into the model's (configured) joint limits, coupled joints set from
//!   their masters;
//! - targets are rate-limited: from one cycle to the next a joint target moves at most its speed
//!   limit times the period, a base target at most the base speed limits times the period. A
//!   planner that jumps its target therefore still produces a motion within limits.
//!
//! - an arm's command likewise: a bad value, or a joint count other than the configured arm's,
//!   holds that arm and its hand; its targets are clamped into the arm's joint ranges and
//!   rate-limited by its joints' speed limits.
//!
//! The command watchdog (hold when no fresh command arrives) lives in the bridge loop, which knows
//! when commands arrive.

use nalgebra::Isometry3;
use preshape_config::Setup;
use preshape_interfaces::{ARM_JOINTS, Check, Command, CommandMode, HANDS, Invalid, Problem};
use preshape_model::arm::ArmModel;
use preshape_model::motion::{step_joints_toward, step_pose_toward};
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_model::{HandModel, NQ};

use crate::backend::{Backend, StateFrame};

/// What the wrapper changed or refused.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SafetyCounters {
    /// Hand commands turned into holds for a non-finite value or a bad quaternion.
    pub rejected_non_finite: u64,
    /// Hand commands turned into holds for an unknown mode.
    pub rejected_mode: u64,
    /// Joint targets clamped into limits.
    pub clamped_joints: u64,
    /// Cycles in which a target was rate-limited.
    pub rate_limited: u64,
    /// The field and value of the last hand command turned into a hold.
    pub last_rejected: Option<Invalid>,
}

/// Limits the wrapper enforces.
#[derive(Debug, Clone)]
pub struct SafetyLimits {
    /// Hand models in wire order; their joint limits and speeds are used.
    pub hands: [HandModel; HANDS],
    /// The arm of each hand, if it has one; its joint limits and speeds are used.
    pub arms: [Option<ArmModel>; HANDS],
    pub base_speed_m_s: f64,
    pub base_angular_speed_rad_s: f64,
    /// Bridge period, s.
    pub period_s: f64,
}

/// A backend behind the safety checks.
#[derive(Debug)]
pub struct Safety<B> {
    inner: B,
    limits: SafetyLimits,
    state: StateFrame,
    have_state: bool,
    /// The last command passed on, per hand: `Some((q, base))` while in position mode.
    last: [Option<([f64; NQ], Isometry3<f64>)>; HANDS],
    /// The last arm targets passed on, per arm, while in position mode.
    last_arm: [Option<[f64; ARM_JOINTS]>; HANDS],
    out: Command,
    counters: SafetyCounters,
}

impl SafetyLimits {
    /// The limits the configuration sets: its hand models' (narrowed) joint limits and speeds,
    /// `[limits]`' base speeds, the loop's period.
    pub fn from_setup(setup: &Setup) -> Self {
        let c = &setup.config;
        Self {
            hands: setup.hands.clone(),
            arms: [0, 1].map(|h| setup.arms[h].as_ref().map(|a| a.model.clone())),
            base_speed_m_s: c.limits.base_speed_m_s,
            base_angular_speed_rad_s: c.limits.base_angular_speed_rad_s,
            period_s: setup.period_ns() as f64 * 1e-9,
        }
    }
}

impl<B: Backend> Safety<B> {
    /// `inner` behind the limits the configuration sets ([`SafetyLimits::from_setup`]).
    pub fn from_setup(inner: B, setup: &Setup) -> Self {
        Self::new(inner, SafetyLimits::from_setup(setup))
    }

    pub fn new(inner: B, limits: SafetyLimits) -> Self {
        Self {
            inner,
            limits,
            state: StateFrame::default(),
            have_state: false,
            last: [None; HANDS],
            last_arm: [None; HANDS],
            out: Command::default(),
            counters: SafetyCounters::default(),
        }
    }
    pub fn counters(&self) -> SafetyCounters {
        self.counters
    }
    pub fn inner(&self) -> &B {
        &self.inner
    }
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
}

impl<B: Backend> Backend for Safety<B> {
    type Error = B::Error;

    fn start(&mut self) -> Result<(), B::Error> {
        self.inner.start()
    }

    fn stop(&mut self) -> Result<(), B::Error> {
        self.inner.stop()
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), B::Error> {
        self.inner.read_state(now_ns, out)?;
        self.state = *out;
        self.have_state = true;
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), B::Error> {
        self.out = *cmd;
        let mut limited = false;
        for h in 0..HANDS {
            limited |= self.arm_command(h);
            let hc = &mut self.out.hands[h];
            let model = &self.limits.hands[h];
            let target = match hc.check() {
                Err(why) => {
                    if why.problem == Problem::Unknown {
                        self.counters.rejected_mode += 1;
                    } else {
                        self.counters.rejected_non_finite += 1;
                    }
                    self.counters.last_rejected = Some(why.under_hand(h));
                    None
                }
                Ok(()) if hc.mode == CommandMode::Hold as u32 => None,
                Ok(()) => iso_from_pose(&hc.base_target),
            };
            let Some(base) = target else {
                hc.mode = CommandMode::Hold as u32;
                self.last[h] = None;
                continue;
            };
            let mut q = hc.joint_position_rad;
            let before = q;
            model.clamp_to_limits(&mut q);
            for &i in model.actuated() {
                if q[i] != before[i] {
                    self.counters.clamped_joints += 1;
                }
            }
            // Rate limiting, from the previous target or (after a hold) the measured state.
            let (q_prev, base_prev) = match self.last[h] {
                Some(v) => v,
                None if self.have_state => {
                    let js = &self.state.joints.hands[h];
                    (js.position_rad, iso_from_pose(&self.state.bases.poses[h]).unwrap_or(base))
                }
                None => (q, base),
            };
            let dt = self.limits.period_s;
            let mut stepped = q_prev;
            limited |= step_joints_toward(model, &mut stepped, &q, dt);
            let q = stepped;
            let (limited_base, lb) =
                step_pose_toward(&base_prev, &base, self.limits.base_speed_m_s * dt, self.limits.base_angular_speed_rad_s * dt);
            limited |= lb;
            hc.joint_position_rad = q;
            hc.base_target = pose_from_iso(&limited_base);
            self.last[h] = Some((q, limited_base));
        }
        if limited {
            self.counters.rate_limited += 1;
        }
        self.inner.write_command(&self.out)
    }
}

impl<B: Backend> Safety<B> {
    /// Checks, clamps and rate-limits the command of hand `h`'s arm in `self.out`; a bad one
    /// holds the arm and its hand. Returns whether a target was rate-limited.
    fn arm_command(&mut self, h: usize) -> bool {
        let ac = &mut self.out.arms[h];
        let Some(model) = &self.limits.arms[h] else {
            // No arm: nothing to command (a stray arm command is ignored).
            ac.mode = CommandMode::Hold as u32;
            return false;
        };
        let refused = match ac.check() {
            Err(why) => Some(why.under("arms", h)),
            Ok(()) if ac.mode == CommandMode::Position as u32 && ac.joints as usize != model.dof() => {
                Some(Invalid { field: "arms[].joints", index: [h as u16, 0], value: f64::from(ac.joints), problem: Problem::Unknown })
            }
            Ok(()) => None,
        };
        if let Some(why) = refused {
            if why.problem == Problem::Unknown {
                self.counters.rejected_mode += 1;
            } else {
                self.counters.rejected_non_finite += 1;
            }
            self.counters.last_rejected = Some(why);
            self.out.hands[h].mode = CommandMode::Hold as u32;
        }
        if refused.is_some() || ac.mode == CommandMode::Hold as u32 {
            ac.mode = CommandMode::Hold as u32;
            self.last_arm[h] = None;
            return false;
        }
        let measured = &self.state.joints.arms[h];
        let prev = match self.last_arm[h] {
            Some(q) => q,
            None if self.have_state && measured.valid == 1 => measured.position_rad,
            None => ac.position_rad,
        };
        let dt = self.limits.period_s;
        let mut limited = false;
        for (k, j) in model.joints().iter().enumerate() {
            let clamped = ac.position_rad[k].clamp(j.lower_rad, j.upper_rad);
            if clamped != ac.position_rad[k] {
                self.counters.clamped_joints += 1;
            }
            let step = j.max_speed_rad_s * dt;
            let q = clamped.clamp(prev[k] - step, prev[k] + step);
            limited |= q != clamped;
            ac.position_rad[k] = q;
        }
        self.last_arm[h] = Some(ac.position_rad);
        limited
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_config::{DEFAULT_CONFIG, Setup};
    use preshape_interfaces::{ArmCommand, LEFT, RIGHT};

    /// Records what the wrapper passed on; reports the start state.
    #[derive(Debug)]
    struct Recorder {
        got: Command,
        start: StateFrame,
    }

    impl Backend for Recorder {
        type Error = std::convert::Infallible;
        fn read_state(&mut self, _now_ns: u64, out: &mut StateFrame) -> Result<(), Self::Error> {
            *out = self.start;
            Ok(())
        }
        fn write_command(&mut self, cmd: &Command) -> Result<(), Self::Error> {
            self.got = *cmd;
            Ok(())
        }
    }

    fn wrapped() -> (Setup, Safety<Recorder>) {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let start = StateFrame::at_start(&setup);
        let mut s = Safety::from_setup(Recorder { got: Command::default(), start }, &setup);
        let mut f = StateFrame::default();
        s.read_state(0, &mut f).expect("state");
        (setup, s)
    }

    /// A position command for the right hand at the start pose with joints `q` (the left holds).
    fn position(setup: &Setup, q: [f64; NQ]) -> Command {
        let mut c = Command::default();
        c.hands[RIGHT].mode = CommandMode::Position as u32;
        c.hands[RIGHT].joint_position_rad = q;
        c.hands[RIGHT].base_target = pose_from_iso(&setup.config.hands.right.base_pose.to_isometry());
        c
    }

    #[test]
    fn an_unknown_mode_or_a_bad_value_turns_that_hand_into_a_hold() {
        let (setup, mut s) = wrapped();
        let open = setup.hands[RIGHT].open();
        let mut c = position(&setup, open);
        c.hands[RIGHT].mode = 7;
        s.write_command(&c).expect("write");
        assert_eq!((s.inner().got.hands[RIGHT].mode, s.counters().rejected_mode), (CommandMode::Hold as u32, 1));

        for bad in [
            |c: &mut Command| c.hands[RIGHT].joint_position_rad[6] = f64::NAN,
            |c: &mut Command| c.hands[RIGHT].joint_velocity_rad_s[0] = f64::INFINITY,
            |c: &mut Command| c.hands[RIGHT].max_torque_nm = -1.0,
            |c: &mut Command| c.hands[RIGHT].base_target.position_m[2] = f64::NAN,
            |c: &mut Command| c.hands[RIGHT].base_target.orientation_xyzw = [0.0, 0.0, 0.0, 0.5],
        ] {
            let mut c = position(&setup, open);
            bad(&mut c);
            let before = s.counters().rejected_non_finite;
            s.write_command(&c).expect("write");
            assert_eq!(s.inner().got.hands[RIGHT].mode, CommandMode::Hold as u32, "{c:?}");
            assert_eq!(s.counters().rejected_non_finite, before + 1);
        }
        // The other hand's good command is untouched by one hand's bad one.
        let mut c = position(&setup, open);
        c.hands[LEFT] = c.hands[RIGHT];
        c.hands[LEFT].base_target = pose_from_iso(&setup.config.hands.left.base_pose.to_isometry());
        c.hands[RIGHT].joint_position_rad[0] = f64::NAN;
        s.write_command(&c).expect("write");
        assert_eq!(
            (s.inner().got.hands[RIGHT].mode, s.inner().got.hands[LEFT].mode),
            (CommandMode::Hold as u32, CommandMode::Position as u32)
        );
    }

    #[test]
    fn targets_are_clamped_into_the_limits_coupled_and_rate_limited() {
        let (setup, mut s) = wrapped();
        let model = &setup.hands[RIGHT];
        let dt = setup.period_ns() as f64 * 1e-9;
        // Every actuated joint far past its upper limit, the coupled ones anywhere.
        let mut q = [9.0; NQ];
        q[8] = -3.0; // index dip: follows the pip whatever is asked
        let c = position(&setup, q);
        let mut prev = model.open();
        for k in 0..3000 {
            s.write_command(&c).expect("write");
            let got = s.inner().got.hands[RIGHT].joint_position_rad;
            assert_eq!(model.limit_violation(&got, 1e-12), None, "cycle {k}: within the limits");
            let mut coupled = got;
            model.apply_coupling(&mut coupled);
            assert_eq!(coupled, got, "cycle {k}: coupled joints follow their masters");
            for &i in model.actuated() {
                assert!((got[i] - prev[i]).abs() <= model.joints()[i].max_speed_rad_s * dt + 1e-12, "cycle {k}: joint {i} too fast");
            }
            prev = got;
        }
        for &i in model.actuated() {
            assert_eq!(prev[i], model.joints()[i].upper_rad, "joint {i} ends at its upper limit");
        }
        assert!(s.counters().clamped_joints >= 3000 && s.counters().rate_limited > 0);

        // A base target 1 m away: at most the base speed a cycle.
        let start = setup.config.hands.right.base_pose.to_isometry();
        let far = Isometry3::from_parts((start.translation.vector + nalgebra::Vector3::new(1.0, 0.0, 0.0)).into(), start.rotation);
        let mut c = position(&setup, prev);
        c.hands[RIGHT].base_target = pose_from_iso(&far);
        s.write_command(&c).expect("write");
        let got = iso_from_pose(&s.inner().got.hands[RIGHT].base_target).expect("pose");
        let moved = (got.translation.vector - start.translation.vector).norm();
        assert!((moved - setup.config.limits.base_speed_m_s * dt).abs() < 1e-12, "moved {moved} m in one cycle");
    }

    #[test]
    fn after_a_hold_the_rate_limit_starts_from_the_measured_state() {
        let (setup, mut s) = wrapped();
        let model = &setup.hands[RIGHT];
        let dt = setup.period_ns() as f64 * 1e-9;
        let mut q = model.open();
        q[6] = 1.0;
        for _ in 0..100 {
            s.write_command(&position(&setup, q)).expect("write");
        }
        let mut hold = Command::default();
        hold.hands[RIGHT].mode = CommandMode::Hold as u32;
        s.write_command(&hold).expect("write");
        // The measured state is the start (the recorder never moves): the next target steps from
        // there, not from the last target.
        let mut f = StateFrame::default();
        s.read_state(1, &mut f).expect("state");
        s.write_command(&position(&setup, q)).expect("write");
        let got = s.inner().got.hands[RIGHT].joint_position_rad[6];
        let step = model.joints()[6].max_speed_rad_s * dt;
        assert!((got - (model.open()[6] + step)).abs() < 1e-12, "index flex at {got}, one step from the measured start");
    }

    /// An arm's command: a bad value or the wrong joint count holds the arm and its hand; a good
    /// one is clamped into the URDF's ranges and stepped from the measured joints at most each
    /// joint's speed a cycle; a hand with no arm ignores a stray arm command.
    #[test]
    fn an_arm_command_is_checked_clamped_and_rate_limited_like_a_hands() {
        let setup = Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the UR5 arms' configuration");
        let start = StateFrame::at_start(&setup);
        let mut s = Safety::from_setup(Recorder { got: Command::default(), start }, &setup);
        let mut f = StateFrame::default();
        s.read_state(0, &mut f).expect("state");
        let arm = setup.arms[RIGHT].as_ref().expect("a right arm").model.clone();
        let n = arm.dof();
        let dt = setup.period_ns() as f64 * 1e-9;
        let command = |q: [f64; ARM_JOINTS]| {
            let mut c = position(&setup, setup.hands[RIGHT].open());
            c.arms[RIGHT] =
                ArmCommand { position_rad: q, velocity_rad_s: [0.0; ARM_JOINTS], joints: n as u32, mode: CommandMode::Position as u32 };
            c
        };
        let measured = start.joints.arms[RIGHT].position_rad;

        for bad in [
            |c: &mut Command| c.arms[RIGHT].position_rad[2] = f64::NAN,
            |c: &mut Command| c.arms[RIGHT].velocity_rad_s[0] = f64::INFINITY,
            |c: &mut Command| c.arms[RIGHT].joints = 7,
            |c: &mut Command| c.arms[RIGHT].mode = 9,
        ] {
            let mut c = command(measured);
            bad(&mut c);
            s.write_command(&c).expect("write");
            let got = s.inner().got;
            assert_eq!(
                (got.arms[RIGHT].mode, got.hands[RIGHT].mode),
                (CommandMode::Hold as u32, CommandMode::Hold as u32),
                "{:?}",
                c.arms[RIGHT]
            );
            let why = s.counters().last_rejected.expect("the refusal is kept");
            assert!(why.to_string().contains("arms"), "{why}");
        }

        // Every joint asked 10 rad past its upper limit: one speed step a cycle from the measured
        // joints, ending at the limit.
        let mut far = [0.0; ARM_JOINTS];
        for (k, j) in arm.joints().iter().enumerate() {
            far[k] = j.upper_rad + 10.0;
        }
        let mut prev = measured;
        for cycle in 0..20_000 {
            s.write_command(&command(far)).expect("write");
            let got = s.inner().got.arms[RIGHT];
            assert_eq!(got.mode, CommandMode::Position as u32);
            for (k, j) in arm.joints().iter().enumerate() {
                assert!(got.position_rad[k] <= j.upper_rad, "cycle {cycle}: joint {k} past its range");
                assert!((got.position_rad[k] - prev[k]).abs() <= j.max_speed_rad_s * dt + 1e-12, "cycle {cycle}: joint {k} too fast");
            }
            prev = got.position_rad;
        }
        for (k, j) in arm.joints().iter().enumerate() {
            assert_eq!(prev[k], j.upper_rad, "joint {k} ends at its upper limit");
        }
        assert!(s.counters().clamped_joints >= 20_000 && s.counters().rate_limited > 0);

        // No arm under the hand: a stray arm command is passed on as a hold.
        let (setup, mut s) = wrapped();
        let mut c = position(&setup, setup.hands[RIGHT].open());
        c.arms[RIGHT] = ArmCommand {
            position_rad: [0.1; ARM_JOINTS],
            velocity_rad_s: [0.0; ARM_JOINTS],
            joints: 6,
            mode: CommandMode::Position as u32,
        };
        s.write_command(&c).expect("write");
        assert_eq!(
            (s.inner().got.arms[RIGHT].mode, s.inner().got.hands[RIGHT].mode),
            (CommandMode::Hold as u32, CommandMode::Position as u32)
        );
    }
}

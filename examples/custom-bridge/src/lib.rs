//! A backend of your own, as a hardware author writes one: a hand that does what it was commanded
//! `delay_ms` ago (a stand-in for a device with a transport delay). Everything else (the clock,
//! the safety wrappers, the iceoryx2 services, signals, the summary) is the bridge runner's.
//!
//! # An arm under the hand
//! With `[hands.<side>.arm]` configured, the command carries the arm's joint targets
//! (`Command.arms`, one per joint of the chain, already clamped into the joints' ranges and
//! rate-limited to their speeds by the runner's safety layer), and the hand's `base_target` is
//! only what the planner asked the arm for. An arm driver does what a real arm's does: it moves
//! the joints (here: to what was commanded `delay_ms` ago), reports them in `joints.arms` with
//! `joints` the chain's joint count and `valid = 1`, and reports the hand's base where the arm's
//! forward kinematics puts it ([`preshape_config::Arm::hand_base_at`]; `bases.kind` stays
//! `ArmFlange`, as [`StateFrame::at_start`] sets it). A hold, or a command for another number of
//! joints, keeps the arm where it is.
//!
//! Its settings live in the configuration file under `[bridge.custom.delayed]`:
//!
//! ```toml
//! [bridge.custom.delayed]
//! delay_ms = 20.0
//! ```

use std::collections::VecDeque;

use preshape_bridge::{Backend, StateFrame};
use preshape_config::Setup;
use preshape_interfaces::{Command, CommandMode, HANDS, JOINTS_PER_HAND};

/// `[bridge.custom.delayed]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayedSettings {
    /// How long after a command the hand does what it says, ms (0 to 1000).
    #[serde(default = "DelayedSettings::default_delay_ms")]
    pub delay_ms: f64,
}

impl DelayedSettings {
    fn default_delay_ms() -> f64 {
        20.0
    }
}

/// Why the delayed hand refused.
#[derive(Debug, thiserror::Error)]
pub enum DelayedError {
    #[error("{file}: bridge.custom.delayed.delay_ms = {value}: must lie in [0, 1000]")]
    BadDelay { file: String, value: f64 },
    #[error("delayed hand: time went backwards ({now_ns} ns after {last_ns} ns)")]
    TimeWentBack { now_ns: u64, last_ns: u64 },
}

/// The hand: joints and bases jump to what was commanded `delay_ms` ago (the runner's safety
/// wrappers have already limited the commands to the joint and speed limits).
#[derive(Debug)]
pub struct DelayedHand {
    frame: StateFrame,
    delay_ns: u64,
    /// Commands not applied yet, with the time they arrived; capacity fixed at start.
    pending: VecDeque<(u64, Command)>,
    newest: Command,
    last_ns: Option<u64>,
    /// Each hand's arm, where it has one (its joints and the hand's base are the arm's).
    arms: [Option<preshape_config::Arm>; HANDS],
}

impl DelayedHand {
    /// At the configuration's start state, with room for a delay's worth of commands.
    pub fn new(setup: &Setup, settings: &DelayedSettings) -> Result<Self, DelayedError> {
        if !(settings.delay_ms.is_finite() && (0.0..=1000.0).contains(&settings.delay_ms)) {
            return Err(DelayedError::BadDelay { file: setup.file.display().to_string(), value: settings.delay_ms });
        }
        let delay_ns = (settings.delay_ms * 1e6) as u64;
        let capacity = (delay_ns / setup.period_ns()) as usize + 2;
        let mut hold = Command::default();
        for hc in &mut hold.hands {
            hc.mode = CommandMode::Hold as u32;
        }
        Ok(Self {
            frame: StateFrame::at_start(setup),
            delay_ns,
            pending: VecDeque::with_capacity(capacity),
            newest: hold,
            last_ns: None,
            arms: setup.arms.clone(),
        })
    }

    fn apply(&mut self, cmd: &Command, dt_s: f64) {
        let speed = |to: f64, from: f64| if dt_s > 0.0 { (to - from) / dt_s } else { 0.0 };
        for h in 0..HANDS {
            if let Some(arm) = &self.arms[h] {
                // The arm: its joints to their targets, the hand's base where they put it.
                let (ac, state) = (&cmd.arms[h], &mut self.frame.joints.arms[h]);
                let n = arm.model.dof();
                if ac.mode == CommandMode::Position as u32 && ac.joints as usize == n {
                    for k in 0..n {
                        state.velocity_rad_s[k] = speed(ac.position_rad[k], state.position_rad[k]);
                    }
                    state.position_rad[..n].copy_from_slice(&ac.position_rad[..n]);
                    let base = arm.hand_base_at(&state.position_rad[..n]);
                    let was = self.frame.bases.poses[h].position_m;
                    for ((v, to), from) in self.frame.bases.twists[h].linear_m_s.iter_mut().zip(base.translation.vector.iter()).zip(was) {
                        *v = speed(*to, from);
                    }
                    let (t, q) = (base.translation.vector, base.rotation.coords);
                    self.frame.bases.poses[h] =
                        preshape_interfaces::Pose { position_m: [t.x, t.y, t.z], orientation_xyzw: [q.x, q.y, q.z, q.w] };
                }
            }
            let hc = &cmd.hands[h];
            if hc.mode != CommandMode::Position as u32 {
                continue; // Hold: stay where we are.
            }
            let (js, base) = (&mut self.frame.joints.hands[h], &mut self.frame.bases.poses[h]);
            for i in 0..JOINTS_PER_HAND {
                js.velocity_rad_s[i] = speed(hc.joint_position_rad[i], js.position_rad[i]);
            }
            js.position_rad = hc.joint_position_rad;
            if self.arms[h].is_some() {
                continue; // The base is where the arm put it.
            }
            let twist = &mut self.frame.bases.twists[h];
            for k in 0..3 {
                twist.linear_m_s[k] = speed(hc.base_target.position_m[k], base.position_m[k]);
            }
            *base = hc.base_target;
        }
    }
}

impl Backend for DelayedHand {
    type Error = DelayedError;

    /// A safe state: what was commanded but not done yet is dropped, the hand stays where it is.
    fn stop(&mut self) -> Result<(), DelayedError> {
        self.pending.clear();
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), DelayedError> {
        self.newest = *cmd;
        Ok(())
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), DelayedError> {
        let dt_s = match self.last_ns {
            Some(last) if now_ns < last => return Err(DelayedError::TimeWentBack { now_ns, last_ns: last }),
            Some(last) => (now_ns - last) as f64 * 1e-9,
            None => 0.0,
        };
        self.last_ns = Some(now_ns);
        if self.pending.len() == self.pending.capacity() {
            // Never grow on the tick: the oldest is due anyway.
            if let Some((_, cmd)) = self.pending.pop_front() {
                self.apply(&cmd, dt_s);
            }
        }
        self.pending.push_back((now_ns, self.newest));
        // Velocities are those of this cycle only: at rest unless a due command moves the hand.
        for js in &mut self.frame.joints.hands {
            js.velocity_rad_s = [0.0; JOINTS_PER_HAND];
        }
        for arm in &mut self.frame.joints.arms {
            arm.velocity_rad_s = Default::default();
        }
        for t in &mut self.frame.bases.twists {
            *t = Default::default();
        }
        while let Some(&(at, cmd)) = self.pending.front() {
            if now_ns.saturating_sub(at) < self.delay_ns {
                break;
            }
            self.pending.pop_front();
            self.apply(&cmd, dt_s);
        }
        *out = self.frame;
        Ok(())
    }
}

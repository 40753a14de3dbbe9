//! The faults the fault benchmark injects, and when they strike in a run.

use nalgebra::Vector3;
use preshape_bridge::Backend;
use preshape_bridge::sim::Sim;
use preshape_interfaces::{Command, CommandMode, LEFT, RIGHT};
use preshape_planner::task::recovery::Task;
use preshape_planner::task::sequencer::Step;

use super::blinding::Blinding;
use super::{SequenceRun, run_with_fault};

/// A fault the fault benchmark injects into a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Fault {
    /// The box falls out of the hand that holds it (or, on the table, stays there).
    DropBox,
    /// The box is shoved 3 cm sideways, on the table or in the hand.
    PushBox,
    /// The hand that works in the step follows no command for 0.5 s (the bridge holds it).
    FreezeHand,
    /// For 2 s the planner sees every state 20 ms late.
    DelayStates,
    /// The bridge restarts: its world starts over (the box on the table, the hands at their start).
    RestartBridge,
    /// The planner restarts: a new one, planned from the configuration, sees the world as it is.
    RestartPlanner,
}

impl Fault {
    pub const ALL: [Fault; 6] =
        [Fault::DropBox, Fault::PushBox, Fault::FreezeHand, Fault::DelayStates, Fault::RestartBridge, Fault::RestartPlanner];

    pub const fn name(self) -> &'static str {
        match self {
            Fault::DropBox => "box dropped",
            Fault::PushBox => "box pushed 3 cm",
            Fault::FreezeHand => "hand frozen 0.5 s",
            Fault::DelayStates => "states 20 ms late for 2 s",
            Fault::RestartBridge => "bridge restarted",
            Fault::RestartPlanner => "planner restarted",
        }
    }
}

/// When a fault strikes: once the task has been `after_s` in `step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultPlan {
    pub fault: Fault,
    pub step: preshape_planner::task::sequencer::Step,
    pub after_s: f64,
    /// The direction of a push, radians about the vertical.
    pub bearing_rad: f64,
}

/// [`run_with_fault`] on the embedded simulator, which does its part of every fault itself: it
/// drops the box, shoves it 3 cm along the plan's bearing, or starts its world over.
pub fn run_with_fault_in_sim(setup: &preshape_config::Setup, max_s: f64, plan: FaultPlan) -> SequenceRun {
    let inject = |sim: &mut Sim, p: &FaultPlan| match p.fault {
        Fault::DropBox => {
            sim.drop_box();
            true
        }
        Fault::PushBox => {
            sim.shove_box(&Vector3::new(0.03 * p.bearing_rad.cos(), 0.03 * p.bearing_rad.sin(), 0.0));
            true
        }
        Fault::RestartBridge => {
            *sim = Sim::new(setup);
            sim.start().is_ok()
        }
        Fault::FreezeHand | Fault::DelayStates | Fault::RestartPlanner => false,
    };
    run_with_fault(setup, max_s, None, 1e-3, Sim::new(setup), Some(plan), inject)
}

/// A fault planned for a run, and what it does once it struck: a frozen hand and until when, a
/// restarted world to tell the planner of.
#[derive(Debug)]
pub(super) struct Faults<'a> {
    setup: &'a preshape_config::Setup,
    pending: Option<FaultPlan>,
    /// The step under way and the time it began, s.
    step_began: (Step, f64),
    frozen: Option<(usize, f64)>,
    /// A restarted bridge's last `seq` and its first, for the planner's next tick.
    pub restarted: Option<(u64, u64)>,
    last_seq: u64,
}

impl<'a> Faults<'a> {
    pub fn new(setup: &'a preshape_config::Setup, plan: Option<FaultPlan>, first: Step) -> Self {
        Self { setup, pending: plan, step_began: (first, 0.0), frozen: None, restarted: None, last_seq: 0 }
    }

    /// After the planner's tick at `t` in `step`: strikes the planned fault once the step has
    /// lasted its `after_s`. `inject` does the backend's part; a restarted planner replaces
    /// `task`. Returns when it struck; an error when the restarted planner could not plan.
    pub fn strike<B: Backend>(
        &mut self,
        step: Step,
        t: f64,
        backend: &mut B,
        inject: &mut impl FnMut(&mut B, &FaultPlan) -> bool,
        task: &mut Task,
        blinding: &mut Blinding,
    ) -> Result<Option<f64>, String> {
        self.last_seq += 1;
        if self.step_began.0 != step {
            self.step_began = (step, t);
        }
        let Some(p) = self.pending.filter(|p| step == p.step && t - self.step_began.1 >= p.after_s) else { return Ok(None) };
        self.pending = None;
        match p.fault {
            Fault::DropBox | Fault::PushBox => {
                inject(backend, &p);
            }
            Fault::RestartBridge => {
                if inject(backend, &p) {
                    self.restarted = Some((self.last_seq, 1));
                    self.last_seq = 1;
                    blinding.forget();
                }
            }
            Fault::FreezeHand => {
                let h = if matches!(step, Step::Regrasp | Step::Release) { LEFT } else { RIGHT };
                self.frozen = Some((h, t + 0.5));
            }
            Fault::DelayStates => blinding.delay_until(t + 2.0),
            Fault::RestartPlanner => {
                *task = Task::new(self.setup).map_err(|e| format!("the restarted planner could not plan: {e}"))?;
            }
        }
        Ok(Some(t))
    }

    /// What the backend is sent at `t`: `cmd`, but a frozen hand follows no command (the bridge
    /// holds it).
    pub fn sent(&mut self, cmd: &Command, t: f64) -> Command {
        let mut sent = *cmd;
        if let Some((h, until)) = self.frozen {
            if t < until {
                sent.hands[h].mode = CommandMode::Hold as u32;
                sent.arms[h].mode = CommandMode::Hold as u32;
            } else {
                self.frozen = None;
            }
        }
        sent
    }
}

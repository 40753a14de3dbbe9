//! The control round trip through the real planner daemon: this process plays the bridge's part on
//! the wire (publishes `state/joints`, `state/bases`, `state/objects`, notifies), the
//! `preshape-planner` process computes its tick and commands, and the round trip ends when the
//! command for that state arrives. The planner's own compute time for the same state comes from
//! its status message, so the transport's share is the round trip minus the compute.
//!
//! The states are the embedded simulator's first state of the default scene, re-stamped each
//! cycle, so the planner does its real work (kinematics, per-group distances, the reach field);
//! or, in task mode ([`FakeBridge::stepping`]), the embedded simulator's states as it carries out
//! the planner's commands through the box opening, so every step's ticks are measured (the
//! simulator steps outside the timed part, after each command came back).

use std::time::Duration;

use anyhow::Result;
use preshape_bridge::{Backend, StateFrame};
use preshape_interfaces::transport::{Endpoint, Listener, Notifier, Publisher, Subscriber};
use preshape_interfaces::{Command, HandBasePoses, Header, Heartbeat, JointStates, LifeState, ObjectPoses, PlannerStatus, Role, services};
use preshape_runtime::clock::{WakeMode, monotonic_ns};

/// One control round trip: total and the planner's compute, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlSample {
    pub round_trip_ns: u64,
    /// `None` when the status for this state did not arrive within a period.
    pub compute_ns: Option<u64>,
}

/// The bridge's side of the wire, without a simulator stepping behind it.
#[derive(Debug)]
pub struct FakeBridge {
    wake: WakeMode,
    joints: Publisher<JointStates>,
    bases: Publisher<HandBasePoses>,
    objects: Publisher<ObjectPoses>,
    state_ready: Notifier,
    command: Subscriber<Command>,
    command_ready: Listener,
    status: Subscriber<PlannerStatus>,
    /// The bridge's heartbeat, as the real bridge sends it (10 Hz): without it the planner would
    /// keep looking for its peer.
    heartbeat: Publisher<Heartbeat>,
    cycles: u64,
    frame: StateFrame,
    cmd: Command,
    st: PlannerStatus,
    /// The simulator the commands drive (task mode); none: the first state over and over.
    sim: Option<preshape_bridge::sim::Sim>,
}

impl FakeBridge {
    pub fn new(endpoint: &Endpoint, setup: &preshape_config::Setup, wake: WakeMode) -> Result<Self> {
        Self::with_sim(endpoint, setup, wake, false)
    }

    /// A bridge whose states come from the embedded simulator carrying out the planner's
    /// commands (for the planner in task mode).
    pub fn stepping(endpoint: &Endpoint, setup: &preshape_config::Setup, wake: WakeMode) -> Result<Self> {
        Self::with_sim(endpoint, setup, wake, true)
    }

    fn with_sim(endpoint: &Endpoint, setup: &preshape_config::Setup, wake: WakeMode, stepping: bool) -> Result<Self> {
        let mut sim = preshape_bridge::sim::Sim::new(setup);
        let mut frame = StateFrame::default();
        sim.start()?;
        sim.read_state(monotonic_ns(), &mut frame)?;
        Ok(Self {
            wake,
            joints: endpoint.publisher(services::JOINT_STATES)?,
            bases: endpoint.publisher(services::HAND_BASE_POSES)?,
            objects: endpoint.publisher(services::OBJECT_POSES)?,
            state_ready: endpoint.notifier(services::STATE_READY)?,
            command: endpoint.subscriber(services::COMMAND, Duration::from_secs(1))?,
            command_ready: endpoint.listener(services::COMMAND_READY)?,
            status: endpoint.subscriber(services::PLANNER_STATUS, Duration::from_secs(1))?,
            heartbeat: endpoint.publisher(services::HEARTBEAT_BRIDGE)?,
            cycles: 0,
            frame,
            cmd: Command::default(),
            st: PlannerStatus::default(),
            sim: stepping.then_some(sim),
        })
    }

    /// The planner's task step from its newest status (1-based, 0 before the first or failed)
    /// and whether the task ended (done or failed).
    pub fn task_step(&self) -> (u32, bool) {
        let failed = self.st.flags & preshape_interfaces::status_flags::TASK_FAILED != 0;
        (self.st.task_step, failed || self.st.task_step == 7)
    }

    /// The planner's count of states it never answered, from its newest status.
    pub fn planner_missed_states(&self) -> u64 {
        self.st.missed_states
    }

    /// Publishes one state and waits up to `timeout_ns` for its command, then (outside the timed
    /// part) up to a millisecond more for the planner's status of the same state.
    pub fn round_trip(&mut self, timeout_ns: u64) -> Result<Option<ControlSample>> {
        let t0 = monotonic_ns();
        let f = &mut self.frame;
        f.joints.header.stamp_ns = t0;
        f.bases.header.stamp_ns = t0;
        f.objects.header.stamp_ns = t0;
        let seq = self.joints.send(&f.joints)?;
        self.bases.send(&f.bases)?;
        self.objects.send(&f.objects)?;
        if self.wake == WakeMode::Event {
            self.state_ready.notify()?;
        }
        let until = t0 + timeout_ns;
        let round_trip_ns = loop {
            if self.command.take_newest(&mut self.cmd)? && self.cmd.state_seq == seq {
                break monotonic_ns() - t0;
            }
            if monotonic_ns() >= until {
                return Ok(None);
            }
            crate::pingpong::wait_or_spin(self.wake, &self.command_ready, until)?;
        };
        // The planner notifies each command; while spinning nobody waited on them.
        self.command_ready.drain()?;
        // Task mode: the simulator carries the command out and reports the next state (after
        // the timed part).
        if let Some(sim) = &mut self.sim {
            sim.write_command(&self.cmd)?;
            sim.read_state(monotonic_ns(), &mut self.frame)?;
        }
        let status_until = monotonic_ns() + 1_000_000;
        let mut compute_ns = None;
        while monotonic_ns() < status_until {
            if self.status.take_newest(&mut self.st)? && self.st.state_seq == seq {
                compute_ns = Some(self.st.compute_ns);
                break;
            }
            core::hint::spin_loop();
        }
        self.cycles += 1;
        if self.cycles % 100 == 1 {
            let hb = Heartbeat {
                header: Header::new(0, monotonic_ns()),
                role: Role::Bridge as u32,
                state: LifeState::Running as u32,
                pid: std::process::id(),
                reserved: 0,
                cycles: self.cycles,
                overruns: 0,
                missed: 0,
            };
            self.heartbeat.send(&hb)?;
        }
        Ok(Some(ControlSample { round_trip_ns, compute_ns }))
    }
}

//! The bridge loop: owns the clock, as hardware does.
//!
//! Each cycle, at its absolute deadline:
//! 1. take the newest command (if one arrived); with none fresher than `bridge.command_timeout_ms`
//!    the backend is told to hold (the watchdog);
//! 2. `write_command`, then `read_state` for this cycle's time;
//! 3. publish `state/joints`, `state/bases`, `state/objects` with one sequence number (the cycle
//!    count) and stamp, then notify `event/state`;
//! 4. every 100 ms, publish the bridge heartbeat and read the planner's.
//!
//! A command computed from the state of cycle k is applied at cycle k+1: the bridge never waits
//! for the planner (determinism and a steady rate over the last fraction of a period of latency).
//!
//! # Real-time
//! [`BridgeLoop::tick`] does not allocate, lock or log; the test suite proves it with a counting
//! allocator.

use preshape_interfaces::transport::{Endpoint, Notifier, Publisher, Subscriber, TransportError};
use preshape_interfaces::{Command, CommandMode, Header, Heartbeat, LifeState, Role, services};

use crate::backend::{Backend, StateFrame};

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("backend failed: {0}")]
    Backend(Box<dyn std::error::Error + Send + Sync>),
}

/// Settings of the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeOptions {
    pub period_ns: u64,
    /// Hold when the newest command is older than this, ns.
    pub command_timeout_ns: u64,
    /// The planner counts as lost when its heartbeat is older than this, ns.
    pub peer_timeout_ns: u64,
}

impl BridgeOptions {
    /// The options the configuration sets: the loop's period, `bridge.command_timeout_ms`,
    /// `loop.peer_timeout_ms`.
    pub fn from_setup(setup: &preshape_config::Setup) -> Self {
        Self {
            period_ns: setup.period_ns(),
            command_timeout_ns: (setup.config.bridge.command_timeout_ms * 1e6) as u64,
            peer_timeout_ns: (setup.config.r#loop.peer_timeout_ms * 1e6) as u64,
        }
    }
}

/// Counters of the loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    pub cycles: u64,
    pub commands: u64,
    /// Commands lost between received ones (sequence gaps).
    pub missed_commands: u64,
    /// Cycles in which the watchdog held the robot for lack of a fresh command.
    pub watchdog_holds: u64,
    /// Whether the planner's heartbeat is fresh.
    pub planner_alive: bool,
    /// Commands dropped because their writer speaks another wire layout, and the last such
    /// layout version (0: none).
    pub foreign_commands: u64,
    pub foreign_version: u32,
}

/// The bridge's side of the wire, around a backend.
#[derive(Debug)]
pub struct BridgeLoop<B: Backend> {
    backend: B,
    opts: BridgeOptions,
    frame: StateFrame,
    incoming: Command,
    cmd: Command,
    hold: Command,
    last_cmd_ns: Option<u64>,
    joints: Publisher<preshape_interfaces::JointStates>,
    bases: Publisher<preshape_interfaces::HandBasePoses>,
    objects: Publisher<preshape_interfaces::ObjectPoses>,
    state_ready: Notifier,
    commands: Subscriber<Command>,
    heartbeat: Publisher<Heartbeat>,
    planner_heartbeat: Subscriber<Heartbeat>,
    planner_hb: Heartbeat,
    planner_hb_ns: Option<u64>,
    heartbeat_every: u64,
    stats: BridgeStats,
    // Last: the node must outlive its ports.
    endpoint: Endpoint,
}

impl<B: Backend> BridgeLoop<B> {
    /// Opens the bridge's services in `endpoint`'s domain (allocates; setup only).
    pub fn new(endpoint: Endpoint, backend: B, opts: BridgeOptions) -> Result<Self, BridgeError> {
        let mut hold = Command::default();
        for h in &mut hold.hands {
            h.mode = CommandMode::Hold as u32;
        }
        Ok(Self {
            joints: endpoint.publisher(services::JOINT_STATES)?,
            bases: endpoint.publisher(services::HAND_BASE_POSES)?,
            objects: endpoint.publisher(services::OBJECT_POSES)?,
            state_ready: endpoint.notifier(services::STATE_READY)?,
            commands: endpoint.subscriber(services::COMMAND, services::stale_after(opts.period_ns))?,
            heartbeat: endpoint.publisher(services::HEARTBEAT_BRIDGE)?,
            planner_heartbeat: endpoint.subscriber(services::HEARTBEAT_PLANNER, services::HEARTBEAT_STALE_AFTER)?,
            planner_hb: Heartbeat::default(),
            planner_hb_ns: None,
            heartbeat_every: (100_000_000 / opts.period_ns.max(1)).max(1),
            backend,
            opts,
            frame: StateFrame::default(),
            incoming: Command::default(),
            cmd: hold,
            hold,
            last_cmd_ns: None,
            stats: BridgeStats::default(),
            endpoint,
        })
    }

    /// Starts the backend and announces the bridge.
    pub fn start(&mut self, now_ns: u64) -> Result<(), BridgeError> {
        self.backend.start().map_err(|e| BridgeError::Backend(Box::new(e)))?;
        self.send_heartbeat(now_ns, LifeState::Starting)
    }

    /// Stops the backend (safe state) and announces it.
    pub fn stop(&mut self, now_ns: u64) -> Result<(), BridgeError> {
        let hold = self.hold;
        let r = self.backend.write_command(&hold).and_then(|_| self.backend.stop());
        self.send_heartbeat(now_ns, LifeState::Stopping)?;
        r.map_err(|e| BridgeError::Backend(Box::new(e)))
    }

    fn send_heartbeat(&mut self, now_ns: u64, state: LifeState) -> Result<(), BridgeError> {
        let hb = Heartbeat {
            header: Header::new(0, now_ns),
            role: Role::Bridge as u32,
            state: state as u32,
            pid: std::process::id(),
            reserved: 0,
            cycles: self.stats.cycles,
            overruns: 0,
            missed: self.commands.missed(),
        };
        self.heartbeat.send(&hb)?;
        Ok(())
    }

    /// One cycle at time `now_ns`.
    ///
    /// # Real-time
    /// No allocation, no lock, no logging.
    pub fn tick(&mut self, now_ns: u64) -> Result<(), BridgeError> {
        if self.commands.take_newest(&mut self.incoming)? {
            self.cmd = self.incoming;
            self.last_cmd_ns = Some(now_ns);
            self.stats.commands = self.commands.received();
            self.stats.missed_commands = self.commands.missed();
        }
        self.stats.foreign_commands = self.commands.rejected();
        self.stats.foreign_version = self.commands.rejected_version();
        let fresh = self.last_cmd_ns.is_some_and(|t| now_ns.saturating_sub(t) <= self.opts.command_timeout_ns);
        let cmd = if fresh {
            &self.cmd
        } else {
            self.stats.watchdog_holds += 1;
            &self.hold
        };
        self.backend.write_command(cmd).map_err(|e| BridgeError::Backend(Box::new(e)))?;
        self.backend.read_state(now_ns, &mut self.frame).map_err(|e| BridgeError::Backend(Box::new(e)))?;

        let seq = self.stats.cycles + 1;
        let header = Header::new(seq, now_ns);
        self.frame.joints.header = header;
        self.frame.bases.header = header;
        self.frame.objects.header = header;
        self.joints.send_with_seq(&self.frame.joints, seq)?;
        self.bases.send_with_seq(&self.frame.bases, seq)?;
        self.objects.send_with_seq(&self.frame.objects, seq)?;
        self.state_ready.notify()?;
        self.stats.cycles = seq;

        if seq.is_multiple_of(self.heartbeat_every) {
            self.send_heartbeat(now_ns, LifeState::Running)?;
            if self.planner_heartbeat.take_newest(&mut self.planner_hb)? {
                self.planner_hb_ns = Some(now_ns);
            }
            self.stats.planner_alive = self.planner_hb_ns.is_some_and(|t| now_ns - t <= self.opts.peer_timeout_ns);
        }
        Ok(())
    }

    pub fn stats(&self) -> BridgeStats {
        self.stats
    }
    /// The last state sent.
    pub fn frame(&self) -> &StateFrame {
        &self.frame
    }
    pub fn backend(&self) -> &B {
        &self.backend
    }
    pub fn endpoint(&self) -> &Endpoint {
        &self.endpoint
    }
}

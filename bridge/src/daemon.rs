//! The bridge loop: owns the clock, as hardware does.
//!
//! Each cycle, at its absolute deadline:
//! 1. read the planner's heartbeat, then take the newest command (if one arrived) and check its
//!    authority ([`Refusal`]): it is applied only while the planner's heartbeat is fresh, only
//!    from the process that heartbeat names, and only when it answers a state this bridge sent
//!    within the command timeout; with no accepted command fresher than
//!    `bridge.command_timeout_ms` the backend is told to hold (the watchdog);
//! 2. `write_command`, then `read_state` for this cycle's time;
//! 3. publish `state/joints`, `state/bases`, `state/objects` with one sequence number (the cycle
//!    count) and stamp, then notify `event/state`;
//! 4. every 100 ms, publish the bridge heartbeat.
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

/// Why a command that arrived was not applied (each is counted in [`Refusals`]; the runner logs
/// them, one line per reason per second).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No planner heartbeat fresher than `loop.peer_timeout_ms` (none yet, the planner stopped
    /// or died): nobody has authority over the hands.
    NoLivePlanner,
    /// Written by another process than the one the planner's heartbeat names (a second planner,
    /// a forgotten test tool).
    OtherWriter,
    /// It answers a state older than the command timeout, or one this bridge never sent (a
    /// command left from before the bridge restarted).
    Stale,
}

impl Refusal {
    /// Every reason, in the order of [`Refusals`]' fields.
    pub const ALL: [Refusal; 3] = [Refusal::NoLivePlanner, Refusal::OtherWriter, Refusal::Stale];

    /// The reason's key in the summary line.
    pub const fn key(self) -> &'static str {
        match self {
            Refusal::NoLivePlanner => "refused_no_planner",
            Refusal::OtherWriter => "refused_other_writer",
            Refusal::Stale => "refused_stale",
        }
    }

    /// What a log line says about it.
    pub const fn describe(self) -> &'static str {
        match self {
            Refusal::NoLivePlanner => "no live planner (its heartbeat is missing, stale or stopping, or its process exited)",
            Refusal::OtherWriter => "written by a process other than the planner its heartbeat names",
            Refusal::Stale => "answering a state older than the command timeout, or one this bridge never sent",
        }
    }
}

/// Commands refused, by reason (see [`Refusal`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refusals {
    pub no_live_planner: u64,
    pub other_writer: u64,
    pub stale: u64,
}

impl Refusals {
    /// The count of `reason`.
    pub const fn of(&self, reason: Refusal) -> u64 {
        match reason {
            Refusal::NoLivePlanner => self.no_live_planner,
            Refusal::OtherWriter => self.other_writer,
            Refusal::Stale => self.stale,
        }
    }

    fn count(&mut self, reason: Refusal) {
        match reason {
            Refusal::NoLivePlanner => self.no_live_planner += 1,
            Refusal::OtherWriter => self.other_writer += 1,
            Refusal::Stale => self.stale += 1,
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
    /// Commands that arrived and were not applied, by reason.
    pub refused: Refusals,
    /// The pid the planner's heartbeat names (0: none heard yet).
    pub planner_pid: u32,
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
    /// The process the planner's heartbeat names: its death is seen at the next cycle.
    planner_watch: preshape_runtime::process::PeerWatch,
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
            planner_watch: preshape_runtime::process::PeerWatch::new(),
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
        // Authority first: whose commands count this cycle.
        if self.planner_heartbeat.take_newest(&mut self.planner_hb)? {
            self.planner_hb_ns = Some(now_ns);
            self.stats.planner_pid = self.planner_hb.pid;
            // (Opens a pidfd only when the pid changes.)
            self.planner_watch.watch(self.planner_hb.pid);
        }
        // A planner killed outright is seen at once (its pidfd), not when its heartbeat goes
        // stale.
        let planner_live = self.planner_hb_ns.is_some_and(|t| now_ns.saturating_sub(t) <= self.opts.peer_timeout_ns)
            && self.planner_hb.role == Role::Planner as u32
            && self.planner_hb.state != LifeState::Stopping as u32
            && !self.planner_watch.exited();
        self.stats.planner_alive = planner_live;
        if self.commands.take_newest(&mut self.incoming)? {
            self.stats.missed_commands = self.commands.missed();
            match self.authority(planner_live) {
                None => {
                    self.cmd = self.incoming;
                    self.last_cmd_ns = Some(now_ns);
                    self.stats.commands += 1;
                }
                Some(why) => self.stats.refused.count(why),
            }
        }
        self.stats.foreign_commands = self.commands.rejected();
        self.stats.foreign_version = self.commands.rejected_version();
        // A planner that stopped (or whose heartbeat went stale) has no authority left: its last
        // command is not followed to its timeout.
        let fresh = planner_live && self.last_cmd_ns.is_some_and(|t| now_ns.saturating_sub(t) <= self.opts.command_timeout_ns);
        let cmd = if fresh {
            &self.cmd
        } else {
            self.stats.watchdog_holds += 1;
            &self.hold
        };
        self.backend.write_command(cmd).map_err(|e| BridgeError::Backend(Box::new(e)))?;
        self.backend.read_state(now_ns, &mut self.frame).map_err(|e| BridgeError::Backend(Box::new(e)))?;

        let seq = self.stats.cycles + 1;
        self.frame.stamp(seq, now_ns);
        self.joints.send_with_seq(&self.frame.joints, seq)?;
        self.bases.send_with_seq(&self.frame.bases, seq)?;
        self.objects.send_with_seq(&self.frame.objects, seq)?;
        self.state_ready.notify()?;
        self.stats.cycles = seq;

        if seq.is_multiple_of(self.heartbeat_every) {
            self.send_heartbeat(now_ns, LifeState::Running)?;
        }
        Ok(())
    }

    /// Whether the command just taken may drive the hands: `None` if so, else why not.
    fn authority(&self, planner_live: bool) -> Option<Refusal> {
        let c = &self.incoming;
        if !planner_live {
            return Some(Refusal::NoLivePlanner);
        }
        if c.header.writer_pid != self.planner_hb.pid {
            return Some(Refusal::OtherWriter);
        }
        // It answers a state of this bridge (not one from before a restart) sent within the
        // command timeout.
        let sent = self.stats.cycles;
        let timeout_cycles = self.opts.command_timeout_ns / self.opts.period_ns.max(1);
        if c.state_seq > sent || sent - c.state_seq > timeout_cycles.max(1) {
            return Some(Refusal::Stale);
        }
        None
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

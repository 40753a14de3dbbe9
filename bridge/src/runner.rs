//! The bridge daemon around any backend: what `preshape-bridge` does for its built-in backends,
//! and what a bridge binary of your own calls.
//!
//! [`BridgeDaemon::start`] parses nothing itself: flatten [`RunArgs`] into your `clap` arguments,
//! then `start` loads the configuration (with the command line's overrides), pins the loop thread
//! and asks for SCHED_FIFO where told to, and installs the SIGTERM/SIGINT handlers.
//! [`BridgeDaemon::run`] then owns everything around your backend: the safety wrappers
//! ([`Safety::from_setup`]), the iceoryx2 services ([`BridgeLoop`]), the clock (real time, or a
//! manual clock with `--fast`), the rate and the wake-up mode, clean shutdown (hold, then
//! [`Backend::stop`]) on a signal, on `--cycles`, or on an error, the peer logging, and the
//! summary.
//!
//! ```no_run
//! use preshape_bridge::runner::{BridgeDaemon, RunArgs};
//! # use preshape_bridge::{Backend, StateFrame};
//! # #[derive(Debug)] struct MyHand;
//! # impl Backend for MyHand {
//! #     type Error = std::io::Error;
//! #     fn read_state(&mut self, _: u64, _: &mut StateFrame) -> Result<(), Self::Error> { Ok(()) }
//! #     fn write_command(&mut self, _: &preshape_interfaces::Command) -> Result<(), Self::Error> { Ok(()) }
//! # }
//! # use clap::Parser;
//! #[derive(clap::Parser)]
//! struct Args {
//!     #[command(flatten)]
//!     run: RunArgs,
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     preshape_bridge::init_logging();
//!     let args = Args::parse();
//!     preshape_bridge::exit_code("my-bridge", (|| {
//!         let daemon = BridgeDaemon::start(&args.run)?;
//!         println!("{}", daemon.run("my-hand", MyHand)?);
//!         Ok::<_, preshape_bridge::runner::RunError>(())
//!     })())
//! }
//! ```
//!
//! # Real-time
//! [`Runner::cycle`] (wait for the deadline, one [`BridgeLoop::tick`]) does not allocate, lock or
//! log, except for one log line when the planner's heartbeat appears or is lost; the test suite
//! counts the allocations of the runner's cycles. The built-in backends are chosen once, before
//! the loop (each is its own monomorphized loop: no dynamic dispatch per cycle).

use std::fmt;

use preshape_config::Setup;
use preshape_interfaces::transport::{Endpoint, TransportError};
use preshape_runtime::clock::{Clock, Manual, Monotonic, Rate, WakeMode};
use preshape_runtime::daemon::{DaemonArgs, StartError};
use preshape_runtime::process::Shutdown;
use preshape_runtime::systemd::ServiceManager;

use crate::backend::Backend;
use crate::daemon::{BridgeError, BridgeLoop, BridgeOptions, BridgeStats, Refusal};
use crate::safety::{Safety, SafetyCounters};

/// Command-line options of a bridge daemon: flatten them into your binary's `clap` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub daemon: DaemonArgs,
    /// Stop after this many cycles (default: run until SIGTERM/SIGINT).
    #[arg(long)]
    pub cycles: Option<u64>,
    /// Run faster than real time: a manual clock jumps to each deadline (simulators only; a
    /// device runs in real time whatever the clock says).
    #[arg(long)]
    pub fast: bool,
}

/// Why a bridge daemon stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Start(#[from] StartError),
    #[error("installing the SIGTERM/SIGINT handlers: {0}")]
    Signals(std::io::Error),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("backend {backend:?}: {source}")]
    Bridge { backend: String, source: BridgeError },
    /// A backend could not be made (its model, its device, its settings).
    #[error("backend {backend:?}: {reason}")]
    Backend { backend: String, reason: String },
    #[error("writing {file}: {source}")]
    Write { file: String, source: std::io::Error },
}

/// What a bridge daemon does, with its configuration loaded.
#[derive(Debug)]
pub struct BridgeDaemon {
    setup: Setup,
    cycles: Option<u64>,
    fast: bool,
    shutdown: Shutdown,
}

impl BridgeDaemon {
    /// Loads the configuration with the command line's overrides, pins the calling thread (the
    /// loop's) to its core (`--core`, else `[cores] bridge`), sets SCHED_FIFO if `--fifo` asks,
    /// and installs the SIGTERM/SIGINT handlers.
    pub fn start(args: &RunArgs) -> Result<Self, RunError> {
        let setup = args.daemon.start(|s| s.config.cores.bridge)?;
        let shutdown = Shutdown::install().map_err(RunError::Signals)?;
        Ok(Self { setup, cycles: args.cycles, fast: args.fast, shutdown })
    }

    /// The configuration, to build the backend from.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    /// Overrides `[bridge] backend` (`preshape-bridge --backend`).
    pub fn with_backend(mut self, backend: Option<preshape_config::BackendKind>) -> Self {
        if let Some(b) = backend {
            self.setup.config.bridge.backend = b;
        }
        self
    }

    /// Runs `backend` (called `name` in logs and the summary) behind the safety wrappers until a
    /// signal, `--cycles` or an error; returns the summary to print. The backend is stopped (after
    /// a hold) on every way out once it started.
    pub fn run<B: Backend>(&self, name: &str, backend: B) -> Result<Summary, RunError> {
        let setup = &self.setup;
        let fail = |source| RunError::Bridge { backend: name.to_owned(), source };
        let endpoint = Endpoint::new(&setup.config.transport.domain, "preshape-bridge")?;
        let bridge = BridgeLoop::new(endpoint, Safety::from_setup(backend, setup), BridgeOptions::from_setup(setup)).map_err(fail)?;
        tracing::info!(
            domain = %setup.config.transport.domain,
            rate_hz = setup.config.r#loop.rate_hz,
            wake = ?setup.config.r#loop.wake,
            backend = name,
            fast = self.fast,
            "bridge running"
        );
        let summary = if self.fast {
            self.drive(name, Runner::new(bridge, Manual::new(Monotonic.now_ns()), setup, self.cycles, self.shutdown.clone()))
        } else {
            self.drive(name, Runner::new(bridge, Monotonic, setup, self.cycles, self.shutdown.clone()))
        }
        .map_err(fail)?;
        tracing::info!(cycles = summary.stats.cycles, backend = name, "bridge stopped");
        Ok(summary)
    }

    fn drive<B: Backend, C: Clock>(&self, name: &str, mut runner: Runner<B, C>) -> Result<Summary, BridgeError> {
        if let Err(e) = runner.start() {
            tracing::error!(backend = name, "backend did not start: {e}");
            return Err(e);
        }
        // systemd (`Type=notify`): ready after the first cycle, the watchdog while cycles run.
        let mut manager = ServiceManager::from_env(describe_bridge);
        let result = loop {
            match runner.cycle() {
                Ok(true) => {
                    let s = runner.bridge().stats();
                    manager.progress().cycle(s.cycles, 0, u32::from(s.planner_alive));
                    if s.cycles == 1 {
                        manager.ready();
                    }
                }
                Ok(false) => break Ok(()),
                Err(e) => break Err(e),
            }
        };
        if let Err(e) = &result {
            tracing::error!(backend = name, "stopping after an error: {e}");
        }
        manager.stopping();
        // Hold, then stop: on every way out.
        let stopped = runner.stop();
        result?;
        stopped?;
        Ok(runner.summary(name))
    }
}

/// The bridge's `STATUS=` line for the service manager.
fn describe_bridge(cycles: u64, _step: u32, planner_alive: u32) -> String {
    let planner = if planner_alive == 1 { "connected" } else { "not connected" };
    format!("running: {cycles} cycles, planner {planner}")
}

/// The bridge loop of one backend on one clock: [`Runner::start`], [`Runner::cycle`] until it
/// returns `false`, [`Runner::stop`]. [`BridgeDaemon::run`] does exactly that; use the parts to
/// embed a bridge in a program of your own or to test one.
#[derive(Debug)]
pub struct Runner<B: Backend, C: Clock> {
    bridge: BridgeLoop<Safety<B>>,
    clock: C,
    rate: Rate,
    wake: WakeMode,
    cycles: Option<u64>,
    shutdown: Shutdown,
    planner_alive: bool,
    foreign_logged: bool,
    dropped: DropLog,
}

/// Why a command that arrived was dropped or held, as the runner logs it: the bridge loop's
/// [`Refusal`]s, then the safety wrapper's (non-finite values, unknown modes), then another wire
/// layout.
const DROP_REASONS: usize = Refusal::ALL.len() + 3;
/// The safety wrapper's reasons among them (their log line names the last refused field).
const SAFETY_REASONS: core::ops::Range<usize> = Refusal::ALL.len()..Refusal::ALL.len() + 2;

/// One log line per reason per second (not per message): what was dropped since the last line.
#[derive(Debug, Clone, Copy, Default)]
struct DropLog {
    /// The count of each reason at its last line, and when that was (ns; 0: never).
    logged: [u64; DROP_REASONS],
    at_ns: [u64; DROP_REASONS],
}

impl DropLog {
    /// The counts of every reason now, and what each means.
    fn counts(stats: &BridgeStats, safety: &SafetyCounters) -> [(u64, &'static str); DROP_REASONS] {
        let r = &stats.refused;
        [
            (r.of(Refusal::NoLivePlanner), Refusal::NoLivePlanner.describe()),
            (r.of(Refusal::OtherWriter), Refusal::OtherWriter.describe()),
            (r.of(Refusal::Stale), Refusal::Stale.describe()),
            (
                safety.rejected_non_finite,
                "a hand's command with a non-finite value, a bad quaternion or a negative torque limit (held instead)",
            ),
            (safety.rejected_mode, "a hand's command with an unknown mode (held instead)"),
            (stats.foreign_commands, "written in another wire layout"),
        ]
    }

    /// Logs each reason whose count grew, at most once a second each.
    fn log(&mut self, now_ns: u64, stats: &BridgeStats, safety: &SafetyCounters) {
        for (k, (count, why)) in Self::counts(stats, safety).into_iter().enumerate() {
            let due = self.at_ns[k] == 0 || now_ns.saturating_sub(self.at_ns[k]) >= 1_000_000_000;
            if count > self.logged[k] && due {
                let new = count - self.logged[k];
                match safety.last_rejected {
                    Some(last) if (SAFETY_REASONS).contains(&k) => {
                        tracing::warn!(refused = new, total = count, planner_pid = stats.planner_pid, %last, "refused {new} command(s): {why}");
                    }
                    _ => tracing::warn!(refused = new, total = count, planner_pid = stats.planner_pid, "refused {new} command(s): {why}"),
                }
                self.logged[k] = count;
                self.at_ns[k] = now_ns.max(1);
            }
        }
    }
}

impl<B: Backend, C: Clock> Runner<B, C> {
    /// A runner at the configuration's rate and wake-up mode.
    pub fn new(bridge: BridgeLoop<Safety<B>>, clock: C, setup: &Setup, cycles: Option<u64>, shutdown: Shutdown) -> Self {
        let rate = Rate::new(setup.period_ns(), clock.now_ns());
        Self {
            bridge,
            clock,
            rate,
            wake: setup.config.r#loop.wake.into(),
            cycles,
            shutdown,
            planner_alive: false,
            foreign_logged: false,
            dropped: DropLog::default(),
        }
    }

    /// Starts the backend and announces the bridge; the deadline grid starts now.
    pub fn start(&mut self) -> Result<(), BridgeError> {
        self.bridge.start(self.clock.now_ns())?;
        self.rate = Rate::new(self.rate.period_ns(), self.clock.now_ns());
        Ok(())
    }

    /// Waits for the next deadline and runs one cycle; `false` (without a cycle) once a signal
    /// arrived or the cycle count is reached.
    ///
    /// # Real-time
    /// No allocation, no lock; a log line only when the planner's heartbeat appears or is lost,
    /// once when a command of another wire layout is dropped, and at most one a second for each
    /// reason commands are refused or held ([`Refusal`], the safety wrapper's rejections).
    pub fn cycle(&mut self) -> Result<bool, BridgeError> {
        if self.shutdown.requested() || self.cycles.is_some_and(|n| self.bridge.stats().cycles >= n) {
            return Ok(false);
        }
        let w = self.rate.wait(&self.clock, self.wake);
        self.bridge.tick(w.deadline_ns)?;
        let alive = self.bridge.stats().planner_alive;
        if alive != self.planner_alive {
            // A state change, not a per-tick log.
            if alive {
                tracing::info!(pid = self.bridge.stats().planner_pid, "planner connected: its commands drive the hands");
            } else {
                tracing::warn!("planner heartbeat lost; holding when commands stop");
            }
            self.planner_alive = alive;
        }
        let s = self.bridge.stats();
        if s.foreign_commands > 0 && !self.foreign_logged {
            // Once: the summary counts the rest.
            tracing::error!(
                version = s.foreign_version,
                "dropping commands written in wire layout version {}: this bridge reads version {} (build the planner from the same release)",
                s.foreign_version,
                preshape_interfaces::LAYOUT_VERSION
            );
            self.foreign_logged = true;
        }
        self.dropped.log(w.deadline_ns, &s, &self.bridge.backend().counters());
        Ok(true)
    }

    /// Commands a hold, stops the backend and announces it.
    pub fn stop(&mut self) -> Result<(), BridgeError> {
        self.bridge.stop(self.clock.now_ns())
    }

    /// The bridge loop (its stats, the last frame, the backend).
    pub fn bridge(&self) -> &BridgeLoop<Safety<B>> {
        &self.bridge
    }

    /// The numbers of the run so far, for the summary line.
    pub fn summary(&self, backend: &str) -> Summary {
        Summary {
            backend: backend.to_owned(),
            stats: self.bridge.stats(),
            safety: self.bridge.backend().counters(),
            overruns: self.rate.overruns(),
            skipped: self.rate.skipped(),
            max_lateness_ns: self.rate.max_lateness_ns(),
            box_held_by: self.bridge.frame().objects.held_by,
        }
    }
}

/// The numbers a bridge prints when it stops (one line, `key=value`).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub backend: String,
    pub stats: BridgeStats,
    pub safety: SafetyCounters,
    /// Cycles that woke a period or more late, and the deadlines they skipped.
    pub overruns: u64,
    pub skipped: u64,
    pub max_lateness_ns: u64,
    /// `held_by` of the last object message (a simulator's truth; -1 from backends without one).
    pub box_held_by: i32,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (s, c) = (&self.stats, &self.safety);
        write!(
            f,
            "bridge summary: backend={} cycles={} overruns={} skipped={} max_lateness_us={:.1} commands={} missed_commands={} watchdog_holds={} rejected={} rejected_non_finite={} rejected_mode={} refused_no_planner={} refused_other_writer={} refused_stale={} clamped={} foreign_layout={} box_held_by={}",
            self.backend,
            s.cycles,
            self.overruns,
            self.skipped,
            self.max_lateness_ns as f64 / 1e3,
            s.commands,
            s.missed_commands,
            s.watchdog_holds,
            c.rejected_non_finite + c.rejected_mode,
            c.rejected_non_finite,
            c.rejected_mode,
            s.refused.of(Refusal::NoLivePlanner),
            s.refused.of(Refusal::OtherWriter),
            s.refused.of(Refusal::Stale),
            c.clamped_joints,
            s.foreign_commands,
            self.box_held_by,
        )
    }
}

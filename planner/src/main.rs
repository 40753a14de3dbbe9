//! `preshape-planner`: the planner daemon. Runs in the foreground (a service manager or `&` puts it
//! in the background), stops cleanly on SIGTERM/SIGINT, and prints a one-line summary on exit.

// Short functions (clippy.toml sets the threshold); tests' own bodies aside.
#![warn(clippy::too_many_lines)]

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use preshape_interfaces::transport::Endpoint;
use preshape_planner::PlannerLoop;
use preshape_planner::task::sequencer::Step;
use preshape_runtime::daemon::{DaemonArgs, exit_code, init_logging};
use preshape_runtime::process::Shutdown;
use preshape_runtime::systemd::ServiceManager;

/// The preshape grasp and motion planner.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    daemon: DaemonArgs,
    /// What the loop does, overriding `planner.mode`: reach, grasp or task.
    #[arg(long, value_enum)]
    mode: Option<preshape_config::PlannerMode>,
    /// Exit once done: status 0 when every reach target is reached (the box is open, in task
    /// mode), 1 when the task failed.
    #[arg(long)]
    exit_when_reached: bool,
    /// Give up (status 1) when not done after this many seconds.
    #[arg(long)]
    timeout_s: Option<f64>,
    /// Answer states played back from a recording (`preshape-replay`): a regrasp plan not ready
    /// at its budget (`planner.sequencer.plan_budget_s`) is waited for. Never on a robot.
    #[arg(long)]
    replay: bool,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("preshape-planner", run(&args))
}

/// The planner's `STATUS=` line for the service manager: the mode, the loop's cycles, the task step, and
/// what the status flags say.
fn describe_planner(iterations: u64, mode_and_step: u32, flags: u32) -> String {
    use preshape_interfaces::status_flags as f;
    let mode = ["reach", "grasp", "task"].get((mode_and_step >> 8) as usize).copied().unwrap_or("?");
    let step = mode_and_step & 0xff;
    let mut line = format!("{mode} mode, {iterations} loop cycles");
    if let Some(st) = Step::from_index(step).filter(|_| mode == "task") {
        line.push_str(&format!(", step {step} ({})", st.name()));
    }
    for (bit, what) in [
        (f::PEER_LOST, "bridge lost"),
        (f::INFEASIBLE, "infeasible: holding"),
        (f::TASK_FAILED, "task failed: holding"),
        (f::RECOVERING, "recovering"),
        (f::HAND_LOST, "a hand is lost: holding"),
        (f::TARGET_REACHED, "done"),
    ] {
        if flags & bit != 0 {
            line.push_str(", ");
            line.push_str(what);
        }
    }
    line
}

fn run(args: &Args) -> anyhow::Result<()> {
    let mut setup = args.daemon.start(|s| s.config.cores.planner)?;
    if let Some(m) = args.mode {
        setup.config.planner.mode = m;
    }
    setup.config.planner.sequencer.wait_for_plans = args.replay;
    let wake = setup.config.r#loop.wake.into();
    let shutdown = Shutdown::install().context("installing the SIGTERM/SIGINT handlers")?;
    let endpoint = Endpoint::new(&setup.config.transport.domain, "preshape-planner")?;
    let mut planner = PlannerLoop::new(endpoint, &setup)?;
    tracing::info!(
        domain = %setup.config.transport.domain,
        rate_hz = setup.config.r#loop.rate_hz,
        wake = ?setup.config.r#loop.wake,
        "planner running"
    );
    if let Some(why) = planner.infeasible_reason() {
        if args.exit_when_reached {
            anyhow::bail!("{why}");
        }
        tracing::error!(%why, "the configured task cannot be done: holding the hands");
    }
    planner.start()?;
    // One period: a state is due every period, and a bridge whose process exited is held for
    // at the first wait that times out.
    let timeout = Duration::from_nanos(setup.period_ns());
    let mut watch = Watch::new(args);
    // systemd (`Type=notify`): ready once the services are open and the loop ran its first
    // wait, the watchdog while the loop runs, the mode and the step in the status.
    let mut manager = ServiceManager::from_env(describe_planner);
    let mode_bits = (setup.config.planner.mode as u32) << 8;
    let mut iterations = 0u64;
    let mut result = Ok(());
    while !shutdown.requested() {
        let ticked = planner.wait_and_poll(wake, timeout)?;
        // The loop's progress, not the ticks: a planner waiting for its bridge is alive too.
        iterations += 1;
        manager.progress().cycle(iterations, mode_bits | planner.status().task_step, planner.status().flags);
        manager.ready();
        if let Some(done) = watch.observe(&planner, ticked) {
            result = done;
            break;
        }
    }
    manager.stopping();
    planner.stop()?;
    print_summary(&planner);
    result
}

/// What the loop has logged so far, so that it logs state changes only (nothing per tick), and
/// when it is done.
struct Watch<'a> {
    args: &'a Args,
    started: Instant,
    deadline: Option<Duration>,
    alive: bool,
    reached: bool,
    have_state: bool,
    lost: [bool; preshape_interfaces::HANDS],
    foreign_logged: bool,
    /// The count of states dropped for a bad field when the last line said so, and when.
    invalid_logged: (u64, Instant),
    task_step: Option<Step>,
    task_events: u32,
    bridge_restarts: u64,
    step_started: Instant,
}

impl<'a> Watch<'a> {
    fn new(args: &'a Args) -> Self {
        Self {
            args,
            started: Instant::now(),
            deadline: args.timeout_s.map(Duration::from_secs_f64),
            alive: false,
            reached: false,
            have_state: false,
            lost: [false; preshape_interfaces::HANDS],
            foreign_logged: false,
            invalid_logged: (0, Instant::now() - Duration::from_secs(2)),
            task_step: None,
            task_events: 0,
            bridge_restarts: 0,
            step_started: Instant::now(),
        }
    }

    /// Logs what changed since the last wait; `Some` when the loop is done, with its result.
    fn observe(&mut self, planner: &PlannerLoop, ticked: bool) -> Option<anyhow::Result<()>> {
        if let Err(e) = self.observe_task(planner) {
            return Some(Err(e));
        }
        let s = planner.stats();
        if s.bridge_restarts != self.bridge_restarts {
            self.bridge_restarts = s.bridge_restarts;
            tracing::warn!(restarts = self.bridge_restarts, "the bridge restarted: its states come from a new writer, numbered afresh");
        }
        if ticked && !self.have_state {
            tracing::info!("first state received");
            self.have_state = true;
        }
        if let Err(e) = self.observe_hands(planner) {
            return Some(Err(e));
        }
        self.observe_input(planner);
        if s.bridge_alive != self.alive {
            self.alive = s.bridge_alive;
            if self.alive {
                tracing::info!("bridge connected");
            } else {
                tracing::warn!("bridge heartbeat lost");
            }
        }
        if s.reached != self.reached {
            self.reached = s.reached;
            if self.reached {
                let what = if planner.task().is_some() { "the box is open" } else { "reach target reached" };
                tracing::info!(after_s = self.started.elapsed().as_secs_f64(), "{what}");
            }
            if self.reached && self.args.exit_when_reached {
                return Some(Ok(()));
            }
        }
        if self.deadline.is_some_and(|d| self.started.elapsed() > d) {
            let (after_s, reached, ticks) = (self.started.elapsed().as_secs_f64(), self.reached, s.ticks);
            return Some(Err(anyhow::anyhow!("not done after {after_s:.1} s (reached: {reached}, states received: {ticks})")));
        }
        None
    }

    /// The task's recovery events and steps, one line each; a failed task ends the loop when it
    /// is to exit when done.
    fn observe_task(&mut self, planner: &PlannerLoop) -> anyhow::Result<()> {
        let Some(t) = planner.task_recovery() else { return Ok(()) };
        if t.events().0 != self.task_events {
            // A violation detected, or what was done about it.
            self.task_events = t.events().0;
            if t.recovering() {
                tracing::warn!(restarts = t.restarts(), "{}", t.events().1);
            } else {
                tracing::info!(restarts = t.restarts(), "{}", t.events().1);
            }
        }
        if self.task_step == Some(t.step()) {
            return Ok(());
        }
        let previous = self.task_step.replace(t.step());
        let took_s = self.step_started.elapsed().as_secs_f64();
        self.step_started = Instant::now();
        match (t.step(), previous) {
            (Step::Failed, _) => {
                let why = t.failure().unwrap_or("unknown").to_owned();
                tracing::error!(%why, "task failed: holding");
                if self.args.exit_when_reached {
                    anyhow::bail!("the task failed: {why}");
                }
            }
            (step, Some(prev)) => tracing::info!(step = step.index(), name = step.name(), previous = prev.name(), took_s, "task step"),
            (step, None) => tracing::info!(step = step.index(), name = step.name(), "task step"),
        }
        Ok(())
    }

    /// A hand the bridge reports lost, once per hand.
    fn observe_hands(&mut self, planner: &PlannerLoop) -> anyhow::Result<()> {
        let s = planner.stats();
        let mut result = Ok(());
        for h in 0..preshape_interfaces::HANDS {
            if s.lost[h] && !self.lost[h] {
                self.lost[h] = true;
                let hand = ["right", "left"][h];
                tracing::error!(
                    hand,
                    "the bridge reports the {hand} hand lost (valid = 0; its log says why): holding both hands until the planner restarts"
                );
                if self.args.exit_when_reached && result.is_ok() {
                    result = Err(anyhow::anyhow!("the bridge lost the {hand} hand"));
                }
            }
        }
        result
    }

    /// States dropped for a foreign layout (once) or a field out of its domain (at most one line
    /// a second): the summary counts them all.
    fn observe_input(&mut self, planner: &PlannerLoop) {
        let s = planner.stats();
        if s.foreign_states > 0 && !self.foreign_logged {
            self.foreign_logged = true;
            tracing::error!(
                version = s.foreign_version,
                "dropping states written in wire layout version {}: this planner reads version {} (build the bridge from the same release)",
                s.foreign_version,
                preshape_interfaces::LAYOUT_VERSION
            );
        }
        if s.invalid_states > self.invalid_logged.0 && self.invalid_logged.1.elapsed() >= Duration::from_secs(1) {
            let new = s.invalid_states - self.invalid_logged.0;
            self.invalid_logged = (s.invalid_states, Instant::now());
            let last = s.last_invalid.map(|i| i.to_string()).unwrap_or_default();
            tracing::warn!(dropped = new, total = s.invalid_states, %last, "dropped {new} state(s) with a field out of its domain");
        }
    }
}

/// The one-line summary on exit.
fn print_summary(planner: &PlannerLoop) {
    let s = planner.stats();
    let st = planner.status();
    println!(
        "planner summary: ticks={} missed_states={} overruns={} max_compute_us={:.1} reached={} lost_hands={} foreign_layout={} invalid_states={} bridge_restarts={} task_restarts={} late_plans={} base_error_m=[{:.4}, {:.4}] joint_error_rad=[{:.4}, {:.4}] min_distance_m=[{}]",
        s.ticks,
        s.missed_states,
        s.overruns,
        s.max_compute_ns as f64 / 1e3,
        s.reached,
        st.lost_hands,
        s.foreign_states,
        s.invalid_states,
        s.bridge_restarts,
        planner.task_recovery().map_or(0, |t| t.restarts()),
        planner.task().map_or(0, |t| t.late_plans()),
        st.base_error_m[0],
        st.base_error_m[1],
        st.joint_error_rad[0],
        st.joint_error_rad[1],
        st.min_distance_m.iter().flatten().map(|d| format!("{d:.4}")).collect::<Vec<_>>().join(", "),
    );
    let arms = planner.arm_ticks();
    for (side, (tick, has)) in ["right", "left"].iter().zip(arms.iter().zip(planner.has_arms())) {
        if has {
            println!(
                "planner {side} arm, last moving tick: error_m={:.4} alpha={:.3} min_clearance_m={:.4} nearest=frame {} to {:?} \
                 held_by={} min_singular_value_m={:.3} nearest_limit=joint {} {:.3} rad{}",
                tick.error_m,
                tick.alpha,
                tick.min_clearance_m,
                tick.nearest.0,
                tick.nearest.1,
                tick.held_by.map_or("none".to_owned(), |(f, b)| format!("frame {f} by {b:?}")),
                tick.min_singular_value_m,
                tick.nearest_limit.0 + 1,
                tick.nearest_limit.1,
                if tick.unsettled { " unsettled" } else { "" }
            );
        }
    }
}

//! `preshape-planner`: the planner daemon. Runs in the foreground (a service manager or `&` puts it
//! in the background), stops cleanly on SIGTERM/SIGINT, and prints a one-line summary on exit.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use preshape_interfaces::transport::Endpoint;
use preshape_planner::PlannerLoop;
use preshape_planner::sequencer::Step;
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
    let started = Instant::now();
    let deadline = args.timeout_s.map(Duration::from_secs_f64);
    let (mut alive, mut reached, mut have_state) = (false, false, false);
    let mut lost = [false; preshape_interfaces::HANDS];
    let mut foreign_logged = false;
    // The count of states dropped for a bad field when the last line said so, and when.
    let mut invalid_logged = (0_u64, Instant::now() - Duration::from_secs(2));
    let mut result = Ok(());
    let mut task_step = None;
    let mut task_events = 0;
    let mut bridge_restarts = 0;
    let mut step_started = Instant::now();
    // systemd (`Type=notify`): ready once the services are open and the loop ran its first
    // wait, the watchdog while the loop runs, the mode and the step in the status.
    let mut manager = ServiceManager::from_env(describe_planner);
    let mode_bits = (setup.config.planner.mode as u32) << 8;
    let mut iterations = 0u64;
    while !shutdown.requested() {
        let ticked = planner.wait_and_poll(wake, timeout)?;
        let s = planner.stats();
        // The loop's progress, not the ticks: a planner waiting for its bridge is alive too.
        iterations += 1;
        manager.progress().cycle(iterations, mode_bits | planner.status().task_step, planner.status().flags);
        manager.ready();
        if let Some(t) = planner.task_recovery()
            && t.events().0 != task_events
        {
            // A violation detected, or what was done about it: one line each.
            task_events = t.events().0;
            if t.recovering() {
                tracing::warn!(restarts = t.restarts(), "{}", t.events().1);
            } else {
                tracing::info!(restarts = t.restarts(), "{}", t.events().1);
            }
        }
        if let Some(t) = planner.task_recovery()
            && task_step != Some(t.step())
        {
            let previous = task_step.replace(t.step());
            let took_s = step_started.elapsed().as_secs_f64();
            step_started = Instant::now();
            match (t.step(), previous) {
                (Step::Failed, _) => {
                    let why = t.failure().unwrap_or("unknown").to_owned();
                    tracing::error!(%why, "task failed: holding");
                    if args.exit_when_reached {
                        result = Err(anyhow::anyhow!("the task failed: {why}"));
                        break;
                    }
                }
                (step, Some(prev)) => tracing::info!(step = step.index(), name = step.name(), previous = prev.name(), took_s, "task step"),
                (step, None) => tracing::info!(step = step.index(), name = step.name(), "task step"),
            }
        }
        if s.bridge_restarts != bridge_restarts {
            bridge_restarts = s.bridge_restarts;
            tracing::warn!(restarts = bridge_restarts, "the bridge restarted: its states come from a new writer, numbered afresh");
        }
        // State changes only: nothing is logged per tick.
        if ticked && !have_state {
            tracing::info!("first state received");
            have_state = true;
        }
        for h in 0..preshape_interfaces::HANDS {
            if s.lost[h] && !lost[h] {
                lost[h] = true;
                let hand = ["right", "left"][h];
                tracing::error!(
                    hand,
                    "the bridge reports the {hand} hand lost (valid = 0; its log says why): holding both hands until the planner restarts"
                );
                if args.exit_when_reached && result.is_ok() {
                    result = Err(anyhow::anyhow!("the bridge lost the {hand} hand"));
                }
            }
        }
        if result.is_err() {
            break;
        }
        if s.foreign_states > 0 && !foreign_logged {
            // Once: the summary counts the rest.
            foreign_logged = true;
            tracing::error!(
                version = s.foreign_version,
                "dropping states written in wire layout version {}: this planner reads version {} (build the bridge from the same release)",
                s.foreign_version,
                preshape_interfaces::LAYOUT_VERSION
            );
        }
        if s.invalid_states > invalid_logged.0 && invalid_logged.1.elapsed() >= Duration::from_secs(1) {
            // At most one line a second: the summary counts them all.
            let new = s.invalid_states - invalid_logged.0;
            invalid_logged = (s.invalid_states, Instant::now());
            let last = s.last_invalid.map(|i| i.to_string()).unwrap_or_default();
            tracing::warn!(dropped = new, total = s.invalid_states, %last, "dropped {new} state(s) with a field out of its domain");
        }
        if s.bridge_alive != alive {
            alive = s.bridge_alive;
            if alive {
                tracing::info!("bridge connected");
            } else {
                tracing::warn!("bridge heartbeat lost");
            }
        }
        if s.reached != reached {
            reached = s.reached;
            if reached {
                let what = if planner.task().is_some() { "the box is open" } else { "reach target reached" };
                tracing::info!(after_s = started.elapsed().as_secs_f64(), "{what}");
            }
            if reached && args.exit_when_reached {
                break;
            }
        }
        if deadline.is_some_and(|d| started.elapsed() > d) {
            result = Err(anyhow::anyhow!(
                "not done after {:.1} s (reached: {reached}, states received: {})",
                started.elapsed().as_secs_f64(),
                s.ticks
            ));
            break;
        }
    }
    manager.stopping();
    planner.stop()?;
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
    result
}

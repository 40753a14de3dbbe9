//! `preshape-bridge`: the bridge daemon. Runs in the foreground (a service manager or `&` puts it
//! in the background), stops cleanly on SIGTERM/SIGINT, and prints a one-line summary on exit.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use preshape_bridge::{BridgeLoop, options, simulated_backend};
use preshape_config::daemon::{DaemonArgs, exit_code, init_logging};
use preshape_config::{BackendKind, Setup};
use preshape_interfaces::clock::{Clock, Manual, Monotonic, Rate, WakeMode};
use preshape_interfaces::runtime::Shutdown;
use preshape_interfaces::transport::Endpoint;

/// The preshape hardware/simulator bridge.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    daemon: DaemonArgs,
    /// Stop after this many cycles (default: run until SIGTERM/SIGINT).
    #[arg(long)]
    cycles: Option<u64>,
    /// Run the simulator faster than real time (a manual clock jumps to each deadline).
    #[arg(long)]
    fast: bool,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("preshape-bridge", run(&args))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let setup = args.daemon.start(|s| s.config.cores.bridge)?;
    let wake = setup.config.r#loop.wake.into();
    let shutdown = Shutdown::install().context("installing the SIGTERM/SIGINT handlers")?;
    let endpoint = Endpoint::new(&setup.config.transport.domain, "preshape-bridge")?;
    let BackendKind::Sim = setup.config.bridge.backend;
    let mut bridge = BridgeLoop::new(endpoint, simulated_backend(&setup), options(&setup))?;
    tracing::info!(
        domain = %setup.config.transport.domain,
        rate_hz = setup.config.r#loop.rate_hz,
        wake = ?setup.config.r#loop.wake,
        backend = "sim",
        fast = args.fast,
        "bridge running"
    );
    let summary = if args.fast {
        drive(&mut bridge, &Manual::new(Monotonic.now_ns()), wake, &setup, args, &shutdown)?
    } else {
        drive(&mut bridge, &Monotonic, wake, &setup, args, &shutdown)?
    };
    println!("{summary}");
    Ok(())
}

fn drive(
    bridge: &mut BridgeLoop<preshape_bridge::Safety<preshape_bridge::sim::Sim>>,
    clock: &impl Clock,
    wake: WakeMode,
    setup: &Setup,
    args: &Args,
    shutdown: &Shutdown,
) -> anyhow::Result<String> {
    let mut rate = Rate::new(setup.period_ns(), clock.now_ns());
    bridge.start(clock.now_ns())?;
    let mut planner_alive = false;
    while !shutdown.requested() && args.cycles.is_none_or(|n| bridge.stats().cycles < n) {
        let w = rate.wait(clock, wake);
        bridge.tick(w.deadline_ns)?;
        let alive = bridge.stats().planner_alive;
        if alive != planner_alive {
            // A state change, not a per-tick log.
            if alive {
                tracing::info!("planner connected");
            } else {
                tracing::warn!("planner heartbeat lost; holding when commands stop");
            }
            planner_alive = alive;
        }
    }
    bridge.stop(clock.now_ns())?;
    let s = bridge.stats();
    let safety = bridge.backend().counters();
    tracing::info!(cycles = s.cycles, "bridge stopped");
    Ok(format!(
        "bridge summary: cycles={} overruns={} skipped={} max_lateness_us={:.1} commands={} missed_commands={} watchdog_holds={} rejected={} clamped={} box_held_by={}",
        s.cycles,
        rate.overruns(),
        rate.skipped(),
        rate.max_lateness_ns() as f64 / 1e3,
        s.commands,
        s.missed_commands,
        s.watchdog_holds,
        safety.rejected_non_finite + safety.rejected_mode,
        safety.clamped_joints,
        bridge.frame().objects.held_by,
    ))
}

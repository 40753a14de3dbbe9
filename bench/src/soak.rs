//! `preshape-soak`: both daemons for a long run (an hour by default) at the configured rate, with a
//! CPU hog spinning on the other core, and what went wrong in it: lost messages (target 0),
//! deadline misses and watchdog holds.
//!
//! The daemons are the release binaries beside this one, pinned to `--daemon-core`; the hog is a
//! thread of this process pinned to `--hog-core`. In task mode (the default) the planner opens the
//! box and exits, the bridge is stopped, and a new round starts with both (a new world); in reach
//! mode one round lasts the whole run. Each round's numbers come from the daemons' own summaries
//! (printed as they stop on SIGTERM), a line a minute from their heartbeats meanwhile.
//!
//! `cargo build --release --bins && target/release/preshape-soak --duration-s 3600`

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use preshape_interfaces::transport::Endpoint;
use preshape_interfaces::{Heartbeat, services};

#[derive(Parser, Debug)]
#[command(about = "Both daemons for a long run with a CPU hog on the other core: lost messages, deadline misses, watchdog holds")]
struct Args {
    /// How long to run, s.
    #[arg(long, default_value_t = 3600.0)]
    duration_s: f64,
    /// Configuration file of both daemons.
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    config: PathBuf,
    /// The core both daemons' loops are pinned to.
    #[arg(long, default_value_t = 1)]
    daemon_core: usize,
    /// The core the CPU hog spins on.
    #[arg(long, default_value_t = 0)]
    hog_core: usize,
    /// "task": the box opening, round after round; "reach": one round of the reach.
    #[arg(long, default_value = "task")]
    mode: String,
    /// Seconds between progress lines.
    #[arg(long, default_value_t = 60.0)]
    report_every_s: f64,
}

/// A daemon whose standard output is kept for its summary line.
struct Proc {
    name: &'static str,
    child: Child,
}

impl Proc {
    fn spawn(program: &Path, args: &[&str], name: &'static str) -> Result<Self> {
        let child = std::process::Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        Ok(Self { name, child })
    }

    /// SIGTERM, wait, and the value of each summary key.
    fn stop(mut self) -> Result<Summary> {
        if self.child.try_wait()?.is_none() {
            let pid = i32::try_from(self.child.id()).context("pid")?;
            // SAFETY: a signal to our own child.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let status = self.child.wait()?;
        let mut out = String::new();
        if let Some(mut o) = self.child.stdout.take() {
            o.read_to_string(&mut out)?;
        }
        let line = out.lines().find(|l| l.contains("summary:")).map(str::to_owned);
        let Some(line) = line else { bail!("{} left no summary ({status})", self.name) };
        Ok(Summary(line))
    }

    fn exited(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(Some(_)))
    }
}

struct Summary(String);

impl Summary {
    fn get(&self, key: &str) -> u64 {
        self.0
            .split_whitespace()
            .find_map(|kv| kv.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
            .and_then(|v| v.trim_end_matches(',').parse().ok())
            .unwrap_or(0)
    }
}

#[derive(Default)]
struct Totals {
    rounds: u64,
    opened: u64,
    bridge_cycles: u64,
    bridge_overruns: u64,
    bridge_skipped: u64,
    missed_commands: u64,
    watchdog_holds: u64,
    planner_ticks: u64,
    planner_overruns: u64,
    missed_states: u64,
}

fn main() -> Result<()> {
    let a = Args::parse();
    if !a.duration_s.is_finite() || a.duration_s <= 0.0 {
        bail!("--duration-s must be positive (got {})", a.duration_s);
    }
    if a.mode != "task" && a.mode != "reach" {
        bail!("--mode is \"task\" or \"reach\" (got {:?})", a.mode);
    }
    let exe = std::env::current_exe().context("finding this binary")?;
    let (planner, bridge) = (exe.with_file_name("preshape-planner"), exe.with_file_name("preshape-bridge"));
    for p in [&planner, &bridge] {
        if !p.exists() {
            bail!("{} is missing: build it with `cargo build --release --bins`", p.display());
        }
    }
    preshape_config::Setup::load(&a.config)?;
    let config = a.config.to_str().context("the configuration path is not UTF-8")?.to_owned();
    let domain = format!("soak-{}", std::process::id());
    let core = a.daemon_core.to_string();

    // The hog.
    let stop = Arc::new(AtomicBool::new(false));
    let hog = {
        let (stop, core) = (stop.clone(), a.hog_core);
        std::thread::spawn(move || {
            if let Err(e) = preshape_runtime::process::pin_to_core(core) {
                eprintln!("the hog runs unpinned: {e}");
            }
            let mut x = 0u64;
            while !stop.load(Ordering::Relaxed) {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                std::hint::black_box(x);
            }
        })
    };
    println!(
        "soak: {:.0} s in {} mode, both daemons on core {}, a CPU hog on core {}, domain {domain}",
        a.duration_s, a.mode, a.daemon_core, a.hog_core
    );

    let endpoint = Endpoint::new(&domain, "soak-monitor")?;
    let stale = services::stale_after(1_000_000);
    let mut bridge_hb = endpoint.subscriber::<Heartbeat>(services::HEARTBEAT_BRIDGE, stale)?;
    let mut planner_hb = endpoint.subscriber::<Heartbeat>(services::HEARTBEAT_PLANNER, stale)?;
    let (mut bhb, mut phb) = (Heartbeat::default(), Heartbeat::default());

    let started = Instant::now();
    let end = Duration::from_secs_f64(a.duration_s);
    let mut next_report = Duration::from_secs_f64(a.report_every_s);
    let mut t = Totals::default();
    let common = ["--config", config.as_str(), "--domain", domain.as_str(), "--core", core.as_str()];
    while started.elapsed() < end {
        let b = Proc::spawn(&bridge, &common, "bridge")?;
        let mut args = common.to_vec();
        args.extend(["--mode", a.mode.as_str()]);
        if a.mode == "task" {
            args.push("--exit-when-reached");
        }
        let mut p = Proc::spawn(&planner, &args, "planner")?;
        while started.elapsed() < end && !p.exited() {
            std::thread::sleep(Duration::from_millis(50));
            bridge_hb.take_newest(&mut bhb)?;
            planner_hb.take_newest(&mut phb)?;
            if started.elapsed() >= next_report {
                next_report += Duration::from_secs_f64(a.report_every_s);
                println!(
                    "  {:>6.0} s  round {}: bridge cycles {} missed commands {} | planner cycles {} overruns {} missed states {}",
                    started.elapsed().as_secs_f64(),
                    t.rounds + 1,
                    bhb.cycles,
                    bhb.missed,
                    phb.cycles,
                    phb.overruns,
                    phb.missed
                );
            }
        }
        let ps = p.stop()?;
        let bs = b.stop()?;
        t.rounds += 1;
        t.opened += u64::from(ps.0.contains("reached=true"));
        t.bridge_cycles += bs.get("cycles");
        t.bridge_overruns += bs.get("overruns");
        t.bridge_skipped += bs.get("skipped");
        t.missed_commands += bs.get("missed_commands");
        t.watchdog_holds += bs.get("watchdog_holds");
        t.planner_ticks += ps.get("ticks");
        t.planner_overruns += ps.get("overruns");
        t.missed_states += ps.get("missed_states");
    }
    stop.store(true, Ordering::Relaxed);
    let _ = hog.join();
    let secs = started.elapsed().as_secs_f64();
    println!("soak done: {secs:.0} s, {} rounds ({} reached their goal)", t.rounds, t.opened);
    println!("  lost messages: {} states, {} commands (target 0)", t.missed_states, t.missed_commands);
    println!(
        "  deadline misses: bridge {} of {} cycles overran ({} deadlines skipped), planner {} of {} ticks overran",
        t.bridge_overruns, t.bridge_cycles, t.bridge_skipped, t.planner_overruns, t.planner_ticks
    );
    println!(
        "  watchdog holds: {} bridge cycles held for want of a fresh command ({:.3}% of cycles; each round's start, before the planner's first command, counts too)",
        t.watchdog_holds,
        100.0 * t.watchdog_holds as f64 / t.bridge_cycles.max(1) as f64
    );
    Ok(())
}

//! `preshape-latency`: latency on two cores, measured side by side in one run.
//!
//! This process (pinned to the first core) measures; the other end of every round trip is a
//! separate process pinned to the second core: a copy of this binary in its hidden `serve` role,
//! or the real `preshape-planner` daemon. For each wake-up strategy (busy-poll and event-driven):
//!
//! 1. the **control round trip**: a state published as the bridge does, the planner's tick, its
//!    command back ([`control`]); the planner's compute time comes from its status message, so
//!    the transport's share is known per sample; then the same with a `preshape-view` attached
//!    (recording the run to MCAP and serving it to Foxglove), which is what a viewer costs the loop;
//! 2. the **transport round trip** alone with the project's message types ([`pingpong`]);
//! 3. the same payload over the **baselines**: raw iceoryx2 publish-subscribe, a Unix domain
//!    socket and TCP on loopback;
//!
//! and the **fixed-rate loop** at each requested rate ([`rate`]): wake-up lateness, period error
//! and deadline misses. An optional soak runs the control round trip at 1 kHz for a long time and
//! counts lost messages and missed deadlines.
//!
//! Output: a table with p50/p90/p99/p99.9/max and the ratios to each baseline on stdout, the
//! results as JSON and a latency distribution plot (PNG) in `--out`.

mod control;
mod pingpong;
mod rate;
mod report;
mod stats;

use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use preshape_interfaces::transport::Endpoint;
use preshape_runtime::clock::{Clock, Monotonic, Rate, WakeMode, monotonic_ns};
use preshape_runtime::process::{pin_to_core, set_fifo};

use crate::pingpong::{Client, Echo, Kind};
use crate::report::{ControlResult, Report, RoundTrip, SoakResult};
use crate::stats::{Samples, Spread, Summary};

#[derive(Debug, Parser)]
#[command(name = "preshape-latency", about = "Latency of the preshape loop and its transport on two pinned cores, with baselines")]
struct Cli {
    #[command(subcommand)]
    role: Option<Role>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Subcommand)]
enum Role {
    /// The echo end of a round trip (started by the harness itself).
    #[command(hide = true)]
    Serve(ServeArgs),
}

/// Which wake-up strategies to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Wakes {
    Spin,
    Event,
    Both,
}

impl Wakes {
    fn modes(self) -> &'static [WakeMode] {
        match self {
            Wakes::Spin => &[WakeMode::Spin],
            Wakes::Event => &[WakeMode::Event],
            Wakes::Both => &[WakeMode::Spin, WakeMode::Event],
        }
    }
}

#[derive(Debug, Clone, Args)]
struct RunArgs {
    /// The two cores: the measuring side, then the other end.
    #[arg(long, value_delimiter = ',', default_value = "0,1")]
    cores: Vec<usize>,
    /// Round trips measured per transport and wake-up strategy (after the warm-up).
    #[arg(long, default_value_t = 20_000)]
    iterations: u64,
    /// Control round trips per wake-up strategy (paced at 1 kHz, as the bridge sends states).
    #[arg(long, default_value_t = 10_000)]
    control_iterations: u64,
    /// Round trips run and discarded before measuring (in each round, per transport).
    #[arg(long, default_value_t = 1_000)]
    warmup: u64,
    /// Rounds the transport round trips are measured in: each round measures every transport
    /// (`--iterations` / rounds round trips) in a rotating order; ratios are also taken per
    /// round and reported as their median and spread.
    #[arg(long, default_value_t = 10)]
    rounds: u64,
    /// Wake-up strategies to measure.
    #[arg(long, value_enum, default_value = "both")]
    wake: Wakes,
    /// Rates of the fixed-rate loop measurement, Hz.
    #[arg(long, value_delimiter = ',', default_value = "1000,500,2000")]
    rates: Vec<f64>,
    /// Seconds of the fixed-rate loop per rate and wake-up strategy.
    #[arg(long, default_value_t = 5.0)]
    rate_seconds: f64,
    /// Seconds of a 1 kHz control soak after the rest (0: none; 600 for the 10-minute soak).
    #[arg(long, default_value_t = 0.0)]
    soak_seconds: f64,
    /// SCHED_FIFO priority for both sides (1-99; needs CAP_SYS_NICE or an rtprio limit).
    #[arg(long)]
    fifo: Option<i32>,
    /// A few thousand iterations and short loops (what CI runs).
    #[arg(long)]
    short: bool,
    /// Where results.json and latency.png go.
    #[arg(long, default_value = "target/latency")]
    out: PathBuf,
    /// iceoryx2 domain for the run (default: a private one per run).
    #[arg(long)]
    domain: Option<String>,
    /// Configuration for the planner of the control round trip.
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    config: PathBuf,
    /// Also measure the control round trip through two `preshape-gateway`s (Zenoh): on loopback,
    /// and between two network namespaces joined by a veth pair (needs root; on loopback
    /// otherwise, saying so). Needs the gateway built (`cargo build --release -p preshape-gateway`).
    #[arg(long)]
    gateways: bool,
    /// The results.json of an earlier run: says for each ratio taken per round whether the two
    /// runs agree (medians no farther apart than the mean of their interquartile ranges).
    #[arg(long)]
    compare: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
struct ServeArgs {
    #[arg(long, value_enum)]
    kind: Kind,
    #[arg(long, value_enum)]
    wake: WakeArg,
    #[arg(long)]
    core: Option<usize>,
    #[arg(long)]
    fifo: Option<i32>,
    #[arg(long)]
    domain: String,
    /// Socket path or `host:port` for the socket baselines.
    #[arg(long, default_value = "")]
    addr: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WakeArg {
    Spin,
    Event,
}

impl From<WakeArg> for WakeMode {
    fn from(w: WakeArg) -> Self {
        match w {
            WakeArg::Spin => WakeMode::Spin,
            WakeArg::Event => WakeMode::Event,
        }
    }
}

fn wake_name(w: WakeMode) -> &'static str {
    match w {
        WakeMode::Spin => "spin",
        WakeMode::Event => "event",
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.role {
        Some(Role::Serve(a)) => serve(&a),
        None => run(cli.run),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("preshape-latency: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn schedule(core: Option<usize>, fifo: Option<i32>) -> Result<()> {
    if let Some(c) = core {
        pin_to_core(c).with_context(|| format!("pinning to core {c}"))?;
    }
    if let Some(p) = fifo {
        set_fifo(p).with_context(|| format!("SCHED_FIFO priority {p}"))?;
    }
    Ok(())
}

/// The echo end: answers pings until none came for 3 s (or the socket closed).
fn serve(a: &ServeArgs) -> Result<()> {
    schedule(a.core, a.fifo)?;
    let wake = WakeMode::from(a.wake);
    let endpoint;
    let mut echo: Box<dyn Echo> = match a.kind {
        Kind::Project => {
            endpoint = Endpoint::new(&a.domain, "latency-echo")?;
            Box::new(pingpong::ProjectEcho::new(&endpoint, wake)?)
        }
        Kind::Iceoryx2 => Box::new(pingpong::RawEcho::new(&a.domain, wake)?),
        Kind::Uds | Kind::Tcp => pingpong::connect(a.kind, &a.addr, wake)?,
    };
    let mut idle_since = monotonic_ns();
    loop {
        match echo.echo_one(Duration::from_millis(100)) {
            Ok(true) => idle_since = monotonic_ns(),
            Ok(false) if monotonic_ns() - idle_since > 3_000_000_000 => return Ok(()),
            Ok(false) => {}
            // The measuring side closed its socket: done.
            Err(_) if matches!(a.kind, Kind::Uds | Kind::Tcp) => return Ok(()),
            Err(e) => return Err(e),
        }
    }
}

/// A child process stopped (SIGTERM, then SIGKILL) when dropped.
struct Peer {
    child: Child,
    name: String,
}

impl Peer {
    fn spawn(program: &Path, args: &[String], name: &str) -> Result<Self> {
        let child = std::process::Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        Ok(Self { child, name: name.to_owned() })
    }

    fn check_alive(&mut self) -> Result<()> {
        if let Some(status) = self.child.try_wait()? {
            bail!("{} exited early ({status})", self.name);
        }
        Ok(())
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: sending a signal to our own child process.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
        let until = monotonic_ns() + 2_000_000_000;
        while monotonic_ns() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Plan {
    cores: [usize; 2],
    iterations: u64,
    rounds: u64,
    control_iterations: u64,
    /// Cycles of the task-mode round trip at most (it ends with the task).
    task_cycles: u64,
    warmup: u64,
    rate_seconds: f64,
}

fn run(mut a: RunArgs) -> Result<()> {
    if a.cores.len() != 2 {
        bail!("--cores takes two cores, e.g. 0,1 (got {:?})", a.cores);
    }
    if a.short {
        a.iterations = a.iterations.min(3_000);
        a.control_iterations = a.control_iterations.min(2_000);
        a.warmup = a.warmup.min(200);
        a.rounds = a.rounds.min(3);
        a.rate_seconds = a.rate_seconds.min(0.5);
    }
    for r in &a.rates {
        if !(r.is_finite() && *r > 0.0 && *r <= 20_000.0) {
            bail!("--rates: {r} Hz is not a rate in (0, 20000]");
        }
    }
    let plan = Plan {
        cores: [a.cores[0], a.cores[1]],
        iterations: a.iterations,
        rounds: a.rounds.max(1),
        control_iterations: a.control_iterations,
        // The whole box opening (some 40 s at 1 kHz), or in the short mode its first 2 s.
        task_cycles: if a.short { a.control_iterations } else { 120_000 },
        warmup: a.warmup,
        rate_seconds: a.rate_seconds,
    };
    let domain = a.domain.clone().unwrap_or_else(|| format!("latency-{}", std::process::id()));
    schedule(Some(plan.cores[0]), a.fifo)?;
    let exe = std::env::current_exe().context("finding this binary")?;
    let planner = exe.with_file_name("preshape-planner");
    if !planner.exists() {
        bail!("{} is missing: build it with `cargo build --release --bins`", planner.display());
    }
    let setup = preshape_config::Setup::load(&a.config)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut report = Report::new(&domain, plan.cores, a.fifo, a.short);

    for &wake in a.wake.modes() {
        // The transports in rounds, each round every transport briefly in a rotating order, so
        // that a noisy minute lands on all of them alike; pooled, and each round's own.
        let mut pooled: Vec<(Kind, Samples, u64, Vec<Summary>)> = Kind::ALL.iter().map(|&k| (k, Samples::new(), 0, Vec::new())).collect();
        let per_round = (plan.iterations / plan.rounds).max(1);
        for round in 0..plan.rounds {
            for j in 0..pooled.len() {
                let slot = &mut pooled[(round as usize + j) % Kind::ALL.len()];
                let domain = format!("{domain}-r{round}");
                let (samples, lost) = transport_samples(&exe, &domain, slot.0, wake, &plan, a.fifo, per_round)?;
                slot.1.add(&samples);
                slot.2 += lost;
                slot.3.push(samples.summary());
            }
        }
        for (kind, samples, lost, rounds) in pooled {
            let rt = RoundTrip {
                transport: kind,
                wake: wake_name(wake),
                ping_bytes: pingpong::PING_BYTES,
                pong_bytes: pingpong::PONG_BYTES,
                summary: samples.summary(),
                rounds,
                lost,
                cdf: samples.cdf(),
            };
            let p99 = Spread::of(rt.rounds.iter().map(|r| r.p99_us));
            let p99 = p99.map_or_else(String::new, |s| format!("  rounds' p99: median {:.2} (IQR {:.2} .. {:.2})", s.median, s.q1, s.q3));
            println!("{:<22} {:<5} {}  lost {}{p99}", kind.name(), wake_name(wake), rt.summary.line(), rt.lost);
            report.round_trips.push(rt);
        }
        // The control round trip alone, then with a viewer recording and serving the run (its
        // cost), then across two hosts' gateways (what the network adds).
        let recording = a.out.join(format!("viewer-{}.mcap", wake_name(wake)));
        let mut ways = vec![Way::Shared, Way::Viewer(recording.as_path()), Way::Task];
        if a.gateways {
            ways.extend([Way::Gateways(GatewayLink::Loopback), Way::Gateways(GatewayLink::Veth)]);
        }
        for way in ways {
            let n = if matches!(way, Way::Task) { plan.task_cycles } else { plan.control_iterations };
            let c = match control_round_trip(&planner, &a.config, &setup, &domain, wake, &plan, a.fifo, n, 0.0, way) {
                Ok(c) => c,
                Err(e) if matches!(way, Way::Gateways(_)) => {
                    println!("{:<22} {:<5} not measured: {e:#}", "control, 2 gateways", wake_name(wake));
                    continue;
                }
                Err(e) => return Err(e),
            };
            let name = match c.via {
                VIA_VIEWER => "control, viewer on",
                VIA_LOOPBACK => "control, 2 gw loopback",
                VIA_VETH => "control, 2 gw veth",
                VIA_TASK => "control, task mode",
                _ => "control round trip",
            };
            println!(
                "{name:<22} {:<5} {}  late {}, planner missed {}",
                wake_name(wake),
                c.round_trip.line(),
                c.late,
                c.planner_missed_states
            );
            println!("{:<22} {:<5} {}", "  planner compute", wake_name(wake), c.compute.line());
            if c.via == VIA_TASK {
                let step = match (c.task_step, c.task_ended) {
                    (7, true) => "the box opened".to_owned(),
                    (_, true) => "the task failed".to_owned(),
                    (s, false) => format!("stopped in step {s} after {} cycles", c.cycles),
                };
                println!("{:<22} {:<5} over the box opening: {step}", "", wake_name(wake));
            }
            println!("{:<22} {:<5} {}", "  transport share", wake_name(wake), c.transport_share.line());
            report.control.push(c);
        }
        let _ = std::fs::remove_file(&recording);
    }
    for &hz in &a.rates {
        for &wake in a.wake.modes() {
            let l = rate::measure(hz, wake, plan.rate_seconds);
            println!(
                "loop {:>6.0} Hz {:<5} lateness {}  period error p99 {:.2} us  misses {} of {} ({:.3}%)",
                hz,
                wake_name(wake),
                l.lateness.line(),
                l.period_error.p99_us,
                l.misses,
                l.cycles,
                l.miss_fraction * 100.0
            );
            report.loops.push(l);
        }
    }
    if a.soak_seconds > 0.0 {
        let wake = a.wake.modes()[0];
        let n = (a.soak_seconds * 1000.0) as u64;
        let c = control_round_trip(&planner, &a.config, &setup, &domain, wake, &plan, a.fifo, n, a.soak_seconds, Way::Shared)?;
        let soak = SoakResult::of(&c, a.soak_seconds);
        println!(
            "soak {:.0} s at 1 kHz ({}): {} lost, {} deadline misses ({:.4}%)",
            a.soak_seconds,
            wake_name(wake),
            soak.lost,
            soak.deadline_misses,
            soak.miss_fraction * 100.0
        );
        report.soak = Some(soak);
    }
    report.finish(setup.period_ns());
    println!();
    for r in &report.ratios {
        println!("{}", r.line());
    }
    if let Some(earlier) = &a.compare {
        compare(&report, earlier)?;
    }
    let json = a.out.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", json.display()))?;
    let png = a.out.join("latency.png");
    report::plot(&report, &png)?;
    println!("\nwrote {} and {}", json.display(), png.display());
    Ok(())
}

/// Prints, for each ratio taken per round in both this run and the earlier one (its results.json),
/// whether they agree: medians no farther apart than the mean of their interquartile ranges.
fn compare(report: &Report, earlier: &Path) -> Result<()> {
    let text = std::fs::read_to_string(earlier).with_context(|| format!("reading {}", earlier.display()))?;
    let before: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{} is not JSON", earlier.display()))?;
    let ratios = before.get("ratios").and_then(|r| r.as_array()).with_context(|| format!("{}: no ratios", earlier.display()))?;
    println!("\ncompared with {}:", earlier.display());
    let (mut agree, mut differ) = (0, 0);
    for r in &report.ratios {
        let Some(now) = r.over_rounds else { continue };
        let then = ratios
            .iter()
            .find(|x| x["name"] == r.name.as_str() && x["wake"] == r.wake)
            .and_then(|x| serde_json::from_value::<Spread>(x["over_rounds"].clone()).ok());
        let Some(then) = then else {
            println!("  {:<56} {:<5} not in the earlier run", r.name, r.wake);
            continue;
        };
        let ok = now.agrees_with(&then);
        if ok {
            agree += 1;
        } else {
            differ += 1;
        }
        println!(
            "  {:<56} {:<5} now {:.3} ({:.3} .. {:.3})  then {:.3} ({:.3} .. {:.3})  {}",
            r.name,
            r.wake,
            now.median,
            now.q1,
            now.q3,
            then.median,
            then.q1,
            then.q3,
            if ok { "agree" } else { "DIFFER" }
        );
    }
    println!("  {agree} ratios agree within their spreads, {differ} differ");
    Ok(())
}

/// Warm-up, then `n` round trips; the samples and how many pings got no pong within 100 ms.
fn measure(client: &mut dyn Client, warmup: u64, n: u64) -> Result<(Samples, u64)> {
    let mut samples = Samples::new();
    let mut lost = 0;
    for i in 0..warmup + n {
        match client.round_trip(i, 100_000_000)? {
            Some(ns) if i >= warmup => samples.record(ns),
            Some(_) => {}
            None if i >= warmup => lost += 1,
            None => {}
        }
    }
    Ok((samples, lost))
}

/// Sends pings until the echo answers one (it may still be starting), at most 10 s.
fn handshake(client: &mut dyn Client, peer: &mut Peer) -> Result<()> {
    let until = monotonic_ns() + 10_000_000_000;
    let mut i = u64::MAX / 2;
    while monotonic_ns() < until {
        peer.check_alive()?;
        if client.round_trip(i, 10_000_000)?.is_some() {
            return Ok(());
        }
        i += 1;
    }
    bail!("{} did not answer within 10 s", peer.name)
}

fn serve_args(kind: Kind, wake: WakeMode, domain: &str, core: usize, fifo: Option<i32>, addr: &str) -> Vec<String> {
    let mut v = vec![
        "serve".to_owned(),
        "--kind".to_owned(),
        kind.key().to_owned(),
        "--wake".to_owned(),
        wake_name(wake).to_owned(),
        "--core".to_owned(),
        core.to_string(),
        "--domain".to_owned(),
        domain.to_owned(),
        "--addr".to_owned(),
        addr.to_owned(),
    ];
    if let Some(p) = fifo {
        v.extend(["--fifo".to_owned(), p.to_string()]);
    }
    v
}

#[allow(clippy::too_many_arguments)]
fn transport_samples(
    exe: &Path,
    domain: &str,
    kind: Kind,
    wake: WakeMode,
    plan: &Plan,
    fifo: Option<i32>,
    iterations: u64,
) -> Result<(Samples, u64)> {
    // Each measurement in its own sub-domain: nothing left from the previous one interferes.
    let domain = format!("{domain}-{}-{}", kind.key(), wake_name(wake));
    let name = format!("{} echo ({})", kind.name(), wake_name(wake));
    let (samples, lost) = match kind {
        Kind::Project | Kind::Iceoryx2 => {
            let mut peer = Peer::spawn(exe, &serve_args(kind, wake, &domain, plan.cores[1], fifo, ""), &name)?;
            let endpoint;
            let mut client: Box<dyn Client> = if kind == Kind::Project {
                endpoint = Endpoint::new(&domain, "latency-client")?;
                Box::new(pingpong::ProjectClient::new(&endpoint, wake)?)
            } else {
                Box::new(pingpong::RawClient::new(&domain, wake)?)
            };
            handshake(client.as_mut(), &mut peer)?;
            measure(client.as_mut(), plan.warmup, iterations)?
        }
        Kind::Uds => {
            let dir = std::env::temp_dir().join(format!("preshape-latency-{}", std::process::id()));
            std::fs::create_dir_all(&dir)?;
            let path = dir.join(format!("{}.sock", wake_name(wake)));
            let _ = std::fs::remove_file(&path);
            let listener = std::os::unix::net::UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
            let addr = path.to_string_lossy().into_owned();
            let mut peer = Peer::spawn(exe, &serve_args(kind, wake, &domain, plan.cores[1], fifo, &addr), &name)?;
            let (stream, _) = listener.accept()?;
            let mut client = pingpong::Stream::unix(stream, wake)?;
            handshake(&mut client, &mut peer)?;
            let r = measure(&mut client, plan.warmup, iterations)?;
            drop(client);
            let _ = std::fs::remove_dir_all(&dir);
            r
        }
        Kind::Tcp => {
            let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
            let addr = listener.local_addr()?.to_string();
            let mut peer = Peer::spawn(exe, &serve_args(kind, wake, &domain, plan.cores[1], fifo, &addr), &name)?;
            let (stream, _) = listener.accept()?;
            let mut client = pingpong::Stream::tcp(stream, wake)?;
            handshake(&mut client, &mut peer)?;
            measure(&mut client, plan.warmup, iterations)?
        }
    };
    Ok((samples, lost))
}

/// How the two ends of the control round trip are joined.
#[derive(Debug, Clone, Copy)]
enum Way<'a> {
    /// One domain, shared memory.
    Shared,
    /// One domain, with a `preshape-view` recording to this file and serving Foxglove.
    Viewer(&'a Path),
    /// Two domains, each with its gateway, the gateways joined by Zenoh.
    Gateways(GatewayLink),
    /// One domain, shared memory, the planner in task mode driving the embedded simulator
    /// through the box opening (every step's ticks, the heaviest among them).
    Task,
}

/// Where the two gateways' Zenoh link runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GatewayLink {
    Loopback,
    /// Two network namespaces joined by a veth pair.
    Veth,
}

use crate::report::{VIA_LOOPBACK, VIA_SHARED, VIA_TASK, VIA_VETH, VIA_VIEWER};

/// The two gateways of a control round trip across hosts: the bridge side in `domain` (where this
/// process plays the bridge), the planner side in the planner's domain; in two namespaces for
/// [`GatewayLink::Veth`]. Stopped (then the namespaces removed) when dropped.
struct Gateways {
    _peers: [Peer; 2],
    _pair: Option<preshape_runtime::netns::NetPair>,
    via: &'static str,
}

impl Gateways {
    fn start(planner: &Path, config: &Path, domains: [&str; 2], link: GatewayLink) -> Result<Self> {
        let program = planner.with_file_name("preshape-gateway");
        if !program.exists() {
            bail!("{} is missing: build it with `cargo build --release -p preshape-gateway`", program.display());
        }
        let (pair, via) = match link {
            GatewayLink::Loopback => (None, VIA_LOOPBACK),
            GatewayLink::Veth => match preshape_runtime::netns::NetPair::create() {
                Ok(p) => (Some(p), VIA_VETH),
                Err(why) => {
                    println!("  (network namespaces cannot be made here: {why}; the veth row runs on loopback)");
                    (None, VIA_LOOPBACK)
                }
            },
        };
        let at = match &pair {
            Some(p) => format!("tcp/{}:7447", p.addrs[1]),
            None => format!("tcp/127.0.0.1:{}", std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port()),
        };
        let key = format!("{}-key", domains[0]);
        let spawn = |i: usize, role: &str, extra: [&str; 2]| -> Result<Peer> {
            let mut args: Vec<String> = Vec::new();
            if let Some(p) = &pair {
                args.extend(p.exec_prefix(i));
                args.push(program.to_string_lossy().into_owned());
            }
            for a in [
                "--config",
                &config.to_string_lossy(),
                "--domain",
                domains[i],
                "--role",
                role,
                "--key",
                &key,
                "--no-multicast",
                extra[0],
                extra[1],
            ] {
                args.push(a.to_owned());
            }
            let exe = if pair.is_some() { Path::new("ip") } else { program.as_path() };
            Peer::spawn(exe, &args, &format!("preshape-gateway ({role})"))
        };
        let planner_side = spawn(1, "planner", ["--listen", &at])?;
        let bridge_side = spawn(0, "bridge", ["--connect", &at])?;
        Ok(Self { _peers: [bridge_side, planner_side], _pair: pair, via })
    }
}

/// The control round trip through a `preshape-planner` process, paced at the configured rate;
/// with `soak_s > 0` also counts the cycles whose command did not come back within the period;
/// with [`Way::Viewer`], a `preshape-view` reads the wire meanwhile, recording to that file and
/// serving Foxglove on a free loopback port (unpinned: it shares the cores as a user's would); with
/// [`Way::Gateways`], the planner runs in a domain of its own and two gateways (unpinned) carry the
/// wire between the two domains over Zenoh.
#[allow(clippy::too_many_arguments)]
fn control_round_trip(
    planner: &Path,
    config: &Path,
    setup: &preshape_config::Setup,
    domain: &str,
    wake: WakeMode,
    plan: &Plan,
    fifo: Option<i32>,
    n: u64,
    soak_s: f64,
    way: Way<'_>,
) -> Result<ControlResult> {
    let viewer = match way {
        Way::Viewer(f) => Some(f),
        _ => None,
    };
    let tag = match way {
        _ if soak_s > 0.0 => "-soak",
        Way::Viewer(_) => "-viewer",
        Way::Gateways(GatewayLink::Loopback) => "-gw-lo",
        Way::Gateways(GatewayLink::Veth) => "-gw-veth",
        Way::Task => "-task",
        Way::Shared => "",
    };
    let domain = format!("{domain}-control-{}{tag}", wake_name(wake));
    let planner_domain = if matches!(way, Way::Gateways(_)) { format!("{domain}-planner") } else { domain.clone() };
    let mut args = vec![
        "--config".to_owned(),
        config.to_string_lossy().into_owned(),
        "--domain".to_owned(),
        planner_domain.clone(),
        "--wake".to_owned(),
        wake_name(wake).to_owned(),
        "--core".to_owned(),
        plan.cores[1].to_string(),
    ];
    if let Some(p) = fifo {
        args.extend(["--fifo".to_owned(), p.to_string()]);
    }
    let task = matches!(way, Way::Task);
    if task {
        args.extend(["--mode".to_owned(), "task".to_owned()]);
    }
    let mut peer = Peer::spawn(planner, &args, &format!("preshape-planner ({})", wake_name(wake)))?;
    let gateways = match way {
        Way::Gateways(link) => Some(Gateways::start(planner, config, [&domain, &planner_domain], link)?),
        _ => None,
    };
    let via = match (&gateways, way) {
        (Some(g), _) => g.via,
        (None, Way::Viewer(_)) => VIA_VIEWER,
        (None, Way::Task) => VIA_TASK,
        _ => VIA_SHARED,
    };
    let mut view = match viewer {
        Some(file) => {
            let program = planner.with_file_name("preshape-view");
            if !program.exists() {
                bail!("{} is missing: build it with `cargo build --release --bins`", program.display());
            }
            let view_args = [
                "--config".to_owned(),
                config.to_string_lossy().into_owned(),
                "--domain".to_owned(),
                domain.clone(),
                "--record".to_owned(),
                file.to_string_lossy().into_owned(),
                "--serve".to_owned(),
                "127.0.0.1:0".to_owned(),
            ];
            Some(Peer::spawn(&program, &view_args, "preshape-view")?)
        }
        None => None,
    };
    let endpoint = Endpoint::new(&domain, "latency-bridge")?;
    let mut bridge =
        if task { control::FakeBridge::stepping(&endpoint, setup, wake)? } else { control::FakeBridge::new(&endpoint, setup, wake)? };
    let period = setup.period_ns();
    // Until the planner answers (it may still be starting).
    let until = monotonic_ns() + 10_000_000_000;
    loop {
        peer.check_alive()?;
        if bridge.round_trip(period)?.is_some() {
            break;
        }
        if monotonic_ns() > until {
            bail!("the planner did not answer a state within 10 s");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if let Some(v) = &mut view {
        // Until the view has its subscribers and its sinks (it reads what the ring holds).
        let until = monotonic_ns() + 2_000_000_000;
        while monotonic_ns() < until && viewer.is_some_and(|f| !f.exists()) {
            v.check_alive()?;
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let clock = Monotonic;
    let mut rate = Rate::new(period, clock.now_ns());
    let (mut rt, mut compute, mut share) = (Samples::new(), Samples::new(), Samples::new());
    let (mut late, mut no_status) = (0u64, 0u64);
    let mut missed_before = 0;
    for i in 0..plan.warmup + n {
        if i == plan.warmup {
            missed_before = bridge.planner_missed_states();
            rate = Rate::new(period, clock.now_ns());
        }
        rate.wait(&clock, wake);
        // A command that is not back within the period missed its deadline.
        let Some(s) = bridge.round_trip(period)? else {
            if i >= plan.warmup {
                late += 1;
            }
            continue;
        };
        if i < plan.warmup {
            continue;
        }
        rt.record(s.round_trip_ns);
        match s.compute_ns {
            Some(c) => {
                compute.record(c);
                share.record(s.round_trip_ns.saturating_sub(c));
            }
            None => no_status += 1,
        }
        if task && bridge.task_step().1 {
            break;
        }
    }
    let (task_step, task_ended) = if task { bridge.task_step() } else { (0, false) };
    peer.check_alive()?;
    if let Some(v) = &mut view {
        v.check_alive()?;
    }
    Ok(ControlResult {
        wake: wake_name(wake),
        via,
        period_us: period as f64 / 1e3,
        round_trip: rt.summary(),
        compute: compute.summary(),
        transport_share: share.summary(),
        late,
        planner_missed_states: bridge.planner_missed_states().saturating_sub(missed_before),
        without_status: no_status,
        pacing_overruns: rate.overruns(),
        cycles: rate.cycles(),
        task_step,
        task_ended,
        cdf: rt.cdf(),
    })
}

//! `preshape-demo`: starts the bridge (embedded simulator, `--backend mirror` or `--backend mujoco`) and the planner as two processes in a
//! private iceoryx2 domain, watches the traffic between them and prints what happens; exits 0 when
//! the planner reports the reach done with no message lost. With `--task`, the planner runs the
//! whole box opening (paper Table I); the demo prints each step with its duration and exits 0
//! when the box is open, non-zero with the reason when not. It draws what it watched into
//! `--plots` (see [`plots`]); built with the feature `mujoco`, a task's run is also drawn by
//! MuJoCo, one frame at the end of each step (`strip.png`, see `preshape_demo::frames`).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use preshape_interfaces::transport::Endpoint;
use preshape_interfaces::{Command, HandBasePoses, JointStates, ObjectPoses, PlannerStatus, services, status_flags};
use preshape_model::wire::iso_from_pose;
use preshape_planner::task::sequencer::Step;

/// Runs the box-scene demo: bridge and planner as two processes.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Configuration file.
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    config: PathBuf,
    /// Wake-up strategy of both processes: "event" or "spin".
    #[arg(long, default_value = "event")]
    wake: String,
    /// Give up after this many seconds (default 30, with --task 180).
    #[arg(long)]
    timeout_s: Option<f64>,
    /// Open the box: the planner runs the task sequencer.
    #[arg(long)]
    task: bool,
    /// Folder for the pictures of the run (PNG; created).
    #[arg(long, default_value = "target/demo")]
    plots: PathBuf,
    /// Draw no pictures.
    #[arg(long)]
    no_plots: bool,
    /// The bridge's backend, overriding `[bridge] backend`: "sim" (the embedded simulator),
    /// "mirror" (commanded joints become measured ones; no box) or "mujoco" (contact physics; a
    /// bridge built with the feature `preshape-bridge/mujoco`).
    #[arg(long, value_enum)]
    backend: Option<preshape_config::BackendKind>,
    /// Record the run to this MCAP file (`preshape-view --record`, started before the daemons
    /// and stopped after them): open it in Foxglove, or replay it with `preshape-replay`.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Control rate of both daemons (and the recorder), overriding `loop.rate_hz`, Hz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// With `--record`: only the wire's messages (the smallest file that replays).
    #[arg(long, requires = "record")]
    record_wire_only: bool,
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the demo binary")?;
    let p = exe.parent().unwrap_or(Path::new(".")).join(name);
    if !p.exists() {
        bail!("{} not found beside {}: build both daemons first (cargo build --release)", p.display(), exe.display());
    }
    Ok(p)
}

fn spawn(bin: &Path, label: &'static str, args: &[String]) -> anyhow::Result<(Child, std::thread::JoinHandle<String>)> {
    let mut child = Process::new(bin)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    let err = child.stderr.take().context("stderr of the child")?;
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            println!("  [{label}] {line}");
        }
    });
    let out = child.stdout.take().context("stdout of the child")?;
    let reader = std::thread::spawn(move || BufReader::new(out).lines().map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    Ok((child, reader))
}

/// The recorder (`preshape-view`): stopped with SIGTERM (its file finalised) however the demo
/// ends, also on an early error.
struct Recorder(Option<(Child, std::thread::JoinHandle<String>)>);

impl Recorder {
    fn stop(&mut self) -> anyhow::Result<(std::process::ExitStatus, String)> {
        let (mut child, out) = self.0.take().context("the recorder was stopped already")?;
        terminate(&child);
        let code = child.wait()?;
        Ok((code, out.join().unwrap_or_default()))
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.0.is_some() {
            let _ = self.stop();
        }
    }
}

fn terminate(child: &Child) {
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
}

/// The frame strip of a task: one MuJoCo frame at the end of each step (feature `mujoco`; without
/// it there is no renderer, and the plots are the pictures).
fn frames(dir: &Path, setup: &preshape_config::Setup, samples: &[preshape_demo::plots::Sample], timeline: &[preshape_demo::plots::Span]) {
    if timeline.is_empty() || !cfg!(feature = "mujoco") {
        return;
    }
    #[cfg(feature = "mujoco")]
    match preshape_demo::frames::write_strip(dir, setup, samples, timeline) {
        Ok(files) => println!("frames: {}", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")),
        Err(e) => println!("no frames: {e:#}"),
    }
    #[cfg(not(feature = "mujoco"))]
    let _ = (dir, setup, samples);
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("preshape-demo: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let timeout_s = args.timeout_s.unwrap_or(if args.task { 180.0 } else { 30.0 });
    let setup = preshape_config::Setup::load(&args.config)?;
    let domain = format!("preshape-demo-{}", std::process::id());
    let backend = args.backend.unwrap_or(setup.config.bridge.backend);
    let backend_text = match backend {
        preshape_config::BackendKind::Sim => "embedded simulator",
        preshape_config::BackendKind::Mirror => "mirror backend",
        preshape_config::BackendKind::Mujoco => "MuJoCo",
        preshape_config::BackendKind::Sah => "SAH hands",
    };
    println!("preshape demo: bridge ({backend_text}) and planner at {} Hz in iceoryx2 domain {domain}", setup.config.r#loop.rate_hz);
    // The recorder first, so that it sees the daemons' first messages.
    let viewer = match &args.record {
        Some(file) => {
            let mut view_args = vec![
                "--config".into(),
                args.config.display().to_string(),
                "--domain".into(),
                domain.clone(),
                "--record".into(),
                file.display().to_string(),
                "--meta".into(),
                format!("planner_mode={}", if args.task { "task" } else { "reach" }),
            ];
            if let Some(r) = args.rate_hz {
                view_args.extend(["--rate-hz".into(), r.to_string()]);
            }
            if args.record_wire_only {
                view_args.extend(["--topics".into(), "wire".into()]);
            }
            let (child, out) = spawn(&sibling("preshape-view")?, "view", &view_args)?;
            // Its subscribers are open once it says it runs; a moment is enough.
            std::thread::sleep(Duration::from_millis(300));
            Some(Recorder(Some((child, out))))
        }
        None => None,
    };
    let common =
        vec!["--config".into(), args.config.display().to_string(), "--domain".into(), domain.clone(), "--wake".into(), args.wake.clone()];
    let mut common = common;
    if let Some(r) = args.rate_hz {
        common.extend(["--rate-hz".into(), r.to_string()]);
    }
    let mut bridge_args = common.clone();
    bridge_args.extend(["--backend".into(), backend.name().into()]);
    let (mut bridge, bridge_out) = spawn(&sibling("preshape-bridge")?, "bridge", &bridge_args)?;
    let mut planner_args = common.clone();
    planner_args.extend(["--exit-when-reached".into(), "--timeout-s".into(), format!("{timeout_s}")]);
    if args.task {
        planner_args.extend(["--mode".into(), "task".into()]);
    }
    let (mut planner, planner_out) = spawn(&sibling("preshape-planner")?, "planner", &planner_args)?;

    let watch = Endpoint::new(&domain, "preshape-demo")?;
    let mut states = watch.subscriber::<JointStates>(services::JOINT_STATES, services::stale_after(1_000_000))?;
    let mut objects = watch.subscriber::<ObjectPoses>(services::OBJECT_POSES, services::stale_after(1_000_000))?;
    let mut commands = watch.subscriber::<Command>(services::COMMAND, services::stale_after(1_000_000))?;
    let mut status = watch.subscriber::<PlannerStatus>(services::PLANNER_STATUS, services::stale_after(1_000_000))?;
    let mut bases = watch.subscriber::<HandBasePoses>(services::HAND_BASE_POSES, services::stale_after(1_000_000))?;
    let (mut js, mut ob, mut cmd, mut st) = (JointStates::default(), ObjectPoses::default(), Command::default(), PlannerStatus::default());
    let mut bp = HandBasePoses::default();
    let mut samples: Vec<preshape_demo::plots::Sample> = Vec::with_capacity(64 * 1024);
    let start = Instant::now();
    let (mut last_t, mut last_states, mut last_cmds) = (0.0, 0u64, 0u64);
    let mut first_box = None;
    let (mut step, mut step_t) = (0u32, 0.0f64);
    let mut timeline: Vec<(u32, f64, f64)> = Vec::new();
    let planner_exit = loop {
        std::thread::sleep(Duration::from_millis(5));
        states.take_newest(&mut js)?;
        objects.take_newest(&mut ob)?;
        commands.take_newest(&mut cmd)?;
        status.take_newest(&mut st)?;
        bases.take_newest(&mut bp)?;
        if let (Some(right), Some(left), Some(box_pose)) =
            (iso_from_pose(&bp.poses[0]), iso_from_pose(&bp.poses[1]), iso_from_pose(&ob.box_pose))
            && states.received() > 0
            && status.received() > 0
        {
            samples.push(preshape_demo::plots::Sample {
                t: start.elapsed().as_secs_f64(),
                step: st.task_step,
                q: [js.hands[0].position_rad, js.hands[1].position_rad],
                contacts: [js.hands[0].contact_groups, js.hands[1].contact_groups],
                distance_m: st.min_distance_m,
                bases: [right, left],
                box_pose,
                box_size_m: ob.box_size_m,
                opening_state: ob.opening_state,
            });
        }
        if first_box.is_none() && objects.received() > 0 {
            first_box = Some(ob.box_pose.position_m);
        }
        let t = start.elapsed().as_secs_f64();
        if args.task && st.task_step != step {
            if let Some(prev) = Step::from_index(step) {
                println!("t={t:6.2} s  step {} done: {} ({:.2} s)", step, prev.name(), t - step_t);
                timeline.push((step, step_t, t));
            }
            if let Some(next) = Step::from_index(st.task_step).filter(|s| *s != Step::Done) {
                println!("t={t:6.2} s  step {}: {}", st.task_step, next.name());
            }
            (step, step_t) = (st.task_step, t);
        }
        if !args.task && t - last_t >= 0.25 {
            let (ns, nc) = (states.received(), commands.received());
            let dt = t - last_t;
            println!(
                "t={t:5.2} s  states {:6} ({:6.0} Hz)  commands {:6} ({:6.0} Hz)  right: base err {:.3} m, joint err {:.3} rad  left: base err {:.3} m, joint err {:.3} rad  min dist palm/thumb/fingers right {:.3}/{:.3}/{:.3} m",
                js.header.seq,
                (ns - last_states) as f64 / dt,
                cmd.header.seq,
                (nc - last_cmds) as f64 / dt,
                st.base_error_m[0],
                st.joint_error_rad[0],
                st.base_error_m[1],
                st.joint_error_rad[1],
                st.min_distance_m[0][0],
                st.min_distance_m[0][1],
                st.min_distance_m[0][2],
            );
            (last_t, last_states, last_cmds) = (t, ns, nc);
        }
        if let Some(code) = planner.try_wait()? {
            break code;
        }
        if let Some(code) = bridge.try_wait()? {
            terminate(&planner);
            let _ = planner.wait();
            bail!("the bridge exited early ({code})");
        }
        if t > timeout_s + 5.0 {
            terminate(&planner);
            terminate(&bridge);
            bail!("no result after {t:.1} s");
        }
    };
    terminate(&bridge);
    let bridge_exit = bridge.wait()?;
    let (bo, po) = (bridge_out.join().unwrap_or_default(), planner_out.join().unwrap_or_default());
    println!("{po}\n{bo}");
    if let Some(mut recorder) = viewer {
        let (code, out) = recorder.stop()?;
        println!("{out}");
        if !code.success() {
            bail!("the recorder failed ({code})");
        }
        if let Some(f) = &args.record {
            println!("recording: {}", f.display());
        }
    }
    let moved = first_box.map_or(0.0, |p| {
        let q = ob.box_pose.position_m;
        ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt()
    });
    println!(
        "watched: {} states, {} commands, {} missed states, {} missed commands, box moved {:.4} m, planner flags {:#x}",
        states.received(),
        commands.received(),
        states.missed(),
        commands.missed(),
        moved,
        st.flags
    );
    if args.task && Step::from_index(step).is_some_and(|s| s != Step::Done) {
        // The step under way when the planner stopped ends there.
        timeline.push((step, step_t, samples.last().map_or(step_t, |s| s.t)));
    }
    if !args.no_plots {
        match preshape_demo::plots::write_all(&args.plots, &setup, &samples, &timeline) {
            Ok(files) => println!("pictures: {}", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")),
            Err(e) => println!("no pictures: {e:#}"),
        }
        frames(&args.plots, &setup, &samples, &timeline);
    }
    if !planner_exit.success() {
        if args.task {
            let failed = Step::from_index(step).map_or("before the first step", |s| s.name());
            bail!("the box was not opened: the planner stopped ({planner_exit}) in step {step} ({failed}); its log above says why");
        }
        bail!("the planner failed ({planner_exit})");
    }
    if !bridge_exit.success() {
        bail!("the bridge did not stop cleanly ({bridge_exit})");
    }
    if st.flags & status_flags::TARGET_REACHED == 0 {
        bail!("the planner exited without reporting the target reached");
    }
    if args.task {
        if ob.opening_state != preshape_interfaces::opening_state::OPEN {
            bail!("the planner reported done but the simulator's box is not open (state {})", ob.opening_state);
        }
        println!("timeline:");
        for (n, a, b) in &timeline {
            println!("  {n} {:<62} {a:6.2} s .. {b:6.2} s  ({:.2} s)", Step::from_index(*n).map_or("", |s| s.name()), b - a);
        }
        println!("demo done: the box is open; both processes stopped cleanly");
        return Ok(());
    }
    println!("demo done: both hands reached their targets; both processes stopped cleanly");
    Ok(())
}

//! Scenario benchmark of the whole box opening (paper Table I), printed, not asserted: seeded
//! random scenes (box size, position and yaw on the table, which face carries the opening area,
//! which face it stands on, an obstacle beside it or not), each run by the task sequencer against the embedded simulator, in
//! one process and faster than real time. Prints how far each scene got, the success rate per
//! step and end to end on the feasible scenes, the failure reasons, and the scenes reported
//! infeasible before anything moved (with their reasons). Run:
//! `cargo bench -p preshape-tests --bench scenarios` (`-- 50` for another number of scenes; `--
//! --backend mujoco` with `--features mujoco` runs them on MuJoCo;
//! `-- --jobs 1` runs the scenes on one thread (default: one per core); `-- --noise 4` scales
//! `[bridge.sensor_noise]` by 4 (0: perfect sensors); `-- --camera perfect` gives the scenes the camera of
//! the first releases (default: the configured, realistic one, its bias seeded per scene),
//! `--camera-error 3` scales its noise and bias by 3, `--camera-latency-ms 100` sets its latency; `-- --scene 6` runs scene 6 alone and traces it every 0.25 s of simulated time (`--every 0.02` for another interval); `-- --config
//! FILE` runs and traces the scene of a configuration file); `-- 40 --faults` (`--fault planner`: only the faults whose name has it) runs each of the first
//! 40 scenes once with each fault of [`Fault::ALL`] injected at a random time in a random step
//! (the embedded simulator), and prints per fault how many feasible scenes still opened.

use std::collections::BTreeMap;
use std::time::Instant;

use clap::Parser;

use preshape_planner::grasp::plan::Infeasibility;
use preshape_planner::task::sequencer::Step;
use preshape_tests::rig::{Fault, FaultPlan, SequenceRun, run_sequence_on, run_with_fault_in_sim};
use proptest::test_runner::{RngAlgorithm, TestRng};
use rand::RngExt;

const FACES: [&str; 4] = ["+x", "-x", "+z", "-z"];

/// The scene of `setup` run on the chosen backend.
fn run(setup: &preshape_config::Setup, backend: &str, trace_every_s: Option<f64>) -> SequenceRun {
    match backend {
        "sim" => run_sequence_on(setup, 180.0, trace_every_s, 1e-3, preshape_bridge::sim::Sim::new(setup)),
        #[cfg(feature = "mujoco")]
        "mujoco" => match preshape_bridge::mujoco::Mujoco::new(setup) {
            Ok(mj) => run_sequence_on(setup, 180.0, trace_every_s, 1e-3, mj),
            Err(e) => panic!("the MuJoCo scene: {e}"),
        },
        other => panic!(
            "--backend {other}: this benchmark knows sim{}",
            if cfg!(feature = "mujoco") { " and mujoco" } else { " (mujoco: build with --features mujoco)" }
        ),
    }
}

/// The scenario benchmark's options.
#[derive(Debug, Parser)]
#[command(about = "Scenario benchmark of the whole box opening over seeded random scenes")]
struct Args {
    /// How many seeded scenes.
    #[arg(default_value_t = 200)]
    scenes: usize,
    /// The backend the scenes run on: sim, or mujoco (built with --features mujoco).
    #[arg(long, default_value = "sim")]
    backend: String,
    /// Run and trace the scene of this configuration file instead.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Run scene K alone, traced.
    #[arg(long)]
    scene: Option<usize>,
    /// The trace's interval of simulated time, s.
    #[arg(long)]
    every: Option<f64>,
    /// Scale `[bridge.sensor_noise]` by this (0: perfect sensors).
    #[arg(long, default_value_t = 1.0)]
    noise: f64,
    /// The camera: the configured one (`realistic`, `[scene.camera.sensor]`) or `perfect`
    /// (every cycle, at once, exact, never lost).
    #[arg(long, default_value = "realistic", value_parser = ["realistic", "perfect"])]
    camera: String,
    /// The camera's error (noise and bias) scaled by this.
    #[arg(long, default_value_t = 1.0)]
    camera_error: f64,
    /// The camera's latency, ms (default: the configured one).
    #[arg(long)]
    camera_latency_ms: Option<f64>,
    /// Threads the scenes run on (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Each hand on an arm: `--arms` (or `--arms ur5`) lays `config/arms-ur5.toml`'s arms (and
    /// hand start poses) over every scene, `--arms panda` those of `config/arms-panda.toml`.
    #[arg(long, num_args = 0..=1, default_missing_value = "ur5", value_parser = ["ur5", "panda"])]
    arms: Option<String>,
    /// Run each scene once per fault instead.
    #[arg(long)]
    faults: bool,
    /// With --faults: only the faults whose name has this.
    #[arg(long)]
    fault: Option<String>,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn main() {
    let args = Args::parse();
    let backend = args.backend.as_str();
    println!("backend: {backend}");
    if let Some(file) = &args.config {
        let mut setup = preshape_config::Setup::load(file).unwrap_or_else(|e| panic!("{e}"));
        // As for the seeded scenes (below): the plans land at their budget, the run is repeatable.
        setup.config.planner.sequencer.wait_for_plans = true;
        let run = run(&setup, backend, Some(args.every.unwrap_or(0.25)));
        println!("{}: {:?}; broken invariants: {:?}; steps {:?}", file.display(), run.result, run.violations, run.steps);
        return;
    }
    let n = args.scene.map_or(args.scenes, |i| i + 1);
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let scenes = draw_scenes(n, args.scene);
    if args.faults {
        faults(&scenes, jobs, &Variation::of(&args), args.fault.as_deref());
        return;
    }
    let started = Instant::now();
    let trace = args.scene.map(|_| args.every.unwrap_or(0.25));
    let variation = Variation::of(&args);
    println!("camera: {}", variation.describe());
    println!("hands: {}", variation.arms.map_or_else(|| "floating".to_owned(), |c| format!("on arms ({c})")));
    let results = on_threads(&scenes, jobs, |(i, _, _, edits)| load_and(*i, edits, &variation, |setup| run(setup, backend, trace)));
    let mut summary = Summary::default();
    for ((i, scene, with_an_obstacle, _), r) in scenes.iter().zip(results) {
        summary.add(*i, scene, *with_an_obstacle, r, args.scene.is_some());
    }
    summary.print(n, started.elapsed().as_secs_f64(), args.noise);
}

/// The seeded scenes, drawn in order (the same seeded scenes whatever runs them); `only`: keep
/// that one alone.
fn draw_scenes(n: usize, only: Option<usize>) -> Vec<DrawnScene> {
    let mut rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]);
    let mut scenes = Vec::new();
    for i in 0..n {
        let size = [rng.random_range(0.04..0.10), rng.random_range(0.10..0.24), rng.random_range(0.06..0.14)];
        let xy = [rng.random_range(0.42..0.58), rng.random_range(-0.10..0.10)];
        let yaw: f64 = rng.random_range(-0.6..0.6);
        let face = FACES[rng.random_range(0..FACES.len())];
        let upside_down = rng.random_range(0..4) == 0;
        // Every other scene: a post or a low wall standing beside the box (a gap of 4-12 cm
        // between their footprints' circles), lower than the box is lifted for the search.
        let obstacle = (rng.random_range(0..2) == 0).then(|| {
            let (w, l, h) = (rng.random_range(0.03..0.06), rng.random_range(0.03..0.20), rng.random_range(0.08..0.20));
            let bearing: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let d = 0.5 * f64::hypot(size[0], size[1]) + 0.5 * f64::hypot(w, l) + rng.random_range(0.04..0.12);
            let yaw: f64 = rng.random_range(-1.5..1.5);
            ([w, l, h], [xy[0] + d * bearing.cos(), xy[1] + d * bearing.sin()], yaw)
        });
        if only.is_some_and(|o| o != i) {
            continue;
        }
        let size_s = format!("size_m = [{:.3}, {:.3}, {:.3}]", size[0], size[1], size[2]);
        let xy_s = format!("position_xy_m = [{:.3}, {:.3}]", xy[0], xy[1]);
        let yaw_s = format!("yaw_rad = {yaw:.3}");
        let face_s = format!("opening_face = \"{face}\"");
        let mut edits = vec![
            ("size_m = [0.06, 0.16, 0.10]".to_owned(), size_s.clone()),
            ("position_xy_m = [0.5, 0.0]".to_owned(), xy_s.clone()),
            ("yaw_rad = 0.0".to_owned(), yaw_s.clone()),
            ("opening_face = \"+x\"".to_owned(), face_s.clone()),
        ];
        if upside_down {
            edits.push(("rests_on = \"-z\"".to_owned(), "rests_on = \"+z\"".to_owned()));
        }
        if let Some((size, xy, yaw)) = obstacle {
            let text = format!(
                "[[scene.obstacles]]\nsize_m = [{:.3}, {:.3}, {:.3}]\nposition_xy_m = [{:.3}, {:.3}]\nyaw_rad = {yaw:.3}\n\n[bridge]",
                size[0], size[1], size[2], xy[0], xy[1]
            );
            edits.push(("[bridge]".to_owned(), text));
        }
        let scene = format!(
            "{size_s} {xy_s} {yaw_s} {face_s}{}{}",
            if upside_down { " upside down" } else { "" },
            obstacle.map_or_else(String::new, |(s, xy, yaw)| format!(
                ", obstacle {:.2} x {:.2} x {:.2} m at [{:.3}, {:.3}] yaw {yaw:.2}",
                s[0], s[1], s[2], xy[0], xy[1]
            ))
        );
        scenes.push((i, scene, obstacle.is_some(), edits));
    }
    scenes
}

/// `work` done on every item, on `jobs` threads (each takes the next item left), the results in
/// the items' order.
fn on_threads<T: Sync, R: Send>(items: &[T], jobs: usize, work: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<R>>> = items.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(item) = items.get(k) else { break };
                    let r = work(item);
                    *results[k].lock().expect("result slot") = Some(r);
                }
            });
        }
    });
    results.into_iter().map(|r| r.into_inner().expect("result slot").expect("every item ran")).collect()
}

/// The shipped configuration with a scene's `edits`, its sensor noise scaled by `noise`, given to
/// `run`; or why it was rejected.
/// What the scenes' sensors and robot are: the hands' noise scaled, the camera as the arguments
/// say, the hands floating or on the shipped arms.
#[derive(Debug, Clone, Copy)]
struct Variation {
    noise: f64,
    perfect: bool,
    camera_error: f64,
    camera_latency_ms: Option<f64>,
    /// Each hand on an arm: the configuration whose arms are laid over the scene.
    arms: Option<&'static str>,
}

impl Variation {
    fn of(args: &Args) -> Self {
        Self {
            noise: args.noise,
            perfect: args.camera == "perfect",
            camera_error: args.camera_error,
            camera_latency_ms: args.camera_latency_ms,
            arms: args
                .arms
                .as_deref()
                .map(|a| if a == "panda" { preshape_config::PANDA_ARMS_CONFIG } else { preshape_config::UR5_ARMS_CONFIG }),
        }
    }

    /// Scene `i`'s camera: the configured one changed as asked, its seed the scene's (each scene
    /// its own bias).
    fn camera(&self, configured: preshape_config::CameraSensor, i: usize) -> preshape_config::CameraSensor {
        if self.perfect {
            return preshape_config::CameraSensor::PERFECT;
        }
        let mut c = configured.with_error_scaled(self.camera_error);
        if let Some(ms) = self.camera_latency_ms {
            c.latency_s = ms * 1e-3;
        }
        c.seed = i as u64 + 1;
        c
    }

    fn describe(&self) -> String {
        if self.perfect {
            return "perfect (every cycle, at once, exact, never lost)".to_owned();
        }
        let c = self.camera(preshape_config::CameraSensor::default(), 0);
        format!(
            "{} Hz, {:.0} ms late, position sd {:.1} mm bias {:.1} mm, angle sd {:.2} deg bias {:.2} deg, {:.0}% of images lost, lost behind hands beyond {:.0}% hidden (error x{})",
            c.rate_hz,
            c.latency_s * 1e3,
            c.position_sd_m * 1e3,
            c.position_bias_m * 1e3,
            c.angle_sd_deg,
            c.angle_bias_deg,
            c.dropout * 100.0,
            c.max_hidden * 100.0,
            self.camera_error
        )
    }
}

fn load_and(
    i: usize,
    edits: &[(String, String)],
    variation: &Variation,
    run: impl FnOnce(&preshape_config::Setup) -> SequenceRun,
) -> Result<SequenceRun, String> {
    let edits: Vec<(&str, &str)> = edits.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    let (_dir, path) =
        if let Some(arms) = variation.arms { preshape_tests::config_with_arms(&edits, arms) } else { preshape_tests::config_with(&edits) };
    preshape_config::Setup::load(&path).map_err(|e| e.to_string()).map(|mut setup| {
        setup.config.bridge.sensor_noise = setup.config.bridge.sensor_noise.scaled(variation.noise);
        setup.config.scene.camera.sensor = variation.camera(setup.config.scene.camera.sensor, i);
        // The rig runs many times faster than real time: a plan the planning thread makes within
        // its budget on a 1 kHz robot would land here some simulated seconds late, on whichever
        // tick the shared machine lets it. Waited for, it lands at its budget, as on the robot, and
        // a scene runs the same every time.
        setup.config.planner.sequencer.wait_for_plans = true;
        run(&setup)
    })
}

/// What the scenes did, added up in the scenes' order.
#[derive(Debug, Default)]
struct Summary {
    infeasible: Vec<(usize, Vec<Infeasibility>)>,
    reached: BTreeMap<&'static str, usize>,
    opened: usize,
    /// Of the opened, the ones that started over at least once.
    after_restart: usize,
    box_error: preshape_tests::rig::BoxError,
    feasible: usize,
    failures: BTreeMap<String, usize>,
    /// Feasible scenes with an obstacle, and of those the ones opened.
    with_obstacle: (usize, usize),
    sim_s: f64,
    agreement: preshape_tests::rig::Agreement,
    worst: Option<(f64, String, f64, usize)>,
}

impl Summary {
    /// Scene `i`'s run (described as `scene`), printing what did not go to plan.
    fn add(&mut self, i: usize, scene: &str, with_an_obstacle: bool, r: Result<SequenceRun, String>, alone: bool) {
        let run = match r {
            Ok(run) => run,
            Err(e) => {
                println!("scene {i}: rejected by the configuration: {e}");
                return;
            }
        };
        if run.steps.is_empty() {
            if alone {
                println!("scene {i} ({scene}): {}", run.result.err().unwrap_or_default());
            }
            self.infeasible.push((i, run.infeasible));
            return;
        }
        let a = &run.agreement;
        self.agreement.ticks += a.ticks;
        self.agreement.agreed += a.agreed;
        for q in 0..4 {
            self.agreement.each[q] += a.each[q];
        }
        self.agreement.seen += a.seen;
        self.agreement.seen_agreed += a.seen_agreed;
        if let Some((len, what, at)) = &a.worst
            && self.worst.as_ref().is_none_or(|w| *len > w.0)
        {
            self.worst = Some((*len, what.clone(), *at, i));
        }
        self.feasible += 1;
        self.with_obstacle.0 += usize::from(with_an_obstacle);
        self.sim_s += run.steps.last().map_or(0.0, |s| s.1);
        // Each step once per scene (a scene that started over reaches some twice).
        let reached: std::collections::BTreeSet<&'static str> = run.steps.iter().map(|(step, _)| step.name()).collect();
        for step in reached {
            *self.reached.entry(step).or_default() += 1;
        }
        self.box_error.add(&run.box_error);
        match (&run.result, run.violations.is_empty()) {
            (Ok(()), true) if run.opened() => {
                self.opened += 1;
                self.after_restart += usize::from(run.restarts > 0);
                self.with_obstacle.1 += usize::from(with_an_obstacle);
            }
            (Ok(()), true) => {
                let v = run.verdict.map_or("no state".to_owned(), |v| format!("{v:?}"));
                *self.failures.entry("done, but the simulator's box is not open".to_owned()).or_default() += 1;
                println!("scene {i} ({scene}): done, but the simulator's box is not open: {v}");
            }
            (Ok(()), false) => {
                *self.failures.entry(format!("opened, but: {}", run.violations[0].split(" (first").next().unwrap_or(""))).or_default() += 1;
                println!("scene {i} ({scene}): opened, but {}", run.violations.join("; "));
            }
            (Err(e), _) => {
                // Group by the reason without its numbers.
                let key: String = e.chars().filter(|c| !c.is_ascii_digit() && *c != '.').collect();
                *self.failures.entry(key).or_default() += 1;
                println!("scene {i} ({scene}): {e}");
            }
        }
    }

    fn print(&self, n: usize, wall_s: f64, noise: f64) {
        println!("\n{n} seeded scenes, {wall_s:.0} s wall, {:.0} s simulated", self.sim_s);
        println!("reported infeasible before moving: {} of {n}", self.infeasible.len());
        // By the hand whose grasp failed first and what stopped its candidates.
        let mut kinds: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, reasons) in &self.infeasible {
            let key = match reasons.first() {
                Some(Infeasibility::Grasp { actor, failure, .. }) => format!("{} hand: {}", actor.name(), failure.kinds().join(", ")),
                Some(other) => other.to_string(),
                None => "other".to_owned(),
            };
            kinds.entry(key).or_default().push(*i);
        }
        for (k, scenes) in &kinds {
            let list: Vec<String> = scenes.iter().map(usize::to_string).collect();
            println!("  {:4}  {k} (scene {})", scenes.len(), list.join(", "));
        }
        let (opened, feasible, with) = (self.opened, self.feasible, self.with_obstacle);
        println!("feasible: {feasible}; steps reached (of the feasible scenes):");
        for s in [Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open, Step::Done] {
            let c = self.reached.get(s.name()).copied().unwrap_or(0);
            println!("  {:5.1}%  {}", 100.0 * c as f64 / feasible.max(1) as f64, s.name());
        }
        println!(
            "end to end (judged by the simulator): {opened} of {feasible} feasible scenes opened with no broken invariant: {:.1}% (target 95%); {} at the first attempt, {} after a restart",
            100.0 * opened as f64 / feasible.max(1) as f64,
            opened - self.after_restart,
            self.after_restart
        );
        println!(
            "  with an obstacle: {} of {} ({:.1}%); without: {} of {} ({:.1}%)",
            with.1,
            with.0,
            100.0 * with.1 as f64 / with.0.max(1) as f64,
            opened - with.1,
            feasible - with.0,
            100.0 * (opened - with.1) as f64 / (feasible - with.0).max(1) as f64
        );
        for (k, c) in &self.failures {
            println!("  {c:4}  {k}");
        }
        self.print_sensing(noise);
    }

    /// The planner decided from its estimate; how often that agreed with the simulator's truth.
    fn print_sensing(&self, noise: f64) {
        println!("box estimate against the simulator's box: {}", self.box_error.line());
        let agreement = &self.agreement;
        let pct = |k: u64| 100.0 * k as f64 / agreement.ticks.max(1) as f64;
        println!(
            "sensing (noise x{noise}): the estimate agreed with the truth on {:.2}% of {} ticks (target 99%): {}",
            pct(agreement.agreed),
            agreement.ticks,
            preshape_tests::rig::Agreement::QUANTITIES
                .iter()
                .zip(agreement.each)
                .map(|(q, k)| format!("{q} {:.2}%", pct(k)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!(
            "  the opening's state while the camera sees the area: agreed on {:.2}% of {} ticks (hidden, the estimate keeps the last state seen)",
            100.0 * agreement.seen_agreed as f64 / agreement.seen.max(1) as f64,
            agreement.seen
        );
        if let Some((len, what, at, i)) = &self.worst {
            println!("  longest disagreement: {len:.3} s in scene {i} from {at:.3} s, {what}");
        }
    }
}

/// A drawn scene: its number, its description, whether it has an obstacle, and its edits of the
/// shipped configuration.
type DrawnScene = (usize, String, bool, Vec<(String, String)>);

/// The fault benchmark: every scene once per fault, each struck at a time and in a step drawn
/// from the scene's own seed (the scenes are the same as without `--faults`).
fn faults(scenes: &[DrawnScene], jobs: usize, variation: &Variation, only: Option<&str>) {
    let started = Instant::now();
    let runs: Vec<(usize, FaultPlan)> = scenes
        .iter()
        .flat_map(|(i, ..)| {
            let mut rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[(*i % 251) as u8 + 1; 32]);
            Fault::ALL
                .iter()
                .map(|&fault| {
                    // (Drawn for every fault, so a scene's plan does not depend on `--fault`.)
                    let steps = [Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open];
                    let step = steps[rng.random_range(0..steps.len())];
                    let plan = FaultPlan {
                        fault,
                        step,
                        after_s: rng.random_range(0.0..2.0),
                        bearing_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                    };
                    (*i, plan)
                })
                .filter(|(_, p)| only.is_none_or(|o| p.fault.name().contains(o)))
                .collect::<Vec<_>>()
        })
        .collect();
    let results = on_threads(&runs, jobs, |(i, plan)| {
        let (_, _, _, edits) = scenes.iter().find(|s| s.0 == *i).expect("the run's scene");
        load_and(*i, edits, variation, |setup| run_with_fault_in_sim(setup, 180.0, *plan))
    });
    print_faults(scenes.len(), &runs, results, started.elapsed().as_secs_f64());
}

/// Per fault, of the feasible scenes: the runs it struck, and of those the ones opened (judged by
/// the simulator) with no broken invariant; the runs it never struck are counted apart (they
/// tell nothing of recovery).
#[derive(Debug, Default)]
struct FaultTally {
    feasible: usize,
    struck: usize,
    opened: usize,
    not_struck: usize,
    not_struck_opened: usize,
    failed: Vec<String>,
}

fn print_faults(scenes: usize, runs: &[(usize, FaultPlan)], results: Vec<Result<SequenceRun, String>>, wall_s: f64) {
    let mut per: BTreeMap<Fault, FaultTally> = BTreeMap::new();
    let mut restarts = 0u32;
    for ((i, plan), r) in runs.iter().zip(results) {
        let Ok(run) = r else { continue };
        if run.steps.is_empty() {
            continue;
        }
        restarts += run.restarts;
        let e = per.entry(plan.fault).or_default();
        e.feasible += 1;
        let Some(t) = run.fault_at_s else {
            e.not_struck += 1;
            e.not_struck_opened += usize::from(run.opened());
            continue;
        };
        e.struck += 1;
        let at = format!("struck at {t:.1} s");
        if run.opened() {
            e.opened += 1;
        } else if let Err(why) = &run.result {
            e.failed.push(format!("scene {i} ({:?} +{:.1} s, {at}): {why}", plan.step, plan.after_s));
        } else if !run.violations.is_empty() {
            e.failed.push(format!("scene {i} ({:?} +{:.1} s, {at}): opened, but {}", plan.step, plan.after_s, run.violations.join("; ")));
        } else {
            e.failed.push(format!("scene {i} ({:?} +{:.1} s, {at}): done, but the simulator's box is not open", plan.step, plan.after_s));
        }
    }
    println!("\nfault benchmark: {scenes} scenes x {} faults, {wall_s:.0} s wall, {restarts} task restarts", Fault::ALL.len());
    let (mut all_opened, mut all_struck) = (0, 0);
    for (fault, t) in &per {
        all_opened += t.opened;
        all_struck += t.struck;
        println!(
            "  {:28} struck in {} of {} feasible scenes, opened after it (judged by the simulator) with no broken invariant in {}: {:.1}% (target 90%); never struck in {} ({} of them opened)",
            fault.name(),
            t.struck,
            t.feasible,
            t.opened,
            100.0 * t.opened as f64 / t.struck.max(1) as f64,
            t.not_struck,
            t.not_struck_opened
        );
        for f in &t.failed {
            println!("      {f}");
        }
    }
    println!(
        "  all faults, of the runs they struck: {all_opened} of {all_struck}: {:.1}%",
        100.0 * all_opened as f64 / all_struck.max(1) as f64
    );
}

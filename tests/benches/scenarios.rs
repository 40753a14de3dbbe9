//! Scenario benchmark of the whole box opening (paper Table I), printed, not asserted: seeded
//! random scenes (box size, position and yaw on the table, which face carries the opening area,
//! which face it stands on, an obstacle beside it or not), each run by the task sequencer against the embedded simulator, in
//! one process and faster than real time. Prints how far each scene got, the success rate per
//! step and end to end on the feasible scenes, the failure reasons, and the scenes reported
//! infeasible before anything moved (with their reasons). Run:
//! `cargo bench -p preshape-tests --bench scenarios` (`-- 50` for another number of scenes; `--
//! --backend mujoco` with `--features mujoco` runs them on MuJoCo;
//! `-- --scene 6` runs scene 6 alone and traces it every 0.25 s of simulated time (`--every 0.02` for another interval); `-- --config
//! FILE` runs and traces the scene of a configuration file).

use std::collections::BTreeMap;
use std::time::Instant;

use preshape_planner::plan::Infeasibility;
use preshape_planner::sequencer::Step;
use preshape_tests::rig::{SequenceRun, run_sequence_on};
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

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let backend = args.iter().position(|a| a == "--backend").and_then(|i| args.get(i + 1)).map_or("sim", String::as_str);
    println!("backend: {backend}");
    if let Some(file) = args.iter().position(|a| a == "--config").and_then(|i| args.get(i + 1)) {
        let setup = preshape_config::Setup::load(file).unwrap_or_else(|e| panic!("{e}"));
        let run = run(&setup, backend, Some(0.25));
        println!("{file}: {:?}; broken invariants: {:?}; steps {:?}", run.result, run.violations, run.steps);
        return;
    }
    let only: Option<usize> = args.iter().position(|a| a == "--scene").and_then(|i| args.get(i + 1)).and_then(|a| a.parse().ok());
    let n: usize = only.map_or_else(|| args.iter().filter_map(|a| a.parse().ok()).next().unwrap_or(200), |i| i + 1);
    let mut rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]);
    let (mut infeasible, mut reached) = (Vec::new(), BTreeMap::<&'static str, usize>::new());
    let (mut opened, mut feasible) = (0usize, 0usize);
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    let order = [Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open, Step::Done];
    let started = Instant::now();
    // Feasible scenes with an obstacle, and of those the ones opened.
    let mut with_obstacle = (0usize, 0usize);
    let mut sim_s = 0.0;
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
        let size_s = format!("size_m = [{:.3}, {:.3}, {:.3}]", size[0], size[1], size[2]);
        let xy_s = format!("position_xy_m = [{:.3}, {:.3}]", xy[0], xy[1]);
        let yaw_s = format!("yaw_rad = {yaw:.3}");
        let face_s = format!("opening_face = \"{face}\"");
        let mut edits = vec![
            ("size_m = [0.06, 0.16, 0.10]", size_s.as_str()),
            ("position_xy_m = [0.5, 0.0]", xy_s.as_str()),
            ("yaw_rad = 0.0", yaw_s.as_str()),
            ("opening_face = \"+x\"", face_s.as_str()),
        ];
        if upside_down {
            edits.push(("rests_on = \"-z\"", "rests_on = \"+z\""));
        }
        let obstacle_s = obstacle.map_or_else(String::new, |(size, xy, yaw)| {
            format!(
                "[[scene.obstacles]]\nsize_m = [{:.3}, {:.3}, {:.3}]\nposition_xy_m = [{:.3}, {:.3}]\nyaw_rad = {yaw:.3}\n\n[bridge]",
                size[0], size[1], size[2], xy[0], xy[1]
            )
        });
        if obstacle.is_some() {
            edits.push(("[bridge]", obstacle_s.as_str()));
        }
        if only.is_some_and(|o| o != i) {
            continue;
        }
        let (_dir, path) = preshape_tests::config_with(&edits);
        let setup = match preshape_config::Setup::load(&path) {
            Ok(s) => s,
            Err(e) => {
                println!("scene {i}: rejected by the configuration: {e}");
                continue;
            }
        };
        let scene = format!(
            "{size_s} {xy_s} {yaw_s} {face_s}{}{}",
            if upside_down { " upside down" } else { "" },
            obstacle.map_or_else(String::new, |(s, xy, yaw)| format!(
                ", obstacle {:.2} x {:.2} x {:.2} m at [{:.3}, {:.3}] yaw {yaw:.2}",
                s[0], s[1], s[2], xy[0], xy[1]
            ))
        );
        let every = args.iter().position(|a| a == "--every").and_then(|i| args.get(i + 1)).and_then(|a| a.parse().ok());
        let run = run(&setup, backend, only.map(|_| every.unwrap_or(0.25)));
        if run.steps.is_empty() {
            if only.is_some() {
                println!("scene {i} ({scene}): {}", run.result.err().unwrap_or_default());
            }
            infeasible.push((scene, run.infeasible));
            continue;
        }
        feasible += 1;
        with_obstacle.0 += usize::from(obstacle.is_some());
        sim_s += run.steps.last().map_or(0.0, |s| s.1);
        for (step, _) in &run.steps {
            *reached.entry(step.name()).or_default() += 1;
        }
        match (&run.result, run.violations.is_empty()) {
            (Ok(()), true) => {
                opened += 1;
                with_obstacle.1 += usize::from(obstacle.is_some());
            }
            (Ok(()), false) => {
                *failures.entry(format!("opened, but: {}", run.violations[0].split(" (first").next().unwrap_or(""))).or_default() += 1;
                println!("scene {i} ({scene}): opened, but {}", run.violations.join("; "));
            }
            (Err(e), _) => {
                // Group by the reason without its numbers.
                let key: String = e.chars().filter(|c| !c.is_ascii_digit() && *c != '.').collect();
                *failures.entry(key).or_default() += 1;
                println!("scene {i} ({scene}): {e}");
            }
        }
    }
    println!("\n{n} seeded scenes, {:.0} s wall, {sim_s:.0} s simulated", started.elapsed().as_secs_f64());
    println!("reported infeasible before moving: {} of {n}", infeasible.len());
    // By the hand whose grasp failed first and what stopped its candidates.
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    for (_, reasons) in &infeasible {
        let key = match reasons.first() {
            Some(Infeasibility::Grasp { actor, failure, .. }) => format!("{} hand: {}", actor.name(), failure.kinds().join(", ")),
            Some(other) => other.to_string(),
            None => "other".to_owned(),
        };
        *kinds.entry(key).or_default() += 1;
    }
    for (k, c) in &kinds {
        println!("  {c:4}  {k}");
    }
    println!("feasible: {feasible}; steps reached (of the feasible scenes):");
    for s in order {
        let c = reached.get(s.name()).copied().unwrap_or(0);
        println!("  {:5.1}%  {}", 100.0 * c as f64 / feasible.max(1) as f64, s.name());
    }
    println!(
        "end to end: {opened} of {feasible} feasible scenes opened with no broken invariant: {:.1}% (target 95%)",
        100.0 * opened as f64 / feasible.max(1) as f64
    );
    println!(
        "  with an obstacle: {} of {} ({:.1}%); without: {} of {} ({:.1}%)",
        with_obstacle.1,
        with_obstacle.0,
        100.0 * with_obstacle.1 as f64 / with_obstacle.0.max(1) as f64,
        opened - with_obstacle.1,
        feasible - with_obstacle.0,
        100.0 * (opened - with_obstacle.1) as f64 / (feasible - with_obstacle.0).max(1) as f64
    );
    for (k, c) in &failures {
        println!("  {c:4}  {k}");
    }
}

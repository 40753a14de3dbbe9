//! Benchmark of grasp planning (paper section III), printed, not asserted: time per whole plan
//! (all tasks, both hands) and per preshape solve, with the fingertip error, for one linearization
//! (the paper) and for the iterated solve, over the paper's scene and seeded random boxes, and then
//! over the same scenes with 20 seeded obstacles around the box. Each measurement repeats in
//! rounds (`-- --rounds N`, 5 by default) and prints, besides the pooled percentiles, the median
//! round's p99 with the interquartile spread of the rounds' p99s. `-- --dump FILE` writes each
//! scene's outcome (status, chosen components, fingertip errors) as JSON lines, to compare the
//! choices of two builds. Run: `cargo bench -p preshape-planner --bench grasp_planning`.

mod common;

use std::time::Instant;

use common::{median_iqr, percentiles};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_planner::grasp::area::BoxShape;
use preshape_planner::grasp::plan::{GraspPlanner, Plan, PlanStatus, Scene, plan};
use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};

/// A small deterministic generator (the benchmark must be repeatable).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn scenes(base: &Scene, n: usize) -> Vec<Scene> {
    let mut r = Lcg(7);
    let mut out = vec![base.clone()];
    while out.len() < n {
        let size = Vector3::new(r.range(0.03, 0.12), r.range(0.08, 0.24), r.range(0.03, 0.15));
        let b = BoxShape::new(size);
        let mut s = base.clone();
        s.box_shape = b;
        s.opening_face = b.long_faces().nth((r.next() * 4.0) as usize % 4).expect("four long faces");
        s.box_pose = Isometry3::from_parts(
            Translation3::new(r.range(0.4, 0.6), r.range(-0.15, 0.15), 0.5 * size.z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, r.range(-3.0, 3.0)),
        );
        out.push(s);
    }
    out
}

/// The scenes with `n` seeded obstacles each around the box.
fn cluttered(scenes: &[Scene], n: usize) -> Vec<Scene> {
    scenes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut s = s.clone();
            s.obstacles.extend(common::clutter(&s.box_pose.translation.vector, n, 100 + i as u64));
            s
        })
        .collect()
}

/// One scene's outcome, as a JSON line: what a faster planner must reproduce.
fn outcome(i: usize, p: &Plan) -> serde_json::Value {
    let grasps: Vec<serde_json::Value> = p
        .grasps
        .iter()
        .map(|g| {
            let chosen = g.chosen.as_ref();
            serde_json::json!({
                "actor": g.actor.name(),
                "tasks": g.tasks,
                "component": chosen.map(|c| c.component.clone()),
                "residual_mm": chosen.map(|c| (c.preshape.residual_m * 1e6).round() / 1e3),
            })
        })
        .collect();
    serde_json::json!({ "scene": i, "feasible": p.status == PlanStatus::Feasible, "grasps": grasps })
}

/// Plans over `rounds` rounds of all `scenes`.
#[derive(Default)]
struct Measured {
    plan_ms: Vec<f64>,
    feasible_ms: Vec<f64>,
    infeasible_ms: Vec<f64>,
    /// Each round's p99 of all plans, of the feasible and of the infeasible ones.
    round_p99: [Vec<f64>; 3],
    solve_ms: Vec<f64>,
    err_mm: Vec<f64>,
    feasible: usize,
    /// Linearizations of the chosen preshapes, and those Clarabel solved.
    linearizations: usize,
    by_clarabel: usize,
    reasons: Vec<String>,
    outcomes: Vec<serde_json::Value>,
}

fn measure(procedure: &Procedure, scenes: &[Scene], planner: &GraspPlanner, rounds: usize) -> Measured {
    let mut m = Measured::default();
    for round in 0..rounds {
        let mut this = [Vec::new(), Vec::new(), Vec::new()];
        for (i, s) in scenes.iter().enumerate() {
            let t = Instant::now();
            let p = plan(procedure, s, planner);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let feasible = p.status == PlanStatus::Feasible;
            m.plan_ms.push(ms);
            this[0].push(ms);
            if feasible {
                m.feasible_ms.push(ms);
                this[1].push(ms);
            } else {
                m.infeasible_ms.push(ms);
                this[2].push(ms);
            }
            // Plans are deterministic: the outcome is taken from the first round.
            if round > 0 {
                continue;
            }
            m.outcomes.push(outcome(i, &p));
            m.feasible += usize::from(feasible);
            if let PlanStatus::Infeasible { reasons } = &p.status
                && m.reasons.len() < 3
                && let Some(r) = reasons.first()
            {
                let r = r.to_string();
                m.reasons.push(format!("box {:?}: {}", s.box_shape.size.as_slice(), &r[..r.len().min(400)]));
            }
            for (_, pre) in p.preshapes.iter().flatten() {
                m.solve_ms.push(pre.solve_time_s * 1e3);
                m.err_mm.push(pre.residual_m * 1e3);
                m.linearizations += pre.iterations;
                m.by_clarabel += pre.clarabel_solves;
            }
        }
        for (k, v) in this.into_iter().enumerate() {
            if !v.is_empty() {
                m.round_p99[k].push(percentiles(v).1);
            }
        }
    }
    m
}

fn report(label: &str, m: &Measured, scenes: usize) {
    let (p50, p99, max) = percentiles(m.plan_ms.clone());
    let (median, _, _) = common::spread(m.round_p99[0].clone());
    println!("\n{label}");
    println!("  whole plan (5 tasks, both hands): p50 {p50:.2} ms  p99 {p99:.2} ms  max {max:.2} ms  (pooled)");
    println!("    rounds' p99: median {} (target < 10 ms: {:.2}x margin)", median_iqr(m.round_p99[0].clone(), "ms"), 10.0 / median);
    for (what, v, k) in [("feasible plans", &m.feasible_ms, 1), ("infeasible plans (time to prove it)", &m.infeasible_ms, 2)] {
        if !v.is_empty() {
            let (a, b, _) = percentiles(v.to_vec());
            println!("    {what}: p50 {a:.2} ms  p99 {b:.2} ms; rounds' p99 median {}", median_iqr(m.round_p99[k].clone(), "ms"));
        }
    }
    if !m.solve_ms.is_empty() {
        let (s50, s99, smax) = percentiles(m.solve_ms.clone());
        let (e50, e99, emax) = percentiles(m.err_mm.clone());
        println!("  preshape solve (chosen grasps):   p50 {s50:.2} ms  p99 {s99:.2} ms  max {smax:.2} ms");
        println!("  fingertip error:                  p50 {e50:.3} mm  p99 {e99:.3} mm  max {emax:.3} mm");
        println!(
            "  linearizations of the chosen preshapes: {}, {:.1}% solved in closed form on the active rows, {} by Clarabel",
            m.linearizations,
            100.0 * (m.linearizations - m.by_clarabel) as f64 / m.linearizations.max(1) as f64,
            m.by_clarabel
        );
    }
    println!("  feasible plans: {}/{scenes}", m.feasible);
    for r in &m.reasons {
        println!("    e.g. infeasible: {r}");
    }
}

fn main() {
    let rounds = common::rounds(5);
    let args: Vec<String> = std::env::args().collect();
    let dump = args.iter().position(|a| a == "--dump").and_then(|i| args.get(i + 1)).cloned();
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let procedure = Procedure::load(DEFAULT_PROCEDURE).expect("default procedure");
    let iterated = GraspPlanner::new(&setup);
    let mut single = iterated.clone();
    single.preshape = preshape_planner::grasp::preshape::PreshapeOptions::paper();
    let scenes = scenes(&Scene::from_setup(&setup), 120);
    let clutter = cluttered(&scenes, 20);
    println!("grasp planning benchmark: {} scenes (the paper's and seeded random boxes), {rounds} rounds", scenes.len());
    let mut lines = Vec::new();
    for (label, planner, scenes) in [
        ("one linearization, undamped, accepted within 1 mm (paper)", &single, &scenes),
        ("iterated to 0.1 mm", &iterated, &scenes),
        ("iterated to 0.1 mm, 20 seeded obstacles 15-70 cm around the box", &iterated, &clutter),
    ] {
        let m = measure(&procedure, scenes, planner, rounds);
        report(label, &m, scenes.len());
        lines.extend(m.outcomes.iter().map(|o| serde_json::json!({ "planner": label, "outcome": o }).to_string()));
    }
    if let Some(path) = dump {
        match std::fs::write(&path, lines.join("\n") + "\n") {
            Ok(()) => println!("\noutcomes of {} plans written to {path}", lines.len()),
            Err(e) => eprintln!("cannot write {path}: {e}"),
        }
    }

    // The single linearization's accuracy, measured directly on every preshaping box the iterated
    // planner chose (the single-step planner accepts no preshape worse than 1 mm).
    let (mut err, mut ms, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for s in &scenes {
        let p = plan(&procedure, s, &iterated);
        for (g, c) in p.grasps.iter().zip(&p.preshapes) {
            let Some((pb, full)) = c else { continue };
            let hand = &single.hands[g.actor.index()];
            let world = s.box_pose * pb.in_object;
            let one = hand.solve(pb, &world, &s.hand_q[g.actor.index()], &single.preshape);
            err.push(one.residual_m * 1e3);
            ms.push(one.solve_time_s * 1e3);
            ratio.push(full.solve_time_s / one.solve_time_s.max(1e-9));
        }
    }
    let (e50, e99, emax) = percentiles(err);
    let (m50, m99, _) = percentiles(ms);
    let (r50, r99, _) = percentiles(ratio);
    println!("\none linearization on the iterated planner's preshaping boxes");
    println!("  solve: p50 {m50:.2} ms  p99 {m99:.2} ms; fingertip error p50 {e50:.1} mm  p99 {e99:.1} mm  max {emax:.1} mm");
    println!("  iterated / one linearization solve time: p50 {r50:.1}x  p99 {r99:.1}x");
}

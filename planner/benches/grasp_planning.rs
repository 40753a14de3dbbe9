//! Benchmark of grasp planning (paper section III), printed, not asserted:
//! time per preshape solve and per whole plan (all tasks, both hands), p50/p99/max, with the
//! fingertip error, for one linearization (the paper) and for the iterated solve, on the paper's
//! scene and on seeded random boxes. Run: `cargo bench -p preshape-planner --bench grasp_planning`.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_planner::area::BoxShape;
use preshape_planner::plan::{GraspPlanner, PlanStatus, Scene, plan};
use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};

fn percentiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), *v.last().unwrap_or(&f64::NAN))
}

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

fn main() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let procedure = Procedure::load(DEFAULT_PROCEDURE).expect("default procedure");
    let iterated = GraspPlanner::new(&setup);
    let mut single = iterated.clone();
    single.preshape = preshape_planner::preshape::PreshapeOptions::paper();
    let scenes = scenes(&Scene::from_setup(&setup), 120);
    println!("grasp planning benchmark: {} scenes (the paper's and seeded random boxes), {} rounds each", scenes.len(), 5);
    for (label, planner) in [("one linearization, undamped, accepted within 1 mm (paper)", &single), ("iterated to 0.1 mm", &iterated)] {
        let (mut plan_ms, mut solve_ms, mut err_mm) = (Vec::new(), Vec::new(), Vec::new());
        let (mut feasible_ms, mut infeasible_ms) = (Vec::new(), Vec::new());
        let (mut feasible, mut total) = (0, 0);
        let mut reasons_seen: Vec<String> = Vec::new();
        for _ in 0..5 {
            for s in &scenes {
                let t = Instant::now();
                let p = plan(&procedure, s, planner);
                let ms = t.elapsed().as_secs_f64() * 1e3;
                plan_ms.push(ms);
                if p.status == PlanStatus::Feasible {
                    feasible_ms.push(ms)
                } else {
                    infeasible_ms.push(ms)
                }
                total += 1;
                match &p.status {
                    PlanStatus::Feasible => feasible += 1,
                    PlanStatus::Infeasible { reasons } => {
                        if reasons_seen.len() < 3 && !reasons.is_empty() {
                            let r = reasons[0].to_string();
                            reasons_seen.push(format!("box {:?}: {}", s.box_shape.size.as_slice(), &r[..r.len().min(400)]));
                        }
                    }
                }
                for g in p.grasps.iter().filter_map(|g| g.chosen.as_ref()) {
                    solve_ms.push(g.preshape.solve_ms);
                    err_mm.push(g.preshape.residual_m * 1e3);
                }
            }
        }
        let (p50, p99, max) = percentiles(plan_ms.clone());
        println!("\n{label}");
        println!(
            "  whole plan (5 tasks, both hands): p50 {p50:.2} ms  p99 {p99:.2} ms  max {max:.2} ms   (target p99 < 20 ms: {:.1}x margin)",
            20.0 / p99
        );
        for (what, v) in [("feasible plans", &feasible_ms), ("infeasible plans (time to prove it)", &infeasible_ms)] {
            if !v.is_empty() {
                let (a, b, c) = percentiles(v.to_vec());
                println!("    {what}: p50 {a:.2} ms  p99 {b:.2} ms  max {c:.2} ms");
            }
        }
        if !solve_ms.is_empty() {
            let (s50, s99, smax) = percentiles(solve_ms);
            let (e50, e99, emax) = percentiles(err_mm);
            println!("  preshape solve (chosen grasps):   p50 {s50:.2} ms  p99 {s99:.2} ms  max {smax:.2} ms");
            println!("  fingertip error:                  p50 {e50:.3} mm  p99 {e99:.3} mm  max {emax:.3} mm");
        }
        println!("  feasible plans: {feasible}/{total}");
        for r in &reasons_seen {
            println!("    e.g. infeasible: {r}");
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

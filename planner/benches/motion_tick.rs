//! Benchmark of the vector-field motion tick (paper section IV), printed, not asserted: compute
//! time per tick for both hands (p50/p99/max) and distance queries per tick, over a whole approach
//! to the paper's preshape with a post in the way. Run:
//! `cargo bench -p preshape-planner --bench motion_tick`.

use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use preshape_planner::distance::Obstacle;
use preshape_planner::grasp_motion::{GraspGoal, GraspMotion};
use preshape_planner::plan::{GraspPlanner, Scene, plan};
use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::vector_field::{Contact, FieldOptions};

fn percentiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), *v.last().unwrap_or(&f64::NAN))
}

fn main() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(&setup), &GraspPlanner::new(&setup));
    let c = &setup.config;
    let obstacles = [
        Obstacle::new(&Vector3::from(c.scene.box_.size_m), &c.scene.box_pose()),
        Obstacle::new(&Vector3::from(c.scene.table.size_m), &c.scene.table.center_pose()),
        Obstacle::new(&Vector3::new(0.06, 0.06, 0.60), &Isometry3::translation(0.56, -0.17, 0.30)),
    ];
    // Both hands move: the right to its first grasp, the left to its grasp (task 3).
    let mut motions = Vec::new();
    for (g, chosen) in p.grasps.iter().zip(&p.preshapes) {
        let Some((pb, pre)) = chosen else { continue };
        let h = g.actor.index();
        if motions.iter().any(|(hh, _)| *hh == h) {
            continue;
        }
        let start = if h == 0 { c.hands.right.base_pose.to_isometry() } else { c.hands.left.base_pose.to_isometry() };
        let goal = GraspGoal::new(pre.base, pre.q, &(c.scene.box_pose() * pb.in_object), 0.15);
        motions.push((h, GraspMotion::new(&setup.hands[h], FieldOptions::default(), start, setup.hands[h].open(), goal)));
    }
    let (mut us, mut queries) = (Vec::new(), Vec::new());
    for _ in 0..8000 {
        let t = Instant::now();
        let mut q = 0;
        for (h, m) in &mut motions {
            q += m.tick(&setup.hands[*h], &obstacles, 0..1, Contact::None, false, 1e-3).field.queries;
        }
        us.push(t.elapsed().as_secs_f64() * 1e6);
        queries.push(q as f64);
    }
    let (p50, p99, max) = percentiles(us);
    let (q50, q99, qmax) = percentiles(queries);
    println!("vector-field tick, {} hands, 8000 ticks of approach and preshape with a post in the way", motions.len());
    println!("  compute: p50 {p50:.1} us  p99 {p99:.1} us  max {max:.1} us  (target p99 < 100 us: {:.1}x margin)", 100.0 / p99);
    println!("  distance queries per tick: p50 {q50:.0}  p99 {q99:.0}  max {qmax:.0}");
}

//! Benchmark of the vector-field motion tick (paper section IV), printed, not asserted: compute
//! time per tick for both hands (p50/p99/max) and distance queries per tick, over a whole approach
//! to the paper's preshape with a post in the way; then the tick in clutter: 1, 10, 50, 200 and
//! 1000 seeded box obstacles standing on the table around the box. Each measurement repeats in
//! rounds (`-- --rounds N`, 5 by default) and prints, besides the pooled percentiles, the median
//! round's p99 with the interquartile spread of the rounds' p99s, so a noisy minute on this shared
//! machine shows as spread instead of moving the figure. Run:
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

/// Median and quartiles of the rounds' figures.
fn spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (v.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x.fract());
        v[i] + (v[(i + 1).min(v.len() - 1)] - v[i]) * f
    };
    (at(0.5), at(0.25), at(0.75))
}

/// `n` box obstacles standing on the table around the box, seeded: 2-6 cm wide, 3-15 cm tall,
/// 15-70 cm from the box's centre, any yaw.
fn clutter(setup: &preshape_config::Setup, n: usize, seed: u64) -> Vec<Obstacle> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut uniform = |lo: f64, hi: f64| {
        // xorshift64*: a fixed sequence per seed, no dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        lo + (hi - lo) * ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64)
    };
    let at = setup.config.scene.box_pose().translation.vector;
    (0..n)
        .map(|_| {
            let (w, l, h) = (uniform(0.02, 0.06), uniform(0.02, 0.06), uniform(0.03, 0.15));
            let (r, bearing, yaw) = (uniform(0.15, 0.70), uniform(-std::f64::consts::PI, std::f64::consts::PI), uniform(-1.5, 1.5));
            let pose = Isometry3::new(Vector3::new(at.x + r * bearing.cos(), at.y + r * bearing.sin(), 0.5 * h), Vector3::z() * yaw);
            Obstacle::new(&Vector3::new(w, l, h), &pose)
        })
        .collect()
}

/// Both hands' motions of the paper's plan: the right to its first grasp, the left to its grasp
/// (task 3).
fn motions(setup: &preshape_config::Setup) -> Vec<(usize, GraspMotion)> {
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(setup), &GraspPlanner::new(setup));
    let c = &setup.config;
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
    motions
}

/// `ticks` ticks of both hands among `obstacles` (the box first): µs per tick and distance
/// queries per tick.
fn run(setup: &preshape_config::Setup, obstacles: &[Obstacle], ticks: usize) -> (Vec<f64>, Vec<f64>) {
    let mut motions = motions(setup);
    let (mut us, mut queries) = (Vec::with_capacity(ticks), Vec::with_capacity(ticks));
    for _ in 0..ticks {
        let t = Instant::now();
        let mut q = 0;
        for (h, m) in &mut motions {
            q += m.tick(&setup.hands[*h], obstacles, 0..1, Contact::None, false, 1e-3).field.queries;
        }
        us.push(t.elapsed().as_secs_f64() * 1e6);
        queries.push(q as f64);
    }
    (us, queries)
}

/// [`run`] `rounds` times afresh: µs per tick and queries per tick of all rounds pooled, and each
/// round's p99.
fn in_rounds(setup: &preshape_config::Setup, obstacles: &[Obstacle], ticks: usize, rounds: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut pooled, mut queries, mut p99s) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let (us, q) = run(setup, obstacles, ticks);
        p99s.push(percentiles(us.clone()).1);
        pooled.extend(us);
        queries.extend(q);
    }
    (pooled, queries, p99s)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rounds: usize = args.iter().position(|a| a == "--rounds").and_then(|i| args.get(i + 1)).and_then(|a| a.parse().ok()).unwrap_or(5);
    let rounds = rounds.max(1);
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let c = &setup.config;
    let scene = [
        Obstacle::new(&Vector3::from(c.scene.box_.size_m), &c.scene.box_pose()),
        Obstacle::new(&Vector3::from(c.scene.table.size_m), &c.scene.table.center_pose()),
    ];
    let post = Obstacle::new(&Vector3::new(0.06, 0.06, 0.60), &Isometry3::translation(0.56, -0.17, 0.30));

    // The paper's approach with a post in the way, in rounds.
    let with_post: Vec<Obstacle> = scene.iter().copied().chain([post]).collect();
    let (pooled, queries, p99s) = in_rounds(&setup, &with_post, 8000, rounds);
    let (p50, p99, max) = percentiles(pooled);
    let (q50, q99, qmax) = percentiles(queries);
    let (m, q1, q3) = spread(p99s);
    println!("vector-field tick, both hands, {rounds} rounds of 8000 ticks of approach and preshape with a post in the way");
    println!("  compute: p50 {p50:.1} us  p99 {p99:.1} us  max {max:.1} us  (pooled)");
    println!("  rounds' p99: median {m:.1} us (IQR {q1:.1} .. {q3:.1} us; target < 100 us: {:.1}x margin)", 100.0 / m);
    println!("  distance queries per tick: p50 {q50:.0}  p99 {q99:.0}  max {qmax:.0}");

    // Clutter: the same motions among more and more obstacles.
    println!("\nthe tick in clutter: box and table plus N seeded boxes 15-70 cm around the box, {rounds} rounds of 3000 ticks per N");
    println!("  {:>5}  {:>9}  {:>9}  {:>24}  {:>9}  {:>12}", "N", "p50 us", "p99 us", "rounds' p99 median (IQR)", "max us", "queries p50");
    for n in [1usize, 10, 50, 200, 1000] {
        let obstacles: Vec<Obstacle> = scene.iter().copied().chain(clutter(&setup, n, 7)).collect();
        let (pooled, queries, p99s) = in_rounds(&setup, &obstacles, 3000, rounds);
        let (p50, p99, max) = percentiles(pooled);
        let (m, q1, q3) = spread(p99s);
        let (q50, _, _) = percentiles(queries);
        println!("  {n:>5}  {p50:>9.1}  {p99:>9.1}  {:>24}  {max:>9.1}  {q50:>12.0}", format!("{m:.1} ({q1:.1} .. {q3:.1})"));
    }
}

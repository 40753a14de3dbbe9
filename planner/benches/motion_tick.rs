//! Benchmark of the vector-field motion tick (paper section IV), printed, not asserted: compute
//! time per tick for both hands (p50/p99/max) and distance queries per tick, over a whole approach
//! to the paper's preshape with a post in the way; then the tick in clutter: 1, 10, 50, 200 and
//! 1000 seeded box obstacles standing on the table around the box. Each measurement repeats in
//! rounds (`-- --rounds N`, 5 by default) and prints, besides the pooled percentiles, the median
//! round's p99 with the interquartile spread of the rounds' p99s, so a noisy minute on this shared
//! machine shows as spread instead of moving the figure. The clutter curve (p50, p99 and the
//! rounds' p99 median against the number of obstacles) is drawn to
//! `target/motion_tick/clutter.png`. Run: `cargo bench -p preshape-planner --bench motion_tick`.

use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use preshape_planner::grasp::plan::{GraspPlanner, Scene, plan};
use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::motion::distance::Obstacle;
use preshape_planner::motion::grasp_motion::{GraspGoal, GraspMotion};
use preshape_planner::motion::vector_field::{Contact, FieldOptions};

mod common;
// The demo's font lookup, shared as source: the planner does not depend on the demo.
#[path = "../../demo/src/font.rs"]
mod font;

use common::{percentiles, spread};

/// `n` seeded box obstacles around the box (see [`common::clutter`]).
fn clutter(setup: &preshape_config::Setup, n: usize, seed: u64) -> Vec<Obstacle> {
    let at = setup.config.scene.box_pose().translation.vector;
    common::clutter(&at, n, seed).iter().map(|(size, pose)| Obstacle::new(size, pose)).collect()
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
    let rounds = common::rounds(5);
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
    let mut curve = Vec::new();
    for n in [1usize, 10, 50, 200, 1000] {
        let obstacles: Vec<Obstacle> = scene.iter().copied().chain(clutter(&setup, n, 7)).collect();
        let (pooled, queries, p99s) = in_rounds(&setup, &obstacles, 3000, rounds);
        let (p50, p99, max) = percentiles(pooled);
        let (m, q1, q3) = spread(p99s);
        let (q50, _, _) = percentiles(queries);
        println!("  {n:>5}  {p50:>9.1}  {p99:>9.1}  {:>24}  {max:>9.1}  {q50:>12.0}", format!("{m:.1} ({q1:.1} .. {q3:.1})"));
        curve.push((n as f64, p50, p99, m));
    }
    let png = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/motion_tick/clutter.png");
    match draw(&png, &curve) {
        Ok(()) => println!("\nthe curve: {}", png.display()),
        Err(e) => eprintln!("\nno curve drawn: {e}"),
    }
}

/// The tick's p50, p99 and rounds' p99 median against the number of obstacles (both axes log),
/// with the 100 us target.
fn draw(path: &std::path::Path, curve: &[(f64, f64, f64, f64)]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    font::register()?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let top = curve.iter().map(|c| c.2.max(c.3)).fold(100.0, f64::max) * 1.5;
    let bottom = curve.iter().map(|c| c.1).fold(10.0, f64::min) * 0.7;
    let mut chart = ChartBuilder::on(&root)
        .caption("vector-field tick, both hands, in clutter", ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(60)
        .build_cartesian_2d((0.8f64..1500.0).log_scale(), (bottom..top).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("box obstacles around the box")
        .y_desc("compute per tick, us (log)")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .draw()?;
    let series = [("p50 (pooled)", BLUE, 1), ("p99 (pooled)", RED, 2), ("rounds' p99 median", BLACK, 3)];
    for (label, color, k) in series {
        let pts: Vec<(f64, f64)> = curve.iter().map(|c| (c.0, [c.1, c.2, c.3][k - 1])).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, color.filled())))?;
    }
    chart
        .draw_series(LineSeries::new([(0.8, 100.0), (1500.0, 100.0)], GREEN.stroke_width(1)))?
        .label("target p99 at 200 obstacles: 100 us")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], GREEN.stroke_width(1)));
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).position(SeriesLabelPosition::UpperLeft).draw()?;
    root.present()?;
    Ok(())
}

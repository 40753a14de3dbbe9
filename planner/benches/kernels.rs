//! criterion benchmarks of the planner's kernels: per-group distance queries of a hand, the
//! grouped reciprocal forces of one vector-field step, one preshape solve (eqs. (4)-(5), iterated),
//! one motion tick, and a whole plan. Run: `cargo bench -p preshape-planner --bench kernels`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use preshape_model::geometry::HandShapes;
use preshape_planner::grasp::plan::{GraspPlanner, Scene, plan};
use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::motion::distance::{GroupDistances, Obstacle};
use preshape_planner::motion::grasp_motion::{GraspGoal, GraspMotion};
use preshape_planner::motion::vector_field::{Contact, FieldOptions, Motion, Stage, VectorField};

fn kernels(c: &mut Criterion) {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let procedure = Procedure::load(DEFAULT_PROCEDURE).expect("procedure");
    let scene = Scene::from_setup(&setup);
    let planner = GraspPlanner::new(&setup);
    let p = plan(&procedure, &scene, &planner);
    let (pb, pre) = p.preshapes[0].clone().expect("the right hand's first grasp");
    let sc = &setup.config.scene;
    let obstacles = [
        Obstacle::new(&Vector3::from(sc.box_.size_m), &sc.box_pose()),
        Obstacle::new(&Vector3::from(sc.table.size_m), &sc.table.center_pose()),
    ];
    let (right, left) = (&setup.hands[0], &setup.hands[1]);
    // The right hand at its approach point (fingers near the box), the left at its start.
    let goal = GraspGoal::new(pre.base, pre.q, &(sc.box_pose() * pb.in_object), 0.02);
    let (mut rf, mut rs) = (right.new_frames(), HandShapes::new(right));
    right.forward(&goal.via, &pre.q, &mut rf);
    rs.update(right, &rf);
    let (mut lf, mut ls) = (left.new_frames(), HandShapes::new(left));
    left.forward(&setup.config.hands.left.base_pose.to_isometry(), &left.open(), &mut lf);
    ls.update(left, &lf);

    c.bench_function("distances: one hand to box, table and the other hand's links", |b| {
        b.iter(|| black_box(GroupDistances::measure(black_box(&rs), &obstacles, Some(&ls))))
    });

    let mut field = VectorField::new(FieldOptions::default(), rs.links.len());
    let mut out = Motion::default();
    c.bench_function("reciprocal forces: one vector-field step near the box", |b| {
        b.iter(|| {
            black_box(field.step(
                right,
                &rf,
                &rs,
                &pre.q,
                &pre.base,
                &pre.q,
                Stage::Preshape,
                Contact::None,
                &obstacles,
                0..1,
                false,
                &mut out,
            ))
        })
    });

    let world = scene.box_pose * pb.in_object;
    c.bench_function("preshape solve: eqs. (4)-(5), iterated to 0.1 mm", |b| {
        b.iter(|| black_box(planner.hands[0].solve(black_box(&pb), &world, &scene.hand_q[0], &planner.preshape)))
    });

    let start = setup.config.hands.right.base_pose.to_isometry();
    let mut motion = GraspMotion::new(right, FieldOptions::default(), start, right.open(), goal);
    c.bench_function("motion tick: one hand (forward kinematics, field, integration)", |b| {
        b.iter(|| {
            // Restart now and then, so the tick stays in the approach with obstacles in range.
            if motion.base.translation.vector.metric_distance(&goal.via.translation.vector) < 0.05 {
                motion.reset(start, right.open());
            }
            black_box(motion.tick(right, &obstacles, 0..1, Contact::None, false, 1e-3))
        })
    });

    c.bench_function("whole plan: the paper's five tasks, both hands", |b| b.iter(|| black_box(plan(&procedure, &scene, &planner))));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = kernels
}
criterion_main!(benches);

//! Zero allocations per tick in both loops after start-up, shown with a counting global allocator.
//!
//! The bridge loop (embedded simulator behind the safety wrappers) and the planner loop run in
//! this thread, alternating as the two processes would, over a real iceoryx2 domain; only
//! allocations made by this thread while counting is on are counted.

use preshape_bridge::conformance::{CountingAllocator, counted};
use preshape_bridge::sim::Sim;
use preshape_tests::rig::LoopPair;

// The conformance suite's counting allocator (`PRESHAPE_ALLOC_TRACE=1` prints where the first
// counted allocations come from); the conformance tests count with it too.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn no_allocation_per_tick_in_either_loop() {
    loops_do_not_allocate(preshape_config::PlannerMode::Reach);
}

#[test]
fn no_allocation_per_tick_in_either_loop_in_grasp_mode() {
    loops_do_not_allocate(preshape_config::PlannerMode::Grasp);
}

/// Task mode through the daemon's loop: the 3000 ticks lie in the first step (the grasp); the
/// whole task is counted by `no_allocation_in_any_tick_of_the_whole_box_opening`.
#[test]
fn no_allocation_per_tick_in_either_loop_in_task_mode() {
    loops_do_not_allocate(preshape_config::PlannerMode::Task);
}

/// Both hands on arms, in task mode: the arms' IK and clearance queries every tick, the sim
/// moving the arms' joints.
#[test]
fn no_allocation_per_tick_in_either_loop_with_arms() {
    loops_do_not_allocate_with(preshape_config::UR5_ARMS_CONFIG, preshape_config::PlannerMode::Task);
}

fn loops_do_not_allocate(mode: preshape_config::PlannerMode) {
    loops_do_not_allocate_with(preshape_config::DEFAULT_CONFIG, mode);
}

fn loops_do_not_allocate_with(config: &str, mode: preshape_config::PlannerMode) {
    let mut pair = LoopPair::connect(config, mode, "alloc", 300);
    let step = |pair: &mut LoopPair| assert!(pair.step(), "the planner saw no state");
    let ticks_before = pair.planner.stats().ticks;
    let ((), allocations) = counted(|| {
        for _ in 0..3000 {
            step(&mut pair);
        }
    });
    let (bridge, planner) = (&pair.bridge, &pair.planner);
    assert_eq!(planner.stats().ticks - ticks_before, 3000, "every bridge cycle got a planner tick");
    assert_eq!(bridge.stats().missed_commands, 0);
    assert!(bridge.stats().commands >= 3000);
    assert_eq!(allocations, 0, "allocations in 3000 ticks of both loops");
    // The hands moved: the ticks did real work (the reach is done in 3 s; the grasp motion has
    // at least left the start for its approach point, 0.5 m away).
    let err = planner.status().base_error_m[0];
    match mode {
        preshape_config::PlannerMode::Reach => assert!(err < 0.01, "right base error {err}"),
        preshape_config::PlannerMode::Grasp | preshape_config::PlannerMode::Task => {
            assert!(err < 0.3, "right base error {err}");
            assert_ne!(planner.status().motion_stage, preshape_interfaces::MotionStage::Idle as u32);
        }
    }
}

#[test]
fn no_allocation_per_tick_in_the_grasp_motion() {
    use nalgebra::Vector3;
    use preshape_planner::grasp::plan::{GraspPlanner, Scene, plan};
    use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
    use preshape_planner::motion::distance::Obstacle;
    use preshape_planner::motion::grasp_motion::{GraspGoal, GraspMotion};
    use preshape_planner::motion::vector_field::{Contact, FieldOptions};

    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let model = &setup.hands[0];
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(&setup), &GraspPlanner::new(&setup));
    let (pb, pre) = p.preshapes[0].as_ref().expect("a grasp");
    let goal = GraspGoal::new(pre.base, pre.q, &(setup.config.scene.box_pose() * pb.in_object), 0.15);
    let obstacles = [
        Obstacle::new(&Vector3::from(setup.config.scene.box_.size_m), &setup.config.scene.box_pose()),
        Obstacle::new(&Vector3::from(setup.config.scene.table.size_m), &setup.config.scene.table.center_pose()),
    ];
    let mut motion = GraspMotion::new(model, FieldOptions::default(), setup.config.hands.right.base_pose.to_isometry(), model.open(), goal);
    // Until the hand comes within the field's influence of the box or the table (the field
    // culls farther pairs before it queries them), then 3000 ticks from there.
    let mut warm = 0;
    while warm < 20_000 && motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3).field.queries == 0 {
        warm += 1;
    }
    assert!(warm < 20_000, "the hand never came near the box in 20 s");
    let (queries, allocations) = counted(|| {
        let mut q = 0;
        for _ in 0..3000 {
            q += motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3).field.queries;
        }
        q
    });
    assert!(queries > 0, "the field measured distances");
    assert_eq!(allocations, 0, "allocations in 3000 ticks of the grasp motion");
}

/// An arm's differential IK tick (forward kinematics, the Jacobian, the QP with clearance rows,
/// the shapes placed for the next distance query), 3000 ticks of tracking a moving goal.
#[test]
fn no_allocation_per_tick_in_the_arm_ik() {
    use nalgebra::{Isometry3, Point3, Vector3, Vector6};
    use preshape_model::arm::{ArmFrames, ArmModel, ArmShapes, MAX_ARM_JOINTS};
    use preshape_planner::motion::arm_ik::{Clearance, DiffIk, DiffIkSettings};

    for name in ["ur5", "panda"] {
        let file = format!("{}/../config/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
        let arm = ArmModel::from_urdf_file(file, &format!("{name}_base"), &format!("{name}_flange")).expect("shipped arm");
        let ik = DiffIk::new(DiffIkSettings::default());
        let home: &[f64] = if arm.dof() == 6 { &[0.3, -1.2, 1.4, -1.77, -1.57, 0.2] } else { &[0.0, -0.4, 0.0, -2.2, 0.0, 1.8, 0.8] };
        let (mut q, mut v) = ([0.0; MAX_ARM_JOINTS], [0.0; MAX_ARM_JOINTS]);
        q[..home.len()].copy_from_slice(home);
        let posture = q;
        let mut frames = ArmFrames::default();
        let mut shapes = ArmShapes::new(&arm);
        arm.forward(&Isometry3::identity(), &q, &mut frames);
        let start = frames.flange.translation.vector;
        let mut rows = [Clearance { frame: 2, point: Point3::origin(), normal: Vector3::z(), distance_m: 0.02 }; 16];
        let (moved, allocations) = counted(|| {
            let mut slowed = 0;
            for t in 0..3000 {
                shapes.update(&arm, &frames);
                for (r, iso) in rows.iter_mut().zip(shapes.isometries.iter().cycle()) {
                    r.point = Point3::from(iso.translation.vector);
                }
                let phase = f64::from(t) * 2e-3;
                let goal = start + Vector3::new(0.1 * phase.cos() - 0.1, 0.1 * phase.sin(), 0.0);
                let dp = (goal - frames.flange.translation.vector) * 5.0;
                let twist = Vector6::new(dp.x, dp.y, dp.z, 0.0, 0.0, 0.0);
                let step = ik.step(&arm, &frames, &q, &v, &posture, &Point3::from(frames.flange.translation.vector), &twist, &rows);
                slowed += usize::from(step.alpha < 1.0);
                (q, v) = (step.position, step.velocity);
                arm.forward(&Isometry3::identity(), &q, &mut frames);
            }
            ((frames.flange.translation.vector - start).norm(), slowed)
        });
        assert!(moved.0 > 0.01, "{name}: the arm followed its goal ({} m)", moved.0);
        assert_eq!(allocations, 0, "{name}: allocations in 3000 ticks of the arm's IK");
    }
}

/// The sequencer's every tick, from the first grasp to the open box, and every step of the
/// embedded simulator it drives (in this thread, one millisecond a step): no allocation, the
/// regrasp plan included (the planning thread makes it; its allocations are on its own thread),
/// the contacts of grasping, crushing and opening included.
#[test]
fn no_allocation_in_any_tick_of_the_whole_box_opening() {
    use preshape_bridge::Backend;
    use preshape_planner::task::recovery::Task;
    use preshape_planner::task::sequencer::{Observed, Step};

    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let mut seq = Task::new(&setup).expect("the paper's task is feasible");
    let mut sim = Sim::new(&setup);
    let fixed = preshape_planner::motion::distance::FixedObstacles::of(&setup.config);
    let mut hands = preshape_planner::sensing::MeasuredHands::new(&setup.hands);
    let floating = [preshape_planner::motion::arm_motion::ArmTick::default(); 2];
    let (mut frame, mut cmd) = (preshape_bridge::StateFrame::default(), preshape_interfaces::Command::default());
    let mut t = 1_000_000u64;
    sim.read_state(t, &mut frame).expect("state");
    frame.stamp(1, t);
    let (mut allocations, mut sim_allocations, mut ticks, mut steps) = (0u64, 0u64, 0u64, vec![seq.step()]);
    while !matches!(seq.step(), Step::Done | Step::Failed) {
        assert!(ticks < 200_000, "the box is not open after {ticks} ticks, at step {:?}", seq.step());
        let (step, n) = counted(|| {
            hands.update(&frame.joints.hands, &frame.bases.poses);
            seq.tick(
                &Observed { hands: &hands, joints: &frame.joints, bases: &frame.bases, objects: &frame.objects, arms: &floating },
                &fixed,
                1e-3,
                None,
                &mut cmd,
            )
        });
        allocations += n;
        ticks += 1;
        if steps.last() != Some(&step) {
            steps.push(step);
        }
        t += 1_000_000;
        let (r, n) = counted(|| sim.write_command(&cmd).and_then(|()| sim.read_state(t, &mut frame)));
        r.expect("simulator step");
        frame.stamp(ticks + 1, t);
        sim_allocations += n;
    }
    assert_eq!(seq.step(), Step::Done, "failed: {:?}", seq.failure());
    assert_eq!(sim_allocations, 0, "allocations in {ticks} steps of the simulator");
    assert_eq!(steps, [Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open, Step::Done]);
    assert_eq!(allocations, 0, "allocations in {ticks} ticks of the sequencer");
}

/// The bridge runner's cycles (deadline wait, command, backend, state, heartbeats, peer
/// tracking) with the mirror and with the simulator, while the planner loop runs beside it in
/// this thread as its peer: no allocation per cycle once both sides see each other.
#[test]
fn no_allocation_per_cycle_in_the_bridge_runner() {
    runner_does_not_allocate("mirror", preshape_bridge::mirror::Mirror::new);
    runner_does_not_allocate("sim", Sim::new);
}

fn runner_does_not_allocate<B: preshape_bridge::Backend>(name: &str, make: fn(&preshape_config::Setup) -> B) {
    use preshape_bridge::{BridgeLoop, BridgeOptions, Runner, Safety};
    use preshape_interfaces::transport::Endpoint;
    use preshape_planner::PlannerLoop;
    use preshape_runtime::clock::Manual;
    use preshape_runtime::process::Shutdown;
    use preshape_tests::unique_domain;

    assert!(CountingAllocator::installed());
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let domain = unique_domain(&format!("alloc-runner-{name}"));
    let bridge = BridgeLoop::new(
        Endpoint::new(&domain, "alloc-bridge").expect("endpoint"),
        Safety::from_setup(make(&setup), &setup),
        BridgeOptions::from_setup(&setup),
    )
    .expect("bridge");
    let mut planner = PlannerLoop::new(Endpoint::new(&domain, "alloc-planner").expect("endpoint"), &setup).expect("planner");
    // The runner's own deadline grid on a manual clock: each cycle jumps to its deadline.
    let mut runner = Runner::new(bridge, Manual::new(1_000_000_000), &setup, Some(6000), Shutdown::manual());
    runner.start().expect("start");
    planner.start().expect("start");
    let started = std::time::Instant::now();
    let mut warm = 0;
    while warm < 300 || !(runner.bridge().stats().planner_alive && planner.stats().bridge_alive) {
        assert!(started.elapsed().as_secs() < 10, "{name}: the loops did not connect");
        assert!(runner.cycle().expect("cycle"));
        planner.poll().expect("planner tick");
        std::thread::sleep(std::time::Duration::from_micros(300));
        warm += 1;
    }
    let cycles_before = runner.bridge().stats().cycles;
    let (ran, allocations) = counted(|| {
        let mut ran = 0;
        while ran < 3000 && runner.cycle().expect("cycle") {
            planner.poll().expect("planner tick");
            ran += 1;
        }
        ran
    });
    assert_eq!(ran, 3000, "{name}: the runner ran its cycles");
    assert_eq!(runner.bridge().stats().cycles - cycles_before, 3000);
    assert!(runner.bridge().stats().commands >= 3000, "{name}: the planner's commands arrived");
    assert_eq!(allocations, 0, "{name}: allocations in 3000 cycles of the runner");
    // The cycle limit ends the run; stop holds and stops the backend.
    while runner.cycle().expect("cycle") {}
    assert_eq!(runner.bridge().stats().cycles, 6000);
    runner.stop().expect("stop");
    assert!(runner.summary(name).to_string().contains(&format!("backend={name} cycles=6000")));
}

//! Zero allocations per tick in both loops after start-up, shown with a counting global allocator.
//!
//! The bridge loop (embedded simulator behind the safety wrappers) and the planner loop run in
//! this thread, alternating as the two processes would, over a real iceoryx2 domain; only
//! allocations made by this thread while counting is on are counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use preshape_bridge::{BridgeLoop, options, simulated_backend};
use preshape_interfaces::transport::Endpoint;
use preshape_planner::PlannerLoop;
use preshape_tests::unique_domain;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the bookkeeping touches only const thread-locals.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
            trace();
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// With `PRESHAPE_ALLOC_TRACE=1`, prints where the first counted allocations come from.
fn trace() {
    if COUNT.with(Cell::get) <= 12 && TRACE.load(std::sync::atomic::Ordering::Relaxed) {
        ON.with(|o| o.set(false));
        eprintln!("allocation on the tick:\n{}", std::backtrace::Backtrace::force_capture());
        ON.with(|o| o.set(true));
    }
}

static TRACE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    let r = f();
    ON.with(|o| o.set(false));
    (r, COUNT.with(Cell::get))
}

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

fn loops_do_not_allocate(mode: preshape_config::PlannerMode) {
    TRACE.store(std::env::var_os("PRESHAPE_ALLOC_TRACE").is_some(), std::sync::atomic::Ordering::Relaxed);
    let mut setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    setup.config.planner.mode = mode;
    let domain = unique_domain("alloc");
    let mut bridge = BridgeLoop::new(Endpoint::new(&domain, "alloc-bridge").expect("endpoint"), simulated_backend(&setup), options(&setup))
        .expect("bridge");
    let mut planner = PlannerLoop::new(Endpoint::new(&domain, "alloc-planner").expect("endpoint"), &setup).expect("planner");
    let period = setup.period_ns();
    let mut now = 1_000_000_000u64;
    bridge.start(now).expect("start");
    planner.start().expect("start");
    let step = |now: &mut u64, bridge: &mut BridgeLoop<_>, planner: &mut PlannerLoop| {
        *now += period;
        bridge.tick(*now).expect("bridge tick");
        assert!(planner.poll().expect("planner tick"), "the planner saw no state");
    };
    // Start-up: the first ticks may allocate (lazy statics, subscribers finding publishers that
    // appeared after them, which they retry every 10 ms). Run at about real time until each side
    // sees the other's heartbeat.
    let started = std::time::Instant::now();
    let mut warm = 0;
    while warm < 300 || !(bridge.stats().planner_alive && planner.stats().bridge_alive) {
        assert!(started.elapsed().as_secs() < 10, "the loops did not connect");
        step(&mut now, &mut bridge, &mut planner);
        std::thread::sleep(std::time::Duration::from_micros(300));
        warm += 1;
    }
    let ticks_before = planner.stats().ticks;
    let ((), allocations) = counted(|| {
        for _ in 0..3000 {
            step(&mut now, &mut bridge, &mut planner);
        }
    });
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
    use preshape_planner::distance::Obstacle;
    use preshape_planner::grasp_motion::{GraspGoal, GraspMotion};
    use preshape_planner::plan::{GraspPlanner, Scene, plan};
    use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};
    use preshape_planner::vector_field::{Contact, FieldOptions};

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
    for _ in 0..100 {
        motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
    }
    let (queries, allocations) = counted(|| {
        let mut q = 0;
        for _ in 0..3000 {
            q += motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3).field.queries;
        }
        q
    });
    assert!(queries > 0, "the field measured distances");
    assert_eq!(allocations, 0, "allocations in 3000 ticks of the grasp motion");
}

/// The sequencer's every tick, from the first grasp to the open box, and every step of the
/// embedded simulator it drives (in this thread, one millisecond a step): no allocation, the
/// regrasp plan included (the planning thread makes it; its allocations are on its own thread),
/// the contacts of grasping, crushing and opening included.
#[test]
fn no_allocation_in_any_tick_of_the_whole_box_opening() {
    use preshape_bridge::Backend;
    use preshape_planner::sequencer::{Observed, Sequencer, SequencerOptions, Step};

    TRACE.store(std::env::var_os("PRESHAPE_ALLOC_TRACE").is_some(), std::sync::atomic::Ordering::Relaxed);
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let mut seq = Sequencer::new(&setup, SequencerOptions::default()).expect("the paper's task is feasible");
    let mut sim = preshape_bridge::sim::Sim::new(&setup);
    let fixed = preshape_planner::distance::fixed_obstacles(&setup.config);
    let (mut frame, mut cmd) = (preshape_bridge::StateFrame::default(), preshape_interfaces::Command::default());
    let mut t = 1_000_000u64;
    sim.read_state(t, &mut frame).expect("state");
    let (mut allocations, mut sim_allocations, mut ticks, mut steps) = (0u64, 0u64, 0u64, vec![seq.step()]);
    while !matches!(seq.step(), Step::Done | Step::Failed) {
        assert!(ticks < 200_000, "the box is not open after {ticks} ticks, at step {:?}", seq.step());
        let (step, n) =
            counted(|| seq.tick(&Observed { joints: &frame.joints, bases: &frame.bases, objects: &frame.objects }, &fixed, 1e-3, &mut cmd));
        allocations += n;
        ticks += 1;
        if steps.last() != Some(&step) {
            steps.push(step);
        }
        t += 1_000_000;
        let (r, n) = counted(|| sim.write_command(&cmd).and_then(|()| sim.read_state(t, &mut frame)));
        r.expect("simulator step");
        sim_allocations += n;
    }
    assert_eq!(seq.step(), Step::Done, "failed: {:?}", seq.failure());
    assert_eq!(sim_allocations, 0, "allocations in {ticks} steps of the simulator");
    assert_eq!(steps, [Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open, Step::Done]);
    assert_eq!(allocations, 0, "allocations in {ticks} ticks of the sequencer");
}

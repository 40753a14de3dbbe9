//! The planning worker: the planner's slow speed (section III, milliseconds, allocating) on its
//! own thread, so the control tick (section IV) never waits for it.
//!
//! The sequencer hands over a request (what it observed: the face the camera found, where the box
//! is) and polls for the answer on later ticks; both go through lock-free bounded queues
//! (crossbeam's `ArrayQueue`, preallocated), and the worker sleeps (`park`) until a request comes.
//! Nothing on the tick's side allocates, locks or waits. The worker holds its own copy of what a
//! plan needs (procedure, planner, the scene at start-up). It inherits the planner's core but runs
//! at nice 10 in the ordinary scheduling class, so the control tick preempts it.
//!
//! Two requests: the regrasp of task 3 (replan the procedure with the face found and place the
//! left hand's grasp on the box where it is now), and, with the right hand on an arm, the pose of
//! the crush or the opening (of the turns the tick tried for the hand, the clearest one the right
//! arm reaches and its own motion gets to from where it stands).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crossbeam_queue::ArrayQueue;
use nalgebra::{Isometry3, Vector3};

use crate::grasp::area::Face;
use crate::grasp::plan::{ArmsNow, GraspPlanner, PlanStatus, Scene, arm_rejection, plan};
use crate::grasp::priority::{Actor, Procedure};
use crate::motion::grasp_motion::GraspGoal;
use crate::task::opening::TURNS;

/// What the sequencer asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegraspRequest {
    /// The face the camera found the opening area on.
    pub face: Face,
    /// Where the box is now.
    pub box_now: Isometry3<f64>,
    /// Each arm's joint angles now (wire order), where the hand has an arm: the left arm's reach
    /// starts from its own, and keeps clear of the right arm holding the box.
    pub arms_q: [Option<[f64; preshape_model::arm::MAX_ARM_JOINTS]>; 2],
    /// The right hand holding the box as measured now, its base (world) and joint angles: the
    /// left hand's grasp keeps clear of it as it is, not only of its planned grasp.
    pub holding: Option<(Isometry3<f64>, [f64; preshape_model::NQ])>,
    /// The left hand's measured base now (world): its candidates are ordered from where it
    /// stands, not from where it started.
    pub left_base: Option<Isometry3<f64>>,
}

/// The answer: the left hand's goal on the box where it is now, or why there is none.
pub type RegraspAnswer = Result<GraspGoal, String>;

/// One pose of the right hand the tick tried for the crush or the opening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkTurn {
    /// How clear the hand keeps of what it must not touch there, m (capped: more buys nothing).
    pub clear_m: f64,
    /// The hand base at the pose, and at the approach point the motion comes from.
    pub pre: Isometry3<f64>,
    pub via: Isometry3<f64>,
}

/// Which of the right hand's poses for the crush or the opening its arm gets to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkRequest {
    /// What the pose is for, as a failure names it: "the crush", "the opening".
    pub what: &'static str,
    /// The face the opening area is on.
    pub face: Face,
    pub turns: [WorkTurn; TURNS],
    /// Where the box is now (in the left hand).
    pub box_now: Isometry3<f64>,
    /// Each arm's joint angles now (wire order): the right arm's motion starts from its own and
    /// keeps clear of the left arm holding the box.
    pub arms_q: [Option<[f64; preshape_model::arm::MAX_ARM_JOINTS]>; 2],
    /// Each hand's base now, as measured.
    pub bases: [Isometry3<f64>; 2],
    /// Whether the box may be carried closer (not once it has been as often as it may).
    pub may_carry: bool,
}

/// What the right hand's work is to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WorkChoice {
    /// Take this turn: the right arm gets to it.
    Turn(usize),
    /// The right arm reaches none of the turns where the box is: the left hand is to carry the
    /// box (and the right hand to go along) where both arms reach and the right arm reaches a
    /// turn; then the turns are tried again.
    CarryBox(Carry),
}

/// A carry of the box for the work: its centre moved by `by_m` (world frame) while the box turns
/// `turn_rad` about the vertical through its centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carry {
    pub by_m: Vector3<f64>,
    pub turn_rad: f64,
}

impl Carry {
    /// The carry as a motion of the world (left-multiplied) for a box centred at `centre`.
    pub fn motion(&self, centre: &Vector3<f64>) -> Isometry3<f64> {
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.turn_rad);
        let to = centre + self.by_m;
        Isometry3::from_parts(nalgebra::Translation3::from(to - turn * centre), turn)
    }

    /// Its length for ordering: metres, and a radian as [`CARRY_RADIUS_M`] metres.
    pub fn length(&self) -> f64 {
        self.by_m.norm() + CARRY_RADIUS_M * self.turn_rad.abs()
    }
}

/// The answer: what to do, or why the arm gets to no pose.
pub type WorkAnswer = Result<WorkChoice, String>;

/// What the sequencer asks of the worker. (Unboxed, whatever the variants' sizes: the queue's
/// slots are preallocated, and a box would allocate on the tick.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    Regrasp(RegraspRequest),
    Work(WorkRequest),
}

/// The worker's answer to a [`Request`] of the same kind (unboxed, as the request).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    Regrasp(RegraspAnswer),
    Work(WorkAnswer),
}

/// The worker thread and its two queues.
#[derive(Debug)]
pub struct PlanningWorker {
    requests: Arc<ArrayQueue<Request>>,
    answers: Arc<ArrayQueue<Answer>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PlanningWorker {
    /// Starts the thread (allocates; setup). `scene` is the scene the first plan was made for
    /// (its box pose is where the left grasp is planned, then moved to the box where it is).
    pub fn start(procedure: Procedure, scene: Scene, planner: GraspPlanner) -> std::io::Result<Self> {
        let requests = Arc::new(ArrayQueue::new(1));
        let answers = Arc::new(ArrayQueue::new(1));
        let stop = Arc::new(AtomicBool::new(false));
        let (rq, an, st) = (Arc::clone(&requests), Arc::clone(&answers), Arc::clone(&stop));
        let thread = std::thread::Builder::new().name("preshape-planning".into()).spawn(move || {
            yield_to_the_control_thread();
            while !st.load(Ordering::Acquire) {
                match rq.pop() {
                    Some(r) => {
                        let answer = match r {
                            Request::Regrasp(r) => Answer::Regrasp(regrasp(&procedure, &scene, &planner, &r)),
                            Request::Work(r) => Answer::Work(work_pose(&scene, &planner, &r)),
                        };
                        // The sequencer takes one answer per request; a stale one is replaced.
                        let _ = an.force_push(answer);
                    }
                    None => std::thread::park(),
                }
            }
        })?;
        Ok(Self { requests, answers, stop, thread: Some(thread) })
    }

    /// Asks for a plan (replacing a request not yet taken). No allocation, no lock.
    pub fn request(&self, r: Request) {
        let _ = self.answers.pop();
        let _ = self.requests.force_push(r);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// The answer, once there is one. No allocation, no lock.
    pub fn poll(&self) -> Option<Answer> {
        self.answers.pop()
    }

    /// The answer, waiting for it (at most `limit`): replay only, never on a robot's tick.
    pub fn wait(&self, limit: std::time::Duration) -> Result<Answer, String> {
        let until = std::time::Instant::now() + limit;
        loop {
            if let Some(a) = self.answers.pop() {
                return Ok(a);
            }
            if std::time::Instant::now() >= until {
                return Err(format!("the planning thread did not answer within {:.1} s", limit.as_secs_f64()));
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
    }
}

impl Drop for PlanningWorker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// Makes the calling thread (the worker) give way to the control thread it shares a core with:
/// the ordinary scheduling class even when the planner runs SCHED_FIFO (a FIFO worker would hold
/// the core for the whole plan), and nice 10, so a waking control tick preempts it.
fn yield_to_the_control_thread() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system calls on the calling thread; failures only leave the priority as is.
    unsafe {
        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param);
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
}

/// Replans with the face found and places the left hand's grasp on the box where it is now.
pub fn regrasp(procedure: &Procedure, scene: &Scene, planner: &GraspPlanner, r: &RegraspRequest) -> RegraspAnswer {
    let mut scene = scene.clone();
    scene.opening_face = r.face;
    let delta = r.box_now * scene.box_pose.inverse();
    // Planned on the box as it stood (the right hand's grasps where they are on it), each arm
    // judged on the box where it is, the right arm holding it in the left arm's way.
    scene.arms_now = ArmsNow { box_moved: delta, q: r.arms_q, judged: [false, true], holding: [r.holding, None] };
    if let Some(b) = r.left_base {
        scene.hand_bases[1] = delta.inverse() * b;
    }
    let p = plan(procedure, &scene, planner);
    let (pb, pre) =
        p.grasps.iter().zip(&p.preshapes).find_map(|(g, c)| (g.actor == Actor::Left).then_some(c.clone()).flatten()).ok_or_else(|| {
            let why = match &p.status {
                PlanStatus::Infeasible { .. } => p.status.reasons_text(),
                PlanStatus::Feasible => "no grasp for the left hand".to_owned(),
            };
            format!("with the opening area on face {} the left hand has no grasp: {why}", r.face.name())
        })?;
    Ok(GraspGoal::new(pre.base, pre.q, &(scene.box_pose * pb.in_object), planner.approach_m).with_fingers(&pre.fingers).moved(&delta))
}

/// Of the right hand's turns for the crush or the opening, the clearest (the smaller turn among
/// equals, as the tick orders them) that the right arm reaches, at the pose and at its approach
/// point, clear of the scene, of the box where it is and of the left arm holding it, and that its
/// own motion gets to from where it stands. None: where the box may be carried, the shortest
/// carry ([`carry_for_work`]) that brings a turn within the right arm's reach. Or why neither
/// is.
pub fn work_pose(scene: &Scene, planner: &GraspPlanner, r: &WorkRequest) -> WorkAnswer {
    let mut scene = scene.clone();
    scene.arms_now = ArmsNow { box_moved: r.box_now * scene.box_pose.inverse(), q: r.arms_q, judged: [true, false], ..ArmsNow::default() };
    // Clearance in tenths of a millimetre: nearer than that counts as equal.
    let mut order: Vec<usize> = (0..TURNS).collect();
    order.sort_by_key(|&k| std::cmp::Reverse((r.turns[k].clear_m * 1e4).floor() as i64));
    let mut first_why = None;
    for &k in &order {
        let t = &r.turns[k];
        match arm_rejection(planner, &scene, 0, &t.via, &t.pre) {
            None => return Ok(WorkChoice::Turn(k)),
            Some(why) => {
                first_why.get_or_insert(why);
            }
        }
    }
    let why = first_why.map_or_else(|| "the right hand has no arm".to_owned(), |w| w.to_string());
    let carried =
        if r.may_carry { carry_for_work(&scene, planner, r, &order) } else { Err("the box was carried as often as it may be".to_owned()) };
    carried.map(WorkChoice::CarryBox).map_err(|not| {
        format!(
            "none of the {TURNS} poses tried for {} of the opening area on face {} is one the right arm gets to (the clearest: {why}), \
             and carrying the box closer does not help ({not})",
            r.what,
            r.face.name()
        )
    })
}

/// How far the left hand may carry the box toward the right arm for the work (in steps of
/// [`CARRY_STEP_M`]), m, and turn it about the vertical (in steps of [`CARRY_TURN_RAD`]), rad.
pub const MAX_CARRY_M: f64 = 0.3;
pub const CARRY_STEP_M: f64 = 0.1;
pub const MAX_CARRY_TURN_RAD: f64 = std::f64::consts::FRAC_PI_2;
pub const CARRY_TURN_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// How far the left hand may lift the box for the work (in steps of [`CARRY_STEP_M`]), m.
pub const MAX_CARRY_LIFT_M: f64 = 0.2;
/// A radian of the box's turn counts as this many metres of its carry, m.
pub const CARRY_RADIUS_M: f64 = 0.15;

/// The shortest carry of the box (its centre moved toward the right arm's base, or 45 degrees
/// either side of it, up to [`MAX_CARRY_M`], and up by as much as [`MAX_CARRY_LIFT_M`]; the box
/// turned about the vertical up to [`MAX_CARRY_TURN_RAD`] either way) after which the box is 2 cm above the table and 1 cm clear
/// of the obstacles, the left arm reaches the left hand carried along, the right arm reaches the
/// right hand carried along and one of the turns (`order`: clearest first) carried along, at the
/// pose and at its approach point, clear of the scene, of the box and of the left arm there. Or
/// why none is (the last refusal).
fn carry_for_work(scene: &Scene, planner: &GraspPlanner, r: &WorkRequest, order: &[usize]) -> Result<Carry, String> {
    let (Some(right), Some(_)) = (&planner.arms[0], &planner.arms[1]) else { return Err("a hand has no arm".to_owned()) };
    let centre = r.box_now.translation.vector;
    let to_base = right.arm.base.translation.vector - centre;
    let Some(toward) = Vector3::new(to_base.x, to_base.y, 0.0).try_normalize(1e-9) else {
        return Err("the box stands over the right arm's base".to_owned());
    };
    let mut carries = Vec::new();
    let (steps, turns) = ((MAX_CARRY_M / CARRY_STEP_M).round() as i32, (MAX_CARRY_TURN_RAD / CARRY_TURN_RAD).round() as i32);
    let lifts = (MAX_CARRY_LIFT_M / CARRY_STEP_M).round() as i32;
    for (turn, lift) in (-turns..=turns).flat_map(|t| (0..=lifts).map(move |l| (t, l))) {
        let (turn_rad, up) = (f64::from(turn) * CARRY_TURN_RAD, Vector3::z() * (f64::from(lift) * CARRY_STEP_M));
        carries.push(Carry { by_m: up, turn_rad });
        for step in 1..=steps {
            for side in [0.0, std::f64::consts::FRAC_PI_4, -std::f64::consts::FRAC_PI_4] {
                let by_m = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), side) * toward * (f64::from(step) * CARRY_STEP_M);
                carries.push(Carry { by_m: by_m + up, turn_rad });
            }
        }
    }
    carries.retain(|c| c.length() > 0.0);
    carries.sort_by(|a, b| a.length().total_cmp(&b.length()));
    let mut last = "no carry tried".to_owned();
    for carry in carries {
        match carried_reach(scene, planner, r, order, &carry.motion(&centre)) {
            Ok(()) => return Ok(carry),
            Err(why) => {
                last = format!("carried {:.0} mm and turned {:.0} degrees, {why}", carry.by_m.norm() * 1e3, carry.turn_rad.to_degrees())
            }
        }
    }
    Err(last)
}

/// Whether, with the box and both hands moved by `moved`, the box is clear of the table and the
/// obstacles, both arms reach their hands, and the right arm one of the turns (see
/// [`carry_for_work`]); or what is in the way.
fn carried_reach(scene: &Scene, planner: &GraspPlanner, r: &WorkRequest, order: &[usize], moved: &Isometry3<f64>) -> Result<(), String> {
    use crate::grasp::plan::{ARM_ARM_CLEARANCE_M, ARM_CLEARANCE_M};
    use crate::grasp::reachability::Solid;
    let (Some(right), Some(left)) = (&planner.arms[0], &planner.arms[1]) else { return Err("a hand has no arm".to_owned()) };
    let (Some(q_right), Some(q_left)) = (r.arms_q[0], r.arms_q[1]) else { return Err("the arms' joints are not known".to_owned()) };
    let fixed = scene.fixed_solids();
    let table_top = scene.table.as_ref().map_or(f64::NEG_INFINITY, |(size, pose)| pose.translation.vector.z + 0.5 * size.z);
    let box_there = moved * r.box_now;
    if preshape_model::geometry::lowest_z(&box_there, &(scene.box_shape.size * 0.5)) < table_top + 0.02 {
        return Err("the box would come within 2 cm of the table".to_owned());
    }
    // The obstacles: the solids after the table (first, where there is one).
    let obstacles = &fixed[usize::from(scene.table.is_some())..];
    if let Some(o) = obstacles.iter().find(|o| o.distance_to_cuboid(&scene.box_shape.size, &box_there) < 0.01) {
        return Err(format!("the box would come within 1 cm of {}", o.what));
    }
    let left_there = left
        .reach(&(moved * r.bases[1]), &fixed, Some(&q_left[..left.arm.model.dof()]))
        .map_err(|why| format!("the left hand is out of {}'s reach: {why}", left.describe()))?
        .q;
    let mut solids = fixed;
    solids.push(Solid::cuboid("the box", &scene.box_shape.size, &box_there, ARM_CLEARANCE_M));
    let from = right
        .reach(&(moved * r.bases[0]), &solids, Some(&q_right[..right.arm.model.dof()]))
        .map_err(|why| format!("the right hand is out of {}'s reach: {why}", right.describe()))?
        .q;
    solids.extend(left.solids_at(&left_there[..left.arm.model.dof()], ARM_ARM_CLEARANCE_M));
    let from = &from[..right.arm.model.dof()];
    let reached = order.iter().any(|&k| {
        let t = &r.turns[k];
        [moved * t.via, moved * t.pre].iter().all(|pose| right.reach(pose, &solids, Some(from)).is_ok())
    });
    if reached { Ok(()) } else { Err(format!("{} reaches none of the poses", right.describe())) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::priority::DEFAULT_PROCEDURE;

    #[test]
    fn the_worker_answers_a_request_with_the_plan_the_caller_would_make() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let (procedure, scene, planner) =
            (Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), Scene::from_setup(&setup), GraspPlanner::new(&setup));
        let worker = PlanningWorker::start(procedure.clone(), scene.clone(), planner.clone()).expect("thread");
        assert!(worker.poll().is_none(), "no answer before a request");
        let r = RegraspRequest {
            face: Face::from_index(1),
            box_now: Isometry3::translation(0.0, 0.0, 0.25) * scene.box_pose,
            arms_q: [None; 2],
            holding: None,
            left_base: None,
        };
        worker.request(Request::Regrasp(r));
        let start = std::time::Instant::now();
        let answer = loop {
            if let Some(a) = worker.poll() {
                break a;
            }
            assert!(start.elapsed().as_secs() < 30, "no answer from the worker");
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        let here = regrasp(&procedure, &scene, &planner, &r);
        assert_eq!(answer, Answer::Regrasp(here.clone()), "the worker's plan is the caller's");
        let goal = here.expect("the paper's box with the opening area on -x has a left grasp");
        // Planned on the box at the start, moved with it: 25 cm up.
        let planned = regrasp(&procedure, &scene, &planner, &RegraspRequest { box_now: scene.box_pose, ..r }).expect("left grasp");
        assert!((goal.base.translation.vector - planned.base.translation.vector - nalgebra::Vector3::z() * 0.25).norm() < 1e-9);
        drop(worker);
    }

    /// The regrasp is planned on the grasp the right hand holds the box by, as measured: the
    /// plan keeps that grasp for the right hand (here its twin with the thumb on the box's other
    /// side, turned half about the preshaping box's normal), plans the left hand's clear of it,
    /// and refuses a holding hand that matches no grasp of its area, saying so.
    #[test]
    fn the_regrasp_is_planned_beside_the_grasp_the_right_hand_holds_the_box_by() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let (procedure, scene, planner) =
            (Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), Scene::from_setup(&setup), GraspPlanner::new(&setup));
        let chosen = |p: &crate::grasp::plan::Plan, actor: Actor| {
            p.grasps.iter().zip(&p.preshapes).find_map(|(g, c)| (g.actor == actor).then(|| c.clone()).flatten())
        };
        let (pb, first) = chosen(&plan(&procedure, &scene, &planner), Actor::Right).expect("a right grasp");
        let pb_world = scene.box_pose * pb.in_object;
        let (c, n) = (pb_world.translation.vector, pb_world.rotation * Vector3::z());
        let twin_turn = Isometry3::translation(c.x, c.y, c.z)
            * Isometry3::rotation(n * std::f64::consts::PI)
            * Isometry3::translation(-c.x, -c.y, -c.z);
        let lifted = Isometry3::translation(0.0, 0.0, 0.2);
        let replan = |held: Isometry3<f64>| {
            let mut s = scene.clone();
            s.arms_now =
                ArmsNow { box_moved: lifted, judged: [false, true], holding: [Some((lifted * held, first.q)), None], ..ArmsNow::default() };
            plan(&procedure, &s, &planner)
        };
        // Held as first planned: the same grasp.
        let (_, same) = chosen(&replan(first.base), Actor::Right).expect("the held grasp");
        assert!((same.base.translation.vector - first.base.translation.vector).norm() < 1e-3);
        // Held by the twin: that grasp, and the left hand's clear of the hand as it holds.
        let twin = twin_turn * first.base;
        let p = replan(twin);
        let (_, right) =
            chosen(&p, Actor::Right).unwrap_or_else(|| panic!("the twin is a grasp of the right hand's area: {}", p.status.reasons_text()));
        let apart = (right.base.translation.vector - twin.translation.vector).norm();
        assert!(apart < 0.05 && right.base.rotation.angle_to(&twin.rotation) < 0.5, "the right grasp is the one held: {apart} m from it");
        assert!(right.base.rotation.angle_to(&first.base.rotation) > 2.0, "not the one first planned");
        let (_, left) = chosen(&p, Actor::Left).unwrap_or_else(|| panic!("a left grasp beside the twin: {}", p.status.reasons_text()));
        let (lm, rm) = (&planner.hands[1].model, &planner.hands[0].model);
        let (mut lf, mut rf) = (lm.new_frames(), rm.new_frames());
        lm.forward(&left.base, &left.q, &mut lf);
        rm.forward(&twin, &first.q, &mut rf);
        let (mut ls, mut rs) = (preshape_model::geometry::HandShapes::new(lm), preshape_model::geometry::HandShapes::new(rm));
        ls.update(lm, &lf);
        rs.update(rm, &rf);
        let d = crate::motion::distance::GroupDistances::measure(&ls, &[], Some(&rs)).nearest();
        assert!(d >= crate::grasp::plan::HOLDER_CLEARANCE_M - 1e-6, "the left grasp keeps {d} m from the right hand as it holds");
        // Held by no grasp of its area (10 cm above where it was): refused, saying why.
        let p = replan(Isometry3::translation(0.0, 0.0, 0.1) * first.base);
        let why = p.status.reasons_text();
        assert!(matches!(p.status, PlanStatus::Infeasible { .. }), "{why}");
        assert!(why.contains("not the grasp the hand holds the box by"), "{why}");
    }

    /// With both hands on arms the regrasp is judged where the box is, the left arm clear of the
    /// right arm that holds it there.
    #[test]
    fn the_regrasp_on_arms_is_reached_on_the_moved_box_clear_of_the_holding_arm() {
        use crate::grasp::plan::ARM_ARM_CLEARANCE_M;
        use crate::grasp::reachability::{ArmReach, Solid};
        let setup = preshape_config::Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let (procedure, scene, planner) =
            (Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), Scene::from_setup(&setup), GraspPlanner::new(&setup));
        let (right, left) = (ArmReach::of(&setup, 0).expect("a right arm"), ArmReach::of(&setup, 1).expect("a left arm"));
        // The right hand holds the box 20 cm up and turned 0.4 rad about the vertical, where its
        // first grasp put it.
        let first = plan(&procedure, &scene, &planner);
        let (_, held) = first
            .grasps
            .iter()
            .zip(&first.preshapes)
            .find_map(|(g, c)| (g.actor == Actor::Right).then(|| c.clone()).flatten())
            .expect("a right grasp");
        let c = scene.box_pose.translation.vector;
        let delta = Isometry3::translation(c.x, c.y, c.z + 0.2)
            * Isometry3::rotation(nalgebra::Vector3::z() * 0.4)
            * Isometry3::translation(-c.x, -c.y, -c.z);
        let q_right = right.reach(&(delta * held.base), &[], None).expect("the right arm holds the box up there").q;
        let r = RegraspRequest {
            face: Face::from_index(1),
            box_now: delta * scene.box_pose,
            arms_q: [Some(q_right), None],
            holding: None,
            left_base: None,
        };
        let goal = regrasp(&procedure, &scene, &planner, &r).expect("a left grasp on the lifted box");
        // Carried out where the box is: the left arm reaches it and its via clear of the right arm
        // and of the box, as the plan judged.
        let mut solids = right.solids_at(&q_right[..6], ARM_ARM_CLEARANCE_M);
        solids.push(Solid::cuboid("the box", &scene.box_shape.size, &r.box_now, 0.005));
        for pose in [goal.base, goal.via] {
            left.reach(&pose, &solids, None).unwrap_or_else(|e| panic!("the left arm reaches {pose}: {e}"));
        }
    }

    /// The crush's pose on the arms: the clearest turn the right arm gets to is taken; none in
    /// reach, the box is carried where one is; not to be carried, the failure names the arm.
    #[test]
    fn the_works_pose_is_one_the_right_arm_gets_to_or_the_box_is_carried_to_one() {
        use crate::grasp::reachability::ArmReach;
        let setup = preshape_config::Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let (scene, planner) = (Scene::from_setup(&setup), GraspPlanner::new(&setup));
        let right = ArmReach::of(&setup, 0).expect("a right arm");
        let starts = [setup.config.hands.right.base_pose.to_isometry(), setup.config.hands.left.base_pose.to_isometry()];
        let q = [0, 1].map(|h| setup.arms[h].as_ref().map(|a| a.start));
        // The box held up beyond the table's middle, the right hand's poses out beyond it, the
        // approach points 10 cm farther out: out of a UR5's 0.85 m from its base at [0.45, -0.6, 0].
        let box_now = Isometry3::translation(0.85, 0.1, 0.3);
        let out_at = |x: f64, y: f64| {
            let pre = Isometry3::from_parts(nalgebra::Translation3::new(x, y, 0.35), starts[0].rotation);
            WorkTurn { clear_m: 0.02, pre, via: Isometry3::translation(0.1, 0.0, 0.0) * pre }
        };
        let far = out_at(1.1, 0.1);
        assert!(right.reach(&far.pre, &[], None).is_err(), "the far pose is out of the right arm's reach");
        let mut r = WorkRequest {
            what: "the crush",
            face: Face::from_index(0),
            turns: [far; TURNS],
            box_now,
            arms_q: q,
            bases: [starts[0], Isometry3::translation(0.85, 0.28, 0.35) * Isometry3::from_parts(Default::default(), starts[1].rotation)],
            may_carry: false,
        };
        // A nearer pose, less clear: taken over the clearer ones the arm does not reach.
        let near = WorkTurn { clear_m: 0.01, ..out_at(0.75, -0.1) };
        r.turns[5] = near;
        assert_eq!(work_pose(&scene, &planner, &r), Ok(WorkChoice::Turn(5)));

        r.turns[5] = far;
        let why = work_pose(&scene, &planner, &r).expect_err("nothing in reach, and no carry");
        assert!(why.starts_with("none of the 12 poses tried for the crush of the opening area on face"), "{why}");
        assert!(why.contains("the right arm (ur5) cannot put the hand's base at [1.100, 0.100, 0.350] m"), "{why}");
        assert!(why.contains("the box was carried as often as it may be"), "{why}");

        r.may_carry = true;
        let Ok(WorkChoice::CarryBox(carry)) = work_pose(&scene, &planner, &r) else { panic!("a carry brings a pose within reach") };
        assert!(carry.length() > 0.0 && carry.by_m.norm() <= MAX_CARRY_M + 1e-9 && carry.turn_rad.abs() <= MAX_CARRY_TURN_RAD + 1e-9);
        let moved = carry.motion(&box_now.translation.vector);
        for pose in [moved * far.pre, moved * far.via] {
            right.reach(&pose, &[], None).unwrap_or_else(|e| panic!("carried by {carry:?}, the right arm reaches {pose}: {e}"));
        }
        // Carried the box stays as high: none of the carries lowers it.
        assert!((moved * box_now).translation.vector.z >= box_now.translation.vector.z - 1e-9);
    }
}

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
//! The one request today is the regrasp of task 3: replan the procedure with the face found and
//! place the left hand's grasp on the box where it is now.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crossbeam_queue::ArrayQueue;
use nalgebra::Isometry3;

use crate::grasp::area::Face;
use crate::grasp::plan::{ArmsNow, GraspPlanner, PlanStatus, Scene, plan};
use crate::grasp::priority::{Actor, Procedure};
use crate::motion::grasp_motion::GraspGoal;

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
}

/// The answer: the left hand's goal on the box where it is now, or why there is none.
pub type RegraspAnswer = Result<GraspGoal, String>;

/// The worker thread and its two queues.
#[derive(Debug)]
pub struct PlanningWorker {
    requests: Arc<ArrayQueue<RegraspRequest>>,
    answers: Arc<ArrayQueue<RegraspAnswer>>,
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
                        let answer = regrasp(&procedure, &scene, &planner, &r);
                        // The sequencer takes one answer per request; a stale one is replaced.
                        let _ = an.force_push(answer);
                    }
                    None => std::thread::park(),
                }
            }
        })?;
        Ok(Self { requests, answers, stop, thread: Some(thread) })
    }

    /// Asks for a regrasp plan (replacing a request not yet taken). No allocation, no lock.
    pub fn request(&self, r: RegraspRequest) {
        let _ = self.answers.pop();
        let _ = self.requests.force_push(r);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// The answer, once there is one. No allocation, no lock.
    pub fn poll(&self) -> Option<RegraspAnswer> {
        self.answers.pop()
    }

    /// The answer, waiting for it (at most `limit`): replay only, never on a robot's tick.
    pub fn wait(&self, limit: std::time::Duration) -> RegraspAnswer {
        let until = std::time::Instant::now() + limit;
        loop {
            if let Some(a) = self.answers.pop() {
                return a;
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
    scene.arms_now = ArmsNow { box_moved: delta, q: r.arms_q, judged: [false, true] };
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
        };
        worker.request(r);
        let start = std::time::Instant::now();
        let answer = loop {
            if let Some(a) = worker.poll() {
                break a;
            }
            assert!(start.elapsed().as_secs() < 30, "no answer from the worker");
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        let here = regrasp(&procedure, &scene, &planner, &r);
        assert_eq!(answer, here, "the worker's plan is the caller's");
        let goal = answer.expect("the paper's box with the opening area on -x has a left grasp");
        // Planned on the box at the start, moved with it: 25 cm up.
        let planned = regrasp(&procedure, &scene, &planner, &RegraspRequest { box_now: scene.box_pose, ..r }).expect("left grasp");
        assert!((goal.base.translation.vector - planned.base.translation.vector - nalgebra::Vector3::z() * 0.25).norm() < 1e-9);
        drop(worker);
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
        let r = RegraspRequest { face: Face::from_index(1), box_now: delta * scene.box_pose, arms_q: [Some(q_right), None] };
        let goal = regrasp(&procedure, &scene, &planner, &r).expect("a left grasp on the lifted box");
        // Carried out where the box is: the left arm reaches it and its via clear of the right arm
        // and of the box, as the plan judged.
        let mut solids = right.solids_at(&q_right[..6], ARM_ARM_CLEARANCE_M);
        solids.push(Solid::cuboid("the box", &scene.box_shape.size, &r.box_now, 0.005));
        for pose in [goal.base, goal.via] {
            left.reach(&pose, &solids, None).unwrap_or_else(|e| panic!("the left arm reaches {pose}: {e}"));
        }
    }
}

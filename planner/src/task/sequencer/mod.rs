//! The task sequencer (paper Table I): the box opening, step by step, from what the bridge
//! reports, commanding both hands.
//!
//! | step | what | ends when | fails when |
//! |---|---|---|---|
//! | 1 grasp | the right hand's first grasp (section III), reached with the vector field and closed along the internal forces | the right hand holds the box | no preshape reached, not held in time |
//! | 2 search | the camera search ([`crate::task::search`]) while the right hand turns the box | the camera reports the opening area | no view shows it |
//! | 3 regrasp | replanned with the face found (by the planning thread, [`crate::daemon::worker`]): the left hand's grasp away from the opening area, placed on the box where it is when the plan arrives and kept there, reached while the right hand holds the box with the opening face toward the camera, closed | the left hand's thumb and fingers are on the box | no grasp, the grasp beside the right hand, not reached or not holding in time |
//! | 4 release | the right hand opens, then backs off through the field (away from the box and the left hand, never down); once it has let go, the left hand turns the box until the opening area faces the camera again (a box turns in fingertips as it is handed over) | the left hand holds the box alone, the area facing the camera | the box is dropped |
//! | 5 crush | the right hand's middle fingertip in front of the opening area (of twelve turns about the face's normal, the pose clearest of the left hand, the table and the obstacles), then pressing along its normal with the crush torque limit, then backing off 5 cm | the camera sees the area crushed, or the fingertip feels `crush_feel_n` (the flap is then presumed crushed; the camera has the last word in step 6) | pressed too deep without effect |
//! | 6 open | the thumb laid along the face under the crushed flap, slid in from beyond its free edge (of twelve turns about its length, the pose clearest of the left hand, the table and the obstacles; desired collision: the thumb touches, the rest keep clear), then carried out along its circle about the flap's hinge, lifting the flap (the paper's "rotating the right hand pinching the opened area") | the camera sees the flap open (after the lift, the hand withdraws 15 cm out of the camera's line of sight) | the camera sees the area intact after a felt crush; not seen open after the lift and the withdrawal |
//!
//! The crush's and the opening's goals keep their place on the box as it moves in the left hand
//! (the box creeps and turns in a fingertip grasp under its weight and the right hand's touch).
//!
//! # What it decides on
//! Only what a robot senses: the [`Estimator`]'s [`Estimate`] of the joint torques, the fingertip
//! forces, the box's pose and the camera's report ([`crate::sensing`]): who holds the box, which
//! groups touch, whether it rests on the table, what the camera has seen of the opening area. The
//! simulators' truth on the wire (`held_by`, `contact_groups`) is never read here.
//!
//! (The paper's five tasks; the hand-over of task 3 is split into regrasp and release.) Each step has a
//! timeout (the opening's bounds reaching the flap: the lift and the withdrawal, as long as the
//! flap's width makes them, get their own time on top); a motion that keeps stalling (more than
//! [`SequencerOptions::max_escapes`] escapes) fails its step as stuck. The plan is made from the scene at start-up, and made again after the search with the
//! face the camera found; the left hand's grasp is placed on the box where the box is then.
//!
//! # Real-time
//! [`Sequencer::tick`] does not allocate, lock or wait (only a failure's message allocates). The
//! regrasp plan after the search (milliseconds) is made by the planning thread
//! ([`crate::daemon::worker`]); the right hand holds the box where the camera saw the area until it
//! comes.

use crate::sensing::{Estimate, Estimator, MeasuredHands};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{Command, CommandMode, HANDS, HandBasePoses, JointStates, LEFT, ObjectPoses, RIGHT, opening_state};
use preshape_model::geometry::{HandShapes, lowest_z};
use preshape_model::wire::{command_hold, iso_from_pose, pose_from_iso, seen_box};
use preshape_model::{Finger, Frames, Group, HandModel, NQ};

use crate::daemon::worker::{Answer, Carry, PlanningWorker, RegraspRequest, Request, WorkChoice, WorkRequest, WorkTurn};
use crate::grasp::area::Face;
use crate::grasp::plan::{GraspPlanner, Scene, plan};
use crate::grasp::priority::{Actor, Procedure};
use crate::motion::distance::{FixedObstacles, Obstacle, arm_shapes, field_capacity, fill_field};
use crate::motion::grasp_motion::{GraspGoal, GraspMotion, Lead, Phase};
use crate::motion::vector_field::Contact;
use crate::task::opening::{FLAP_SLAB_M, FingertipPose, OPENING_FLEX, TURNS, WorldFlap, open_with, thumb_half_thickness, wire_joint};
use crate::task::search::{CameraSearch, SearchOptions, SearchPhase};

mod grasp;
mod regrasp;
mod release;
mod search;
mod work;

use work::{Opening, Tool, Work};

/// How far above the table (or a nearby obstacle's top) the hand and the box stay in every view
/// of the camera search, m.
pub const SEARCH_FLOOR_CLEARANCE_M: f64 = 0.04;

/// A releasing hand whose back-off ends with a link this near the box (the box turned onto it as
/// it let go) backs off again, m.
const RELEASE_CLEAR_M: f64 = 0.002;

/// The steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Grasp,
    Search,
    Regrasp,
    Release,
    Crush,
    Open,
    /// The box is open.
    Done,
    /// Stopped; [`Sequencer::failure`] says why.
    Failed,
}

impl Step {
    pub const fn name(self) -> &'static str {
        match self {
            Step::Grasp => "grasp the box with the right hand",
            Step::Search => "find the opening area with the camera while rotating the box",
            Step::Regrasp => "regrasp with the left hand away from the opening area",
            Step::Release => "release the right hand",
            Step::Crush => "crush the opening area with the right hand",
            Step::Open => "pinch and open the opening area",
            Step::Done => "done",
            Step::Failed => "failed",
        }
    }

    /// Number of the step on the wire (`task_step` in task mode): 1 grasp, 2 search, 3 regrasp,
    /// 4 release, 5 crush, 6 open, 7 done; 0 for failed (the status flags say so, and the step
    /// reported before is the one that failed).
    pub const fn index(self) -> u32 {
        match self {
            Step::Grasp => 1,
            Step::Search => 2,
            Step::Regrasp => 3,
            Step::Release => 4,
            Step::Crush => 5,
            Step::Open => 6,
            Step::Done => 7,
            Step::Failed => 0,
        }
    }

    /// The step of wire number `i` (see [`Self::index`]).
    pub const fn from_index(i: u32) -> Option<Self> {
        Some(match i {
            1 => Step::Grasp,
            2 => Step::Search,
            3 => Step::Regrasp,
            4 => Step::Release,
            5 => Step::Crush,
            6 => Step::Open,
            7 => Step::Done,
            _ => return None,
        })
    }

    /// The paper's task number (1-5) of the step (the hand-over of task 3 is steps 3 and 4; every
    /// message, the wire and the log number the steps by [`Self::index`]).
    pub const fn task(self) -> u32 {
        match self {
            Step::Grasp => 1,
            Step::Search => 2,
            Step::Regrasp | Step::Release => 3,
            Step::Crush => 4,
            Step::Open | Step::Done | Step::Failed => 5,
        }
    }

    /// Longest time the step may take, s.
    pub const fn timeout_s(self, t: &StepTimeouts) -> f64 {
        match self {
            Step::Grasp => t.grasp_s,
            Step::Search => t.search_s,
            Step::Regrasp => t.regrasp_s,
            Step::Release => t.release_s,
            Step::Crush => t.crush_s,
            Step::Open => t.open_s,
            Step::Done | Step::Failed => f64::INFINITY,
        }
    }
}

/// What the bridge reported this cycle.
#[derive(Debug, Clone, Copy)]
pub struct Observed<'a> {
    /// Both hands placed from `joints` and `bases` this tick ([`MeasuredHands::update`], once,
    /// by whoever received the states).
    pub hands: &'a MeasuredHands,
    pub joints: &'a JointStates,
    pub bases: &'a HandBasePoses,
    pub objects: &'a ObjectPoses,
    /// What each arm's last tick did, its least singular value among it (a default for a
    /// floating hand).
    pub arms: &'a [crate::motion::arm_motion::ArmTick; HANDS],
}

/// Settings: `[planner.sequencer]` of the configuration ([`Setup::sequencer_options`]).
pub use preshape_config::tunables::{SequencerOptions, StepTimeouts};

/// The step under way, with what only it needs (paper Table I; the hand-over of task 3 split into
/// regrasp and release).
// The search's variant is the large one; boxing it would allocate on the tick that enters it, and
// there is only one state, in the sequencer.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum State {
    /// Step 1: the right hand's motion to its planned grasp, closed once there.
    Grasp,
    /// Step 2: the camera search with the box in the right hand; then the regrasp plan asked of
    /// the planning thread.
    Search {
        search: CameraSearch,
        /// How many of the search's views have been raised clear of what lies below.
        views_raised: usize,
        /// A regrasp plan was asked for and has not taken effect yet: how long ago, s.
        awaiting_plan: Option<f64>,
    },
    /// Step 3: the left hand's motion to its grasp, kept on the box as it moves.
    Regrasp,
    /// Step 4: the right hand opens, then backs off (from `from`, once it started to).
    Release {
        from: Option<Vector3<f64>>,
    },
    /// Steps 5 and 6.
    Work(Opening),
    Done,
    Failed,
}

impl State {
    fn step(&self) -> Step {
        match self {
            State::Grasp => Step::Grasp,
            State::Search { .. } => Step::Search,
            State::Regrasp => Step::Regrasp,
            State::Release { .. } => Step::Release,
            State::Work(o) => o.tool.step(),
            State::Done => Step::Done,
            State::Failed => Step::Failed,
        }
    }

    fn work(tool: Tool) -> Self {
        let none = WorkTurn { clear_m: f64::NEG_INFINITY, pre: Isometry3::identity(), via: Isometry3::identity() };
        State::Work(Opening { tool, work: Work::Choosing, progress: 0.0, turns_tried: 0, turns: [none; TURNS], carried: 0 })
    }
}

/// This tick's world, from the bridge's report: what every step reads.
#[derive(Debug, Clone, Copy)]
struct Now<'a> {
    obs: &'a Observed<'a>,
    box_pose: Isometry3<f64>,
    box_size: Vector3<f64>,
    /// The opening area on the face found (the configured one until then): world centre and
    /// outward normal.
    area: (Point3<f64>, Vector3<f64>),
    /// What does not move: the table, the scene's obstacles, the camera's body.
    fixed: &'a FixedObstacles,
    /// What the planner senses (never the simulator's truth).
    est: Estimate,
    dt: f64,
}

impl Now<'_> {
    /// The groups of hand `h` that touch something.
    fn contacts(&self, h: usize) -> u32 {
        self.est.hands[h].touching
    }

    fn thumb_and_fingers(&self, h: usize) -> bool {
        self.contacts(h) & (1 << Group::Thumb.index()) != 0 && self.contacts(h) & (1 << Group::Fingers.index()) != 0
    }

    /// Whether hand `h` holds the box.
    fn holds(&self, h: usize) -> bool {
        self.est.hands[h].holds
    }
}

/// The sequencer.
#[derive(Debug)]
pub struct Sequencer {
    models: [HandModel; HANDS],
    /// Makes the regrasp plan after the search, off the control thread.
    worker: PlanningWorker,
    /// Regrasp plans that took effect after their budget (`plan_budget_s`): a run with one does
    /// not replay exactly.
    late_plans: u32,
    options: SequencerOptions,
    /// The senses: every decision on contact, holding and the opening reads its estimate.
    estimator: Estimator,
    /// The crush ended on what its fingertip felt (`felt_n`, N), not yet on what the camera saw.
    crush_felt: bool,
    felt_n: f64,
    /// Where the right hand withdraws after the lift (unit, world), and how long it has stood out
    /// of the camera's line of sight since, s.
    withdraw_dir: Vector3<f64>,
    look_s: f64,
    /// How long the left hand has turned the opening area back to the camera in the withdrawal, s.
    present_s: f64,
    state: State,
    step_s: f64,
    /// Time the step may take beyond its timeout: the opening's lift and withdrawal, whose
    /// length the flap sets (a wide flap's free edge travels far), s.
    allowance_s: f64,
    settled_s: f64,
    /// How long the left hand has not held the box since it must, s.
    left_lost_s: f64,
    /// How long neither hand has held the box in the regrasp, s.
    right_lost_s: f64,
    failure: Option<String>,
    /// The failure was the box leaving the hand that held it.
    dropped: bool,
    /// Motions of the right and left hand (to their grasps, to the crush and open poses, away
    /// from the box), allocated once and retargeted; `active` says which drives its hand.
    motions: [GraspMotion; HANDS],
    active: [bool; HANDS],
    /// The face the camera found.
    found: Option<Face>,
    /// Commanded state of each hand (what goes out when no motion drives it).
    base: [Isometry3<f64>; HANDS],
    q: [[f64; NQ]; HANDS],
    torque: [f64; HANDS],
    started: bool,
    obstacles: Vec<Obstacle>,
    box_config: preshape_config::BoxConfig,
    /// The scene's camera: where it stands and what it sees.
    camera: preshape_config::Camera,
    search_options: SearchOptions,
    /// The search's views out of the right arm's reach (none for a floating hand).
    views_out: [bool; crate::task::search::VIEWS],
    /// How far the waiting left hand has given way to the right arm in this step, m.
    given_way_m: f64,
    /// What each hand's motion reported last.
    status: [Option<crate::motion::grasp_motion::MotionStatus>; HANDS],
    /// Scratch kinematics and shapes of the right hand, for placing a fingertip.
    scratch: Frames,
    scratch_shapes: HandShapes,
    /// The box pose the moving hand's goal is placed relative to: the left hand's from the
    /// search's plan request on, the right hand's in the crush's and the opening's approach and
    /// the lift. The goal moves with the box (a box held by fingertips creeps and turns in them).
    goal_box: Isometry3<f64>,
    /// The way the right hand came to its first grasp, reversed, in its base frame (unit): the
    /// way its fingers leave the box when it lets go.
    retreat_in_hand: Vector3<f64>,
    /// The hands as the bridge reported them this tick.
    measured_base: [Isometry3<f64>; HANDS],
    measured_q: [[f64; NQ]; HANDS],
    /// Scratch kinematics and shapes of the left hand.
    scratch_left: (Frames, HandShapes),
    /// Half the right thumb's last link's thickness, m: how far the thumb tip laid along a face
    /// stands off it.
    thumb_half_thickness_m: f64,
    /// How far the camera's box may be off: the approaching hands keep this much more clearance
    /// from it (`planner.sensing.box_margin_m`).
    box_margin_m: f64,
}

/// Why the box opening cannot start.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(transparent)]
    Procedure(#[from] crate::grasp::priority::ProcedureError),
    /// The plan says why, cause by cause.
    #[error("the task is infeasible: {}", crate::grasp::plan::outcome::one_line(.0))]
    Infeasible(Vec<crate::grasp::plan::Infeasibility>),
    #[error("the plan has no grasp for the right hand")]
    NoRightGrasp,
    #[error("starting the planning thread: {0}")]
    Worker(std::io::Error),
}

/// The camera sees the box where the scene puts it, or the task is infeasible, naming the view.
fn box_in_view(scene: &Scene, camera: &preshape_config::Camera) -> Result<(), TaskError> {
    let centre = nalgebra::Point3::from(scene.box_pose.translation.vector);
    let sighting = camera.sighting(&centre);
    if sighting.in_view(camera) {
        return Ok(());
    }
    Err(TaskError::Infeasible(vec![crate::grasp::plan::Infeasibility::BoxOutOfView {
        at_m: centre.coords.into(),
        off_axis_deg: sighting.off_axis_rad.to_degrees(),
        half_fov_deg: camera.half_fov_rad().to_degrees(),
        distance_m: sighting.distance_m,
        range_m: camera.range_m,
    }]))
}

impl Sequencer {
    /// Plans the scene of `setup` (allocates; setup). Fails with the planner's reasons when the
    /// task is infeasible.
    pub fn new(setup: &Setup, options: SequencerOptions) -> Result<Self, TaskError> {
        let procedure = Procedure::load(setup.procedure_file())?;
        let planner = GraspPlanner::new(setup);
        let scene = Scene::from_setup(setup);
        let camera = &setup.config.scene.camera;
        box_in_view(&scene, camera)?;
        let p = plan(&procedure, &scene, &planner);
        if let crate::grasp::plan::PlanStatus::Infeasible { reasons } = p.status {
            return Err(TaskError::Infeasible(reasons));
        }
        let (pb, pre) = p
            .grasps
            .iter()
            .zip(&p.preshapes)
            .find_map(|(g, c)| (g.actor == Actor::Right).then_some(c.clone()).flatten())
            .ok_or(TaskError::NoRightGrasp)?;
        let c = &setup.config;
        let tune = &c.planner;
        let goal =
            GraspGoal::new(pre.base, pre.q, &(scene.box_pose * pb.in_object), tune.motion.approach_back_off_m).with_fingers(&pre.fingers);
        let held = CameraSearch::new(pre.base, scene.box_pose, &scene.box_shape.size, camera, c.planner.search);
        let views_out = search::views_out_of_reach(&planner, &scene, &held).map_err(|why| TaskError::Infeasible(vec![why]))?;
        let models = setup.hands.clone();
        let right = GraspMotion::new(&models[RIGHT], tune.field, c.hands.right.base_pose.to_isometry(), models[RIGHT].open(), goal)
            .with_options(&tune.motion);
        // The left hand's motion gets its goal after the search.
        let left = GraspMotion::new(&models[LEFT], tune.field, c.hands.left.base_pose.to_isometry(), models[LEFT].open(), goal)
            .with_options(&tune.motion);
        let links = models.iter().map(|m| m.collision_links().len()).max().unwrap_or(0);
        let thumb_half_thickness_m = thumb_half_thickness(&models[RIGHT]);
        Ok(Self {
            thumb_half_thickness_m,
            box_margin_m: c.planner.sensing.box_margin_m,
            scratch: models[RIGHT].new_frames(),
            scratch_shapes: HandShapes::new(&models[RIGHT]),
            scratch_left: (models[LEFT].new_frames(), HandShapes::new(&models[LEFT])),
            measured_base: [Isometry3::identity(); HANDS],
            goal_box: Isometry3::identity(),
            retreat_in_hand: (goal.base.rotation.inverse() * (goal.via.translation.vector - goal.base.translation.vector))
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::zeros),
            measured_q: [[0.0; NQ]; HANDS],
            base: [c.hands.right.base_pose.to_isometry(), c.hands.left.base_pose.to_isometry()],
            q: [models[0].open(), models[1].open()],
            models,
            worker: PlanningWorker::start(procedure, scene, planner).map_err(TaskError::Worker)?,
            late_plans: 0,
            options,
            state: State::Grasp,
            step_s: 0.0,
            allowance_s: 0.0,
            settled_s: 0.0,
            left_lost_s: 0.0,
            right_lost_s: 0.0,
            failure: None,
            dropped: false,
            motions: [right, left],
            active: [true, false],
            found: None,
            torque: [0.0; HANDS],
            started: false,
            obstacles: Vec::with_capacity(field_capacity(2, &FixedObstacles::of(c), links, arm_shapes(setup))),
            box_config: c.scene.box_.clone(),
            camera: c.scene.camera.clone(),
            search_options: c.planner.search,
            views_out,
            given_way_m: 0.0,
            status: [None; HANDS],
            estimator: Estimator::new(setup, c.planner.sensing),
            crush_felt: false,
            felt_n: 0.0,
            withdraw_dir: Vector3::zeros(),
            look_s: 0.0,
            present_s: 0.0,
        })
    }

    /// What the planner senses this tick: contacts, holding, the opening's state.
    pub fn estimate(&self) -> &Estimate {
        self.estimator.estimate()
    }

    pub fn step(&self) -> Step {
        self.state.step()
    }

    /// What hand `h`'s motion reported on its last tick (while one drives it).
    pub fn motion_status(&self, h: usize) -> Option<crate::motion::grasp_motion::MotionStatus> {
        self.status[h]
    }

    /// Where hand `h`'s motion is headed (its grasp goal), while one drives it.
    pub fn motion_goal(&self, h: usize) -> Option<&GraspGoal> {
        self.active[h].then(|| self.motions[h].goal())
    }

    /// Why the sequence stopped, when it failed.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// The face the camera found the opening area on.
    pub fn found_face(&self) -> Option<Face> {
        self.found
    }

    /// Seconds in the current step.
    pub fn step_seconds(&self) -> f64 {
        self.step_s
    }

    /// Step `step` failed for `why`: the sequence stops (the failure's message allocates).
    fn fail(&mut self, step: Step, why: String) -> State {
        self.failure = Some(format!("step {} ({}; paper task {}): {why}", step.index(), step.name(), step.task()));
        State::Failed
    }

    /// Step `step` failed because the box left the hand that held it ([`Self::dropped_the_box`]).
    fn fail_dropped(&mut self, step: Step, why: &str) -> State {
        self.dropped = true;
        self.fail(step, why.to_owned())
    }

    /// Whether the sequence failed because the box left the hand that held it (what
    /// [`crate::task::recovery::Task`] recovers from by starting over from where the box lies).
    pub fn dropped_the_box(&self) -> bool {
        self.dropped
    }

    /// Enters `next`: its time and its settle time start from zero.
    fn enter(&mut self, next: State) -> State {
        self.step_s = 0.0;
        self.given_way_m = 0.0;
        self.allowance_s = 0.0;
        self.settled_s = 0.0;
        next
    }

    /// True once `cond` has held for the settle time.
    fn settled(&mut self, cond: bool, dt: f64) -> bool {
        self.settled_s = if cond { self.settled_s + dt } else { 0.0 };
        self.settled_s >= self.options.settle_s
    }

    /// Box, table, the scene's obstacles and the other hand's links, from the measured state.
    fn fill_obstacles(&mut self, hand: usize, w: &Now<'_>) {
        self.fill_obstacles_with(hand, w, None);
    }

    /// [`Sequencer::fill_obstacles`] with `flap` (the crushed flap) right after the box; returns
    /// how many obstacles the object is (the box, and the flap).
    fn fill_obstacles_with(&mut self, hand: usize, w: &Now<'_>, flap: Option<Obstacle>) -> usize {
        // Until the fingers close on it, the hand keeps the camera's error clear of the box.
        let closing = self.status[hand].is_some_and(|st| st.phase == Phase::Grasp);
        let margin = if closing { 0.0 } else { self.box_margin_m };
        self.fill_object(w, flap, Some(1 - hand), margin)
    }

    /// The box and `flap` (the crushed flap) right after it, then what does not move: the table
    /// and the scene's obstacles. Returns how many obstacles the object is.
    fn fill_object_and_fixed(&mut self, w: &Now<'_>, flap: Option<Obstacle>) -> usize {
        self.fill_object(w, flap, None, self.box_margin_m)
    }

    /// The box (grown by `margin` on every side), `flap`, the fixed bodies, the links of hand
    /// `other` and the shapes of its arm.
    fn fill_object(&mut self, w: &Now<'_>, flap: Option<Obstacle>, other: Option<usize>, margin: f64) -> usize {
        let the_box = Obstacle::new(&(w.box_size + Vector3::repeat(2.0 * margin)), &w.box_pose);
        let (other, arm) = match other {
            Some(h) => (Some(&w.obs.hands.shapes()[h]), w.obs.hands.arm_obstacles(h)),
            None => (None, &[][..]),
        };
        match flap {
            Some(f) => fill_field(&mut self.obstacles, &[the_box, f], w.fixed, other, arm),
            None => fill_field(&mut self.obstacles, &[the_box], w.fixed, other, arm),
        }
    }

    /// Whether `step` has run past its timeout (and the allowance its bounds earned).
    fn timed_out(&self, step: Step) -> bool {
        self.step_s > step.timeout_s(&self.options.timeouts) + self.allowance_s
    }

    /// One control tick of `dt` s: reads `obs`, writes both hands' commands into `cmd`.
    ///
    /// `fixed` is what does not move ([`FixedObstacles::of`] the configuration).
    pub fn tick(&mut self, obs: &Observed<'_>, fixed: &FixedObstacles, dt: f64, cmd: &mut Command) -> Step {
        // The box's pose is the camera's report (the tracker's estimate), meaningful only while
        // it is known: while it is not, the hands keep their last commands and the step's time
        // runs on.
        let Some(box_pose) = seen_box(obs.objects) else {
            self.step_s += dt;
            let step = self.step();
            if !matches!(self.state, State::Done | State::Failed) && self.timed_out(step) {
                let s = self.step_s;
                self.state = self.fail(step, format!("timed out after {s:.1} s, the box unseen by the camera"));
                command_hold(cmd);
            }
            return self.step();
        };
        self.measure(obs);
        let est = *self.estimator.update(obs.hands, &obs.joints.hands, obs.objects, fixed.all());
        let w = Now { obs, box_pose, box_size: Vector3::from(obs.objects.box_size_m), area: self.opening_area(&box_pose), fixed, est, dt };
        self.step_s += dt;
        let step = self.step();
        let state = std::mem::replace(&mut self.state, State::Failed);
        let state = if self.timed_out(step) {
            let s = self.step_s;
            self.fail(step, format!("timed out after {s:.1} s"))
        } else {
            match state {
                State::Grasp => self.grasp(&w),
                State::Search { search, views_raised, awaiting_plan } => self.search(search, views_raised, awaiting_plan, &w),
                State::Regrasp => self.regrasp(&w),
                State::Release { from } => self.release(from, &w),
                State::Work(o) => self.work_on_opening(o, &w),
                done @ (State::Done | State::Failed) => done,
            }
        };
        self.state = self.watch(state, &w);
        self.keep_squeezing(&w);
        for h in 0..HANDS {
            let hc = &mut cmd.hands[h];
            hc.mode = if matches!(self.state, State::Failed) { CommandMode::Hold } else { CommandMode::Position } as u32;
            hc.joint_position_rad = self.q[h];
            hc.base_target = pose_from_iso(&self.base[h]);
            // The holding hand braces from the moment it holds the box alone: the other lets go
            // (the box's weight comes onto it), then presses on the box.
            let brace = h == LEFT && matches!(self.state, State::Release { .. } | State::Work(_)) && self.torque[h] > 0.0;
            hc.max_torque_nm = if brace { self.torque[h].max(self.options.brace_torque_nm) } else { self.torque[h] };
        }
        self.step()
    }

    /// Senses this tick without running a step: both hands' collision boxes placed where the
    /// bridge reports them, and the estimate (for a recovery that drives the hands itself).
    pub fn sense(&mut self, obs: &Observed<'_>, fixed: &FixedObstacles) -> &Estimate {
        self.measure(obs);
        self.estimator.update(obs.hands, &obs.joints.hands, obs.objects, fixed.all())
    }

    /// Regrasp plans that took effect later than their budget (`plan_budget_s`).
    pub fn late_plans(&self) -> u32 {
        self.late_plans
    }

    /// Both hands as the bridge reports them; on the first tick, the commanded state too.
    fn measure(&mut self, obs: &Observed<'_>) {
        let mut measured = [Isometry3::identity(); HANDS];
        for (h, at) in measured.iter_mut().enumerate() {
            if let Some(b) = iso_from_pose(&obs.bases.poses[h]) {
                *at = b;
            }
        }
        self.measured_base = measured;
        for (q, js) in self.measured_q.iter_mut().zip(&obs.joints.hands) {
            *q = js.position_rad;
        }
        if !self.started {
            self.base = measured;
            self.q = self.measured_q;
            self.motions[RIGHT].reset(measured[RIGHT], self.q[RIGHT]);
            self.started = true;
        }
    }

    /// What fails any step: a hand's motion stuck (too many escapes), the left hand losing the
    /// box once it holds it alone.
    fn watch(&mut self, state: State, w: &Now<'_>) -> State {
        let step = state.step();
        if matches!(state, State::Failed) {
            return state;
        }
        for (h, name) in [(RIGHT, "right"), (LEFT, "left")] {
            if let Some(st) = self.status[h].filter(|st| self.active[h] && st.escapes > self.options.max_escapes) {
                let why = format!(
                    "the {name} hand's motion is stuck: {} escapes from stalls, still {:.0} mm from its goal",
                    st.escapes,
                    st.field.base_error_m * 1e3
                );
                return self.fail(step, why);
            }
        }
        // Lost for a settle window, not for one report (contacts come and go for a step or two).
        // (In the release, once the right hand has let go: until then the box is reported held by
        // the right hand.)
        let alone = match step {
            Step::Release => w.contacts(RIGHT) == 0,
            Step::Crush | Step::Open | Step::Done => true,
            _ => false,
        };
        let lost = alone && !w.holds(LEFT);
        self.left_lost_s = if lost { self.left_lost_s + w.dt } else { 0.0 };
        if self.left_lost_s >= self.options.settle_s {
            return self.fail_dropped(step, "the left hand lost the box");
        }
        // In the regrasp the right hand holds the box until the left hand has it: neither holding
        // it for a settle window, it fell.
        let fell = step == Step::Regrasp && !w.holds(RIGHT) && !w.holds(LEFT);
        self.right_lost_s = if fell { self.right_lost_s + w.dt } else { 0.0 };
        if self.right_lost_s >= self.options.settle_s {
            return self.fail_dropped(step, "the box left the right hand before the left hand had it");
        }
        state
    }

    /// While the right hand lets go, crushes and opens, the left hand that holds the box alone
    /// keeps closing on it along the internal forces (its command at most `max_lead_rad` ahead of
    /// the measured joints): a torque-limited grip whose fingers follow the box when the other
    /// hand pushes it, instead of stopping where the regrasp's closing ended.
    fn keep_squeezing(&mut self, w: &Now<'_>) {
        let holding = matches!(self.state, State::Release { .. } | State::Work(_));
        let m = &mut self.motions[LEFT];
        if !holding || m.phase() != Phase::Grasp {
            return;
        }
        m.tick(&self.models[LEFT], &[], 0..0, Contact::None, false, w.dt);
        let lead = self.options.max_lead_rad;
        for (q, measured) in m.q.iter_mut().zip(&self.measured_q[LEFT]) {
            *q = q.clamp(measured - lead, measured + lead);
        }
        // A finger whose joints already exert more than the grip's limit presses no further
        // (its flex, PIP and DIP commanded no farther closed than on the last tick): squeezing
        // on drives a kinematic finger ever deeper and turns the box out of the grip. It keeps
        // what it presses with: a command pulled back to the measured joints would drop a
        // servo's torque to nothing, the box would spring back in the grip, and the squeeze
        // would start over, a wobble of a few degrees at 5 Hz that the other hand's goals on the
        // box follow (in MuJoCo, where a servo saturates at the limit and its reading's noise
        // crosses it on every other tick).
        let limit = self.torque[LEFT].max(self.options.brace_torque_nm);
        let tau = &w.obs.joints.hands[LEFT].torque_nm;
        for flex in crate::sensing::FLEXING {
            if flex.iter().any(|&j| tau[j] > limit) {
                for j in flex[0]..=flex[1] + 1 {
                    m.q[j] = m.q[j].min(self.q[LEFT][j]);
                }
            }
        }
        self.q[LEFT] = m.q;
    }

    /// The planning thread's answer `waited_s` after the request, the hand holding meanwhile: at
    /// the plan budget (in state time, so that a replay lands it on the same tick), or when it
    /// comes, if later (a late plan is counted); waited for in a replay. `Err` when a replay's
    /// wait ran out.
    fn answer_in_budget(&mut self, waited_s: f64, dt: f64) -> Option<Result<Answer, String>> {
        let budget = self.options.plan_budget_s;
        let answer = match (waited_s + 1e-9 >= budget, self.options.wait_for_plans) {
            (false, _) => None,
            (true, false) => self.worker.poll().map(Ok),
            (true, true) => Some(self.worker.wait(std::time::Duration::from_secs(30))),
        };
        if answer.is_some() && waited_s > budget + dt {
            self.late_plans += 1;
        }
        answer
    }

    /// How the box moved since [`Self::goal_box`], when it moved by more than 10 um or 10 urad
    /// (then `goal_box` becomes `box_pose`; smaller motions add up until they do).
    fn box_moved(&mut self, box_pose: &Isometry3<f64>) -> Option<Isometry3<f64>> {
        let moved = box_pose * self.goal_box.inverse();
        let at_all = moved.translation.vector.norm() > 1e-5 || moved.rotation.angle() > 1e-5;
        if at_all {
            self.goal_box = *box_pose;
        }
        at_all.then_some(moved)
    }

    /// How close the left hand at `base` (joints `q`) comes to `fixed` and the right hand as
    /// measured, m. No allocation (scratch kinematics).
    fn left_clearance(&mut self, base: &Isometry3<f64>, q: &[f64; NQ], fixed: &[Obstacle], right: &HandShapes) -> f64 {
        let left = &self.models[LEFT];
        left.forward(base, q, &mut self.scratch_left.0);
        self.scratch_left.1.update(left, &self.scratch_left.0);
        crate::motion::distance::GroupDistances::measure(&self.scratch_left.1, fixed, Some(right)).nearest()
    }

    /// One tick of the left hand turning the box it holds alone about the box's centre, at most
    /// at `present_speed_rad_s`, until the opening area's normal is within `present_within_rad` of
    /// the way to the camera (a box turns in a fingertip grasp as it is handed over, and the crush
    /// and the opening are judged by what the camera sees). True once it is, or when turning
    /// further would bring the left hand within 1 cm of the table, an obstacle or the right hand,
    /// or the box within 2 cm of the table: then it is as presented as it can be. No allocation
    /// (scratch kinematics). It waits while the right hand is within 2 cm of the box.
    fn present_face(&mut self, w: &Now<'_>) -> bool {
        let (c, n) = w.area;
        let Some(to_cam) = (Point3::from(self.camera.position_m) - c).try_normalize(1e-9) else { return true };
        let excess = n.dot(&to_cam).clamp(-1.0, 1.0).acos() - self.options.present_within_rad;
        if excess <= 0.0 {
            return true;
        }
        let Some(axis) = nalgebra::Unit::try_new(n.cross(&to_cam), 1e-9).or_else(|| nalgebra::Unit::try_new(n.cross(&Vector3::z()), 1e-9))
        else {
            return true;
        };
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&axis, excess.min(self.options.present_speed_rad_s * w.dt));
        let centre = w.box_pose.translation.vector;
        let delta = Isometry3::from_parts(Translation3::from(centre - turn * centre), turn);
        // Not into the right hand that is backing off: wait until it is 2 cm clear of the box.
        let turned = [Obstacle::new(&w.box_size, &(delta * w.box_pose))];
        let right = crate::motion::distance::GroupDistances::measure(&w.obs.hands.shapes()[RIGHT], &turned, None);
        if right.0.iter().any(|&x| x < 0.02) {
            return false;
        }
        let (at, q) = (delta * self.base[LEFT], self.q[LEFT]);
        let clearance = self.left_clearance(&at, &q, w.fixed.all(), &w.obs.hands.shapes()[RIGHT]);
        let table_top = w.fixed.table_top_z();
        let box_low = lowest_z(&(delta * w.box_pose), &(w.box_size * 0.5));
        if clearance < 0.01 || box_low < table_top + 0.02 {
            return true;
        }
        self.motions[LEFT].follow(&delta);
        self.base[LEFT] = delta * self.base[LEFT];
        false
    }

    /// One tick of hand `h`'s grasp motion (avoiding the box, the table, the obstacles and the
    /// other hand), closing once at the preshape; its phase, `None` when no motion drives the hand.
    fn drive_grasp(&mut self, h: usize, w: &Now<'_>) -> Option<Phase> {
        if !self.active[h] {
            return None;
        }
        self.fill_obstacles(h, w);
        let lead = Lead {
            base: &self.measured_base[h],
            q: &self.measured_q[h],
            max_m: self.options.max_lead_m,
            max_rad: self.options.max_lead_rad,
            approach: true,
        };
        let m = &mut self.motions[h];
        let st = m.drive_grasp(&self.models[h], &self.obstacles, Some(lead), false, self.options.grasp_torque_nm, w.dt);
        self.status[h] = Some(st);
        (self.base[h], self.q[h], self.torque[h]) = (m.base, m.q, m.max_torque_nm);
        Some(st.phase)
    }

    /// The opening area on the face found (the configured one until then), box frame.
    fn area_in_box(&self) -> preshape_config::OpeningArea {
        let mut b = self.box_config.clone();
        if let Some(f) = self.found {
            b.opening_face = f;
        }
        b.opening_area()
    }

    /// The opening area on the face found (the configured one until then): world centre and
    /// outward normal.
    fn opening_area(&self, box_pose: &Isometry3<f64>) -> (Point3<f64>, Vector3<f64>) {
        let a = self.area_in_box();
        (box_pose * Point3::from(a.center), box_pose.rotation * Vector3::from(a.normal))
    }

    /// The opening area's flap with the box at `box_pose`.
    fn flap(&self, box_pose: &Isometry3<f64>) -> WorldFlap {
        WorldFlap::of(&self.area_in_box(), box_pose)
    }

    /// Hand `h`'s motion, from its commanded state, to `goal`; it drives the hand from now on.
    fn start_motion(&mut self, h: usize, goal: GraspGoal) {
        self.motions[h].retarget(self.base[h], self.q[h], goal);
        self.active[h] = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The planner's standing flap is the configuration's flap (`FlapEdge`) turned out of the
    /// face: its inner side lies at the crushed angle about the hinge, it spans the area, and the
    /// thumb's place under it (the face, a few millimetres up) is outside it.
    #[test]
    fn the_standing_flap_lies_on_the_hinge_at_the_crushed_angle() {
        let setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let mut b = setup.config.scene.box_.clone();
        for face in [preshape_config::Face::PosX, preshape_config::Face::NegZ, preshape_config::Face::PosY] {
            b.opening_face = face;
            let area = b.opening_area();
            let edge = area.flap();
            let box_pose = Isometry3::new(Vector3::new(0.5, -0.1, 0.2), Vector3::new(0.3, -0.2, 0.9));
            let flap = WorldFlap::of(&area, &box_pose);
            let angle = 0.35;
            let (pose, size) = flap.slab(angle, FLAP_SLAB_M);
            let inside = |p: &Point3<f64>| {
                let local = pose.inverse_transform_point(p);
                let h = size * 0.5;
                local.x.abs() <= h.x + 1e-9 && local.y.abs() <= h.y + 1e-9 && local.z.abs() <= h.z + 1e-9
            };
            let to_box = box_pose.inverse();
            for (s, t) in [(0.1, 0.0), (0.5, 0.5), (0.95, -0.9)] {
                // A point just inside the slab's inner side: at the crushed angle about the hinge.
                let turn = nalgebra::UnitQuaternion::from_axis_angle(&flap.axis, angle);
                let p = flap.hinge
                    + turn * flap.along * (s * flap.width_m)
                    + flap.axis.into_inner() * (t * flap.half_length_m)
                    + turn * flap.normal * 1e-6;
                assert!(inside(&p), "{face:?}: ({s}, {t}) of the flap is not in the slab");
                let a = edge.angle_of(&area, &(to_box * p).coords.into());
                assert!((a - angle).abs() < 0.01, "{face:?}: the slab stands at {a} rad, not {angle}");
                // Half way up between the face and the flap, where the thumb goes: free.
                let under = flap.hinge + flap.along * (s * flap.width_m) + flap.normal * (0.5 * s * flap.width_m * angle.tan());
                assert!(!inside(&under), "{face:?}: the face under the flap is in the slab");
            }
            // Beyond the free edge and beyond the ends of the hinge: free.
            let beyond = flap.hinge + turn_out(&flap, angle) * (flap.width_m + 0.003);
            assert!(!inside(&beyond), "{face:?}: the slab reaches past the free edge");
            let side = flap.hinge + flap.axis.into_inner() * (flap.half_length_m + 0.003);
            assert!(!inside(&side), "{face:?}: the slab reaches past the hinge's end");
        }
    }

    fn turn_out(flap: &WorldFlap, angle: f64) -> Vector3<f64> {
        nalgebra::UnitQuaternion::from_axis_angle(&flap.axis, angle) * flap.along
    }

    /// With the right hand on an arm, the camera search keeps to the views the arm reaches: on
    /// the shipped UR5 arms some are left out and the rest reached; a grasp the arm holds far from
    /// the camera's views is infeasible, naming the arm and the first view; a floating hand shows
    /// every view.
    #[test]
    fn the_search_keeps_to_the_views_the_holding_arm_reaches() {
        let setup = Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the UR5 arms' configuration");
        let (planner, scene) = (GraspPlanner::new(&setup), Scene::from_setup(&setup));
        let p = plan(&Procedure::load(setup.procedure_file()).expect("procedure"), &scene, &planner);
        let (_, pre) = p.preshapes[0].as_ref().expect("a right grasp");
        let c = &setup.config;
        let held = CameraSearch::new(pre.base, scene.box_pose, &scene.box_shape.size, &c.scene.camera, c.planner.search);
        let out = search::views_out_of_reach(&planner, &scene, &held).expect("the arm reaches some view");
        let solids = scene.fixed_solids();
        let arm = planner.arms[RIGHT].as_ref().expect("a right arm");
        for (n, &left_out) in out.iter().enumerate() {
            assert_eq!(arm.reach(&held.view(n), &solids, None).is_err(), left_out, "view {n}");
        }
        assert!(out.contains(&false), "{out:?}");

        // A grip with the hand's base 2 m from the box: the views, about the box, are beyond the arm.
        let far = Isometry3::translation(0.0, 2.0, 0.0) * pre.base;
        let held = CameraSearch::new(far, scene.box_pose, &scene.box_shape.size, &c.scene.camera, c.planner.search);
        let why = search::views_out_of_reach(&planner, &scene, &held).expect_err("out of reach").to_string();
        assert!(
            why.starts_with("the right arm (ur5) cannot show the box to the camera: it reaches none of the search's 12 views"),
            "{why}"
        );

        let floating = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let out = search::views_out_of_reach(&GraspPlanner::new(&floating), &Scene::from_setup(&floating), &held).expect("no arm");
        assert_eq!(out, [false; crate::task::search::VIEWS]);
    }
}

//! The motion to a planned grasp, tick by tick (paper section IV): the vector field of
//! [`crate::motion::vector_field`] driven through the stages, with stall detection and escape.
//!
//! 1. **Approach** a point backed off from the preshape along the preshaping box's palm normal
//!    (repulsion moves the base only);
//! 2. **Preshape**: the preshape's base pose and joint angles (repulsion to base and joints);
//! 3. **Done** when within tolerance (the grasp stage closes the fingers, [`Stage::Grasp`]).
//!
//! The field runs on the *commanded* state, which this controller integrates and sends as position
//! targets; the hand follows it. A moving target (the box carried by the other hand) is followed
//! by adding its motion to the goal each tick (the paper compensates the holding hand's command).
//! When no progress is made over a window ([`StallDetector`]), the controller escapes: up from
//! where the hand is, then over to the approach point at that height, then on; each escape is
//! counted and reported.
//!
//! # Real-time
//! [`GraspMotion::tick`] does not allocate.

use core::ops::Range;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_model::geometry::HandShapes;
use preshape_model::{Frames, HandModel, NQ};

use crate::motion::distance::Obstacle;
use crate::motion::vector_field::{Contact, FieldOptions, FieldReport, Motion, Stage, StallDetector, VectorField};

/// Where a grasp motion goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspGoal {
    /// The preshape: hand base pose and joint angles.
    pub base: Isometry3<f64>,
    pub q: [f64; NQ],
    /// The approach point: `base` backed off along the preshaping box's palm normal.
    pub via: Isometry3<f64>,
    /// Fingers the grasp uses, in `Finger` order (thumb, index, middle, ring).
    pub fingers: [bool; 4],
}

impl GraspGoal {
    /// The goal of a preshape for a preshaping box at `pb_world`, approached from `backoff_m`
    /// away along the palm normal.
    pub fn new(base: Isometry3<f64>, q: [f64; NQ], pb_world: &Isometry3<f64>, backoff_m: f64) -> Self {
        let back = pb_world.rotation * -Vector3::z() * backoff_m;
        Self { base, q, via: Isometry3::from_parts(Translation3::from(base.translation.vector + back), base.rotation), fingers: [true; 4] }
    }

    /// The same goal, closing only `fingers` in the grasp stage.
    pub fn with_fingers(mut self, fingers: &[preshape_model::Finger]) -> Self {
        self.fingers = [false; 4];
        for f in fingers {
            self.fingers[*f as usize] = true;
        }
        self
    }

    /// The goal moved rigidly by `delta` (world), as the object it belongs to moved.
    pub fn moved(&self, delta: &Isometry3<f64>) -> Self {
        Self { base: delta * self.base, q: self.q, via: delta * self.via, fingers: self.fingers }
    }
}

/// Where the motion is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Approach,
    Preshape,
    /// Escaping a stall: first up, then over to the approach point.
    Escape,
    /// At the preshape.
    Done,
    /// Closing the fingers along the internal forces (after [`GraspMotion::close`]).
    Grasp,
}

/// What a tick reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionStatus {
    pub phase: Phase,
    pub field: FieldReport,
    /// Stalls detected so far (each answered by an escape).
    pub escapes: u32,
}

/// The controller.
#[derive(Debug, Clone)]
pub struct GraspMotion {
    field: VectorField,
    stall: StallDetector,
    goal: GraspGoal,
    phase: Phase,
    /// Escape waypoints: up, then over.
    escape: [Option<Isometry3<f64>>; 2],
    escapes: u32,
    /// The commanded state.
    pub base: Isometry3<f64>,
    pub q: [f64; NQ],
    frames: Frames,
    shapes: HandShapes,
    motion: Motion,
    /// Distance at which a waypoint counts as reached, m.
    pub waypoint_tolerance_m: f64,
    /// The approach point is reached only with the base turned to within this of it, rad.
    pub waypoint_tolerance_rad: f64,
    /// Tolerances of "at the preshape".
    pub position_tolerance_m: f64,
    pub joint_tolerance_rad: f64,
    /// A preshape whose base is in place and whose joints have stopped within this of their goal
    /// (held off by the object's repulsion) counts as reached, rad.
    pub settled_joint_tolerance_rad: f64,
    /// The joints have settled when their error has not improved by 1% for this long, s.
    pub settle_window_s: f64,
    /// How long the joint error has not improved (see `settled_joint_tolerance_rad`), s, and the
    /// best.
    unimproved_s: f64,
    best_joint_error: f64,
    /// A preshape stalled within this base distance (and the settled joint tolerance) of its
    /// goal counts as reached, m.
    pub held_short_tolerance_m: f64,
    /// How far an escape goes up, m.
    pub escape_height_m: f64,
    /// The way out the escapes take (see [`Self::escape_direction`]), and the point the escape
    /// under way goes out to (until it gets there).
    escape_way: usize,
    escape_out: Option<Vector3<f64>>,
    /// Joint torque limit of the grasp stage for the bridge, N m (0: the bridge's default).
    pub max_torque_nm: f64,
    /// Whether the influences are fitted to the goal (on the first tick, and again once the goal
    /// has followed its object by [`REFIT_AFTER_M`]: the object moved, what lies around the goal
    /// did not).
    fitted: bool,
    /// How far the goal has followed its object since the influences were fitted, m.
    followed_m: f64,
}

/// The goal refits its influences after following its object this far, m: a box that creeps in the
/// other hand carries the goal toward that hand, and an influence fitted where the hand was would
/// hold the hand short of its goal.
const REFIT_AFTER_M: f64 = 0.002;

/// How far from its base a hand's turn is measured for progress, m (about a fingertip's reach).
const TURN_REACH_M: f64 = 0.1;

/// How far a grasp's command may run ahead of the measured hand (see [`GraspMotion::limit_lead`]).
#[derive(Debug, Clone, Copy)]
pub struct Lead<'a> {
    pub base: &'a Isometry3<f64>,
    pub q: &'a [f64; NQ],
    pub max_m: f64,
    pub max_rad: f64,
    /// Bounded in the approach too, not only in the preshape: for motions whose approach passes
    /// close by what the hand must not touch (a grasp's, the opening's past the standing flap).
    pub approach: bool,
}

/// The motion's tolerances and windows: `[planner.motion]` of the configuration.
pub use preshape_config::tunables::MotionOptions;

impl GraspMotion {
    /// A motion of `model` from the commanded state (`base`, `q`) to `goal` (allocates; setup).
    /// Its tolerances and windows are [`MotionOptions::default`]'s; [`Self::with_options`] sets
    /// the configured ones.
    pub fn new(model: &HandModel, options: FieldOptions, base: Isometry3<f64>, q: [f64; NQ], goal: GraspGoal) -> Self {
        let d = MotionOptions::default();
        Self {
            field: VectorField::new(options, model.collision_links().len()),
            stall: StallDetector::new(d.stall_window_s, d.stall_min_progress, d.stall_floor_m),
            goal,
            phase: Phase::Approach,
            escape: [None; 2],
            escapes: 0,
            base,
            q,
            frames: model.new_frames(),
            shapes: HandShapes::new(model),
            motion: Motion::default(),
            waypoint_tolerance_m: d.waypoint_tolerance_m,
            waypoint_tolerance_rad: d.waypoint_tolerance_rad,
            position_tolerance_m: d.position_tolerance_m,
            joint_tolerance_rad: d.joint_tolerance_rad,
            settled_joint_tolerance_rad: d.settled_joint_tolerance_rad,
            settle_window_s: d.settle_window_s,
            unimproved_s: 0.0,
            best_joint_error: f64::INFINITY,
            held_short_tolerance_m: d.held_short_tolerance_m,
            escape_height_m: d.escape_height_m,
            escape_way: 0,
            escape_out: None,
            max_torque_nm: 0.0,
            fitted: false,
            followed_m: 0.0,
        }
    }

    /// One tick of the grasp: the motion to the preshape through the field (the object is
    /// obstacle 0, its target), then, once there, closing along the internal forces with the joint
    /// torque limit `torque_nm`. `lead` keeps the command at most that far ahead of the measured
    /// hand (see [`Self::limit_lead`]); `thumb_touching` is the thumb's contact as sensed. The one
    /// grasp driver of grasp mode and the sequencer.
    ///
    /// # Real-time
    /// No allocation.
    pub fn drive_grasp(
        &mut self,
        model: &HandModel,
        obstacles: &[Obstacle],
        lead: Option<Lead<'_>>,
        thumb_touching: bool,
        torque_nm: f64,
        dt: f64,
    ) -> MotionStatus {
        if let Some(l) = lead {
            self.limit_lead(&l);
        }
        let st = self.tick(model, obstacles, 0..1, Contact::None, thumb_touching, dt);
        if st.phase == Phase::Done {
            self.close(torque_nm);
        }
        st
    }

    /// The motion with the tolerances and windows of `o` (`[planner.motion]`).
    pub fn with_options(mut self, o: &MotionOptions) -> Self {
        self.stall = StallDetector::new(o.stall_window_s, o.stall_min_progress, o.stall_floor_m);
        self.waypoint_tolerance_m = o.waypoint_tolerance_m;
        self.waypoint_tolerance_rad = o.waypoint_tolerance_rad;
        self.position_tolerance_m = o.position_tolerance_m;
        self.joint_tolerance_rad = o.joint_tolerance_rad;
        self.settled_joint_tolerance_rad = o.settled_joint_tolerance_rad;
        self.settle_window_s = o.settle_window_s;
        self.held_short_tolerance_m = o.held_short_tolerance_m;
        self.escape_height_m = o.escape_height_m;
        self
    }

    /// The same motion toward a new `goal` from the commanded state (`base`, `q`), as if new,
    /// without allocating (the sequencer's next step on the tick).
    pub fn retarget(&mut self, base: Isometry3<f64>, q: [f64; NQ], goal: GraspGoal) {
        self.goal = goal;
        (self.base, self.q) = (base, q);
        self.phase = Phase::Approach;
        (self.escape, self.escapes) = ([None; 2], 0);
        (self.escape_way, self.escape_out) = (0, None);
        self.motion = Motion::default();
        (self.unimproved_s, self.best_joint_error) = (0.0, f64::INFINITY);
        self.max_torque_nm = 0.0;
        self.fitted = false;
        self.stall.reset();
    }

    /// Starts the grasp stage: the fingers close along the internal-force directions from the
    /// preshape until the joint torque limit `max_torque_nm` stops them on the object (the limit
    /// goes to the bridge in the command: a holding grasp uses a small one, a crush a larger one).
    pub fn close(&mut self, max_torque_nm: f64) {
        self.phase = Phase::Grasp;
        self.max_torque_nm = max_torque_nm;
    }

    /// Restarts from the commanded state (`base`, `q`), e.g. the first measured state.
    pub fn reset(&mut self, base: Isometry3<f64>, q: [f64; NQ]) {
        self.base = base;
        self.q = q;
        self.phase = Phase::Approach;
        self.escape = [None; 2];
        self.stall.reset();
    }

    /// The velocity the last tick commanded (integrated into `base` and `q`).
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// Where the motion is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn goal(&self) -> &GraspGoal {
        &self.goal
    }

    /// Follows a goal that moved (the box carried by the other hand moved by `delta`). Near the
    /// object (preshape, at it, closing) the commanded base moves with it too: the paper adds the
    /// holding hand's motion to the approaching hand's command, so the hand keeps its pose
    /// relative to the moving box and the field only corrects what is left.
    pub fn follow(&mut self, delta: &Isometry3<f64>) {
        self.goal = self.goal.moved(delta);
        self.followed_m += delta.translation.vector.norm();
        if self.followed_m > REFIT_AFTER_M {
            self.fitted = false;
        }
        for w in self.escape.iter_mut().flatten() {
            *w = delta * *w;
        }
        if matches!(self.phase, Phase::Preshape | Phase::Done | Phase::Grasp) {
            self.base = delta * self.base;
        }
    }

    /// Keeps the commanded state near the measured one (`lead`) while the hand closes in on the
    /// object (the preshape stage, and with `lead.approach` the approach too): the base at most
    /// `max_m` and `max_rad` ahead, each joint at most `max_rad` ahead. The field measures
    /// distances on the commanded state; with the lead bounded they are the hand's to within it,
    /// however the hand lags its command (in MuJoCo an arm lags by a centimetre at full speed).
    pub fn limit_lead(&mut self, lead: &Lead<'_>) {
        let bounded = match self.phase {
            Phase::Preshape => true,
            Phase::Approach => lead.approach,
            Phase::Escape | Phase::Grasp | Phase::Done => false,
        };
        if !bounded {
            return;
        }
        // The measured base stepped toward the command by at most the lead.
        self.base = preshape_model::motion::step_pose_toward(lead.base, &self.base, lead.max_m, lead.max_rad).0;
        for (q, m) in self.q.iter_mut().zip(lead.q) {
            *q = q.clamp(m - lead.max_rad, m + lead.max_rad);
        }
    }

    /// Where the next escape goes (a unit vector). Up first (over what is in the way; again and
    /// higher while the escapes get out); when an escape stalls before it got out, the next way
    /// of: up and away from the obstacles, away alone, sideways of the way to the goal (either
    /// side), down, so a hand under a box or beside the other hand finds a way out.
    fn escape_direction(&self, here: &Vector3<f64>) -> Vector3<f64> {
        let away = self.field.away();
        let to_goal = self.goal.via.translation.vector - here;
        let side = Vector3::z().cross(&to_goal).try_normalize(1e-9).unwrap_or_else(Vector3::y);
        let candidates = [Vector3::z(), Vector3::z() + away, Vector3::new(away.x, away.y, 0.0), side, -side, -Vector3::z() + away * 0.5];
        (0..candidates.len())
            .map(|i| candidates[(self.escape_way + i) % candidates.len()])
            .find_map(|c| c.try_normalize(1e-6))
            .unwrap_or_else(Vector3::z)
    }

    /// One tick of `dt` seconds: updates the commanded state (`self.base`, `self.q`).
    ///
    /// # Real-time
    /// No allocation.
    pub fn tick(
        &mut self,
        model: &HandModel,
        obstacles: &[Obstacle],
        targets: Range<usize>,
        contact: Contact,
        thumb_touching: bool,
        dt: f64,
    ) -> MotionStatus {
        if !self.fitted {
            model.forward(&self.goal.base, &self.goal.q, &mut self.frames);
            self.shapes.update(model, &self.frames);
            self.field.fit_influence(&self.shapes, obstacles, targets.clone());
            self.fitted = true;
            self.followed_m = 0.0;
        }
        model.forward(&self.base, &self.q, &mut self.frames);
        self.shapes.update(model, &self.frames);
        let here = self.base.translation.vector;
        self.pass_waypoints(&here);
        let (stage, target_base) = match self.phase {
            Phase::Approach => (Stage::Approach, self.goal.via),
            Phase::Escape => (Stage::Approach, self.escape[0].unwrap_or(self.goal.via)),
            Phase::Preshape | Phase::Done => (Stage::Preshape, self.goal.base),
            Phase::Grasp => (Stage::Grasp, self.goal.base),
        };
        let goal_q = self.goal.q;
        self.field.closing_fingers = self.goal.fingers;
        let report = self.field.step(
            model,
            &self.frames,
            &self.shapes,
            &self.q,
            &target_base,
            &goal_q,
            stage,
            contact,
            obstacles,
            targets,
            thumb_touching,
            &mut self.motion,
        );
        self.settle(&report, dt);
        self.watch_stall(&report, &here, dt);
        self.integrate(model, dt);
        MotionStatus { phase: self.phase, field: report, escapes: self.escapes }
    }

    /// The approach point or an escape's waypoint passed: on to the next phase.
    fn pass_waypoints(&mut self, here: &Vector3<f64>) {
        match self.phase {
            Phase::Approach
                if (self.goal.via.translation.vector - here).norm() < self.waypoint_tolerance_m
                    && self.goal.via.rotation.angle_to(&self.base.rotation) < self.waypoint_tolerance_rad =>
            {
                self.phase = Phase::Preshape;
                self.stall.reset();
            }
            Phase::Escape => {
                if let Some(w) = self.escape[0]
                    && (w.translation.vector - here).norm() < self.waypoint_tolerance_m
                {
                    self.escape = [self.escape[1], None];
                    self.escape_out = None;
                    self.stall.reset();
                    if self.escape[0].is_none() {
                        self.phase = Phase::Approach;
                    }
                }
            }
            _ => {}
        }
    }

    /// At the preshape's base pose: done once the joints are within tolerance, or settled (no
    /// improvement of the joint error by 1% for the settle window) near enough.
    fn settle(&mut self, report: &FieldReport, dt: f64) {
        let at_base = self.phase == Phase::Preshape && report.base_error_m < self.position_tolerance_m;
        if !at_base {
            (self.unimproved_s, self.best_joint_error) = (0.0, f64::INFINITY);
            return;
        }
        if report.joint_error_rad < 0.99 * self.best_joint_error {
            self.best_joint_error = report.joint_error_rad;
            self.unimproved_s = 0.0;
        } else {
            self.unimproved_s += dt;
        }
        let settled = self.unimproved_s + 0.5 * dt >= self.settle_window_s && report.joint_error_rad < self.settled_joint_tolerance_rad;
        if report.joint_error_rad < self.joint_tolerance_rad || settled {
            self.phase = Phase::Done;
        }
    }

    /// A stalled motion: held short but turned as planned, it goes on; otherwise it escapes.
    fn watch_stall(&mut self, report: &FieldReport, here: &Vector3<f64>, dt: f64) {
        // Turning in place is progress too: the base's turn counts as the motion of a point a
        // hand's reach from its base (a hand that has reached the approach point and still turns
        // toward its preshape is not stalled).
        let error = report.base_error_m + TURN_REACH_M * report.base_angle_rad + 0.02 * report.joint_error_rad;
        let stalled = !matches!(self.phase, Phase::Done | Phase::Grasp) && self.stall.update(error, dt);
        if !stalled {
            return;
        }
        if self.phase == Phase::Approach
            && report.base_error_m < 3.0 * self.waypoint_tolerance_m
            && report.base_angle_rad < self.waypoint_tolerance_rad
        {
            // Held a little short of the approach point (by the table's repulsion, say), turned as
            // planned: it has done its work; go on to the preshape rather than escape. (Not
            // turned: a preshape that turns the hand as it slides in sweeps the fingertips through
            // what they were to slide along; in MuJoCo the opening's thumb, 25 degrees short of its
            // turn, pushed the box out of the other hand.)
            self.phase = Phase::Preshape;
            self.stall.reset();
        } else if self.phase == Phase::Preshape
            && report.base_error_m < self.held_short_tolerance_m
            && report.joint_error_rad < self.settled_joint_tolerance_rad
        {
            // Held a few millimetres short of the preshape by the object's repulsion (the
            // damper's safety distance keeps a link off a box that moved since the plan): close
            // from here; going away and back would end here again.
            self.phase = Phase::Done;
        } else {
            self.start_escape(here);
        }
    }

    /// An escape from a stall: out along [`Self::escape_direction`], then over (or straight to)
    /// the approach point.
    fn start_escape(&mut self, here: &Vector3<f64>) {
        if self.phase == Phase::Escape && self.escape_out.is_some() {
            // This way out is blocked: the next.
            self.escape_way += 1;
        }
        let d = self.escape_direction(here);
        self.escapes += 1;
        let out = here + d * self.escape_height_m;
        let v = self.goal.via.translation.vector;
        // Over the approach point when the escape went up; straight to it otherwise.
        let over = if d.z > 0.3 { Vector3::new(v.x, v.y, out.z.max(v.z)) } else { v };
        self.escape_out = Some(out);
        self.escape = [
            Some(Isometry3::from_parts(Translation3::from(out), self.base.rotation)),
            Some(Isometry3::from_parts(Translation3::from(over), self.goal.via.rotation)),
        ];
        self.phase = Phase::Escape;
    }

    /// The commanded state integrated over `dt` along the field's motion, within the joint limits.
    fn integrate(&mut self, model: &HandModel, dt: f64) {
        let m = &self.motion;
        self.base = Isometry3::from_parts(
            Translation3::from(self.base.translation.vector + m.base_linear * dt),
            UnitQuaternion::from_scaled_axis(m.base_angular * dt) * self.base.rotation,
        );
        for &i in model.actuated() {
            self.q[i] += m.qd[i] * dt;
        }
        model.clamp_to_limits(&mut self.q);
    }
}

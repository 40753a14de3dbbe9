//! Task-level recovery: the box opening as it runs next to a robot, where the box can slip out of
//! a hand and the bridge can restart under it.
//!
//! [`Task`] wraps the [`Sequencer`]. Every tick it checks what a step relies on beyond its own
//! checks:
//! - **the world is continuous**: the bridge that sends the states is the one the task started
//!   with (a restarted bridge is seen by its new generation of the state services and its `seq`
//!   starting over; the planner loop tells [`Task::tick`]); a restarted simulator puts the box back
//!   on the table, a restarted driver may have dropped it;
//! - **the box is held by the hand that should hold it** (the sequencer's own watch: the right
//!   hand from the grasp to the hand-over, the left hand after it; [`Sequencer::dropped_the_box`]);
//! - **the box is where the step expects it**: until the first grasp closes, where the grasp was
//!   planned for (within 15 mm and 0.15 rad); at start, where the configuration puts it (a
//!   restarted planner next to a moved box plans for where the camera sees it; one that finds
//!   the box held in the air has the hand that holds it put it down on the table below, open and
//!   rise (a hand that holds it from below lowers it until the hand is just above the table,
//!   opens and slides out from under it), and then plans for where it lies).
//!
//! On a violation both hands hold at once (the same tick), for
//! `planner.sequencer.recovery_hold_s` of unbroken states (after a drop both hands then open and
//! back off 10 cm; after a drop or a put-down both go back to where the configuration starts
//! them, so the new plan starts as planned); then the task starts over from what is observed: the procedure is planned again for the box where the camera sees it now (its
//! position, its yaw, the face it rests on; the opening area on the face the camera found, if it
//! did), and runs from step 1. A box the camera does not see, one that lies tilted, off the table
//! or out of every grasp, or a violation past `planner.sequencer.max_restarts`, fails the task
//! with the reason. [`Task::events`] tells what was detected and what was done, for the log and
//! the status.
//!
//! # Two machines, layered
//! Recovery is the outer machine, the [`Sequencer`] the inner one, and a reader can take them
//! one at a time. Each tick [`Task::tick`] is in exactly one of: **failed** (both hands hold);
//! **putting down or going home** (a `PutDown` phase drives both hands itself; the sequencer
//! only senses); **holding after a violation** (both hands hold, the sequencer does not run);
//! **running** (the sequencer's step runs and commands the hands, its own steps and failures
//! unchanged). A violation moves running to holding; the hold ends in a put-down or straight in a
//! new sequencer (the task started over); a put-down ends in a new sequencer.
//!
//! # Real-time
//! A tick without a violation is the sequencer's tick (no allocation). Detecting a violation
//! allocates its message; the replan after the hold allocates and takes milliseconds (as long as
//! the plan at start-up), once per recovery, while both hands hold.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_config::{Face, Setup};
use preshape_interfaces::{Command, RIGHT};
use preshape_model::NQ;
use preshape_model::wire::{command_hold, command_position, seen_box};

use crate::motion::distance::FixedObstacles;
use crate::motion::grasp_motion::Phase;
use crate::sensing::BoxTracker;
use crate::task::sequencer::{Observed, Sequencer, Step};

/// A box tilted more than this from resting flat on one of its faces cannot be planned for, rad.
const MAX_TILT_RAD: f64 = 0.17;

/// At start, a box this far (m) or this much turned (rad) from the configuration's pose is
/// planned for where the camera sees it; one whose lowest corner stands this far above the table
/// (m) is not resting on it.
const START_MOVED_M: f64 = 0.01;
const START_TURNED_RAD: f64 = 0.1;
const START_OFF_TABLE_M: f64 = 0.01;

/// Putting a held box down: the speed the hand lowers it and rises after, m/s; the box counts as
/// down this near the table, m; and it must be down within this, s.
const PUT_DOWN_SPEED_M_S: f64 = 0.04;
const PUT_DOWN_M: f64 = 0.003;
const PUT_DOWN_S: f64 = 15.0;
/// A hand group this near the box touches it, m.
const GRIP_M: f64 = 0.005;
/// Lowering stops when the holding hand's lowest link is this far above the table, m.
const HAND_CLEARANCE_M: f64 = 0.008;
/// A hand sliding out from under a box is out when every group is this far from it, m; it
/// slides at most `SLIDE_M`.
const SLIDE_CLEAR_M: f64 = 0.02;
const SLIDE_M: f64 = 0.2;
/// Going home: the hands' speed, m/s and rad/s, how near counts as there, m and rad, and how
/// long it may take before the task starts over from wherever they got, s.
const HOME_SPEED_M_S: f64 = 0.08;
const HOME_SPEED_RAD_S: f64 = 0.5;
const HOME_NEAR_M: f64 = 0.002;
const HOME_NEAR_RAD: f64 = 0.02;
const HOME_S: f64 = 20.0;

/// Where putting the box down (or backing off from a dropped one) is.
#[derive(Debug, Clone)]
enum PutDown {
    /// After a drop: both hands open and back off 10 cm up and away from the box (commanded
    /// `bases`), then go home, and the task starts over after `violation`.
    Withdraw { bases: [Isometry3<f64>; 2], violation: Violation, t: f64 },
    /// Sensing which hand holds it (one tick).
    Choosing,
    /// The other hand opens its fingers and backs off 10 cm along `away` (to `other`), out of
    /// the way of the box going down; the holding hand holds (`base`, joints `q`).
    Clear { held: Held, away: Vector3<f64>, t: f64 },
    /// The holding hand carries the box above where the configuration placed it (clear of the
    /// obstacles); the other stays clear.
    Carry { held: Held, t: f64 },
    /// The holding hand lowers the box; the other stays clear.
    Lower { held: Held, t: f64 },
    /// On the table, or as low as the hand can go (a hand that holds the box from below stops
    /// with its lowest link `HAND_CLEARANCE_M` above the table): the fingers open.
    Open { hand: usize, base: Isometry3<f64>, t: f64 },
    /// The box still rests on the open hand (it held it from below): the hand slides out from
    /// under it along `away` (horizontal, from the box toward the hand's base), and the box
    /// drops the last centimetres onto the table.
    Slide { hand: usize, base: Isometry3<f64>, away: Vector3<f64>, t: f64 },
    /// The open hand rises 10 cm.
    Rise { hand: usize, base: Isometry3<f64>, t: f64 },
    /// Both hands, open, go back to where the configuration starts them (up to the higher of
    /// the two heights first, then over, then down: `stage` 0, 1, 2), so the task starts over as
    /// it was planned to start, with neither hand in the other's way; then it starts over
    /// (after `violation`, or after the box was put down).
    Home { bases: [Isometry3<f64>; 2], stage: [u8; 2], violation: Option<Violation>, t: f64 },
}

/// The box in one hand while it is put down: the holding `hand` at `base` with joints `q` (held
/// there), the other hand's base `other` (open, out of the way).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held {
    hand: usize,
    base: Isometry3<f64>,
    q: [f64; NQ],
    other: Isometry3<f64>,
}

/// Before the first grasp closes, a box this far (m) or this much turned (rad) from where the
/// grasp was planned is planned for again.
const MOVED_M: f64 = 0.015;
const MOVED_RAD: f64 = 0.15;

/// What was violated.
#[derive(Debug, Clone, PartialEq)]
pub enum Violation {
    /// The bridge restarted: its states come from a new writer (another generation, or `seq`
    /// numbered afresh).
    BridgeRestarted { last_seq: u64, new_seq: u64 },
    /// The box left the hand that held it (the sequencer's failure says which and in what step).
    BoxDropped { why: String },
    /// The box is not where the first grasp was planned for any more, before the hand reached it
    /// (pushed, knocked): m and rad from the planned pose.
    BoxMoved { moved_m: f64, turned_rad: f64 },
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::BridgeRestarted { last_seq, new_seq } => {
                write!(f, "the bridge restarted (states went from seq {last_seq} to a new writer at seq {new_seq})")
            }
            Violation::BoxDropped { why } => write!(f, "the box was dropped: {why}"),
            Violation::BoxMoved { moved_m, turned_rad } => write!(
                f,
                "the box moved {:.0} mm and {:.0} degrees from where the grasp was planned, before the hand reached it",
                moved_m * 1e3,
                turned_rad.to_degrees()
            ),
        }
    }
}

/// A violation being recovered from: both hands hold until the states have run on unbroken for
/// the hold time.
#[derive(Debug)]
struct Holding {
    violation: Violation,
    /// The step that was running when it was detected.
    step: Step,
    held_s: f64,
}

/// The box opening with recovery; the planner loop's task mode.
#[derive(Debug)]
pub struct Task {
    sequencer: Sequencer,
    /// The configuration the task was first planned from; a restart changes only the box.
    setup: Setup,
    holding: Option<Holding>,
    restarts: u32,
    /// Detections and what was done about them, counted; the last one's words.
    events: u32,
    last_event: String,
    /// Why the task failed, when recovery could not help (else the sequencer's failure).
    failure: Option<String>,
    /// The box's first sighting was compared with where the plan expects it.
    checked_start: bool,
    /// The box pose the running sequencer was planned for.
    planned_box: Isometry3<f64>,
    /// Putting down a box found held in the air at start, or backing off from a dropped one.
    put_down: Option<PutDown>,
    /// The box from the camera's reports and the holding hand's motion.
    tracker: BoxTracker,
    /// The step reported meanwhile (the one that ran when the violation was detected).
    paused: Option<Step>,
}

impl Task {
    /// Plans the task of `setup` (allocates; setup).
    pub fn new(setup: &Setup) -> Result<Self, crate::task::sequencer::TaskError> {
        let sequencer = Sequencer::new(setup, setup.sequencer_options())?;
        Ok(Self {
            sequencer,
            setup: setup.clone(),
            holding: None,
            restarts: 0,
            events: 0,
            last_event: String::new(),
            failure: None,
            checked_start: false,
            planned_box: setup.config.scene.box_pose(),
            put_down: None,
            tracker: BoxTracker::default(),
            paused: None,
        })
    }

    /// The running sequencer (a new one after each restart).
    pub fn sequencer(&self) -> &Sequencer {
        &self.sequencer
    }

    /// The step: the sequencer's, [`Step::Failed`] once recovery gave up. While holding after a
    /// violation, the step that was running when it was detected.
    pub fn step(&self) -> Step {
        match (&self.failure, &self.holding, self.paused) {
            (Some(_), _, _) => Step::Failed,
            (None, Some(h), _) => h.step,
            (None, None, Some(step)) => step,
            (None, None, None) => self.sequencer.step(),
        }
    }

    /// Why the task failed.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref().or(self.sequencer.failure())
    }

    /// Whether both hands hold after a violation, waiting to start over (or one puts the box
    /// down first).
    pub fn recovering(&self) -> bool {
        self.holding.is_some() || self.put_down.is_some()
    }

    /// How often the task started over.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// How many detections and recoveries happened, and the words of the last one (for the log:
    /// log when the count changes).
    pub fn events(&self) -> (u32, &str) {
        (self.events, &self.last_event)
    }

    fn event(&mut self, what: String) {
        self.events += 1;
        self.last_event = what;
    }

    /// One tick. `world_restarted` is the planner loop's finding that the states come from a
    /// restarted bridge (with the last `seq` before it and the first after).
    ///
    /// The box is read from the camera through the [`BoxTracker`] (fed which hands hold it as
    /// last sensed): everything below, the sequencer and recovery, sees the tracker's estimate
    /// as the camera's report.
    pub fn tick(
        &mut self,
        obs: &Observed<'_>,
        fixed: &FixedObstacles,
        dt: f64,
        world_restarted: Option<(u64, u64)>,
        cmd: &mut Command,
    ) -> Step {
        let est = self.sequencer.estimate();
        let (holds, pressing) = (est.holds(), est.pressing_near_box());
        let objects = *self.tracker.update(obs.objects, obs.hands, obs.joints.header.stamp_ns, holds, pressing);
        let believed = Observed { objects: &objects, ..*obs };
        self.tick_believed(&believed, fixed, dt, world_restarted, cmd)
    }

    /// The box as the planner believes it now (the tracker's estimate), when it is known.
    pub fn box_estimate(&self) -> Option<Isometry3<f64>> {
        self.tracker.estimate()
    }

    fn tick_believed(
        &mut self,
        obs: &Observed<'_>,
        fixed: &FixedObstacles,
        dt: f64,
        world_restarted: Option<(u64, u64)>,
        cmd: &mut Command,
    ) -> Step {
        if self.failure.is_some() {
            command_hold(cmd);
            return Step::Failed;
        }
        if !self.checked_start && obs.objects.camera.box_visible == 1 {
            self.checked_start = true;
            if let Err(why) = self.check_start(obs) {
                self.failure = Some(why.clone());
                self.event(why);
                command_hold(cmd);
                return Step::Failed;
            }
        }
        if let Some(phase) = self.put_down.take() {
            match self.put_down(phase, obs, fixed, dt, cmd) {
                Ok(next) => self.put_down = next,
                Err(why) => {
                    self.failure = Some(why.clone());
                    self.event(why);
                    command_hold(cmd);
                    return Step::Failed;
                }
            }
            if self.put_down.is_some() {
                return self.step();
            }
        }
        if let Some((last_seq, new_seq)) = world_restarted {
            let step = self.step();
            self.detect(Violation::BridgeRestarted { last_seq, new_seq }, step);
        }
        self.check_box_where_planned(obs);
        if self.holding.is_none() && self.failure.is_none() {
            let before = self.sequencer.step();
            let step = self.sequencer.tick(obs, fixed, dt, cmd);
            if step != Step::Failed || !self.sequencer.dropped_the_box() {
                return step;
            }
            let why = self.sequencer.failure().unwrap_or("the box left the hand").to_owned();
            self.detect(Violation::BoxDropped { why }, before);
        }
        command_hold(cmd);
        self.hold_then_recover(obs, dt);
        self.step()
    }

    /// Until the first grasp closes: a box moved or turned from where the grasp was planned is a
    /// violation.
    fn check_box_where_planned(&mut self, obs: &Observed<'_>) {
        if self.holding.is_some() || self.failure.is_some() || self.sequencer.step() != Step::Grasp {
            return;
        }
        let reaching =
            self.sequencer.motion_status(RIGHT).is_some_and(|m| matches!(m.phase, Phase::Approach | Phase::Preshape | Phase::Escape));
        if let Some(pose) = seen_box(obs.objects)
            && reaching
        {
            let moved_m = (pose.translation.vector - self.planned_box.translation.vector).norm();
            let turned_rad = pose.rotation.angle_to(&self.planned_box.rotation);
            if moved_m > MOVED_M || turned_rad > MOVED_RAD {
                self.detect(Violation::BoxMoved { moved_m, turned_rad }, Step::Grasp);
            }
        }
    }

    /// While a violation holds both hands: once the hold lasted `recovery_hold_s`, a dropped box
    /// is backed off from (then the hands go home), anything else starts the task over.
    fn hold_then_recover(&mut self, obs: &Observed<'_>, dt: f64) {
        let hold_s = self.sequencer_hold_s();
        let Some(h) = &mut self.holding else { return };
        h.held_s += dt;
        if h.held_s < hold_s {
            return;
        }
        let violation = h.violation.clone();
        if matches!(violation, Violation::BoxDropped { .. }) {
            // The hand that let it fall is still about where the box was: both hands open and
            // back off 10 cm, up and away from the box, before the new grasp comes for it.
            let bases = [0, 1].map(|k| measured_base(obs, k).unwrap_or_else(Isometry3::identity));
            self.paused = Some(h.step);
            self.holding = None;
            self.put_down = Some(PutDown::Withdraw { bases, violation, t: 0.0 });
            return;
        }
        self.holding = None;
        self.restart(obs, violation);
    }

    /// Starts the task over from what is observed after `violation` (or fails, saying why).
    fn restart(&mut self, obs: &Observed<'_>, violation: Violation) {
        self.paused = None;
        match self.start_over(obs) {
            Ok(()) => {
                self.restarts += 1;
                let what = format!("after {violation}: the task starts over from step 1 (restart {})", self.restarts);
                self.event(what);
            }
            Err(why) => {
                let what = format!("after {violation}: cannot start over: {why}");
                self.failure = Some(what.clone());
                self.event(what);
            }
        }
    }

    /// At the first sight of the box: where the plan expects it (the configuration's pose, or
    /// where the last restart planned for)? A planner (re)started next to a box that was moved
    /// plans again for where the camera sees it; one that stands anywhere but on the table (in a
    /// hand) cannot be started from.
    fn check_start(&mut self, obs: &Observed<'_>) -> Result<(), String> {
        let Some(pose) = seen_box(obs.objects) else { return Ok(()) };
        let planned = self.setup.config.scene.box_pose();
        let moved_m = (pose.translation.vector - planned.translation.vector).norm();
        let turned = pose.rotation.angle_to(&planned.rotation);
        if moved_m <= START_MOVED_M && turned <= START_TURNED_RAD {
            return Ok(());
        }
        let above = self.box_above_table(obs);
        if above > START_OFF_TABLE_M {
            // Held in the air (a planner restarted mid-task): put it down first.
            self.put_down = Some(PutDown::Choosing);
            self.event(format!(
                "at start the box is {:.0} mm above the table, held in a hand: putting it down, then planning for where it lies",
                above * 1e3
            ));
            return Ok(());
        }
        self.start_over(obs).map_err(|why| format!("at start the box is not where the configuration puts it, and {why}"))?;
        self.event(format!(
            "at start the box is {:.0} mm and {:.0} degrees from where the configuration puts it: planned for where the camera sees it",
            moved_m * 1e3,
            turned.to_degrees()
        ));
        Ok(())
    }

    /// How far the box's lowest corner stands above the table top, m.
    fn box_above_table(&self, obs: &Observed<'_>) -> f64 {
        let Some(pose) = seen_box(obs.objects) else { return 0.0 };
        let size = Vector3::from(obs.objects.box_size_m);
        preshape_model::geometry::lowest_z(&pose, &(size * 0.5)) - self.table_top_z()
    }

    fn table_top_z(&self) -> f64 {
        self.setup.config.scene.table.top_center_m[2]
    }

    /// One tick of putting the box down: the other hand opens and backs off 10 cm, then the hand
    /// that holds the box (as the sequencer's estimate senses it) carries it above where the
    /// configuration placed it (a place clear of the obstacles) and lowers it onto the table,
    /// opens its fingers and rises 10 cm; then the task is planned for where the box lies. Each
    /// phase is a method below; each returns the next phase (`None` when done).
    fn put_down(
        &mut self,
        phase: PutDown,
        obs: &Observed<'_>,
        fixed: &FixedObstacles,
        dt: f64,
        cmd: &mut Command,
    ) -> Result<Option<PutDown>, String> {
        let next = match phase {
            PutDown::Withdraw { bases, violation, t } => self.withdraw_from_drop(bases, violation, t, obs, dt, cmd),
            PutDown::Choosing => self.choose_holding_hand(obs, fixed, dt, cmd)?,
            PutDown::Clear { mut held, away, t } => {
                command_hold(cmd);
                command_position(&mut cmd.hands[held.hand], &held.base, &held.q, 0.0);
                let o = held.other;
                held.other = self.open_hand_at(1 - held.hand, o.translation.vector + away * (PUT_DOWN_SPEED_M_S * dt), &o, cmd);
                if t > 0.1 / PUT_DOWN_SPEED_M_S { PutDown::Carry { held, t: 0.0 } } else { PutDown::Clear { held, away, t: t + dt } }
            }
            PutDown::Carry { held, t } => self.carry(held, t, obs, dt, cmd),
            PutDown::Lower { held, t } => self.lower(held, t, obs, fixed, dt, cmd)?,
            PutDown::Open { hand, base, t } => {
                command_hold(cmd);
                self.open_hand_at(hand, base.translation.vector, &base, cmd);
                if t <= 1.0 {
                    PutDown::Open { hand, base, t: t + dt }
                } else if self.box_above_table(obs) <= PUT_DOWN_M {
                    PutDown::Rise { hand, base, t: 0.0 }
                } else {
                    let away = level_away(&base.translation.vector, &box_at_or(obs, &base.translation.vector));
                    PutDown::Slide { hand, base, away, t: 0.0 }
                }
            }
            PutDown::Slide { hand, base, away, t } => {
                command_hold(cmd);
                let est = self.sequencer.sense(obs, fixed);
                let clear = est.hands[hand].to_box_m.iter().all(|&d| d > SLIDE_CLEAR_M);
                if clear || self.box_above_table(obs) <= PUT_DOWN_M || t > SLIDE_M / PUT_DOWN_SPEED_M_S {
                    PutDown::Rise { hand, base, t: 0.0 }
                } else {
                    let base = self.open_hand_at(hand, base.translation.vector + away * (PUT_DOWN_SPEED_M_S * dt), &base, cmd);
                    PutDown::Slide { hand, base, away, t: t + dt }
                }
            }
            PutDown::Rise { hand, base, t } => {
                command_hold(cmd);
                if t > 0.1 / PUT_DOWN_SPEED_M_S {
                    let mut bases = [0, 1].map(|k| measured_base(obs, k).unwrap_or(base));
                    bases[hand] = base;
                    return Ok(Some(PutDown::Home { bases, stage: [0; 2], violation: None, t: 0.0 }));
                }
                let base = self.open_hand_at(hand, base.translation.vector + Vector3::z() * (PUT_DOWN_SPEED_M_S * dt), &base, cmd);
                PutDown::Rise { hand, base, t: t + dt }
            }
            PutDown::Home { bases, stage, violation, t } => return self.go_home(bases, stage, violation, t, obs, dt, cmd),
        };
        Ok(Some(next))
    }

    /// Hand `h`, open, commanded to `base` moved to `at`; the pose commanded.
    fn open_hand_at(&self, h: usize, at: Vector3<f64>, base: &Isometry3<f64>, cmd: &mut Command) -> Isometry3<f64> {
        let mut base = *base;
        base.translation.vector = at;
        command_position(&mut cmd.hands[h], &base, &self.setup.hands[h].open(), 0.0);
        base
    }

    /// After a drop: both hands open and back off, up and away from the box, for 10 cm; then home.
    fn withdraw_from_drop(
        &mut self,
        mut bases: [Isometry3<f64>; 2],
        violation: Violation,
        t: f64,
        obs: &Observed<'_>,
        dt: f64,
        cmd: &mut Command,
    ) -> PutDown {
        let box_at = seen_box(obs.objects).map(|b| b.translation.vector);
        for (k, base) in bases.iter_mut().enumerate() {
            let mut away = box_at.map_or_else(Vector3::zeros, |b| base.translation.vector - b);
            away.z = 0.0;
            let away = away.try_normalize(1e-9).unwrap_or_else(Vector3::zeros) + Vector3::z();
            *base = self.open_hand_at(k, base.translation.vector + away.normalize() * (PUT_DOWN_SPEED_M_S * dt), base, cmd);
        }
        if t > 0.1 / PUT_DOWN_SPEED_M_S {
            command_hold(cmd);
            return PutDown::Home { bases, stage: [0; 2], violation: Some(violation), t: 0.0 };
        }
        PutDown::Withdraw { bases, violation, t: t + dt }
    }

    /// One sequencer tick senses who holds the box (its commands are not sent); the other hand
    /// then opens and backs off 10 cm from the box, out of the way down.
    fn choose_holding_hand(&mut self, obs: &Observed<'_>, fixed: &FixedObstacles, dt: f64, cmd: &mut Command) -> Result<PutDown, String> {
        self.sequencer.tick(obs, fixed, dt, cmd);
        let est = self.sequencer.estimate();
        let near = |h: usize| est.hands[h].to_box_m.iter().copied().fold(f64::INFINITY, f64::min);
        // Holding: the thumb against the box and the other fingers or the palm too (the
        // estimate's `holds` takes a settle time this first tick has not had).
        let grips = |h: usize| {
            let d = &est.hands[h].to_box_m;
            est.hands[h].holds || (d[1] < GRIP_M && d[0].min(d[2]) < GRIP_M)
        };
        let hand = match (grips(0), grips(1)) {
            (_, true) => 1,
            (true, false) => 0,
            _ if near(1) < near(0) => 1,
            _ => 0,
        };
        let base = measured_base(obs, hand).ok_or("the holding hand's base pose is not a pose")?;
        let other = measured_base(obs, 1 - hand).ok_or("the other hand's base pose is not a pose")?;
        let away = level_away(&other.translation.vector, &box_at_or(obs, &base.translation.vector));
        command_hold(cmd);
        Ok(PutDown::Clear { held: Held { hand, base, q: obs.joints.hands[hand].position_rad, other }, away, t: 0.0 })
    }

    /// The holding hand carries the box above where the configuration placed it (clear of the
    /// scene's obstacles by the configuration's own check), at the height it has.
    fn carry(&mut self, mut held: Held, t: f64, obs: &Observed<'_>, dt: f64, cmd: &mut Command) -> PutDown {
        command_hold(cmd);
        self.open_hand_at(1 - held.hand, held.other.translation.vector, &held.other, cmd);
        let [x, y] = self.setup.config.scene.box_.position_xy_m;
        let at = box_at_or(obs, &held.base.translation.vector);
        let mut to = Vector3::new(x - at.x, y - at.y, 0.0);
        if to.norm() <= 0.005 || t > PUT_DOWN_S {
            return PutDown::Lower { held, t: 0.0 };
        }
        to *= (PUT_DOWN_SPEED_M_S * dt / to.norm()).min(1.0);
        held.base.translation.vector += to;
        command_position(&mut cmd.hands[held.hand], &held.base, &held.q, 0.0);
        PutDown::Carry { held, t: t + dt }
    }

    /// The holding hand lowers the box until it is on the table or the hand is just above it.
    fn lower(
        &mut self,
        mut held: Held,
        t: f64,
        obs: &Observed<'_>,
        fixed: &FixedObstacles,
        dt: f64,
        cmd: &mut Command,
    ) -> Result<PutDown, String> {
        let Held { hand, q, other, .. } = held;
        command_hold(cmd);
        self.open_hand_at(1 - hand, other.translation.vector, &other, cmd);
        self.sequencer.sense(obs, fixed);
        let hand_above = obs.hands.shapes()[hand].lowest_z() - fixed.table_top_z();
        if self.box_above_table(obs) <= PUT_DOWN_M || hand_above <= HAND_CLEARANCE_M {
            return Ok(PutDown::Open { hand, base: held.base, t: 0.0 });
        }
        if t > PUT_DOWN_S {
            return Err(format!(
                "putting the box down: the hand stopped with the box {:.0} mm above the table (the hand or the box on an obstacle?)",
                self.box_above_table(obs) * 1e3
            ));
        }
        held.base.translation.vector.z -= PUT_DOWN_SPEED_M_S * dt;
        command_position(&mut cmd.hands[hand], &held.base, &q, 0.0);
        Ok(PutDown::Lower { held, t: t + dt })
    }

    /// Both hands, open, back to where the configuration starts them (up to the higher of the
    /// two heights, over, down); then the task starts over.
    #[allow(clippy::too_many_arguments)]
    fn go_home(
        &mut self,
        mut bases: [Isometry3<f64>; 2],
        mut stage: [u8; 2],
        violation: Option<Violation>,
        t: f64,
        obs: &Observed<'_>,
        dt: f64,
        cmd: &mut Command,
    ) -> Result<Option<PutDown>, String> {
        let homes = [self.setup.config.hands.right.base_pose.to_isometry(), self.setup.config.hands.left.base_pose.to_isometry()];
        let high = homes.iter().chain(&bases).map(|b| b.translation.z).fold(f64::NEG_INFINITY, f64::max);
        for k in 0..2 {
            let mut goal = homes[k];
            match stage[k] {
                0 => {
                    goal = Isometry3::from_parts(Translation3::new(bases[k].translation.x, bases[k].translation.y, high), bases[k].rotation)
                }
                1 => goal.translation.z = high,
                _ => {}
            }
            let (next, _) = preshape_model::motion::step_pose_toward(&bases[k], &goal, HOME_SPEED_M_S * dt, HOME_SPEED_RAD_S * dt);
            bases[k] = next;
            let there = (next.translation.vector - goal.translation.vector).norm() <= HOME_NEAR_M
                && next.rotation.angle_to(&goal.rotation) <= HOME_NEAR_RAD;
            if there && stage[k] < 2 {
                stage[k] += 1;
            }
            self.open_hand_at(k, next.translation.vector, &next, cmd);
        }
        let home = (0..2).all(|k| {
            stage[k] == 2
                && measured_base(obs, k).is_some_and(|m| (m.translation.vector - homes[k].translation.vector).norm() <= 2.0 * HOME_NEAR_M)
        });
        if !home && t <= HOME_S {
            return Ok(Some(PutDown::Home { bases, stage, violation, t: t + dt }));
        }
        command_hold(cmd);
        match violation {
            Some(v) => self.restart(obs, v),
            None => {
                self.start_over(obs).map_err(|why| format!("after putting the box down: {why}"))?;
                self.restarts += 1;
                self.event(format!("the box is down: the task starts over from step 1 (restart {})", self.restarts));
            }
        }
        Ok(None)
    }

    fn sequencer_hold_s(&self) -> f64 {
        self.setup.config.planner.sequencer.recovery_hold_s
    }

    /// Records a violation: hold from now on (a second one while holding starts the hold again).
    fn detect(&mut self, violation: Violation, step: Step) {
        let max = self.setup.config.planner.sequencer.max_restarts;
        if self.restarts >= max {
            let what =
                format!("{violation}; the task already started over {} times (planner.sequencer.max_restarts): failed", self.restarts);
            self.failure = Some(what.clone());
            self.event(what);
            return;
        }
        self.event(format!("{violation}: holding both hands for {:.2} s, then starting over", self.sequencer_hold_s()));
        self.holding = Some(Holding { violation, step, held_s: 0.0 });
    }

    /// Plans the task again for the box where the camera sees it.
    fn start_over(&mut self, obs: &Observed<'_>) -> Result<(), String> {
        let pose = seen_box(obs.objects).ok_or("the camera does not see the box")?;
        let mut setup = self.setup.clone();
        let found = self.sequencer.found_face();
        let b = &mut setup.config.scene.box_;
        let (rests_on, yaw, tilt) = resting(&pose);
        if tilt > MAX_TILT_RAD {
            return Err(format!("the box lies tilted {:.0} degrees off any of its faces", tilt.to_degrees()));
        }
        b.rests_on = rests_on;
        b.yaw_rad = yaw;
        b.position_xy_m = [pose.translation.x, pose.translation.y];
        if let Some(f) = found {
            b.opening_face = f;
        }
        // The arms stand where the failed attempt left them: the new plan's candidates are
        // rehearsed from there, not from where they started.
        for (h, arm) in setup.arms.iter_mut().enumerate() {
            if let (Some(arm), Some(q)) = (arm.as_mut(), obs.hands.arm_q(h)) {
                arm.start = q;
            }
        }
        let file = setup.file.clone();
        setup.config.validate(&file).map_err(|e| format!("the box where it lies: {e}"))?;
        self.sequencer = Sequencer::new(&setup, setup.sequencer_options()).map_err(|e| e.to_string())?;
        // Where the camera saw it (the plan's own pose is that, laid flat): a box that moves on
        // from here is what the check compares with.
        self.planned_box = pose;
        Ok(())
    }
}

/// Where the camera sees the box, or `fallback` when it does not.
fn box_at_or(obs: &Observed<'_>, fallback: &Vector3<f64>) -> Vector3<f64> {
    seen_box(obs.objects).map_or(*fallback, |b| b.translation.vector)
}

/// The level unit direction from `from_box` toward `to`; +x when `to` is straight above or below.
fn level_away(to: &Vector3<f64>, from_box: &Vector3<f64>) -> Vector3<f64> {
    let mut away = to - from_box;
    away.z = 0.0;
    away.try_normalize(1e-9).unwrap_or_else(Vector3::x)
}

/// Hand `h`'s base as the bridge reports it (`None` when it is not a pose).
fn measured_base(obs: &Observed<'_>, h: usize) -> Option<Isometry3<f64>> {
    preshape_model::wire::iso_from_pose(&obs.bases.poses[h])
}

/// The face a box at `pose` rests on (the one whose outward normal points most nearly down), its
/// yaw about the vertical as the configuration gives it (`scene.box.yaw_rad` with `rests_on`), and
/// how far it is tilted from resting flat on that face, rad.
pub fn resting(pose: &Isometry3<f64>) -> (Face, f64, f64) {
    let down = -Vector3::z();
    let (face, cos) = Face::ALL
        .into_iter()
        .map(|f| {
            let (axis, sign) = f.axis_sign();
            (f, (pose.rotation * Vector3::ith(axis, sign)).dot(&down))
        })
        .fold((Face::NegZ, f64::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best });
    let tilt = cos.clamp(-1.0, 1.0).acos();
    let (axis, sign) = face.axis_sign();
    let stand = UnitQuaternion::rotation_between(&Vector3::ith(axis, sign), &down)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    // pose = yaw * tilt * stand; the yaw is the turn of the box's stood frame about z.
    let turned = pose.rotation * stand.inverse();
    let x = turned * Vector3::x();
    let yaw = x.y.atan2(x.x);
    (face, yaw, tilt)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The configuration's own box pose comes back as what it was made from, on every face and at
    /// any yaw; a tilted box says how far it is tilted.
    #[test]
    fn a_box_pose_gives_back_its_face_and_yaw() {
        let mut setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        for face in Face::ALL {
            for yaw in [-2.5, -0.3, 0.0, 0.7, 3.0] {
                setup.config.scene.box_.rests_on = face;
                setup.config.scene.box_.yaw_rad = yaw;
                let pose = setup.config.scene.box_pose();
                let (f, y, tilt) = resting(&pose);
                assert_eq!(f, face);
                assert!(tilt < 1e-6, "{face:?} {yaw}: tilt {tilt}");
                let mut again = setup.clone();
                again.config.scene.box_.yaw_rad = y;
                let back = again.config.scene.box_pose();
                assert!((back.rotation.angle_to(&pose.rotation)) < 1e-9, "{face:?} yaw {yaw} came back as {y}");
            }
        }
        let pose = setup.config.scene.box_pose();
        let tilted = Isometry3::from_parts(pose.translation, UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0) * pose.rotation);
        let (_, _, tilt) = resting(&tilted);
        assert!((tilt - 0.3).abs() < 1e-9, "tilt {tilt}");
    }
}

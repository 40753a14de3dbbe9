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
//!   hand from the grasp to the hand-over, the left hand after it; [`Sequencer::dropped_the_box`]).
//!
//! On a violation both hands hold at once (the same tick), for
//! `planner.sequencer.recovery_hold_s` of unbroken states; then the task starts over from what is
//! observed: the procedure is planned again for the box where the camera sees it now (its
//! position, its yaw, the face it rests on; the opening area on the face the camera found, if it
//! did), and runs from step 1. A box the camera does not see, one that lies tilted, off the table
//! or out of every grasp, or a violation past `planner.sequencer.max_restarts`, fails the task
//! with the reason. [`Task::events`] tells what was detected and what was done, for the log and
//! the status.
//!
//! # Real-time
//! A tick without a violation is the sequencer's tick (no allocation). Detecting a violation
//! allocates its message; the replan after the hold allocates and takes milliseconds (as long as
//! the plan at start-up), once per recovery, while both hands hold.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use preshape_config::{Face, Setup};
use preshape_interfaces::{Command, CommandMode};

use crate::distance::Obstacle;
use crate::sequencer::{Observed, Sequencer, Step};

/// A box tilted more than this from resting flat on one of its faces cannot be planned for, rad.
const MAX_TILT_RAD: f64 = 0.17;

/// What was violated.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Violation {
    /// The bridge restarted: its states come from a new writer (another generation, or `seq`
    /// numbered afresh).
    BridgeRestarted { last_seq: u64, new_seq: u64 },
    /// The box left the hand that held it (the sequencer's failure says which and in what step).
    BoxDropped { why: String },
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::BridgeRestarted { last_seq, new_seq } => {
                write!(f, "the bridge restarted (states went from seq {last_seq} to a new writer at seq {new_seq})")
            }
            Violation::BoxDropped { why } => write!(f, "the box was dropped: {why}"),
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
}

impl Task {
    /// Plans the task of `setup` (allocates; setup).
    pub fn new(setup: &Setup) -> Result<Self, crate::sequencer::TaskError> {
        let sequencer = Sequencer::new(setup, setup.sequencer_options())?;
        Ok(Self { sequencer, setup: setup.clone(), holding: None, restarts: 0, events: 0, last_event: String::new(), failure: None })
    }

    /// The running sequencer (a new one after each restart).
    pub fn sequencer(&self) -> &Sequencer {
        &self.sequencer
    }

    /// The step: the sequencer's, [`Step::Failed`] once recovery gave up. While holding after a
    /// violation, the step that was running when it was detected.
    pub fn step(&self) -> Step {
        match (&self.failure, &self.holding) {
            (Some(_), _) => Step::Failed,
            (None, Some(h)) => h.step,
            (None, None) => self.sequencer.step(),
        }
    }

    /// Why the task failed.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref().or(self.sequencer.failure())
    }

    /// Whether both hands hold after a violation, waiting to start over.
    pub fn recovering(&self) -> bool {
        self.holding.is_some()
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
    pub fn tick(
        &mut self,
        obs: &Observed<'_>,
        fixed: &[Obstacle],
        dt: f64,
        world_restarted: Option<(u64, u64)>,
        cmd: &mut Command,
    ) -> Step {
        if self.failure.is_some() {
            hold(cmd);
            return Step::Failed;
        }
        if let Some((last_seq, new_seq)) = world_restarted {
            let step = self.step();
            self.detect(Violation::BridgeRestarted { last_seq, new_seq }, step);
        }
        if self.holding.is_none() && self.failure.is_none() {
            let before = self.sequencer.step();
            let step = self.sequencer.tick(obs, fixed, dt, cmd);
            if step != Step::Failed || !self.sequencer.dropped_the_box() {
                return step;
            }
            let why = self.sequencer.failure().unwrap_or("the box left the hand").to_owned();
            self.detect(Violation::BoxDropped { why }, before);
        }
        hold(cmd);
        let hold_s = self.sequencer_hold_s();
        let Some(h) = &mut self.holding else { return self.step() };
        h.held_s += dt;
        if h.held_s < hold_s {
            return self.step();
        }
        let violation = h.violation.clone();
        self.holding = None;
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
        self.step()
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
        if obs.objects.camera.box_visible != 1 {
            return Err("the camera does not see the box".to_owned());
        }
        let pose = preshape_model::wire::iso_from_pose(&obs.objects.box_pose).ok_or("the camera's box pose is not a pose")?;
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
        let file = setup.file.clone();
        setup.config.validate(&file).map_err(|e| format!("the box where it lies: {e}"))?;
        self.sequencer = Sequencer::new(&setup, setup.sequencer_options()).map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// Both hands hold where they are.
fn hold(cmd: &mut Command) {
    for hc in &mut cmd.hands {
        hc.mode = CommandMode::Hold as u32;
    }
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

//! The planner's senses: what touches what, whether a hand holds the box, whether the box rests
//! on the table, and the opening area's state, estimated from what a robot has. A real hand
//! reports joint angles, speeds, joint torques and fingertip forces; a camera reports the box's
//! pose and what it sees of the opening area. Simulators also publish their truth (`held_by`,
//! `contact_groups`, `on_table`); the planner never decides on it, tests compare it with
//! the [`Estimate`].
//!
//! Both hands are placed once a tick by [`MeasuredHands::update`] (forward kinematics of the
//! measured joints at the measured base); the daemon's distances, the sequencer and the estimator
//! all read that one placement. Per hand, each tick ([`Estimator::update`]):
//! - each motion group's distance to the known bodies is measured: the box where the camera sees
//!   it, the table and the obstacles of the configuration, the other hand's links;
//! - a finger **presses** when its fingertip sensor's force exceeds `press_force_n`, or its
//!   flexing joints exert more than `press_torque_nm` toward closing (a contact below the
//!   fingertip shows only in the torques);
//! - the box is where the camera sees it; until the camera has reported it once, where the
//!   configuration places it (a hand with no camera, the SAH alone, is told where the box is);
//!   once seen, an unseen box is unknown (nothing is near it);
//! - a group **touches** something when it lies within `touch_m` of a known body, or within
//!   `sense_radius_m` of one while pressing (the camera's and the kinematics' error); the palm has
//!   no sensor and touches by distance alone;
//! - the hand **holds** the box when its thumb presses within `sense_radius_m` of the box and its
//!   other fingers press within that distance of it too, or its palm touches the box: the grasp
//!   of the paper's Fig. 2, thumb against fingers or palm;
//! - the box **rests on the table** when its lowest corner (camera pose and configured size) is
//!   within `touch_m` of the table's top;
//! - the **opening state** is the last state the camera reported while it saw the opening area
//!   (`opening_visible`); the area only goes forward (intact, crushed, open), so a state seen
//!   once stays until a later one is seen.
//!
//! Thresholds are `[planner.sensing]` ([`SensingOptions`]).
//!
//! # Real-time
//! [`MeasuredHands::update`] and [`Estimator::update`] do not allocate: the frames and shapes
//! are made in [`MeasuredHands::new`], the distance queries are [`GroupDistances::measure_within`], out to
//! `sense_radius_m` only (pairs farther apart are culled by their bounding spheres).

use nalgebra::{Isometry3, Vector3};
use preshape_interfaces::{FINGERS, GROUPS, HANDS, HandJointState, ObjectPoses, Pose, opening_state};
use preshape_model::geometry::{HandShapes, lowest_z};
use preshape_model::wire::iso_from_pose;
use preshape_model::{Finger, Frames, Group, HandModel};

use crate::motion::distance::{GroupDistances, Obstacle};
pub use tracker::{BoxTracker, TrackerOptions};

mod tracker;
pub use preshape_config::tunables::SensingOptions;

/// What the estimator believes of one hand.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandEstimate {
    /// Bit `i` set: motion group `i` (0 palm, 1 thumb, 2 other fingers) touches something (the
    /// wire's `contact_groups` bits).
    pub touching: u32,
    /// Per finger ([`Finger`] order), whether it presses on something, and the magnitude of its
    /// fingertip sensor's force, N.
    pub pressing: [bool; FINGERS],
    pub tip_force_n: [f64; FINGERS],
    /// Whether the hand holds the box.
    pub holds: bool,
    /// Each group's distance to the box, and to anything known (box, table, obstacles, the
    /// other hand), from the measured joints and the camera's box pose, m; `INFINITY` beyond
    /// `sense_radius_m`.
    pub to_box_m: [f64; GROUPS],
    pub to_anything_m: [f64; GROUPS],
}

impl HandEstimate {
    /// Whether group `g` touches something.
    pub fn touches(&self, g: Group) -> bool {
        self.touching & (1 << g.index()) != 0
    }
}

/// What the estimator believes this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub hands: [HandEstimate; HANDS],
    /// Whether the box rests on the table.
    pub on_table: bool,
    /// The opening area's state as the camera last saw it ([`opening_state`] values).
    pub opening_state: u32,
}

impl Default for Estimate {
    fn default() -> Self {
        Self { hands: [HandEstimate::default(); HANDS], on_table: true, opening_state: opening_state::INTACT }
    }
}

impl Estimate {
    /// Which hands hold the box.
    pub fn holds(&self) -> [bool; HANDS] {
        std::array::from_fn(|h| self.hands[h].holds)
    }

    /// Which hands press within the sensing radius of the box (so may be moving it): what
    /// [`BoxTracker::update`] asks.
    pub fn pressing_near_box(&self) -> [bool; HANDS] {
        std::array::from_fn(|h| {
            let e = &self.hands[h];
            e.pressing.iter().any(|&p| p) && e.to_box_m.iter().any(|d| d.is_finite())
        })
    }
}

/// The wire joints that flex each finger (closing positive): the thumb's flex and PIP, each other
/// finger's flex and PIP (the DIPs follow the PIPs and the SAH measures no torque of their own).
pub const FLEXING: [[usize; 2]; FINGERS] = [[2, 3], [6, 7], [10, 11], [14, 15]];

/// Both hands as the bridge reports them this tick: each hand's links placed by its measured
/// joints at its measured base, once, for everyone who reads them (the daemon's distances, the
/// sequencer's steps, the estimator).
///
/// A hand whose report is unusable this tick (joints not valid or not finite, or no base pose)
/// keeps its last placement and is not [`placed`](Self::placed).
#[derive(Debug, Clone)]
pub struct MeasuredHands {
    models: [HandModel; HANDS],
    frames: [Frames; HANDS],
    shapes: [HandShapes; HANDS],
    bases: [Isometry3<f64>; HANDS],
    placed: [bool; HANDS],
    arms: [Option<MeasuredArm>; HANDS],
}

/// An arm under a hand, placed from its reported joints: its shapes beyond the shoulder, each as
/// the cuboid that holds it (what the other hand's vector field keeps clear of).
#[derive(Debug, Clone)]
struct MeasuredArm {
    arm: preshape_config::Arm,
    frames: preshape_model::arm::ArmFrames,
    /// Per shape kept: its frame, its cuboid's full edge lengths and its pose in that frame.
    boxes: Vec<(usize, nalgebra::Vector3<f64>, Isometry3<f64>)>,
    obstacles: Vec<crate::motion::distance::Obstacle>,
    /// The joint angles last placed from, if any.
    q: Option<[f64; preshape_model::arm::MAX_ARM_JOINTS]>,
}

impl MeasuredArm {
    fn new(arm: &preshape_config::Arm) -> Self {
        let boxes: Vec<_> = arm
            .model
            .shapes()
            .iter()
            .filter(|s| s.frame > 1)
            .map(|s| {
                let (size, pose) = s.geometry.bounding_cuboid();
                (s.frame, size, s.origin * pose)
            })
            .collect();
        let obstacles = boxes.iter().map(|(_, size, _)| crate::motion::distance::Obstacle::new(size, &Isometry3::identity())).collect();
        Self { arm: arm.clone(), frames: preshape_model::arm::ArmFrames::default(), boxes, obstacles, q: None }
    }

    fn update(&mut self, state: &preshape_interfaces::ArmJointState) {
        let n = self.arm.model.dof();
        if state.valid != 1 || state.joints as usize != n || !state.position_rad.iter().all(|q| q.is_finite()) {
            return;
        }
        self.arm.model.forward(&self.arm.base, &state.position_rad, &mut self.frames);
        self.q = Some(state.position_rad);
        for ((frame, size, local), o) in self.boxes.iter().zip(&mut self.obstacles) {
            *o = crate::motion::distance::Obstacle::new(size, &(self.frames.frames[*frame] * local));
        }
    }
}

impl MeasuredHands {
    /// Room for both hands of `models` (allocates; setup only).
    pub fn new(models: &[HandModel; HANDS]) -> Self {
        Self {
            frames: [models[0].new_frames(), models[1].new_frames()],
            shapes: [HandShapes::new(&models[0]), HandShapes::new(&models[1])],
            models: models.clone(),
            bases: [Isometry3::identity(); HANDS],
            placed: [false; HANDS],
            arms: [None, None],
        }
    }

    /// The same with the arms `setup` configures placed too ([`Self::update_arms`]; allocates,
    /// setup only).
    pub fn with_arms(mut self, setup: &preshape_config::Setup) -> Self {
        self.arms = [0, 1].map(|h| setup.arms[h].as_ref().map(MeasuredArm::new));
        self
    }

    /// Places the arms from this tick's arm joint states (an arm whose report is unusable keeps
    /// its last placement; no allocation).
    pub fn update_arms(&mut self, arms: &[preshape_interfaces::ArmJointState; HANDS]) {
        for (arm, state) in self.arms.iter_mut().zip(arms) {
            if let Some(arm) = arm {
                arm.update(state);
            }
        }
    }

    /// The shapes of hand `h`'s arm beyond its shoulder as cuboids, where last placed (empty for
    /// a floating hand).
    pub fn arm_obstacles(&self, h: usize) -> &[crate::motion::distance::Obstacle] {
        self.arms[h].as_ref().map_or(&[], |a| &a.obstacles)
    }

    /// Hand `h`'s arm's joint angles as last placed (`None` for a floating hand or an arm not
    /// reported yet).
    pub fn arm_q(&self, h: usize) -> Option<[f64; preshape_model::arm::MAX_ARM_JOINTS]> {
        self.arms[h].as_ref().and_then(|a| a.q)
    }

    /// Places both hands from this tick's joint states and base poses (no allocation).
    pub fn update(&mut self, joints: &[HandJointState; HANDS], bases: &[Pose; HANDS]) {
        for h in 0..HANDS {
            let usable = joints[h].valid == 1 && joints[h].position_rad.iter().all(|q| q.is_finite());
            self.placed[h] = false;
            if let (true, Some(b)) = (usable, iso_from_pose(&bases[h])) {
                self.models[h].forward(&b, &joints[h].position_rad, &mut self.frames[h]);
                self.shapes[h].update(&self.models[h], &self.frames[h]);
                self.bases[h] = b;
                self.placed[h] = true;
            }
        }
    }

    /// Whether hand `h` was placed from this tick's report.
    pub fn placed(&self, h: usize) -> bool {
        self.placed[h]
    }

    /// Both hands' collision boxes where they were last placed.
    pub fn shapes(&self) -> &[HandShapes; HANDS] {
        &self.shapes
    }

    /// Hand `h`'s link frames where it was last placed.
    pub fn frames(&self, h: usize) -> &Frames {
        &self.frames[h]
    }

    /// Hand `h`'s base pose as last reported.
    pub fn base(&self, h: usize) -> &Isometry3<f64> {
        &self.bases[h]
    }

    /// The hands' models.
    pub fn models(&self) -> &[HandModel; HANDS] {
        &self.models
    }
}

/// Estimates contact, holding and the opening's state from joint states, fingertip forces and
/// the camera's report.
#[derive(Debug, Clone)]
pub struct Estimator {
    options: SensingOptions,
    table_top_z: f64,
    /// The configured box (pose, size) and whether the camera has reported one since.
    prior: (nalgebra::Isometry3<f64>, Vector3<f64>),
    seen_box_once: bool,
    estimate: Estimate,
}

impl Estimator {
    /// An estimator for the two hands of `setup` with `options` (allocates; setup only).
    pub fn new(setup: &preshape_config::Setup, options: SensingOptions) -> Self {
        let t = &setup.config.scene.table;
        Self {
            options,
            table_top_z: t.center_pose().translation.vector.z + 0.5 * t.size_m[2],
            prior: (setup.config.scene.box_pose(), Vector3::from(setup.config.scene.box_.size_m)),
            seen_box_once: false,
            estimate: Estimate::default(),
        }
    }

    /// The latest estimate.
    pub fn estimate(&self) -> &Estimate {
        &self.estimate
    }

    /// Updates the estimate from this tick's placed `hands`, their joint states (torques and
    /// fingertip forces), the camera's report, and `fixed` (what does not move).
    pub fn update(
        &mut self,
        hands: &MeasuredHands,
        joints: &[HandJointState; HANDS],
        objects: &ObjectPoses,
        fixed: &[Obstacle],
    ) -> &Estimate {
        let placed: [bool; HANDS] = std::array::from_fn(|h| hands.placed(h));
        let seen_box = preshape_model::wire::seen_box(objects).filter(|_| objects.box_size_m.iter().all(|s| s.is_finite() && *s > 0.0));
        self.seen_box_once |= seen_box.is_some();
        let the_box = match seen_box {
            Some(p) => Some(Obstacle::new(&Vector3::from(objects.box_size_m), &p)),
            None if !self.seen_box_once => Some(Obstacle::new(&self.prior.1, &self.prior.0)),
            None => None,
        };
        let o = self.options;
        for h in 0..HANDS {
            if !placed[h] {
                self.estimate.hands[h] = HandEstimate::default();
                continue;
            }
            let shapes = &hands.shapes()[h];
            let to_box =
                the_box.map_or([f64::INFINITY; GROUPS], |b| GroupDistances::measure_within(shapes, &[b], None, o.sense_radius_m).0);
            let other = placed[1 - h].then(|| &hands.shapes()[1 - h]);
            let to_rest = GroupDistances::measure_within(shapes, fixed, other, o.sense_radius_m).0;
            let to_anything: [f64; GROUPS] = std::array::from_fn(|g| to_box[g].min(to_rest[g]));
            let js = &joints[h];
            let tip_force_n: [f64; FINGERS] = std::array::from_fn(|f| Vector3::from(js.fingertip_force_n[f]).norm());
            let pressing: [bool; FINGERS] = std::array::from_fn(|f| {
                let torque = FLEXING[f].iter().map(|&j| js.torque_nm[j]).fold(f64::NEG_INFINITY, f64::max);
                tip_force_n[f] > o.press_force_n || torque > o.press_torque_nm
            });
            let thumb_presses = pressing[Finger::Thumb as usize];
            let fingers_press = pressing[1..].iter().any(|&p| p);
            let group_presses = |g: Group| match g {
                Group::Palm => false,
                Group::Thumb => thumb_presses,
                Group::Fingers => fingers_press,
            };
            let mut touching = 0;
            for g in Group::ALL {
                let d = to_anything[g.index()];
                if d <= o.touch_m || (d <= o.sense_radius_m && group_presses(g)) {
                    touching |= 1 << g.index();
                }
            }
            let (palm, thumb, fingers) = (Group::Palm.index(), Group::Thumb.index(), Group::Fingers.index());
            let holds = thumb_presses
                && to_box[thumb] <= o.sense_radius_m
                && ((fingers_press && to_box[fingers] <= o.sense_radius_m) || to_box[palm] <= o.touch_m);
            self.estimate.hands[h] = HandEstimate { touching, pressing, tip_force_n, holds, to_box_m: to_box, to_anything_m: to_anything };
        }
        if let (Some(p), true) = (seen_box, the_box.is_some()) {
            let lowest = lowest_z(&p, &(Vector3::from(objects.box_size_m) * 0.5));
            self.estimate.on_table = lowest <= self.table_top_z + o.touch_m;
        }
        let cam = &objects.camera;
        if cam.opening_visible == 1 && cam.opening_state <= opening_state::OPEN {
            self.estimate.opening_state = self.estimate.opening_state.max(cam.opening_state);
        }
        &self.estimate
    }

    /// Forgets the opening area's state (a new box).
    pub fn reset_opening(&mut self) {
        self.estimate.opening_state = opening_state::INTACT;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_interfaces::{JointStates, LEFT, RIGHT};
    use preshape_model::wire::pose_from_iso;

    fn setup() -> preshape_config::Setup {
        preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config")
    }

    /// Places the hands, then estimates.
    fn sense<'a>(
        e: &'a mut Estimator,
        m: &mut MeasuredHands,
        joints: &[HandJointState; HANDS],
        bases: &[preshape_interfaces::Pose; HANDS],
        o: &ObjectPoses,
        fixed: &[Obstacle],
    ) -> &'a Estimate {
        m.update(joints, bases);
        e.update(m, joints, o, fixed)
    }

    /// The box where the configuration puts it, seen by the camera, and both hands at their
    /// start poses with open fingers and quiet sensors.
    fn at_start(setup: &preshape_config::Setup) -> (JointStates, [preshape_interfaces::Pose; HANDS], ObjectPoses) {
        let c = &setup.config;
        let mut js = JointStates::default();
        let mut bases = [preshape_interfaces::Pose::default(); HANDS];
        for (h, base) in [(RIGHT, &c.hands.right.base_pose), (LEFT, &c.hands.left.base_pose)] {
            js.hands[h].position_rad = setup.hands[h].open();
            js.hands[h].valid = 1;
            bases[h] = pose_from_iso(&base.to_isometry());
        }
        let mut o = ObjectPoses { box_pose: pose_from_iso(&c.scene.box_pose()), box_size_m: c.scene.box_.size_m, ..Default::default() };
        o.camera.box_visible = 1;
        o.camera.box_pose = o.box_pose;
        (js, bases, o)
    }

    /// A box between the right hand's thumb tip and index tip (at the start pose, fingers open):
    /// both tips on its faces.
    fn box_in_the_hand(setup: &preshape_config::Setup, js: &JointStates, bases: &[preshape_interfaces::Pose; HANDS]) -> ObjectPoses {
        let model = &setup.hands[RIGHT];
        let mut frames = model.new_frames();
        model.forward(&iso_from_pose(&bases[RIGHT]).expect("pose"), &js.hands[RIGHT].position_rad, &mut frames);
        let (t, i) = (model.fingertip(&frames, Finger::Thumb), model.fingertip(&frames, Finger::Index));
        let x = (i - t).normalize();
        let frame = nalgebra::Rotation3::rotation_between(&Vector3::x(), &x).expect("a direction");
        let pose = nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(nalgebra::center(&t, &i).coords), frame.into());
        let mut o = ObjectPoses { box_pose: pose_from_iso(&pose), box_size_m: [(i - t).norm(), 0.02, 0.02], ..Default::default() };
        o.camera.box_visible = 1;
        o.camera.box_pose = o.box_pose;
        o
    }

    #[test]
    fn the_opening_state_is_what_the_camera_saw_last() {
        let setup = setup();
        let mut m = MeasuredHands::new(&setup.hands);
        let mut e = Estimator::new(&setup, SensingOptions::default());
        let (js, bases, mut o) = at_start(&setup);
        // Reported crushed, but not seen: still intact.
        o.camera.opening_state = opening_state::CRUSHED;
        assert_eq!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).opening_state, opening_state::INTACT);
        o.camera.opening_visible = 1;
        assert_eq!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).opening_state, opening_state::CRUSHED);
        // Hidden again, whatever the report says: what was seen stands.
        o.camera.opening_visible = 0;
        o.camera.opening_state = opening_state::INTACT;
        assert_eq!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).opening_state, opening_state::CRUSHED);
        o.camera.opening_visible = 1;
        o.camera.opening_state = opening_state::OPEN;
        assert_eq!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).opening_state, opening_state::OPEN);
        o.camera.opening_state = 7;
        assert_eq!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).opening_state, opening_state::OPEN, "an unknown state is ignored");
        e.reset_opening();
        assert_eq!(e.estimate().opening_state, opening_state::INTACT);
    }

    #[test]
    fn the_box_rests_on_the_table_until_it_is_lifted() {
        let setup = setup();
        let mut m = MeasuredHands::new(&setup.hands);
        let mut e = Estimator::new(&setup, SensingOptions::default());
        let (js, bases, mut o) = at_start(&setup);
        assert!(sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).on_table);
        o.camera.box_pose.position_m[2] += 0.05;
        assert!(!sense(&mut e, &mut m, &js.hands, &bases, &o, &[]).on_table);
    }

    /// With the fingertips on the box the groups touch it, but nothing holds it until the thumb
    /// and a finger press; far from everything, no force makes a contact.
    #[test]
    fn a_hand_holds_the_box_when_its_thumb_and_fingers_press_on_it() {
        let setup = setup();
        let fixed = crate::motion::distance::FixedObstacles::of(&setup.config);
        let mut m = MeasuredHands::new(&setup.hands);
        let mut e = Estimator::new(&setup, SensingOptions::default());
        let (mut js, bases, o) = at_start(&setup);
        let far = *sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all());
        assert_eq!(far.hands[RIGHT].touching, 0, "{far:?}");
        assert!(!far.hands[RIGHT].holds);
        // Pressing hard in the air: near nothing, so neither contact nor hold.
        js.hands[RIGHT].fingertip_force_n = [[0.0, 0.0, 3.0]; FINGERS];
        js.hands[RIGHT].torque_nm[2] = 1.0;
        let air = sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all()).hands[RIGHT];
        assert_eq!((air.touching, air.holds), (0, false), "{air:?}");
        assert!(air.pressing.iter().all(|&p| p));

        let o = box_in_the_hand(&setup, &js, &bases);
        js.hands[RIGHT].fingertip_force_n = [[0.0; 3]; FINGERS];
        js.hands[RIGHT].torque_nm = [0.0; preshape_model::NQ];
        let resting = sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all()).hands[RIGHT];
        assert!(resting.to_box_m[Group::Thumb.index()] <= 0.01 && resting.to_box_m[Group::Fingers.index()] <= 0.01, "{resting:?}");
        assert!(!resting.holds, "fingertips on the box, pressing nothing: {resting:?}");
        // The thumb alone presses: not held.
        js.hands[RIGHT].fingertip_force_n[Finger::Thumb as usize] = [0.0, 0.0, 2.0];
        assert!(!sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all()).hands[RIGHT].holds);
        // Thumb and index press (the index below its fingertip: by its torque): held, and both
        // groups touch.
        js.hands[RIGHT].torque_nm[FLEXING[Finger::Index as usize][1]] = 0.6;
        let held = sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all()).hands[RIGHT];
        assert!(held.holds, "{held:?}");
        assert!(held.touches(Group::Thumb) && held.touches(Group::Fingers), "{held:?}");
        // A torque that opens the finger is no press.
        js.hands[RIGHT].torque_nm[FLEXING[Finger::Index as usize][1]] = -0.6;
        assert!(!sense(&mut e, &mut m, &js.hands, &bases, &o, fixed.all()).hands[RIGHT].holds);
        // The camera losing the box loses the hold with it.
        js.hands[RIGHT].torque_nm[FLEXING[Finger::Index as usize][1]] = 0.6;
        let mut unseen = o;
        unseen.camera.box_visible = 0;
        assert!(!sense(&mut e, &mut m, &js.hands, &bases, &unseen, fixed.all()).hands[RIGHT].holds);
    }

    /// A hand with no camera (the SAH alone) is told where the box is: until the camera reports
    /// one, the configured box is the box; once the camera has seen it, an unseen box is unknown.
    /// (The hand stays at its start, so the sensing radius is stretched to reach the box.)
    #[test]
    fn the_configured_box_stands_until_the_camera_reports_one() {
        let setup = setup();
        let (mut js, bases, seen) = at_start(&setup);
        let mut m = MeasuredHands::new(&setup.hands);
        let mut e = Estimator::new(&setup, SensingOptions { sense_radius_m: 10.0, ..SensingOptions::default() });
        js.hands[RIGHT].fingertip_force_n[Finger::Thumb as usize] = [0.0, 0.0, 2.0];
        js.hands[RIGHT].fingertip_force_n[Finger::Index as usize] = [0.0, 0.0, 2.0];
        let blind = ObjectPoses::default();
        let told = sense(&mut e, &mut m, &js.hands, &bases, &blind, &[]).hands[RIGHT];
        assert!(told.holds && told.to_box_m.iter().all(|d| d.is_finite()), "the configured box, no camera: {told:?}");
        assert!(sense(&mut e, &mut m, &js.hands, &bases, &seen, &[]).hands[RIGHT].holds);
        let lost = sense(&mut e, &mut m, &js.hands, &bases, &blind, &[]).hands[RIGHT];
        assert!(!lost.holds && lost.to_box_m.iter().all(|d| d.is_infinite()), "seen once, then unseen: {lost:?}");
    }
}

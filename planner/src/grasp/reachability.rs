//! Whether an arm reaches a hand base pose clear of the scene, at plan time.
//!
//! A preshape the planner chooses (section III) fixes the hand base's pose; with the hand on an arm,
//! that pose is only a grasp if the arm can put its flange there within its joint limits and clear of
//! the scene. The solver is the model's ([`preshape_model::arm::solve`]); [`ArmReach`] gives it the
//! flange pose of a hand base and the scene's clearance check.
//!
//! A pose the solver reaches may lie on another branch of the arm's inverse kinematics than the
//! one the arm stands on (a shoulder turned the other way, an elbow below), which the tick's
//! differential IK, moving continuously and clear of the table, never gets to. Where the arm's joints
//! are known (the regrasp's), [`ArmReach::follow`] rehearses the tick's own arm motion
//! ([`ArmMotion`], at [`FOLLOW_DT_S`] a step) from where the arm stands through the approach point
//! to the preshape, and a pose it does not bring the hand to is no grasp.

use nalgebra::{Isometry3, Vector3};
use preshape_interfaces::{ArmCommand, ArmJointState, CommandMode, HandCommand};
use preshape_model::wire::pose_from_iso;

use crate::motion::arm_motion::{ArmMotion, ArmSurroundings, ArmTick, Body};
use crate::motion::distance::Obstacle;
pub use preshape_model::arm::solve::{ReachSettings, Reachability, Reached, Unreached};
use preshape_model::arm::{ArmFrames, ArmShapes};
use preshape_model::geometry::{cuboid, to_pose};
use preshape_model::parry::math::Pose;
use preshape_model::parry::query;
use preshape_model::parry::shape::SharedShape;

/// Something an arm must keep clear of at plan time, placed in the world: a cuboid of the scene
/// or another arm's link.
#[derive(Debug, Clone)]
pub struct Solid {
    /// What it is, as a failure names it: "the table", "the box", "the right arm (ur5)".
    pub what: String,
    shape: SharedShape,
    pose: Pose,
    /// How near the arm's shapes may come, m.
    pub clearance_m: f64,
}

impl Solid {
    /// A cuboid of full edge lengths `size`, its centre at `pose`.
    pub fn cuboid(what: &str, size: &Vector3<f64>, pose: &Isometry3<f64>, clearance_m: f64) -> Self {
        Self { what: what.to_owned(), shape: SharedShape::new(cuboid(size)), pose: to_pose(pose), clearance_m }
    }

    /// How far a cuboid of full edge lengths `size` centred at `pose` is from this, m (0 when
    /// they touch or overlap).
    pub fn distance_to_cuboid(&self, size: &Vector3<f64>, pose: &Isometry3<f64>) -> f64 {
        query::distance(&self.pose, self.shape.as_ref(), &to_pose(pose), &cuboid(size)).map_or(0.0, |d| d.distance)
    }
}

/// Why an arm does not reach a hand base pose: the solver's answer, and, when every solution
/// touched something, what the last one touched.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NotReached {
    pub why: Unreached,
    pub touching: Option<String>,
}

impl std::fmt::Display for NotReached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.touching {
            Some(what) => write!(f, "{} (the last within the clearance of {what})", self.why),
            None => write!(f, "{}", self.why),
        }
    }
}

/// The step of a rehearsal of the arm's motion, s.
pub const FOLLOW_DT_S: f64 = 0.01;
/// The longest a rehearsal may take to each waypoint, s.
pub const FOLLOW_S: f64 = 15.0;
/// A rehearsal that gets less than [`FOLLOW_PROGRESS_M`] nearer its waypoint in this long has
/// stalled, s.
pub const FOLLOW_WINDOW_S: f64 = 1.0;
/// The least progress over [`FOLLOW_WINDOW_S`], m (a radian counted as 0.1 m).
pub const FOLLOW_PROGRESS_M: f64 = 0.005;
/// How far from its position limits a rehearsal must leave every joint, rad.
pub const FOLLOW_LIMIT_MARGIN_RAD: f64 = 0.3;
/// How near a rehearsal must come to a waypoint, m and rad.
const FOLLOW_TOLERANCE: (f64, f64) = (1e-3, 0.01);

/// Why the arm's own motion does not bring the hand's base to a pose from where the arm stands.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Unfollowed {
    /// The waypoint not reached (0 the first: the approach point).
    pub waypoint: usize,
    /// How far short the motion stalled, m and rad.
    pub short_m: f64,
    pub short_rad: f64,
    /// The share of the asked motion its last step did.
    pub alpha: f64,
    /// What held it back at its last step: the arm's frame and the body its clearance row kept
    /// it from; `None` when no clearance row did (a joint's limit or a near-singular pose).
    pub held_by: Option<(usize, Body)>,
    /// The smallest singular value of the arm's weighted Jacobian there, m per rad.
    pub min_singular_value_m: f64,
    /// When the motion got there but left a joint within [`FOLLOW_LIMIT_MARGIN_RAD`] of one of
    /// its position limits (a wrist wound up a whole turn: the work there turns it on): the
    /// joint (0-based) and how near, rad.
    pub at_limit: Option<(usize, f64)>,
}

impl std::fmt::Display for Unfollowed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let goal = if self.waypoint == 0 { "the approach point" } else { "the preshape" };
        if let Some((joint, room)) = self.at_limit {
            return write!(f, "its motion from where it stands gets to {goal} with joint {} {:.2} rad from its limit", joint + 1, room);
        }
        write!(
            f,
            "its motion from where it stands stalls {:.0} mm and {:.1} degrees short of {goal} (at {:.0}% of the asked speed, ",
            self.short_m * 1e3,
            self.short_rad.to_degrees(),
            self.alpha * 100.0
        )?;
        match self.held_by {
            Some((frame, body)) => write!(f, "its frame {frame} held back by {})", body.name()),
            None => {
                write!(f, "held back by a joint's limits or a near-singular pose: least singular value {:.3} m)", self.min_singular_value_m)
            }
        }
    }
}

/// A hand's arm as the grasp planner checks it: the configured arm, the solver, and the tick's
/// arm motion for rehearsals.
#[derive(Debug, Clone)]
pub struct ArmReach {
    /// `"right"` or `"left"`.
    pub side: &'static str,
    pub arm: preshape_config::Arm,
    pub solver: Reachability,
    motion: ArmMotion,
}

impl ArmReach {
    /// The arm of hand `hand` (wire order) in `setup`, if it has one.
    pub fn of(setup: &preshape_config::Setup, hand: usize) -> Option<Self> {
        let arm = setup.arms[hand].clone()?;
        let motion = ArmMotion::with_period(setup, hand, FOLLOW_DT_S)?;
        Some(Self { side: ["right", "left"][hand], arm, solver: Reachability::new(ReachSettings::default()), motion })
    }

    /// The tick's motion of this arm standing at joint angles `q` (another arm's rehearsal keeps
    /// clear of it).
    pub fn standing_at(&self, q: &[f64]) -> ArmMotion {
        let mut motion = self.motion.clone();
        motion.measure(&joint_state(&self.arm, q));
        motion
    }

    /// Whether the tick's arm motion, from joint angles `from`, brings the hand's base to each of
    /// `waypoints` in turn (within 1 mm and 0.01 rad, in at most [`FOLLOW_S`] s each, never
    /// stalling: [`FOLLOW_PROGRESS_M`] nearer every [`FOLLOW_WINDOW_S`]), kept clear of `fixed`
    /// (the table first), `the_box` and `other_arm` as on the tick. Some hundred steps of the IK
    /// a waypoint; allocates (plan time).
    pub fn follow(
        &self,
        from: &[f64],
        waypoints: &[Isometry3<f64>],
        fixed: &[Obstacle],
        the_box: &Obstacle,
        other_arm: Option<&ArmMotion>,
    ) -> Result<(), Unfollowed> {
        let mut motion = self.motion.clone();
        let mut state = joint_state(&self.arm, from);
        let mut hc = HandCommand { mode: CommandMode::Position as u32, ..HandCommand::default() };
        let mut ac = ArmCommand::default();
        let mut frames = ArmFrames::default();
        let around = ArmSurroundings { fixed, the_box, other_hand: None, other_arm };
        let steps = (FOLLOW_S / FOLLOW_DT_S).ceil() as usize;
        let window = (FOLLOW_WINDOW_S / FOLLOW_DT_S).ceil() as usize;
        for (waypoint, target) in waypoints.iter().enumerate() {
            hc.base_target = pose_from_iso(target);
            let mut last = ArmTick::default();
            let mut before = f64::INFINITY;
            for step in 0..=steps {
                let base = self.arm.hand_base(&state.position_rad, &mut frames);
                let short_m = (target.translation.vector - base.translation.vector).norm();
                let short_rad = target.rotation.angle_to(&base.rotation);
                if short_m <= FOLLOW_TOLERANCE.0 && short_rad <= FOLLOW_TOLERANCE.1 {
                    break;
                }
                let short = short_m + 0.1 * short_rad;
                let stalled = step % window == 0 && before - short < FOLLOW_PROGRESS_M;
                if step % window == 0 {
                    before = short;
                }
                if step == steps || (step > 0 && stalled) {
                    let (alpha, held_by, min_singular_value_m) = (last.alpha, last.held_by, last.min_singular_value_m);
                    return Err(Unfollowed { waypoint, short_m, short_rad, alpha, held_by, min_singular_value_m, at_limit: None });
                }
                last = motion.tick(&state, &hc, &around, &mut ac);
                (state.position_rad, state.velocity_rad_s) = (ac.position_rad, ac.velocity_rad_s);
            }
        }
        // Got there, but with a joint at its limit, any work there that turns the hand on (the
        // opening's lift) stalls.
        let (joint, room) = self.arm.model.nearest_limit(&state.position_rad);
        if room < FOLLOW_LIMIT_MARGIN_RAD {
            let waypoint = waypoints.len().saturating_sub(1);
            return Err(Unfollowed {
                waypoint,
                short_m: 0.0,
                short_rad: 0.0,
                alpha: 1.0,
                held_by: None,
                min_singular_value_m: 0.0,
                at_limit: Some((joint, room)),
            });
        }
        Ok(())
    }

    /// "the right arm (ur5)".
    pub fn describe(&self) -> String {
        format!("the {} arm ({})", self.side, self.arm.model.name())
    }

    /// Joint angles that put the hand's base at `hand_base` with every arm shape past the first
    /// joint (those that move other than by turning in place about the base) at least each
    /// solid's clearance from it, trying `from` first (the arm's joints where it stands, when
    /// known; its configured posture otherwise).
    pub fn reach(&self, hand_base: &Isometry3<f64>, solids: &[Solid], from: Option<&[f64]>) -> Result<Reached, NotReached> {
        let model = &self.arm.model;
        let mut shapes = ArmShapes::new(model);
        let mut touching = None;
        let clear = |frames: &ArmFrames| {
            shapes.update(model, frames);
            let hit = model.shapes().iter().zip(&shapes.poses).filter(|(s, _)| s.frame > 1).find_map(|(s, pose)| {
                solids.iter().position(|o| {
                    let d = query::distance(pose, s.geometry.shape(), &o.pose, o.shape.as_ref());
                    !d.is_ok_and(|d| d.distance >= o.clearance_m)
                })
            });
            touching = hit.or(touching);
            hit.is_none()
        };
        let posture = from.unwrap_or(&self.arm.posture);
        self.solver
            .solve(model, &self.arm.base, &self.arm.flange_for(hand_base), posture, clear)
            .map_err(|why| NotReached { why, touching: touching.map(|i| solids[i].what.clone()) })
    }

    /// The arm's shapes past its first joint at joint angles `q`, as solids another arm keeps
    /// `clearance_m` from.
    pub fn solids_at(&self, q: &[f64], clearance_m: f64) -> Vec<Solid> {
        let model = &self.arm.model;
        let mut frames = ArmFrames::default();
        model.forward(&self.arm.base, q, &mut frames);
        let mut shapes = ArmShapes::new(model);
        shapes.update(model, &frames);
        let what = self.describe();
        model
            .shapes()
            .iter()
            .zip(&shapes.poses)
            .filter(|(s, _)| s.frame > 1)
            .map(|(s, pose)| Solid { what: what.clone(), shape: s.geometry.shared(), pose: *pose, clearance_m })
            .collect()
    }
}

/// An arm's joint state at `q` (at rest).
fn joint_state(arm: &preshape_config::Arm, q: &[f64]) -> ArmJointState {
    let n = arm.model.dof();
    let mut state = ArmJointState { joints: n as u32, valid: 1, ..ArmJointState::default() };
    state.position_rad[..n].copy_from_slice(&q[..n]);
    state
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_model::arm::pose;
    use preshape_model::arm::solve::seed;
    use preshape_model::arm::{ArmModel, MAX_ARM_JOINTS};

    fn arm(name: &str) -> ArmModel {
        let file = format!("{}/../config/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
        ArmModel::from_urdf_file(file, &format!("{name}_base"), &format!("{name}_flange")).expect("shipped arm loads")
    }

    #[test]
    fn poses_an_arm_can_take_are_reached_within_its_limits() {
        for (name, posture) in [("ur5", vec![0.3, -1.2, 1.4, -1.77, -1.57, 0.2]), ("panda", vec![0.0, -0.4, 0.0, -2.2, 0.0, 1.8, 0.8])] {
            let arm = arm(name);
            let base = pose([0.0, 0.4, 0.7], [0.0, 0.0, -1.0]);
            let solver = Reachability::new(ReachSettings::default());
            let mut frames = ArmFrames::default();
            let mut reached = 0;
            for i in 1..=50 {
                let mut q = [0.0; MAX_ARM_JOINTS];
                seed(&arm, &posture, 1000 + i, &mut q);
                arm.forward(&base, &q, &mut frames);
                let goal = frames.flange;
                if let Ok(r) = solver.solve(&arm, &base, &goal, &posture, |_| true) {
                    assert_eq!(arm.limit_violation(&r.q[..arm.dof()], 1e-12), None, "{name}");
                    arm.forward(&base, &r.q, &mut frames);
                    assert!((frames.flange.translation.vector - goal.translation.vector).norm() <= 1e-4, "{name}");
                    assert!(frames.flange.rotation.angle_to(&goal.rotation) <= 1e-3, "{name}");
                    reached += 1;
                }
            }
            assert!(reached >= 48, "{name}: {reached} of 50 reachable poses reached");
        }
    }

    /// The shipped configuration with a UR5 under the right hand, its base at `base_xyz`.
    fn with_right_arm(base_xyz: &str, posture: &str) -> Result<preshape_config::Setup, preshape_config::ConfigError> {
        let text = std::fs::read_to_string(preshape_config::DEFAULT_CONFIG).expect("shipped configuration");
        let arm = format!(
            "\n[hands.right.arm]\nurdf = \"robots/ur5.urdf\"\nbase_link = \"ur5_base\"\nflange_link = \"ur5_flange\"\n\
             base_pose = {{ position_m = {base_xyz}, rpy_rad = [0.0, 0.0, 1.5707963267949] }}\n\
             mount = {{ position_m = [0.0, 0.0, 0.01] }}\nposture_rad = {posture}\n"
        );
        preshape_config::Setup::from_str(&(text + &arm), std::path::Path::new(preshape_config::DEFAULT_CONFIG))
    }

    const POSTURE: &str = "[0.3, -1.2, 1.4, -1.77, -1.57, 0.2]";

    fn paper_plan(setup: &preshape_config::Setup) -> crate::grasp::plan::Plan {
        use crate::grasp::plan::{GraspPlanner, Scene, plan};
        use crate::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
        plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(setup), &GraspPlanner::new(setup))
    }

    #[test]
    fn an_arm_loads_by_configuration_and_its_errors_name_the_key() {
        let setup = with_right_arm("[0.45, -0.8, 0.0]", POSTURE).expect("a UR5 under the right hand loads");
        let arm = setup.arms[0].as_ref().expect("the right hand's arm");
        assert_eq!((arm.model.dof(), arm.posture.len()), (6, 6));
        assert!(setup.arms[1].is_none(), "the left hand floats");
        let e = with_right_arm("[0.45, -0.8, 0.0]", "[0.3, -1.2, 1.4]").expect_err("three angles for six joints").to_string();
        assert!(e.contains("hands.right.arm.posture_rad") && e.contains("has 3 angles") && e.contains("6 joints"), "{e}");
        let e = with_right_arm("[0.45, -0.8, 0.0]", "[0.3, -1.2, 4.0, -1.77, -1.57, 0.2]").expect_err("elbow beyond pi").to_string();
        assert!(e.contains("hands.right.arm.posture_rad[2]") && e.contains("ur5_joint3"), "{e}");
        let e = with_right_arm("[0.45, nan, 0.0]", POSTURE).expect_err("a NaN base").to_string();
        assert!(e.contains("hands.right.arm.base_pose.position_m[1]"), "{e}");
    }

    #[test]
    fn a_plan_with_an_arm_keeps_to_what_the_arm_reaches_and_names_it_when_nothing_is() {
        let floating = paper_plan(&preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("shipped"));
        assert_eq!(floating.status, crate::grasp::plan::PlanStatus::Feasible);
        // Beside the table's right edge, under the hand's start: the grasps are within its reach.
        let setup = with_right_arm("[0.45, -0.85, 0.0]", POSTURE).expect("loads");
        let near = paper_plan(&setup);
        assert_eq!(near.status, crate::grasp::plan::PlanStatus::Feasible, "{}", near.status.reasons_text());
        let arm = ArmReach::of(&setup, 0).expect("the right arm");
        let mut right = 0;
        for (g, chosen) in near.grasps.iter().zip(&near.preshapes).filter(|(g, _)| g.actor.index() == 0) {
            let (_, pre) = chosen.as_ref().unwrap_or_else(|| panic!("tasks {:?}: no grasp", g.tasks));
            assert!(arm.reach(&pre.base, &[], None).is_ok(), "tasks {:?}: the right arm reaches its chosen grasp", g.tasks);
            right += 1;
        }
        assert!(right >= 1, "the right hand has no grasp");
        // Two metres off (moved after loading: a configuration whose arm cannot hold the hand at its
        // start is refused at load): nothing the right hand could grasp is within a UR5's 0.85 m.
        let mut moved = setup.clone();
        if let Some(a) = &mut moved.arms[0] {
            a.base.translation.vector.y -= 1.65;
        }
        let far = paper_plan(&moved);
        let why = far.status.reasons_text();
        assert!(why.contains("right hand") && why.contains("the right arm (ur5) cannot put the hand's base at"), "{why}");
        assert!(why.contains("out of its reach"), "{why}");
        eprintln!("{why}");
    }
    #[test]
    fn a_pose_beyond_the_arm_is_out_of_reach_and_a_blocked_one_named() {
        let arm = arm("ur5");
        let base = Isometry3::identity();
        let solver = Reachability::new(ReachSettings::default());
        let far = pose([1.5, 0.0, 0.3], [0.0, 0.0, 0.0]);
        let e = solver.solve(&arm, &base, &far, &[0.3, -1.2, 1.4, -1.77, -1.57, 0.2], |_| true).expect_err("1.5 m is beyond a UR5");
        let Unreached::OutOfReach { position_m, .. } = e else { panic!("{e:?}") };
        assert!(position_m > 0.5, "{position_m}");
        assert!(e.to_string().contains("out of its reach"), "{e}");
        let near = pose([-0.4, -0.2, 0.4], [std::f64::consts::PI, 0.0, 0.0]);
        let e = solver.solve(&arm, &base, &near, &[0.3, -1.2, 1.4, -1.77, -1.57, 0.2], |_| false).expect_err("everything is blocked");
        assert!(matches!(e, Unreached::Blocked { solutions } if solutions > 0), "{e:?}");
    }

    /// An arm's links where it stands are solids another arm keeps clear of, and a pose every
    /// solution of which comes too near them names the arm.
    #[test]
    fn a_pose_blocked_by_the_other_arm_names_it() {
        let setup = preshape_config::Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let (right, left) = (ArmReach::of(&setup, 0).expect("right"), ArmReach::of(&setup, 1).expect("left"));
        let start = setup.config.hands.left.base_pose.to_isometry();
        let q_right = setup.arms[0].as_ref().expect("right").start;
        let standing = right.solids_at(&q_right[..6], 0.03);
        assert_eq!(standing.len(), setup.arms[0].as_ref().expect("right").model.shapes().iter().filter(|s| s.frame > 1).count());
        assert!(standing.iter().all(|s| s.what == "the right arm (ur5)"));
        left.reach(&start, &standing, None).expect("at the starts the arms are 70 cm apart");
        // Kept 1.2 m from: nothing within the left arm's reach is.
        let e = left.reach(&start, &right.solids_at(&q_right[..6], 1.2), None).expect_err("blocked by the right arm");
        assert_eq!(e.touching.as_deref(), Some("the right arm (ur5)"), "{e}");
        assert!(e.to_string().contains("the last within the clearance of the right arm (ur5)"), "{e}");
    }

    /// The rehearsal of the tick's arm motion: from the arm's start, a pose 10 cm over is got
    /// to; one under the table's top stalls with the arm at the table, named; the right arm
    /// standing in the way of the left holds the left back, named.
    #[test]
    fn the_arms_own_motion_is_rehearsed_and_a_stall_is_named() {
        use crate::motion::distance::Obstacle;
        let setup = preshape_config::Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let right = ArmReach::of(&setup, 0).expect("right");
        let q = setup.arms[0].as_ref().expect("right").start;
        let start = setup.config.hands.right.base_pose.to_isometry();
        let c = &setup.config.scene;
        let table = Obstacle::new(&Vector3::from(c.table.size_m), &c.table.center_pose());
        let far_box = Obstacle::new(&Vector3::new(0.1, 0.1, 0.1), &Isometry3::translation(5.0, 5.0, 5.0));
        let over = Isometry3::translation(0.1, 0.0, 0.0) * start;
        right.follow(&q[..6], &[over, start], std::slice::from_ref(&table), &far_box, None).expect("10 cm over and back");

        let under = Isometry3::translation(0.0, 0.0, -0.45) * start;
        let e = right.follow(&q[..6], &[over, under], std::slice::from_ref(&table), &far_box, None).expect_err("under the table");
        assert_eq!(e.waypoint, 1, "{e}");
        assert!(matches!(e.held_by, Some((_, Body::Table))), "{e}");
        assert!(e.short_m > 0.05, "{e}");
        assert!(e.to_string().starts_with("its motion from where it stands stalls"), "{e}");

        // The right arm standing with its hand in the middle of the table: the left hand sent
        // next to it gets there without it, and is held back by it with it.
        let left = ArmReach::of(&setup, 1).expect("left");
        let q_left = setup.arms[1].as_ref().expect("left").start;
        let left_start = setup.config.hands.left.base_pose.to_isometry();
        let meet = Isometry3::from_parts(nalgebra::Translation3::new(0.45, 0.1, 0.35), start.rotation);
        let q_meet = right.reach(&meet, &[], None).expect("the right arm reaches the middle").q;
        let standing = right.standing_at(&q_meet[..6]);
        let there = Isometry3::from_parts(nalgebra::Translation3::new(0.45, 0.05, 0.35), left_start.rotation);
        left.follow(&q_left[..6], &[there], std::slice::from_ref(&table), &far_box, None).expect("the left hand gets there alone");
        let e = left
            .follow(&q_left[..6], &[there], std::slice::from_ref(&table), &far_box, Some(&standing))
            .expect_err("the right arm in the way");
        assert!(matches!(e.held_by, Some((_, Body::OtherArm))), "{e}");
    }

    /// A motion that gets there with a joint wound up to within [`FOLLOW_LIMIT_MARGIN_RAD`] of
    /// its limit is refused, naming the joint: the hand turned about its own axis (the last
    /// joint's) by 4.5 rad one way winds joint 6 from -1.57 rad to near its -6.28 limit or out to
    /// +2.9 rad, the other way round; one of the two is refused, the other gets there.
    #[test]
    fn a_motion_ending_near_a_joint_limit_is_refused_naming_the_joint() {
        use crate::motion::distance::Obstacle;
        let setup = preshape_config::Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let right = ArmReach::of(&setup, 0).expect("right");
        let q = setup.arms[0].as_ref().expect("right").start;
        let start = setup.config.hands.right.base_pose.to_isometry();
        let far_box = Obstacle::new(&Vector3::new(0.1, 0.1, 0.1), &Isometry3::translation(5.0, 5.0, 5.0));
        let wound = |sign: f64| -> [Isometry3<f64>; 3] {
            core::array::from_fn(|k| start * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), sign * 1.5 * (k + 1) as f64))
        };
        let [a, b] = [1.0, -1.0].map(|sign| right.follow(&q[..6], &wound(sign), &[], &far_box, None));
        let refused = match (&a, &b) {
            (Err(e), Ok(_)) | (Ok(_), Err(e)) => e,
            _ => panic!("one way refused, the other not: {a:?} {b:?}"),
        };
        let (joint, room) = refused.at_limit.expect("refused for the joint's limit");
        assert_eq!(joint, 5, "{refused}");
        assert!(room < FOLLOW_LIMIT_MARGIN_RAD, "{refused}");
        assert!(refused.to_string().contains("with joint 6"), "{refused}");
    }
}

//! Whether an arm reaches a hand base pose: an inverse kinematics at plan time.
//!
//! A preshape the planner chooses (section III) fixes the hand base's pose; with the hand on an arm,
//! that pose is only a grasp if the arm can put its flange there within its joint limits and clear of
//! the scene. [`Reachability::solve`] answers with joint angles or with why not: damped least
//! squares (Levenberg-Marquardt: `dq = J' (J J' + lambda^2 I)^-1 e`, the error `e` of position and
//! of orientation weighed as in the tick's IK, every iterate clamped into the joint limits) from a
//! few starts in turn: the arm's posture, then the seeds spread over the joint ranges by a fixed
//! low-discrepancy sequence (the same every run). The first start whose solution is within the
//! tolerance and passes the caller's clearance check answers. [`Reachability::reference`] is the
//! same solver with many more starts and iterations, for judging the fast one.
//!
//! Allocation-free but not for the tick: milliseconds at worst, at plan time.

use nalgebra::{Cholesky, Isometry3, SMatrix, SVector, Vector3, Vector6};
use preshape_model::arm::{ArmFrames, ArmGeometry, ArmModel, ArmShapes, MAX_ARM_JOINTS};
use preshape_model::geometry::{cuboid, to_pose};
use preshape_model::parry::query;

/// How hard the solver tries and what counts as reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachSettings {
    /// Starts tried, the posture first.
    pub starts: usize,
    /// Iterations per start.
    pub iterations: usize,
    /// Position tolerance, m.
    pub tolerance_m: f64,
    /// Orientation tolerance, rad.
    pub tolerance_rad: f64,
    /// A rotation of one radian weighs as this many metres.
    pub rotation_scale_m: f64,
    /// Levenberg-Marquardt damping.
    pub damping: f64,
}

impl Default for ReachSettings {
    fn default() -> Self {
        Self { starts: 32, iterations: 80, tolerance_m: 1e-4, tolerance_rad: 1e-3, rotation_scale_m: 0.2, damping: 0.02 }
    }
}

/// Why a pose was not reached.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Unreached {
    /// No start came within the tolerance: the nearest it came, m and rad.
    OutOfReach { position_m: f64, orientation_rad: f64 },
    /// Solutions were found, but every one was refused by the clearance check.
    Blocked { solutions: usize },
}

impl std::fmt::Display for Unreached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unreached::OutOfReach { position_m, orientation_rad } => {
                write!(
                    f,
                    "out of its reach within its joint limits (at best {:.1} mm and {:.2} degrees off)",
                    position_m * 1e3,
                    orientation_rad.to_degrees()
                )
            }
            Unreached::Blocked { solutions } => write!(f, "reached by {solutions} arm postures, each of them touching the scene"),
        }
    }
}

/// Joint angles that put the flange at the pose asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reached {
    pub q: [f64; MAX_ARM_JOINTS],
    /// Which start found it (0 the posture).
    pub start: usize,
    /// Iterations it took from that start.
    pub iterations: usize,
}

/// The plan-time IK of one arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reachability {
    settings: ReachSettings,
}

impl Reachability {
    pub fn new(settings: ReachSettings) -> Self {
        Self { settings }
    }

    /// The slow reference: 200 starts of 300 iterations.
    pub fn reference() -> Self {
        Self::new(ReachSettings { starts: 200, iterations: 300, ..ReachSettings::default() })
    }

    /// Joint angles that put the flange of `arm` (its base at `base`) at `flange`, within its joint
    /// limits, that `clear` accepts (given the arm's frames there), trying `posture` first.
    pub fn solve(
        &self,
        arm: &ArmModel,
        base: &Isometry3<f64>,
        flange: &Isometry3<f64>,
        posture: &[f64],
        mut clear: impl FnMut(&ArmFrames) -> bool,
    ) -> Result<Reached, Unreached> {
        let mut frames = ArmFrames::default();
        let (mut best_p, mut best_r, mut blocked) = (f64::INFINITY, f64::INFINITY, 0);
        for start in 0..self.settings.starts {
            let mut q = [0.0; MAX_ARM_JOINTS];
            seed(arm, posture, start, &mut q);
            let (iterations, dp, dr) = self.descend(arm, base, flange, &mut q, &mut frames);
            if dp <= self.settings.tolerance_m && dr <= self.settings.tolerance_rad {
                if clear(&frames) {
                    return Ok(Reached { q, start, iterations });
                }
                blocked += 1;
            }
            if dp + dr * self.settings.rotation_scale_m < best_p + best_r * self.settings.rotation_scale_m {
                (best_p, best_r) = (dp, dr);
            }
        }
        Err(if blocked > 0 {
            Unreached::Blocked { solutions: blocked }
        } else {
            Unreached::OutOfReach { position_m: best_p, orientation_rad: best_r }
        })
    }

    /// Damped least squares from `q`; leaves `frames` at the last iterate. Returns the iterations
    /// taken and the position and orientation errors left.
    fn descend(
        &self,
        arm: &ArmModel,
        base: &Isometry3<f64>,
        goal: &Isometry3<f64>,
        q: &mut [f64; MAX_ARM_JOINTS],
        frames: &mut ArmFrames,
    ) -> (usize, f64, f64) {
        let s = &self.settings;
        let n = arm.dof();
        let mut jac = SMatrix::<f64, 6, MAX_ARM_JOINTS>::zeros();
        let damping = SMatrix::<f64, 6, 6>::identity() * (s.damping * s.damping);
        for it in 0..=s.iterations {
            arm.forward(base, q, frames);
            let dp = goal.translation.vector - frames.flange.translation.vector;
            let dphi = (goal.rotation * frames.flange.rotation.inverse()).scaled_axis();
            let (ep, er) = (dp.norm(), dphi.norm());
            if (ep <= s.tolerance_m && er <= s.tolerance_rad) || it == s.iterations {
                return (it, ep, er);
            }
            arm.jacobian(frames, &nalgebra::Point3::from(frames.flange.translation.vector), &mut jac);
            let mut e = Vector6::new(dp.x, dp.y, dp.z, dphi.x, dphi.y, dphi.z);
            for r in 3..6 {
                e[r] *= s.rotation_scale_m;
                for k in 0..n {
                    jac[(r, k)] *= s.rotation_scale_m;
                }
            }
            let Some(ch) = Cholesky::new(jac * jac.transpose() + damping) else { return (it, ep, er) };
            let dq: SVector<f64, MAX_ARM_JOINTS> = jac.transpose() * ch.solve(&e);
            for (k, j) in arm.joints().iter().enumerate() {
                q[k] = (q[k] + dq[k]).clamp(j.lower_rad, j.upper_rad);
            }
        }
        (s.iterations, f64::INFINITY, f64::INFINITY)
    }
}

/// A hand's arm as the grasp planner checks it: the configured arm and the solver.
#[derive(Debug, Clone)]
pub struct ArmReach {
    /// `"right"` or `"left"`.
    pub side: &'static str,
    pub arm: preshape_config::Arm,
    pub solver: Reachability,
}

impl ArmReach {
    /// The arm of hand `hand` (wire order) in `setup`, if it has one.
    pub fn of(setup: &preshape_config::Setup, hand: usize) -> Option<Self> {
        let arm = setup.arms[hand].clone()?;
        Some(Self { side: ["right", "left"][hand], arm, solver: Reachability::new(ReachSettings::default()) })
    }

    /// "the right arm (ur5)".
    pub fn describe(&self) -> String {
        format!("the {} arm ({})", self.side, self.arm.model.name())
    }

    /// Joint angles that put the hand's base at `hand_base` with every arm shape past the first
    /// joint (those that move other than by turning in place about the base) at least
    /// `clearance_m` from each of `cuboids` (full edge lengths, pose of the centre).
    pub fn reach(
        &self,
        hand_base: &Isometry3<f64>,
        cuboids: &[(Vector3<f64>, Isometry3<f64>)],
        clearance_m: f64,
    ) -> Result<Reached, Unreached> {
        let model = &self.arm.model;
        let mut shapes = ArmShapes::new(model);
        let solids: Vec<_> = cuboids.iter().map(|(size, pose)| (cuboid(size), to_pose(pose))).collect();
        let clear = |frames: &ArmFrames| {
            shapes.update(model, frames);
            model.shapes().iter().zip(&shapes.poses).filter(|(s, _)| s.frame > 1).all(|(s, pose)| {
                solids.iter().all(|(c, at)| {
                    let d = match &s.geometry {
                        ArmGeometry::Cuboid(b) => query::distance(pose, b, at, c),
                        ArmGeometry::Capsule(k) => query::distance(pose, k, at, c),
                    };
                    d.is_ok_and(|d| d.distance >= clearance_m)
                })
            })
        };
        self.solver.solve(model, &self.arm.base, &self.arm.flange_for(hand_base), &self.arm.posture, clear)
    }
}

/// Start `start`: 0 the posture, then points of a Halton sequence (bases 2, 3, 5, ...) over the
/// joint ranges, kept off their ends.
fn seed(arm: &ArmModel, posture: &[f64], start: usize, q: &mut [f64; MAX_ARM_JOINTS]) {
    const PRIMES: [usize; MAX_ARM_JOINTS] = [2, 3, 5, 7, 11, 13, 17];
    for (k, j) in arm.joints().iter().enumerate() {
        q[k] = if start == 0 {
            posture[k].clamp(j.lower_rad, j.upper_rad)
        } else {
            let u = halton(start, PRIMES[k]);
            j.lower_rad + (0.05 + 0.9 * u) * (j.upper_rad - j.lower_rad)
        };
    }
}

/// The `i`-th element of the van der Corput sequence in `base`.
fn halton(mut i: usize, base: usize) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_model::arm::pose;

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
            assert!(arm.reach(&pre.base, &[], 0.0).is_ok(), "tasks {:?}: the right arm reaches its chosen grasp", g.tasks);
            right += 1;
        }
        assert!(right >= 1, "the right hand has no grasp");
        // Two metres off: nothing the right hand could grasp is within a UR5's 0.85 m.
        let far = paper_plan(&with_right_arm("[0.45, -2.5, 0.0]", POSTURE).expect("loads"));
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
}

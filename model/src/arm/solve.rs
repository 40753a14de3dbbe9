//! Whether an arm reaches a flange pose: the inverse kinematics of set-up and plan time.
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
//! The configuration solves with it for each arm's start (the joint angles that put the hand at its
//! configured base pose); the grasp planner for each candidate preshape
//! (`preshape_planner::grasp::reachability`).
//!
//! Allocation-free but not for the tick: milliseconds at worst, at set-up and plan time.

use nalgebra::{Cholesky, Isometry3, SMatrix, SVector, Vector6};

use super::{ArmFrames, ArmModel, MAX_ARM_JOINTS};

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

/// Start `start`: 0 the posture, then points of a Halton sequence (bases 2, 3, 5, ...) over the
/// joint ranges, kept off their ends.
pub fn seed(arm: &ArmModel, posture: &[f64], start: usize, q: &mut [f64; MAX_ARM_JOINTS]) {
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

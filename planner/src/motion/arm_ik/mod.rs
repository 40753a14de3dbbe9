//! Differential IK: the hand base motion the vector field asks for, as arm joint speeds, every
//! tick.
//!
//! The paper moves each hand's base along the field ("hand base motion corresponds to arm motion.
//! We derive arm motion so that its tip, namely hand base can converge to its desired position and
//! orientation"). With the hand on an arm, the base's commanded twist `V` (its velocity and angular
//! velocity, world axes, at the base's origin) becomes joint speeds `v` by a small QP, in
//! `x = [v; alpha]`:
//!
//! ```text
//! min  rho/2 |W (J v - alpha V)|^2 + lambda^2/2 |v|^2 + w/2 |v - v_posture|^2 + mu/2 (1 - alpha)^2
//! s.t. lo <= v <= hi                          joint position, speed and acceleration limits
//!      0 <= alpha <= 1                         never faster than commanded
//!      n_i' J_i v >= -s (d_i - d_min) / (d_s - d_min)   a clearance row per arm shape near something
//! ```
//!
//! `alpha` is the share of the commanded motion done this tick (Drake's differential IK keeps the
//! direction the same way). With `rho` far above the other weights, the QP keeps the direction and
//! slows down (`alpha < 1`) where the limits or a near-singular pose would need the joints to go
//! faster than they may, instead of turning the hand off its path; `lambda` grows as the smallest
//! singular value of `W J` falls below [`DiffIkSettings::singular_value`] (damped least squares),
//! so no joint speed blows up near a singularity and the hand slows there rather than stops. `W` weighs a rotation of one radian as [`DiffIkSettings::rotation_scale_m`]
//! metres. `v_posture` pulls toward a configured posture, weighed only in the null space of `J`
//! (`w` is `w N`, `N = I - J^+ J`), so that it turns the arm's redundant joints (the seventh) and
//! nothing the hand would feel.
//!
//! The clearance rows are what the distance queries found: for an arm shape at distance `d_i` from
//! something (within the influence distance `d_s`), its witness point may approach along the
//! normal at most at `s` at `d_s`, slower in proportion nearer, and not at all at `d_min`: a
//! velocity damper, so the approach dies out before `d_min` at a deceleration the joints can give
//! (a row that only forbade crossing `d_min` within the tick would let a shape arrive at speed,
//! with no room to brake). A row that already fails where the joints brake hardest (the arm is
//! inside `d_min`) is kept from getting worse rather than made infeasible.
//!
//! # How it is solved, and why that is exact
//! A primal active-set method on the dense problem (8 unknowns, at most 32 rows): it starts at the
//! braking point (`v` as near zero as the acceleration limits allow, `alpha = 0`), which meets every
//! row; each iteration solves the problem with the working set's rows as equalities in closed
//! form (the range-space equations with the Cholesky factors of `H` and of `C H^-1 C'`), steps
//! toward that solution as far as the other rows allow, takes in the row that blocks, or drops the
//! row with the most negative multiplier when the step is zero. It ends when the step is zero and
//! every multiplier non-negative: the QP's KKT conditions, which a convex QP's optimum meets and
//! only it, so the answer is certified, not approximate. When the iterations run out
//! ([`IkEnd::Unsettled`]) the point reached is still feasible (every iterate is), just not optimal.
//!
//! # Real-time
//! [`DiffIk::step`] uses fixed-size matrices only: no allocation.

use nalgebra::{Cholesky, Point3, SMatrix, SVector, SymmetricEigen, Vector6};
use preshape_model::arm::{ArmFrames, ArmModel, MAX_ARM_JOINTS};

/// The QP's unknowns: the joint speeds (padded to seven) and `alpha`.
const NV: usize = MAX_ARM_JOINTS + 1;
/// Index of `alpha` in the unknowns.
const ALPHA: usize = MAX_ARM_JOINTS;
/// The most clearance rows one step takes.
pub const MAX_CLEARANCE_ROWS: usize = 16;
/// Rows: two bounds per unknown, then the clearance rows.
const MAX_ROWS: usize = 2 * NV + MAX_CLEARANCE_ROWS;
/// The weight of keeping the commanded direction (`rho`).
const RHO: f64 = 1e4;
/// Below this smallest singular value of `W J` (m per rad) the hand may leave the commanded
/// direction to leave the singular pose ([`DiffIk::way_out`]).
pub const ESCAPE_SINGULAR_VALUE: f64 = 0.005;
/// Iterations of the active-set method before it gives up on optimality.
const MAX_ITERATIONS: usize = 4 * MAX_ROWS;

/// How the IK weighs and limits; the defaults suit an arm carrying a hand at 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffIkSettings {
    /// The tick, s.
    pub dt_s: f64,
    /// Every joint's acceleration limit, rad/s^2.
    pub max_accel_rad_s2: f64,
    /// A rotation of one radian weighs as this many metres of translation.
    pub rotation_scale_m: f64,
    /// The largest damping `lambda`, at a singular pose.
    pub max_damping: f64,
    /// Below this smallest singular value of `W J` (m per rad) the damping grows.
    pub singular_value: f64,
    /// Gain of the pull toward the posture, 1/s.
    pub posture_gain: f64,
    /// The least distance every arm shape keeps, m.
    pub min_clearance_m: f64,
    /// The distance within which the clearance rows slow the approach, m.
    pub influence_m: f64,
    /// How fast a shape may approach something at the influence distance, m/s.
    pub approach_speed_m_s: f64,
}

impl Default for DiffIkSettings {
    fn default() -> Self {
        Self {
            dt_s: 1e-3,
            max_accel_rad_s2: 10.0,
            rotation_scale_m: 0.2,
            max_damping: 0.1,
            singular_value: 0.05,
            posture_gain: 1.0,
            min_clearance_m: 0.005,
            influence_m: 0.05,
            approach_speed_m_s: 0.25,
        }
    }
}

/// One clearance row: an arm shape's witness point near something.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// The arm frame the shape moves with (as [`preshape_model::arm::ArmShape::frame`]).
    pub frame: usize,
    /// The witness point on the arm's shape, world frame.
    pub point: Point3<f64>,
    /// Unit normal from the other body toward the arm.
    pub normal: nalgebra::Vector3<f64>,
    /// Their distance, m (negative when they overlap).
    pub distance_m: f64,
}

/// How the QP ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkEnd {
    /// At its certified optimum.
    Optimal,
    /// The iterations ran out; the speeds are feasible but not optimal.
    Unsettled,
}

/// One tick's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkStep {
    /// Joint speeds, rad/s (entries past the arm's joints are zero).
    pub velocity: [f64; MAX_ARM_JOINTS],
    /// The joint targets for the next tick: `q + v dt`.
    pub position: [f64; MAX_ARM_JOINTS],
    /// The share of the commanded motion done: 1 in the clear, less near a limit or a singularity.
    pub alpha: f64,
    /// The smallest singular value of `W J`, m per rad.
    pub min_singular_value: f64,
    /// Rows that held with equality at the end.
    pub active_rows: usize,
    /// The clearance row (its index in the step's `clearances`) that holds the motion back: of
    /// those met with equality, the one with the least slack.
    pub held_by: Option<usize>,
    pub end: IkEnd,
}

/// The QP of one tick, dense, in `x = [v; alpha]`: `min x'Hx/2 + g'x  s.t.  C x <= d`.
struct Qp {
    h: SMatrix<f64, NV, NV>,
    g: SVector<f64, NV>,
    c: [SVector<f64, NV>; MAX_ROWS],
    d: [f64; MAX_ROWS],
    rows: usize,
}

impl Qp {
    fn push(&mut self, c: SVector<f64, NV>, d: f64) {
        self.c[self.rows] = c;
        self.d[self.rows] = d;
        self.rows += 1;
    }
}

/// The differential IK of one arm: its settings (the step keeps no state between ticks; the caller
/// hands it the speeds it commanded last).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffIk {
    settings: DiffIkSettings,
}

impl DiffIk {
    pub fn new(settings: DiffIkSettings) -> Self {
        Self { settings }
    }

    pub fn settings(&self) -> &DiffIkSettings {
        &self.settings
    }

    /// Joint speeds that move `point` (carried by the flange: the hand base) along `twist`
    /// (`[velocity; angular velocity]`, world axes) from joint angles `q`, having commanded
    /// `v_prev` last tick, pulled toward `posture` where the arm is redundant, kept clear by
    /// `clearances` (at most [`MAX_CLEARANCE_ROWS`]; the rest are left out).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        arm: &ArmModel,
        frames: &ArmFrames,
        q: &[f64],
        v_prev: &[f64],
        posture: &[f64],
        point: &Point3<f64>,
        twist: &Vector6<f64>,
        clearances: &[Clearance],
    ) -> IkStep {
        let s = &self.settings;
        let n = arm.dof();
        let mut jac = SMatrix::<f64, 6, MAX_ARM_JOINTS>::zeros();
        arm.jacobian(frames, point, &mut jac);
        for r in 3..6 {
            for k in 0..n {
                jac[(r, k)] *= s.rotation_scale_m;
            }
        }
        let mut v_cmd = *twist;
        for r in 3..6 {
            v_cmd[r] *= s.rotation_scale_m;
        }
        let sigma_min = min_singular_value(&jac);
        let ratio = (sigma_min / s.singular_value).min(1.0);
        let damping2 = s.max_damping * s.max_damping * (1.0 - ratio * ratio) + 1e-9;
        let mut qp = Qp { h: SMatrix::zeros(), g: SVector::zeros(), c: [SVector::zeros(); MAX_ROWS], d: [0.0; MAX_ROWS], rows: 0 };
        self.objective(&mut qp, &jac, &v_cmd, q, posture, n, damping2);
        self.way_out(&mut qp, &jac, &v_cmd, sigma_min, n);
        let x0 = self.bounds(&mut qp, arm, q, v_prev);
        let first = qp.rows;
        self.clearance_rows(&mut qp, arm, frames, clearances, &x0);
        let (mut x, active, end) = solve(&qp, x0);
        let held_by = (first..qp.rows)
            .map(|r| (r - first, qp.d[r] - qp.c[r].dot(&x)))
            .filter(|&(i, slack)| slack <= 1e-7 * (1.0 + qp.d[first + i].abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        // Every iterate meets the rows; rounding may leave alpha a hair outside [0, 1].
        x[ALPHA] = x[ALPHA].clamp(0.0, 1.0);
        let mut step = IkStep {
            velocity: [0.0; MAX_ARM_JOINTS],
            position: [0.0; MAX_ARM_JOINTS],
            alpha: x[ALPHA],
            min_singular_value: sigma_min,
            active_rows: active,
            held_by,
            end,
        };
        for k in 0..n {
            step.velocity[k] = x[k];
            step.position[k] = q[k] + x[k] * s.dt_s;
        }
        step
    }

    /// `H` and `g` of the objective; the padded speeds of a six-joint arm get a unit diagonal and
    /// nothing else, so they stay zero.
    #[allow(clippy::too_many_arguments)]
    fn objective(
        &self,
        qp: &mut Qp,
        jac: &SMatrix<f64, 6, MAX_ARM_JOINTS>,
        v_cmd: &Vector6<f64>,
        q: &[f64],
        posture: &[f64],
        n: usize,
        damping2: f64,
    ) {
        const POSTURE_WEIGHT: f64 = 1e-2;
        const MU: f64 = 1.0;
        let mut a = SMatrix::<f64, 6, NV>::zeros();
        a.fixed_view_mut::<6, MAX_ARM_JOINTS>(0, 0).copy_from(jac);
        a.set_column(ALPHA, &(-v_cmd));
        qp.h = a.transpose() * a * RHO;
        // The posture's pull, in the null space of J only: `w/2 (v - v_p)' N (v - v_p)` with
        // `N = I - J' (J J' + eps)^-1 J`, so it turns a redundant arm's elbow and neither slows nor
        // turns the hand (a six-joint arm's `N` is all but zero).
        let mut pull = SVector::<f64, MAX_ARM_JOINTS>::zeros();
        for k in 0..n {
            pull[k] = self.settings.posture_gain * (posture[k] - q[k]);
        }
        let mut null = SMatrix::<f64, MAX_ARM_JOINTS, MAX_ARM_JOINTS>::zeros();
        if let Some(ch) = Cholesky::new(jac * jac.transpose() + SMatrix::<f64, 6, 6>::identity() * 1e-10) {
            null = SMatrix::identity() - jac.transpose() * ch.solve(jac);
        }
        let towards = null * pull;
        for k in 0..MAX_ARM_JOINTS {
            if k < n {
                for l in 0..n {
                    qp.h[(k, l)] += POSTURE_WEIGHT * null[(k, l)];
                }
                qp.h[(k, k)] += damping2;
                qp.g[k] = -POSTURE_WEIGHT * towards[k];
            } else {
                qp.h[(k, k)] = 1.0;
            }
        }
        qp.h[(ALPHA, ALPHA)] += MU;
        qp.g[ALPHA] = -MU;
    }

    /// At (all but) an exact singular pose the direction can be kept only by standing still (the
    /// commanded motion has a part no joint speed gives): below [`ESCAPE_SINGULAR_VALUE`] the
    /// least-squares term `beta/2 |J v - V|^2` joins the objective, `beta` growing to `rho` at a
    /// singular value of 0, so the hand does what it can of the commanded motion (and leaves the
    /// singular pose) instead of halting there. Above it nothing changes: near a singularity the
    /// hand slows and keeps its direction.
    fn way_out(&self, qp: &mut Qp, jac: &SMatrix<f64, 6, MAX_ARM_JOINTS>, v_cmd: &Vector6<f64>, sigma_min: f64, n: usize) {
        if sigma_min >= ESCAPE_SINGULAR_VALUE {
            return;
        }
        let beta = RHO * (1.0 - sigma_min / ESCAPE_SINGULAR_VALUE);
        let jtj = jac.transpose() * jac * beta;
        let jtv = jac.transpose() * v_cmd * beta;
        for k in 0..n {
            for l in 0..n {
                qp.h[(k, l)] += jtj[(k, l)];
            }
            qp.g[k] -= jtv[k];
        }
    }

    /// The joints' and `alpha`'s bounds as rows; returns the braking point, which meets them.
    fn bounds(&self, qp: &mut Qp, arm: &ArmModel, q: &[f64], v_prev: &[f64]) -> SVector<f64, NV> {
        let (dt, acc) = (self.settings.dt_s, self.settings.max_accel_rad_s2);
        let mut x0 = SVector::<f64, NV>::zeros();
        for (k, j) in arm.joints().iter().enumerate() {
            // Reaching a limit at the most the acceleration allows to brake, and within a tick.
            let room_hi = (j.upper_rad - q[k]).max(0.0);
            let room_lo = (q[k] - j.lower_rad).max(0.0);
            let hi_pos = (2.0 * acc * room_hi).sqrt().min(room_hi / dt);
            let lo_pos = -(2.0 * acc * room_lo).sqrt().min(room_lo / dt);
            let (mut hi, mut lo) = (hi_pos.min(j.max_speed_rad_s), lo_pos.max(-j.max_speed_rad_s));
            let (acc_hi, acc_lo) = (v_prev[k] + acc * dt, v_prev[k] - acc * dt);
            if acc_lo <= hi && acc_hi >= lo {
                hi = hi.min(acc_hi);
                lo = lo.max(acc_lo);
            } else if acc_lo > hi {
                lo = hi; // the limits win over the acceleration: brake to the nearest allowed speed
            } else {
                hi = lo;
            }
            qp.push(SVector::ith(k, 1.0), hi);
            qp.push(SVector::ith(k, -1.0), -lo);
            x0[k] = 0.0f64.clamp(lo, hi);
        }
        qp.push(SVector::ith(ALPHA, 1.0), 1.0);
        qp.push(SVector::ith(ALPHA, -1.0), 0.0);
        x0
    }

    /// A row per clearance: the witness point may not come nearer than the least clearance.
    fn clearance_rows(&self, qp: &mut Qp, arm: &ArmModel, frames: &ArmFrames, clearances: &[Clearance], x0: &SVector<f64, NV>) {
        let mut jp = SMatrix::<f64, 3, MAX_ARM_JOINTS>::zeros();
        for c in clearances.iter().take(MAX_CLEARANCE_ROWS) {
            arm.point_jacobian(frames, c.frame, &c.point, &mut jp);
            let along = jp.transpose() * c.normal;
            let mut row = SVector::<f64, NV>::zeros();
            row.fixed_rows_mut::<MAX_ARM_JOINTS>(0).copy_from(&(-along));
            // The velocity damper: approach at most `approach_speed` at the influence distance,
            // slower in proportion nearer, not at all at the least clearance.
            let s = &self.settings;
            let rhs = s.approach_speed_m_s * (c.distance_m - s.min_clearance_m) / (s.influence_m - s.min_clearance_m);
            qp.push(row, rhs.max(row.dot(x0)));
        }
    }
}

/// The smallest singular value of a 6 x 7 matrix (from the eigenvalues of `J J'`).
fn min_singular_value(jac: &SMatrix<f64, 6, MAX_ARM_JOINTS>) -> f64 {
    let e = SymmetricEigen::new(jac * jac.transpose());
    e.eigenvalues.min().max(0.0).sqrt()
}

/// The primal active-set method from the feasible `x0`: the point reached, how many rows are active,
/// and whether it is the certified optimum.
fn solve(qp: &Qp, mut x: SVector<f64, NV>) -> (SVector<f64, NV>, usize, IkEnd) {
    let Some(hc) = Cholesky::new(qp.h) else { return (x, 0, IkEnd::Unsettled) };
    let mut work = [0usize; NV];
    let mut k = 0usize;
    // After a full step the iterate is the working set's optimum: its step is zero but for
    // rounding, and only the multipliers are left to look at.
    let mut at_optimum = false;
    for _ in 0..MAX_ITERATIONS {
        let grad = qp.h * x + qp.g;
        let Some((p, lambda)) = equality_step(qp, &hc, &work[..k], &grad) else { return (x, k, IkEnd::Unsettled) };
        if at_optimum || p.norm() <= 1e-10 {
            let (most_negative, at) = (0..k).fold((0.0, usize::MAX), |(m, at), i| if lambda[i] < m { (lambda[i], i) } else { (m, at) });
            if most_negative >= -1e-9 {
                return (x, k, IkEnd::Optimal);
            }
            work.copy_within(at + 1..k, at);
            k -= 1;
            at_optimum = false;
            continue;
        }
        let (mut t, mut block) = (1.0f64, None);
        for r in 0..qp.rows {
            if work[..k].contains(&r) {
                continue;
            }
            let cp = qp.c[r].dot(&p);
            if cp > 1e-14 {
                let tr = ((qp.d[r] - qp.c[r].dot(&x)) / cp).max(0.0);
                if tr < t {
                    (t, block) = (tr, Some(r));
                }
            }
        }
        x += p * t;
        match block {
            None => at_optimum = true,
            Some(_) if k == NV => return (x, k, IkEnd::Unsettled),
            Some(r) => {
                work[k] = r;
                k += 1;
            }
        }
    }
    (x, k, IkEnd::Unsettled)
}

/// The step `p` to the optimum with the working rows as equalities, and their multipliers:
/// `min p'Hp/2 + grad'p  s.t.  C_W p = 0`, by the range-space equations. `None` when the working
/// rows are dependent.
fn equality_step(
    qp: &Qp,
    hc: &Cholesky<f64, nalgebra::Const<NV>>,
    work: &[usize],
    grad: &SVector<f64, NV>,
) -> Option<(SVector<f64, NV>, SVector<f64, NV>)> {
    let hg = hc.solve(grad);
    if work.is_empty() {
        return Some((-hg, SVector::zeros()));
    }
    // Y = H^-1 C_W', M = C_W Y (padded with a unit diagonal past the working rows).
    let mut y = SMatrix::<f64, NV, NV>::zeros();
    let mut m = SMatrix::<f64, NV, NV>::identity();
    let mut rhs = SVector::<f64, NV>::zeros();
    for (i, &r) in work.iter().enumerate() {
        y.set_column(i, &hc.solve(&qp.c[r]));
    }
    for (i, &r) in work.iter().enumerate() {
        for (l, _) in work.iter().enumerate() {
            m[(i, l)] = qp.c[r].dot(&y.column(l));
        }
        rhs[i] = -qp.c[r].dot(&hg);
    }
    let mc = Cholesky::new(m)?;
    // A working row (nearly) a combination of the others leaves a pivot at zero (or NaN).
    if !(0..work.len()).all(|i| mc.l()[(i, i)] > 1e-9) {
        return None;
    }
    let lambda = mc.solve(&rhs);
    let p = -hg - y * lambda;
    Some((p, lambda))
}

#[cfg(test)]
mod tests;

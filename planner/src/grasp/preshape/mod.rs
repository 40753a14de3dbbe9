//! Preshape planning (paper section III-D): desired fingertip positions from the preshaping box,
//! then the hand base pose and joint angles from the linearized problem of eqs. (4)-(5):
//!
//! ```text
//!   p_fid = p_h + R_h(phi_h) p_fi(q_i)                        (4)
//!   min dx'dx  s.t.  A1 dx = b1 (eq. 4 linearized),  A2 dx <= b2 (joint limits)   (5)
//! ```
//!
//! `x = [p_h; phi_h; q]` with `q` the actuated joints (the coupled distal joints follow their
//! masters, so the coupling holds in every solution). The nominal state `x_0` puts the hand base
//! where the grasping plane of a nominal preshape coincides with the preshaping box. The paper
//! solves (5) once; [`PreshapeOptions::max_iterations`] > 1 re-linearizes at the solution until the
//! fingertip error is below [`PreshapeOptions::tolerance_m`], minimizing the distance to `x_0`
//! (`|x_n + dx - x_0|^2`, eq. (5)'s objective at the first step). Each QP is solved as the `qp` module says: in closed form on the
//! rows active at the previous linearization when that is provably its optimum, with Clarabel otherwise.
//!
//! The *grasping plane* of fingertips: its origin is midway between the thumb tip and the centre
//! of the other fingertips' triangle (or segment, or point); x is that triangle's normal (or the
//! direction orthogonal to the segment through the thumb tip), pointing toward the thumb; y runs
//! from the ring (last) to the index (first) fingertip. Force closure holds when the line along x
//! through the thumb tip passes through the triangle (segment).

use std::time::Instant;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3};
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, from_point, from_vector, sphere_to_cuboid_bound, to_pose};
use preshape_model::parry::math::{Pose, Vector};
use preshape_model::parry::shape::Cuboid;
use preshape_model::{Finger, Frames, HandModel, NQ, NX, displace_base};
use serde::Serialize;

use self::qp::{Linearized, QpEnd, RowKey, SolvedBy};
use crate::grasp::preshaping_box::PreshapingBox;

mod qp;

/// Settings of the preshape solve: `[planner.preshape]` of the configuration.
pub use preshape_config::tunables::PreshapeOptions;

/// The fingertip error below which [`HandGeometry::solve_clear`] adds the clearance rows, m.
const CLEARANCE_FROM_RESIDUAL_M: f64 = 5e-3;

/// A body the links of a preshape keep clear of (see [`HandGeometry::solve_clear`]).
#[derive(Debug, Clone, Copy)]
pub struct KeepOut {
    pub shape: Cuboid,
    pub pose: Pose,
    pub clearance_m: f64,
}

impl KeepOut {
    /// A box of full edge lengths `size` at `pose`.
    pub fn cuboid(size: &Vector3<f64>, pose: &Isometry3<f64>, clearance_m: f64) -> Self {
        Self { shape: cuboid(size), pose: to_pose(pose), clearance_m }
    }
}

/// How a preshape solve ended. Callers must match it: only `Solved` has a usable preshape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum PreshapeStatus {
    /// Every fingertip within the tolerance of its target.
    Solved,
    /// The last linearization's targets cannot be met within the joint limits.
    Infeasible,
    /// The iterations ran out before the tolerance was met (the residual says how close).
    IterationLimit,
    /// The QP solver failed numerically.
    SolverFailure,
}

/// Why a preshape solve ended without a preshape.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PreshapeFailure {
    /// The linearizations ran out, or stopped as not converging, with a fingertip `residual_m`
    /// from its target.
    NotConverged { linearizations: usize, residual_m: f64, diverging: bool },
    /// Eq. (5) at linearization `linearization` (1-based) has no step within the joint limits (and,
    /// when `keeping_clear`, the clearance rows).
    Unreachable { linearization: usize, residual_m: f64, keeping_clear: bool },
    /// The QP solver failed numerically.
    Solver { what: String },
}

impl std::fmt::Display for PreshapeFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotConverged { linearizations, residual_m, diverging } => write!(
                f,
                "{linearizations} linearizations left a fingertip {:.2} mm from its target{}",
                residual_m * 1e3,
                if *diverging { " (not converging)" } else { "" }
            ),
            Self::Unreachable { linearization, residual_m, keeping_clear } => write!(
                f,
                "the fingertip targets cannot be reached within the joint limits{} (linearization {linearization}, fingertip error {:.1} mm)",
                if *keeping_clear { " keeping the links clear of the box and the table" } else { "" },
                residual_m * 1e3
            ),
            Self::Solver { what } => f.write_str(what),
        }
    }
}

/// The result of a preshape solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Preshape {
    pub status: PreshapeStatus,
    /// Why it is not `Solved`.
    pub reason: Option<PreshapeFailure>,
    /// Hand base pose.
    pub base: Isometry3<f64>,
    /// Joint angles (wire order, coupled joints set).
    pub q: [f64; NQ],
    /// Fingers the grasp uses (the thumb first).
    pub fingers: Vec<Finger>,
    /// Their targets and reached positions (world).
    pub targets: Vec<Point3<f64>>,
    pub reached: Vec<Point3<f64>>,
    /// Largest fingertip error, m.
    pub residual_m: f64,
    pub iterations: usize,
    /// Whether the solved fingertips form a force-closure grasping plane.
    pub force_closure: bool,
    pub solve_time_s: f64,
    /// Linearizations Clarabel solved; the others were solved in closed form on the rows active
    /// at the previous one (see the `qp` module).
    pub clarabel_solves: usize,
}

/// A grasping plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspingPlane {
    pub pose: Isometry3<f64>,
    pub force_closure: bool,
}

/// The grasping plane of a thumb tip and the other fingertips (index first, ring last).
pub fn grasping_plane(thumb: &Point3<f64>, others: &[Point3<f64>]) -> Option<GraspingPlane> {
    let n = others.len();
    if n == 0 {
        return None;
    }
    let centroid = Point3::from(others.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64);
    let to_thumb = thumb - centroid;
    let (mut x, fc) = if n >= 3 {
        let normal = (others[1] - others[0]).cross(&(others[2] - others[0]));
        let nn = normal.norm();
        if nn < 1e-9 {
            return None;
        }
        let normal = normal / nn * normal.dot(&to_thumb).signum();
        (normal, inside_triangle(thumb, &normal, &others[0], &others[1], &others[2]))
    } else if n == 2 {
        let s = others[1] - others[0];
        let t = (thumb - others[0]).dot(&s) / s.norm_squared();
        let foot = others[0] + s * t;
        ((thumb - foot), (-1e-9..=1.0 + 1e-9).contains(&t))
    } else {
        (to_thumb, true)
    };
    let xn = x.norm();
    if xn < 1e-9 {
        return None;
    }
    x /= xn;
    let y_raw = if n >= 2 { others[0] - others[n - 1] } else { x.cross(&Vector3::z()) + x.cross(&Vector3::y()) * 1e-3 };
    let mut y = y_raw - x * x.dot(&y_raw);
    if y.norm() < 1e-9 {
        y = x.cross(&Vector3::z());
    }
    let y = y.normalize();
    let z = x.cross(&y);
    let origin = Point3::from((thumb.coords + centroid.coords) * 0.5);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(GraspingPlane {
        pose: Isometry3::from_parts(Translation3::from(origin.coords), UnitQuaternion::from_rotation_matrix(&r)),
        force_closure: fc,
    })
}

fn inside_triangle(p: &Point3<f64>, n: &Vector3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> bool {
    // Project p along n onto the triangle's plane, then barycentric signs.
    let q = p - n * n.dot(&(p - a));
    let s = |u: &Point3<f64>, v: &Point3<f64>| (v - u).cross(&(q - u)).dot(n);
    let (d1, d2, d3) = (s(a, b), s(b, c), s(c, a));
    (d1 >= -1e-12 && d2 >= -1e-12 && d3 >= -1e-12) || (d1 <= 1e-12 && d2 <= 1e-12 && d3 <= 1e-12)
}

/// What the planner knows of a hand's grasping geometry, measured from its model.
#[derive(Debug, Clone)]
pub struct HandGeometry {
    pub model: HandModel,
    /// +1 for a right hand (index on the grasping plane's +y), -1 for a left hand.
    pub chirality: f64,
    /// The preshape joint angles of a middle opening (thumb opposed, fingers slightly flexed).
    pub q_nominal: [f64; NQ],
    /// Grasping plane of `q_nominal` in the hand base frame.
    pub plane_in_hand: Isometry3<f64>,
    /// Nominal preshapes of several openings: (thumb-to-fingers distance, joint angles, grasping
    /// plane in the hand frame). The solve starts from the one whose opening fits the box.
    pub nominals: Vec<(f64, [f64; NQ], Isometry3<f64>)>,
    /// Largest thumb-to-finger distance at which the fingertips still face each other, m.
    pub span_m: f64,
    /// How deep below the palm surface the fingertips reach, m.
    pub reach_depth_m: f64,
}

fn wire(name: &str) -> usize {
    preshape_interfaces::JOINT_NAMES.iter().position(|n| *n == name).expect("a wire joint name")
}

impl HandGeometry {
    /// Measures the hand (allocates; setup only).
    pub fn measure(model: &HandModel) -> Self {
        let mut q = [0.0; NQ];
        let lim = |i: usize| (model.joints()[i].lower_rad, model.joints()[i].upper_rad);
        let at = |i: usize, f: f64| {
            let (lo, hi) = lim(i);
            lo + f * (hi - lo)
        };
        q[wire("thumb_palm_joint")] = at(wire("thumb_palm_joint"), 0.95);
        q[wire("thumb_flex_joint")] = at(wire("thumb_flex_joint"), 0.3);
        q[wire("thumb_pip_joint")] = at(wire("thumb_pip_joint"), 0.1);
        for f in ["index", "middle", "ring"] {
            q[wire(&format!("{f}_flex_joint"))] = at(wire(&format!("{f}_flex_joint")), 0.45);
            q[wire(&format!("{f}_pip_joint"))] = at(wire(&format!("{f}_pip_joint")), 0.2);
        }
        model.clamp_to_limits(&mut q);
        let mut frames = model.new_frames();
        model.forward(&Isometry3::identity(), &q, &mut frames);
        let tips: Vec<Point3<f64>> = Finger::ALL.iter().map(|&f| model.fingertip(&frames, f)).collect();
        let plane = grasping_plane(&tips[0], &tips[1..]).expect("the nominal preshape has a grasping plane");
        // Openings from wide to narrow: flex the fingers and the thumb together.
        let mut nominals = Vec::new();
        for k in 0..=10 {
            let f = k as f64 / 10.0;
            let mut qk = q;
            qk[wire("thumb_flex_joint")] = at(wire("thumb_flex_joint"), 0.1 + 0.5 * f);
            for name in ["index", "middle", "ring"] {
                qk[wire(&format!("{name}_flex_joint"))] = at(wire(&format!("{name}_flex_joint")), 0.2 + 0.6 * f);
                qk[wire(&format!("{name}_pip_joint"))] = at(wire(&format!("{name}_pip_joint")), 0.1 + 0.4 * f);
            }
            model.clamp_to_limits(&mut qk);
            model.forward(&Isometry3::identity(), &qk, &mut frames);
            let t: Vec<Point3<f64>> = Finger::ALL.iter().map(|&fi| model.fingertip(&frames, fi)).collect();
            // Keep only openings whose grasping plane faces the palm's side like the middle one
            // (a plane turned over would put the hand on the far side of the box).
            if let Some(gp) = grasping_plane(&t[0], &t[1..])
                && (gp.pose.rotation * Vector3::z()).dot(&(plane.pose.rotation * Vector3::z())) > 0.9
                && (gp.pose.rotation * Vector3::y()).dot(&(plane.pose.rotation * Vector3::y())) > 0.9
            {
                let centre = Point3::from((t[1].coords + t[2].coords + t[3].coords) / 3.0);
                nominals.push(((t[0] - centre).norm(), qk, gp.pose));
            }
        }
        // The plane's z is the palm normal for a right hand and its opposite for a left hand.
        let chirality = (plane.pose.rotation * Vector3::z()).x.signum();
        // Span and reach: sample thumb and finger flexion; keep poses whose pads face each other.
        let (mut span, mut depth) = (0.0f64, 0.0f64);
        let mut qs = q;
        for i in 0..=12 {
            for j in 0..=12 {
                qs[wire("thumb_flex_joint")] = at(wire("thumb_flex_joint"), i as f64 / 12.0);
                for f in ["index", "middle", "ring"] {
                    qs[wire(&format!("{f}_flex_joint"))] = at(wire(&format!("{f}_flex_joint")), j as f64 / 12.0);
                }
                model.clamp_to_limits(&mut qs);
                model.forward(&Isometry3::identity(), &qs, &mut frames);
                let t = model.fingertip(&frames, Finger::Thumb);
                let m = model.fingertip(&frames, Finger::Middle);
                let pad_t = frames.links[model.tip_link(Finger::Thumb)].rotation * Vector3::x();
                let pad_m = frames.links[model.tip_link(Finger::Middle)].rotation * Vector3::x();
                let d = m - t;
                if d.norm() > 1e-6 && pad_t.dot(&d) > 0.3 * d.norm() && pad_m.dot(&-d) > 0.3 * d.norm() {
                    span = span.max(d.norm());
                }
                depth = depth.max(m.x.min(t.x));
            }
        }
        Self { model: model.clone(), chirality, q_nominal: q, plane_in_hand: plane.pose, nominals, span_m: span, reach_depth_m: depth }
    }

    /// The fingers used for a preshaping box: all four when the fingers' face is wide enough for
    /// three fingertips at the finger spacing, three for two, else the thumb and the middle finger.
    pub fn fingers_for(&self, pb: &PreshapingBox, o: &PreshapeOptions) -> Vec<Finger> {
        let width = 2.0 * pb.half.y;
        if width >= 2.5 * o.finger_spacing_m {
            vec![Finger::Thumb, Finger::Index, Finger::Middle, Finger::Ring]
        } else if width >= 1.25 * o.finger_spacing_m {
            vec![Finger::Thumb, Finger::Index, Finger::Middle]
        } else {
            vec![Finger::Thumb, Finger::Middle]
        }
    }

    /// Desired fingertip positions (world) for a preshaping box placed at `pb_world`: the thumb at
    /// the centre of the thumb face, the others spread along y on the fingers' face, so that their
    /// grasping plane is the box's frame.
    pub fn targets(&self, pb: &PreshapingBox, pb_world: &Isometry3<f64>, fingers: &[Finger], o: &PreshapeOptions) -> Vec<Point3<f64>> {
        let others = fingers.len() - 1;
        let s = o.finger_spacing_m.min(if others > 1 { 1.6 * pb.half.y / (others - 1) as f64 } else { 0.0 });
        fingers
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let local = if *f == Finger::Thumb {
                    Point3::new(pb.half.x, 0.0, 0.0)
                } else {
                    // index (k = 1) on +y for a right hand, spread symmetrically.
                    let offset = ((others as f64 - 1.0) * 0.5 - (k - 1) as f64) * s * self.chirality;
                    Point3::new(-pb.half.x, offset, 0.0)
                };
                pb_world * local
            })
            .collect()
    }

    /// Solves eqs. (4)-(5) for a preshaping box at `pb_world`. The linearization starts from the
    /// nominal preshape (of [`Self::nominals`]) whose opening best fits the box, with the hand base
    /// placed so that its grasping plane coincides with the preshaping box; `_q_now` (the current
    /// joint angles) is kept for callers that plan from the current posture.
    pub fn solve(&self, pb: &PreshapingBox, pb_world: &Isometry3<f64>, q_now: &[f64; NQ], o: &PreshapeOptions) -> Preshape {
        self.solve_clear(pb, pb_world, q_now, o, &[])
    }

    /// [`Self::solve`], keeping every link of the hand at least its clearance from each body of
    /// `keep_out` (the object itself, the table): eq. (5) with one more linearized inequality per
    /// link near a body, `n^T J dx <= d - clearance` (`n` the unit normal from the link toward the
    /// body at their closest points, `d` their distance, `J` the link point's Jacobian).
    pub fn solve_clear(
        &self,
        pb: &PreshapingBox,
        pb_world: &Isometry3<f64>,
        _q_now: &[f64; NQ],
        o: &PreshapeOptions,
        keep_out: &[KeepOut],
    ) -> Preshape {
        let start = Instant::now();
        let model = &self.model;
        let fingers = self.fingers_for(pb, o);
        let targets = self.targets(pb, pb_world, &fingers, o);
        let (q0, base0) = self.nominal_start(pb_world, &fingers, &targets);
        let (mut base, mut q) = (base0, q0);
        let mut s = Scratch::new(model);
        let mut out = Preshape {
            status: PreshapeStatus::IterationLimit,
            reason: None,
            base,
            q,
            fingers: fingers.clone(),
            targets: targets.clone(),
            reached: Vec::new(),
            residual_m: f64::INFINITY,
            iterations: 0,
            force_closure: false,
            solve_time_s: 0.0,
            clarabel_solves: 0,
        };
        // The inequality rows active at the last linearization's optimum (see `qp`).
        let mut active = Vec::new();
        for it in 0..=o.max_iterations {
            model.forward(&base, &q, &mut s.frames);
            let reached: Vec<Point3<f64>> = fingers.iter().map(|&f| model.fingertip(&s.frames, f)).collect();
            let residual = reached.iter().zip(&targets).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
            (out.base, out.q, out.residual_m, out.iterations) = (base, q, residual, it);
            out.reached = reached;
            if residual <= o.tolerance_m {
                out.status = PreshapeStatus::Solved;
                break;
            }
            // A solve that converges is within millimetres after a few linearizations; one that
            // is not is stopped early rather than run to the limit.
            let diverging = it >= 8 && residual > 2e-3;
            if it == o.max_iterations || diverging {
                out.fail(
                    PreshapeStatus::IterationLimit,
                    PreshapeFailure::NotConverged { linearizations: it, residual_m: residual, diverging },
                );
                break;
            }
            let mut qp = Linearized::new(qp_columns(model));
            add_fingertip_rows(&mut qp, model, &mut s, &fingers, &out.reached, &targets);
            add_joint_limit_rows(&mut qp, model, &q);
            // The clearance rows only once the fingertips are near their targets: far from them a
            // linearization's step is long and the linearized clearance would be wrong.
            if residual < CLEARANCE_FROM_RESIDUAL_M {
                add_clearance_rows(&mut qp, model, &mut s, keep_out, o.max_step_m.min(0.05));
            }
            let lin = objective(model, (&base, &q), (&base0, &q0));
            let dx = match qp.solve(&lin, &mut active) {
                Ok((dx, by)) => {
                    out.clarabel_solves += usize::from(by == SolvedBy::Clarabel);
                    dx
                }
                Err(QpEnd::Infeasible) => {
                    let failure =
                        PreshapeFailure::Unreachable { linearization: it + 1, residual_m: residual, keeping_clear: !keep_out.is_empty() };
                    out.fail(PreshapeStatus::Infeasible, failure);
                    break;
                }
                Err(QpEnd::Failed(what)) => {
                    out.fail(PreshapeStatus::SolverFailure, PreshapeFailure::Solver { what });
                    break;
                }
            };
            (base, q) = damped_step(model, (&base, &q), &dx, o);
        }
        if out.reached.len() == fingers.len()
            && let Some(gp) = grasping_plane(&out.reached[0], &out.reached[1..])
        {
            out.force_closure = gp.force_closure;
        }
        out.solve_time_s = start.elapsed().as_secs_f64();
        out
    }

    /// The turn that lays this hand's grasping plane on a preshaping box: none for a right hand,
    /// half about x for a left one (its index then lies on -y).
    fn plane_flip(&self) -> Isometry3<f64> {
        if self.chirality > 0.0 { Isometry3::identity() } else { Isometry3::rotation(Vector3::x() * std::f64::consts::PI) }
    }

    /// The hand base's orientation with its grasping plane on the preshaping box at `pb_world`
    /// (the nominal opening's, as [`Self::nominal_start`] places it): where a preshape on that
    /// box turns the hand to, before the solve.
    pub fn nominal_rotation(&self, pb_world: &Isometry3<f64>) -> UnitQuaternion<f64> {
        let flip = self.plane_flip();
        (pb_world * flip * self.plane_in_hand.inverse()).rotation
    }

    /// The nominal state `x_0` of eq. (5): of the nominal openings, the one whose fingertips start
    /// nearest their targets, with the hand base placed so that its grasping plane lies on the
    /// preshaping box (for a left hand the plane is turned half about x so the index lies on -y).
    /// Fingers the grasp does not use stretch along the palm, out of the way of box and table (a
    /// curled finger would hang below the palm, where the object is). Returns `(q_0, base_0)`.
    fn nominal_start(&self, pb_world: &Isometry3<f64>, fingers: &[Finger], targets: &[Point3<f64>]) -> ([f64; NQ], Isometry3<f64>) {
        let model = &self.model;
        let flip = self.plane_flip();
        let mut frames = model.new_frames();
        let mut best: Option<(f64, [f64; NQ], Isometry3<f64>)> = None;
        for (_, qn, plane) in self.nominals.iter().chain(std::iter::once(&(0.0, self.q_nominal, self.plane_in_hand))) {
            // (The grasping plane here is that of all four fingers; the targets use `fingers`.)
            let b = pb_world * flip * plane.inverse();
            model.forward(&b, qn, &mut frames);
            let err = fingers.iter().zip(targets).map(|(&f, t)| (model.fingertip(&frames, f) - t).norm()).fold(0.0, f64::max);
            if best.as_ref().is_none_or(|(e, _, _)| err < *e) {
                best = Some((err, *qn, b));
            }
        }
        let (_, mut q0, base) = best.expect("at least the middle nominal preshape");
        for f in Finger::ALL.into_iter().filter(|f| !fingers.contains(f)) {
            for j in ["flex", "pip"] {
                let i = wire(&format!("{}_{j}_joint", f.name()));
                q0[i] = model.joints()[i].lower_rad;
            }
        }
        model.clamp_to_limits(&mut q0);
        (q0, base)
    }
}

impl Preshape {
    fn fail(&mut self, status: PreshapeStatus, why: PreshapeFailure) {
        self.status = status;
        self.reason = Some(why);
    }
}

/// Kinematics scratch of one solve.
struct Scratch {
    frames: Frames,
    shapes: HandShapes,
    /// A point's Jacobian over all joints, and over the base and the actuated joints.
    full: SMatrix<f64, 3, NX>,
    act: SMatrix<f64, 3, NX>,
}

impl Scratch {
    fn new(model: &HandModel) -> Self {
        Self { frames: model.new_frames(), shapes: HandShapes::new(model), full: SMatrix::zeros(), act: SMatrix::zeros() }
    }
}

/// `A1 dx = b1`: eq. (4) linearized at each fingertip, `J_i dx = p_fid - p_fi` (three rows a
/// finger).
fn add_fingertip_rows(
    qp: &mut Linearized,
    model: &HandModel,
    s: &mut Scratch,
    fingers: &[Finger],
    reached: &[Point3<f64>],
    targets: &[Point3<f64>],
) {
    for (k, &f) in fingers.iter().enumerate() {
        model.point_jacobian_actuated(&s.frames, model.tip_link(f), &reached[k], &mut s.full, &mut s.act);
        for r in 0..3 {
            let act = &s.act;
            qp.push_equality((0..qp_columns(model)).map(|c| (c, act[(r, c)])), targets[k][r] - reached[k][r]);
        }
    }
}

/// `A2 dx <= b2`: the actuated joints stay within their limits, `q + dq <= q_max` and
/// `-(q + dq) <= -q_min`.
fn add_joint_limit_rows(qp: &mut Linearized, model: &HandModel, q: &[f64; NQ]) {
    for (a, &w) in model.actuated().iter().enumerate() {
        let j = &model.joints()[w];
        qp.push_inequality(RowKey::Upper(a), std::iter::once((6 + a, 1.0)), j.upper_rad - q[w]);
        qp.push_inequality(RowKey::Lower(a), std::iter::once((6 + a, -1.0)), q[w] - j.lower_rad);
    }
}

/// The clearance rows, `n^T J dx <= d - clearance`, for every link within its body's clearance
/// plus `reach_m` (what one step can cover) of a body of `keep_out`.
fn add_clearance_rows(qp: &mut Linearized, model: &HandModel, s: &mut Scratch, keep_out: &[KeepOut], reach_m: f64) {
    s.shapes.update(model, &s.frames);
    // The bodies within range of the whole hand (its bounding sphere against each body's box:
    // exact, and most obstacles of a cluttered table are out of it); the rows keep their order.
    let (center, radius) = s.shapes.bounding_sphere();
    let near: Vec<bool> = keep_out
        .iter()
        .map(|body| {
            let at = Vector::new(center.x, center.y, center.z);
            sphere_to_cuboid_bound(&at, radius, &body.pose, &body.shape) <= body.clearance_m + reach_m
        })
        .collect();
    for k in 0..s.shapes.links.len() {
        for (i, body) in keep_out.iter().enumerate().filter(|(i, _)| near[*i]) {
            let range = body.clearance_m + reach_m;
            let Some(c) = cuboid_contact(&s.shapes.parry_poses[k], &s.shapes.cuboids[k], &body.pose, &body.shape, range) else {
                continue;
            };
            let (point, n) = (from_point(c.point1), from_vector(c.normal1));
            model.point_jacobian_actuated(&s.frames, s.shapes.links[k], &point, &mut s.full, &mut s.act);
            let act = &s.act;
            let row = (0..qp_columns(model)).map(|col| (col, (0..3).map(|r| n[r] * act[(r, col)]).sum::<f64>()));
            qp.push_inequality(RowKey::Clearance { link: k, body: i }, row, c.dist - body.clearance_m);
        }
    }
}

/// The columns of eq. (5): the base's six and the actuated joints.
fn qp_columns(model: &HandModel) -> usize {
    6 + model.actuated().len()
}

/// The linear term of the objective: eq. (5)'s `dx'dx` at the first linearization; at later ones
/// the distance of the new state to the nominal state `x_0` (not to the last iterate), so the
/// iterations converge to the solution nearest the nominal preshape instead of drifting.
fn objective(model: &HandModel, (base, q): (&Isometry3<f64>, &[f64; NQ]), (base0, q0): (&Isometry3<f64>, &[f64; NQ])) -> Vec<f64> {
    let mut lin = vec![0.0; qp_columns(model)];
    let dp = base.translation.vector - base0.translation.vector;
    let dr = (base.rotation * base0.rotation.inverse()).scaled_axis();
    lin[..3].copy_from_slice(dp.as_slice());
    lin[3..6].copy_from_slice(dr.as_slice());
    for (a, &w) in model.actuated().iter().enumerate() {
        lin[6 + a] = q[w] - q0[w];
    }
    lin
}

/// The damped step of a linearization: the linearization holds near `x_n` only, so a step longer
/// than [`PreshapeOptions::max_step_m`] (base translation) or [`PreshapeOptions::max_step_rad`]
/// (any angle) is shortened (the direction is the QP's; the limits stay satisfied since they are
/// convex).
fn damped_step(
    model: &HandModel,
    (base, q): (&Isometry3<f64>, &[f64; NQ]),
    dx: &[f64],
    o: &PreshapeOptions,
) -> (Isometry3<f64>, [f64; NQ]) {
    let longest = (dx[0..3].iter().map(|v| v * v).sum::<f64>().sqrt() / o.max_step_m)
        .max(dx[3..].iter().fold(0.0f64, |m, v| m.max(v.abs())) / o.max_step_rad);
    let alpha = if longest > 1.0 { 1.0 / longest } else { 1.0 };
    let base = displace_base(base, &[alpha * dx[0], alpha * dx[1], alpha * dx[2], alpha * dx[3], alpha * dx[4], alpha * dx[5]]);
    let mut q = *q;
    for (a, &w) in model.actuated().iter().enumerate() {
        q[w] += alpha * dx[6 + a];
    }
    model.clamp_to_limits(&mut q);
    (base, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sah_spans_a_hand_sized_box() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let [r, l] = [HandGeometry::measure(&setup.hands[0]), HandGeometry::measure(&setup.hands[1])];
        eprintln!("span {:.3} m, reach depth {:.3} m", r.span_m, r.reach_depth_m);
        assert!(r.span_m > 0.08 && r.span_m < 0.30, "span {}", r.span_m);
        assert!((r.span_m - l.span_m).abs() < 1e-9, "mirrored hands span alike");
        assert_eq!((r.chirality, l.chirality), (1.0, -1.0));
    }
}

#[cfg(test)]
mod clearance {
    use super::*;
    use crate::grasp::area::{BoxShape, Component};
    use crate::grasp::preshaping_box::{PreshapingBox, PreshapingBoxOptions};

    /// Nearest distance of any link of the preshape to the box, m.
    fn nearest(g: &HandGeometry, pre: &Preshape, size: &Vector3<f64>, pose: &Isometry3<f64>) -> f64 {
        let mut frames = g.model.new_frames();
        g.model.forward(&pre.base, &pre.q, &mut frames);
        let mut shapes = HandShapes::new(&g.model);
        shapes.update(&g.model, &frames);
        let (shape, at) = (cuboid(size), to_pose(pose));
        (0..shapes.links.len())
            .filter_map(|k| cuboid_contact(&shapes.parry_poses[k], &shapes.cuboids[k], &at, &shape, 0.1))
            .map(|c| c.dist)
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_links_keep_their_clearance_from_the_box_where_the_plain_solve_touches_it() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let g = HandGeometry::measure(&setup.hands[0]);
        let pose = setup.config.scene.box_pose();
        let (mut plain_touching, mut solved) = (0, 0);
        for size in [Vector3::new(0.047, 0.176, 0.109), Vector3::new(0.06, 0.16, 0.10), Vector3::new(0.09, 0.12, 0.07)] {
            let b = BoxShape::new(size);
            let o = PreshapingBoxOptions { clearance_m: 0.015, span_m: g.span_m, reach_depth_m: g.reach_depth_m };
            for c in Component::all(&b) {
                let Ok(pb) = PreshapingBox::build(&b, c, None, &o) else { continue };
                let world = pose * pb.in_object;
                let keep = [KeepOut::cuboid(&size, &pose, 0.003)];
                let clear = g.solve_clear(&pb, &world, &g.q_nominal, &PreshapeOptions::default(), &keep);
                let plain = g.solve(&pb, &world, &g.q_nominal, &PreshapeOptions::default());
                if plain.status == PreshapeStatus::Solved && nearest(&g, &plain, &size, &pose) < 0.002 {
                    plain_touching += 1;
                }
                if clear.status == PreshapeStatus::Solved {
                    solved += 1;
                    let d = nearest(&g, &clear, &size, &pose);
                    assert!(d > 0.0025, "{} of box {size:?}: a link {:.2} mm from the box", c.describe(), d * 1e3);
                    assert!(clear.residual_m <= PreshapeOptions::default().tolerance_m);
                }
            }
        }
        eprintln!("solved with clearance: {solved}; plain solves with a link within 2 mm: {plain_touching}");
        assert!(solved > 10, "the clearance leaves most grasps solvable ({solved})");
        assert!(plain_touching > 0, "some plain preshapes put a link against the box (the case the clearance is for)");
    }
}

#[cfg(test)]
mod convergence {
    use super::*;
    use crate::grasp::area::{BoxShape, Component, Face};
    use crate::grasp::preshaping_box::{PreshapingBox, PreshapingBoxOptions};

    #[test]
    fn iterations_converge_to_the_solution_near_the_nominal_preshape() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let g = HandGeometry::measure(&setup.hands[0]);
        let b = BoxShape::new(Vector3::new(0.06, 0.16, 0.10));
        let o = PreshapingBoxOptions { clearance_m: 0.015, span_m: g.span_m, reach_depth_m: g.reach_depth_m };
        let pb = PreshapingBox::build(
            &b,
            Component { thumb: Face::from_index(0), palm: Face::from_index(4), segment: 0 },
            Some(Face::from_index(5)),
            &o,
        )
        .expect("pb");
        let world = setup.config.scene.box_pose() * pb.in_object;
        let mut errs = Vec::new();
        for n in [0, 1, 2, 4, 8, 30] {
            let opts = PreshapeOptions { max_iterations: n, tolerance_m: 0.0, ..PreshapeOptions::default() };
            errs.push(g.solve(&pb, &world, &g.q_nominal, &opts).residual_m);
        }
        eprintln!("residual after 0, 1, 2, 4, 8, 30 linearizations: {errs:?}");
        assert!(errs[5] < 1e-6 && errs[3] < errs[0] * 0.2, "{errs:?}");
        let solved = g.solve(&pb, &world, &g.q_nominal, &PreshapeOptions::default());
        assert_eq!(solved.status, PreshapeStatus::Solved);
        // Palm on the top face: the hand stays above the box (the solution near the nominal
        // placement, not one turned over under it).
        assert!(solved.base.translation.vector.z > 0.10, "hand base at {}", solved.base.translation.vector);
    }
}

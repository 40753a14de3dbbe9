//! Vector-field motion planning (paper section IV): an attractive field toward the desired state
//! (hand base pose and joint angles) and repulsive fields from the obstacles, acting on each link's
//! collision box, with the paper's grouping.
//!
//! - Distances, witness points and directions come from parry (exact Euclidean distances between
//!   the link boxes and the obstacle boxes; no per-pair LP).
//! - **Grouped repulsion**: the links form three groups (palm B1, thumb B2, other fingers B3). For
//!   each group the minimum distance is found, with every link within `tie_eps_m` of it counted as
//!   a minimum too; the group's *reciprocal force* is the average of `G^T f` over those tied
//!   minima, `G` the Jacobian of the reciprocal point. So a thumb and fingers at equal distances on
//!   opposite faces push the hand base by opposite, cancelling amounts instead of into the box.
//! - **Target components** by [`Stage`]: approach moves only the hand base with the summed group
//!   forces; preshape moves base and joints (each group's force to its own joints), and only the
//!   joints when close to the goal; grasp applies no repulsion and closes the fingers along the
//!   internal-force directions (toward the grasp centre); the bridge's torque limit stops them.
//! - **Desired collision** ([`Contact::ThumbTouches`], task 5): the thumb group may touch the target
//!   object and is not repelled by it once the hand is at its approach point (the preshape);
//!   on the way there it keeps clear like every link (a thumb that brushed a held box on the
//!   way in turned it in the other hand's fingertips). Before the thumb touches, the others'
//!   repulsion goes to the base and the other fingers' joints, after it to the other fingers'
//!   joints only.
//! - **Velocity damper** (beyond the paper): inside an obstacle's influence a link may approach it
//!   only at a speed falling to zero at the safety distance ([`FieldOptions::damper_speed_m_s`]),
//!   so neither the attraction nor a fast turn of the hand pushes a link through the repulsion,
//!   and the hand settles at an obstacle instead of chattering.
//!
//! # Real-time
//! [`VectorField::step`] does not allocate; per hand and tick it makes at most 18 x (obstacles)
//! box-box queries (an obstacle beyond the influence distance of the whole hand's bounding sphere
//! is culled once for every link, a pair beyond it by the link's sphere, both before any query) and
//! at most 2 x 18 point Jacobians (reciprocal forces and the damper).

use core::ops::Range;

use nalgebra::{Isometry3, Point3, SMatrix, SVector, Vector3};
use preshape_interfaces::GROUPS;
use preshape_model::geometry::{HandShapes, cuboid_contact, from_point, from_vector};
use preshape_model::parry::query;
use preshape_model::{Finger, Frames, Group, HandModel, NQ, NX};

use crate::motion::distance::Obstacle;

/// Gains and limits of the field: `[planner.field]` of the configuration.
pub use preshape_config::tunables::FieldOptions;

/// Stage of a motion (paper section IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Bring the hand near the object: repulsion moves the base only.
    Approach,
    /// Reach the preshape: repulsion moves base and joints (only joints when close to the goal).
    Preshape,
    /// Close the fingers along the internal forces; no repulsion.
    Grasp,
}

/// Which group may touch the target object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    /// Nothing may touch it (approach and preshape of an ordinary grasp).
    None,
    /// The thumb must reach it while palm and other fingers keep clear (task 5).
    ThumbTouches,
}

/// A velocity for the hand: base twist (world, about the base origin) and joint speeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub base_linear: Vector3<f64>,
    pub base_angular: Vector3<f64>,
    pub qd: [f64; NQ],
}

impl Default for Motion {
    fn default() -> Self {
        Self { base_linear: Vector3::zeros(), base_angular: Vector3::zeros(), qd: [0.0; NQ] }
    }
}

/// What a step saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldReport {
    /// Minimum distance of each group to what it must avoid, m (`INFINITY`: nothing in range).
    pub min_distance_m: [f64; GROUPS],
    /// Tied minima per group.
    pub ties: [usize; GROUPS],
    /// Distance queries made.
    pub queries: usize,
    /// Base position error to the goal, m; base orientation error, rad; largest joint error,
    /// rad.
    pub base_error_m: f64,
    pub base_angle_rad: f64,
    pub joint_error_rad: f64,
}

/// A link's nearest obstacle in a step.
#[derive(Debug, Clone, Copy)]
struct Near {
    dist: f64,
    /// Influence distance of that obstacle.
    d0: f64,
    point: Point3<f64>,
    /// Unit direction from the obstacle toward the link (the way it is pushed).
    away: Vector3<f64>,
}

/// The field, with its scratch (allocated once).
#[derive(Debug, Clone)]
pub struct VectorField {
    pub options: FieldOptions,
    /// Fingers the grasp stage closes (the grasp's), in [`Finger`] order; the others hold.
    pub closing_fingers: [bool; 4],
    near: Vec<Option<Near>>,
    /// Per link, the target's influence distance (see [`FieldOptions::target_influence_m`]) and
    /// the other obstacles' ([`VectorField::fit_influence`]).
    target_d0: Vec<f64>,
    other_d0: Vec<f64>,
    jac: SMatrix<f64, 3, NX>,
    /// Group reciprocal forces in x-space (6 base, then the joints).
    force: [SVector<f64, NX>; GROUPS],
}

impl VectorField {
    /// A field for hands with up to `links` collision boxes (allocates; setup only).
    pub fn new(options: FieldOptions, links: usize) -> Self {
        Self {
            options,
            closing_fingers: [true; 4],
            near: vec![None; links],
            target_d0: vec![options.target_influence_m; links],
            other_d0: vec![options.influence_m; links],
            jac: SMatrix::zeros(),
            force: [SVector::zeros(); GROUPS],
        }
    }

    /// Fits the influence distances to the goal (`goal_shapes`, the hand's collision boxes at the
    /// goal state) so that the goal itself is never repelled: per link, the target's influence
    /// becomes at most 80% of that link's distance from `obstacles[targets]` at the goal, and every
    /// other obstacle's at most 80% of its distance from the nearest other obstacle there (a side
    /// grasp of a low box ends close to the table), but not below 1 mm. Call when the goal
    /// changes relative to the obstacles.
    ///
    /// # Real-time
    /// No allocation (18 x obstacles box-box queries).
    pub fn fit_influence(&mut self, goal_shapes: &HandShapes, obstacles: &[Obstacle], targets: Range<usize>) {
        let (dt, d0) = (self.options.target_influence_m, self.options.influence_m);
        let links = goal_shapes.links.len().min(self.target_d0.len());
        // The nearest target and other obstacle of each link, obstacle by obstacle after the
        // whole hand's sphere (as in `step`).
        self.target_d0[..links].fill(dt);
        self.other_d0[..links].fill(d0);
        let (hc, hr) = goal_shapes.bounding_sphere();
        for (oi, ob) in obstacles.iter().enumerate() {
            let is_target = targets.contains(&oi);
            let range = if is_target { dt } else { d0 };
            if ob.lower_bound(&hc, hr) > range {
                continue;
            }
            for k in 0..links {
                let (c, r) = (goal_shapes.poses[k].translation.vector, goal_shapes.cuboids[k].half_extents.length());
                if ob.lower_bound(&c, r) > range {
                    continue;
                }
                // The distance alone (zero when they overlap): parry's penetration depth (EPA)
                // would allocate.
                let Ok(d) = query::distance(&goal_shapes.parry_poses[k], &goal_shapes.cuboids[k], &ob.pose, &ob.shape) else {
                    continue;
                };
                let nearest = if is_target { &mut self.target_d0[k] } else { &mut self.other_d0[k] };
                *nearest = nearest.min(d.distance);
            }
        }
        for k in 0..links {
            self.target_d0[k] = (0.8 * self.target_d0[k]).clamp(1e-3, dt);
            self.other_d0[k] = (0.8 * self.other_d0[k]).clamp(1e-3, d0);
        }
    }

    /// The reciprocal force of group `g` from the last step, in x-space (6 base, then the joints).
    pub fn group_force(&self, g: Group) -> &SVector<f64, NX> {
        &self.force[g.index()]
    }
    /// The way out of the last step's obstacles: the mean of the links' directions away from
    /// their nearest obstacle, each weighted by how deep it is in that obstacle's influence
    /// (unit length; zero when no link was near anything).
    pub fn away(&self) -> Vector3<f64> {
        let sum = self.near.iter().flatten().fold(Vector3::zeros(), |a, n| a + n.away * (1.0 - n.dist / n.d0).max(0.0));
        sum.try_normalize(1e-9).unwrap_or_else(Vector3::zeros)
    }

    /// One step for one hand at (`frames`, `shapes`, `q`): the velocity toward `goal_base`,
    /// `goal_q`, avoiding `obstacles`. `targets` are the indices in `obstacles` of the object to
    /// be grasped (the box; for the opening, the box and its standing flap); `thumb_touching`
    /// whether the thumb already touches it.
    ///
    /// # Real-time
    /// No allocation.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        model: &HandModel,
        frames: &Frames,
        shapes: &HandShapes,
        q: &[f64; NQ],
        goal_base: &Isometry3<f64>,
        goal_q: &[f64; NQ],
        stage: Stage,
        contact: Contact,
        obstacles: &[Obstacle],
        targets: Range<usize>,
        thumb_touching: bool,
        out: &mut Motion,
    ) -> FieldReport {
        let mut report = self.attract(model, &frames.base, q, goal_base, goal_q, out);
        if stage == Stage::Grasp {
            self.close(model, frames, out);
            return report;
        }
        let skip_thumb = contact == Contact::ThumbTouches && stage != Stage::Approach;
        self.nearest(shapes, obstacles, &targets, skip_thumb, &mut report);
        self.reciprocal_forces(model, frames, shapes, &mut report);
        // To the target components of the stage.
        let close = report.base_error_m < self.options.close_to_goal_m;
        let to_base = match (stage, contact) {
            (Stage::Approach, _) => true,
            (Stage::Preshape, Contact::None) => !close,
            (Stage::Preshape, Contact::ThumbTouches) => !thumb_touching,
            (Stage::Grasp, _) => false,
        };
        self.repel(model, to_base, stage == Stage::Preshape, out);
        self.limit(model, out);
        self.damp(model, frames, shapes, to_base, out);
        report
    }

    /// The attractive field toward `goal_base` and `goal_q` from `base` and `q` (into `out`), and
    /// the report's errors.
    fn attract(
        &self,
        model: &HandModel,
        base: &Isometry3<f64>,
        q: &[f64; NQ],
        goal_base: &Isometry3<f64>,
        goal_q: &[f64; NQ],
        out: &mut Motion,
    ) -> FieldReport {
        let o = self.options;
        let e_p = goal_base.translation.vector - base.translation.vector;
        let e_r = (goal_base.rotation * base.rotation.inverse()).scaled_axis();
        out.base_linear = e_p * o.k_position;
        out.base_angular = e_r * o.k_orientation;
        let mut joint_err = 0.0f64;
        out.qd = [0.0; NQ];
        for &i in model.actuated() {
            let e = goal_q[i] - q[i];
            joint_err = joint_err.max(e.abs());
            out.qd[i] = e * o.k_joint;
        }
        FieldReport {
            min_distance_m: [f64::INFINITY; GROUPS],
            ties: [0; GROUPS],
            queries: 0,
            base_error_m: e_p.norm(),
            base_angle_rad: e_r.norm(),
            joint_error_rad: joint_err,
        }
    }

    /// Per link, the obstacle it is deepest into the influence zone of (`self.near`), and each
    /// group's minimum distance. Obstacle by obstacle (each link still sees them in their
    /// order), each first against the whole hand's sphere and the largest influence distance: in
    /// clutter most are out of every link's reach. `skip_thumb`: the thumb's links ignore the
    /// target (the desired collision).
    fn nearest(&mut self, shapes: &HandShapes, obstacles: &[Obstacle], targets: &Range<usize>, skip_thumb: bool, report: &mut FieldReport) {
        let links = shapes.links.len();
        self.near[..links].fill(None);
        let (hc, hr) = shapes.bounding_sphere();
        let reach = |d0: &[f64]| d0[..links].iter().copied().fold(0.0, f64::max);
        let (target_reach, other_reach) = (reach(&self.target_d0), reach(&self.other_d0));
        for (oi, ob) in obstacles.iter().enumerate() {
            let is_target = targets.contains(&oi);
            if ob.lower_bound(&hc, hr) > if is_target { target_reach } else { other_reach } {
                continue;
            }
            for k in 0..links {
                if is_target && skip_thumb && shapes.groups[k] == Group::Thumb {
                    continue;
                }
                let d0 = if is_target { self.target_d0[k] } else { self.other_d0[k] };
                if ob.lower_bound(&shapes.poses[k].translation.vector, shapes.cuboids[k].half_extents.length()) > d0 {
                    continue;
                }
                report.queries += 1;
                let Some(hit) = cuboid_contact(&shapes.parry_poses[k], &shapes.cuboids[k], &ob.pose, &ob.shape, d0) else { continue };
                if self.near[k].is_none_or(|n| hit.dist / d0 < n.dist / n.d0) {
                    self.near[k] = Some(Near { dist: hit.dist, d0, point: from_point(hit.point1), away: -from_vector(hit.normal1) });
                }
            }
        }
        for k in 0..links {
            if let Some(n) = self.near[k] {
                let g = shapes.groups[k].index();
                report.min_distance_m[g] = report.min_distance_m[g].min(n.dist);
            }
        }
    }

    /// Each group's reciprocal force: the mean of G^T f over its tied minima (`self.force`), and
    /// the ties counted into the report.
    fn reciprocal_forces(&mut self, model: &HandModel, frames: &Frames, shapes: &HandShapes, report: &mut FieldReport) {
        let o = self.options;
        for g in Group::ALL {
            let gi = g.index();
            self.force[gi].fill(0.0);
            let d_min = report.min_distance_m[gi];
            if !d_min.is_finite() {
                continue;
            }
            let mut m = 0usize;
            for k in 0..shapes.links.len() {
                let Some(n) = self.near[k] else { continue };
                if shapes.groups[k] != g || n.dist > d_min + o.tie_eps_m {
                    continue;
                }
                let d = n.dist.max(1e-4);
                let mag = if d < n.d0 { (o.k_repulsion * (1.0 / d - 1.0 / n.d0)).min(o.max_repulsion_m_s) } else { 0.0 };
                model.point_jacobian(frames, shapes.links[k], &n.point, &mut self.jac);
                self.force[gi] += self.jac.transpose() * (n.away * mag);
                m += 1;
            }
            if m > 0 {
                self.force[gi] /= m as f64;
            }
            report.ties[gi] = m;
        }
    }

    /// The groups' reciprocal forces added to the motion: to the base when `to_base`, to each
    /// group's own joints when `to_joints` (a coupled joint's share to its master).
    fn repel(&self, model: &HandModel, to_base: bool, to_joints: bool, out: &mut Motion) {
        for g in Group::ALL {
            let f = self.force[g.index()];
            if to_base {
                out.base_linear += Vector3::new(f[0], f[1], f[2]);
                out.base_angular += Vector3::new(f[3], f[4], f[5]);
            }
            if to_joints {
                for (i, j) in model.joints().iter().enumerate() {
                    if model.links()[j.link].group != g {
                        continue;
                    }
                    match j.mimic {
                        None => out.qd[i] += f[6 + i],
                        Some((m, k, _)) => out.qd[m] += k * f[6 + i],
                    }
                }
            }
        }
    }

    /// The velocity damper (see [`FieldOptions::damper_speed_m_s`]): for each link inside an
    /// obstacle's influence whose nearest point approaches it faster than allowed, the whole
    /// motion is slowed down to the allowed approach; inside the safety distance, the link is moved
    /// away at the allowed rate through the base (when the stage lets repulsion move it) and its
    /// own group's joints.
    fn damp(&mut self, model: &HandModel, frames: &Frames, shapes: &HandShapes, to_base: bool, out: &mut Motion) {
        let o = self.options;
        if !o.damper_speed_m_s.is_finite() {
            return;
        }
        for k in 0..shapes.links.len() {
            let Some(n) = self.near[k] else { continue };
            if n.dist >= n.d0 {
                continue;
            }
            let safety = o.safety_m.min(0.5 * n.d0);
            let allowed = o.damper_speed_m_s * (n.dist - safety) / (n.d0 - safety);
            model.point_jacobian(frames, shapes.links[k], &n.point, &mut self.jac);
            // Fold the coupling in: a coupled joint moves with its master.
            for (i, j) in model.joints().iter().enumerate() {
                if let Some((m, mult, _)) = j.mimic {
                    let col = self.jac.fixed_view::<3, 1>(0, 6 + i) * mult;
                    let mut master = self.jac.fixed_view_mut::<3, 1>(0, 6 + m);
                    master += col;
                    self.jac.fixed_view_mut::<3, 1>(0, 6 + i).fill(0.0);
                }
            }
            let toward = -n.away;
            // g = J^T n over the components the stage allows.
            let mut g: SVector<f64, NX> = self.jac.transpose() * toward;
            if !to_base {
                g.fixed_rows_mut::<6>(0).fill(0.0);
            }
            // The link's own group's joints in every stage: the damper is a safety constraint on
            // the whole motion (the joints' attraction moves fingers too), not a repulsion target.
            let group = shapes.groups[k];
            for (i, j) in model.joints().iter().enumerate() {
                if model.links()[j.link].group != group || j.mimic.is_some() {
                    g[6 + i] = 0.0;
                }
            }
            let gg = g.norm_squared();
            if gg < 1e-12 {
                continue;
            }
            let mut speed =
                toward.dot(&(self.jac.fixed_view::<3, 3>(0, 0) * out.base_linear + self.jac.fixed_view::<3, 3>(0, 3) * out.base_angular));
            for i in 0..NQ {
                speed += toward.dot(&self.jac.fixed_view::<3, 1>(0, 6 + i).into_owned()) * out.qd[i];
            }
            if speed <= allowed {
                continue;
            }
            if allowed >= 0.0 {
                // Slow the whole motion down: a uniform scale keeps it within every speed limit
                // (a correction added to it could be clipped by them again) and cannot speed up
                // any other link's approach.
                let s = allowed / speed;
                out.base_linear *= s;
                out.base_angular *= s;
                out.qd.iter_mut().for_each(|v| *v *= s);
            } else {
                // Inside the safety distance: move away at the allowed rate.
                let c = (speed - allowed) / gg;
                out.base_linear -= Vector3::new(g[0], g[1], g[2]) * c;
                out.base_angular -= Vector3::new(g[3], g[4], g[5]) * c;
                for i in 0..NQ {
                    out.qd[i] -= g[6 + i] * c;
                }
            }
        }
        self.limit(model, out);
    }

    /// The grasp stage: the base holds, each closing finger moves along its internal-force direction
    /// (toward the grasp centre) through its Jacobian transpose.
    fn close(&mut self, model: &HandModel, frames: &Frames, out: &mut Motion) {
        let o = self.options;
        out.base_linear = Vector3::zeros();
        out.base_angular = Vector3::zeros();
        out.qd = [0.0; NQ];
        // The grasp centre: midway between the thumb tip and the other closing fingertips.
        let mut others = Vector3::zeros();
        let mut n = 0.0;
        for f in Finger::ALL.into_iter().skip(1).filter(|f| self.closing_fingers[*f as usize]) {
            others += model.fingertip(frames, f).coords;
            n += 1.0;
        }
        if n == 0.0 {
            self.limit(model, out);
            return;
        }
        let centre = (model.fingertip(frames, Finger::Thumb).coords + others / n) * 0.5;
        for f in Finger::ALL.into_iter().filter(|f| self.closing_fingers[*f as usize]) {
            let p = model.fingertip(frames, f);
            let Some(u) = (centre - p.coords).try_normalize(1e-9) else { continue };
            let link = model.tip_link(f);
            model.point_jacobian(frames, link, &p, &mut self.jac);
            for &i in model.actuated() {
                if model.joint_moves_link(i, link) {
                    let col = self.jac.fixed_view::<3, 1>(0, 6 + i);
                    // Jacobian transpose, scaled so that the finger's (about three) joints
                    // together move the fingertip at about `closing_speed_m_s` along u.
                    out.qd[i] += o.closing_speed_m_s * col.dot(&u) / col.norm_squared().max(1e-4) / 3.0;
                }
            }
        }
        self.limit(model, out);
    }

    fn limit(&self, model: &HandModel, out: &mut Motion) {
        let o = self.options;
        let v = out.base_linear.norm();
        if v > o.max_base_speed_m_s {
            out.base_linear *= o.max_base_speed_m_s / v;
        }
        let w = out.base_angular.norm();
        if w > o.max_base_angular_speed_rad_s {
            out.base_angular *= o.max_base_angular_speed_rad_s / w;
        }
        for (i, j) in model.joints().iter().enumerate() {
            let lim = o.max_joint_speed_rad_s.min(j.max_speed_rad_s);
            out.qd[i] = if j.mimic.is_some() { 0.0 } else { out.qd[i].clamp(-lim, lim) };
        }
    }
}

/// Detects a stall: no progress toward the goal over a window of time, or an oscillation around
/// a point. The window is in seconds, so the detector behaves alike at every control rate.
///
/// # Real-time
/// [`StallDetector::update`] does not allocate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallDetector {
    /// Window length, s.
    pub window_s: f64,
    /// Progress below this fraction of the error over a window is a stall.
    pub min_progress: f64,
    /// Errors below this are "arrived", never a stall, m.
    pub floor_m: f64,
    /// Time into the current window, s; `None` before its first tick.
    elapsed_s: Option<f64>,
    start_error: f64,
}

impl StallDetector {
    pub fn new(window_s: f64, min_progress: f64, floor_m: f64) -> Self {
        Self { window_s, min_progress, floor_m, elapsed_s: None, start_error: f64::INFINITY }
    }

    /// Feeds the current error (m, joint errors weighted in) after a tick of `dt` s; true when
    /// the window just closed without progress.
    pub fn update(&mut self, error: f64, dt: f64) -> bool {
        let elapsed = match self.elapsed_s {
            None => {
                self.start_error = error;
                dt
            }
            Some(e) => e + dt,
        };
        // The window closes on the tick that reaches it (half a tick early, against rounding).
        if elapsed + 0.5 * dt < self.window_s {
            self.elapsed_s = Some(elapsed);
            return false;
        }
        self.elapsed_s = None;
        error > self.floor_m && error > self.start_error * (1.0 - self.min_progress)
    }

    /// Starts a new window (after an escape or a new goal).
    pub fn reset(&mut self) {
        self.elapsed_s = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::plan::{GraspPlanner, Scene, plan};
    use crate::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
    use nalgebra::{Rotation3, Translation3, UnitQuaternion};

    /// Distance from the collision boxes of `links` to `ob`, the smallest.
    fn dist(shapes: &HandShapes, ob: &Obstacle, group: Group) -> f64 {
        (0..shapes.links.len())
            .filter(|&k| shapes.groups[k] == group)
            .filter_map(|k| cuboid_contact(&shapes.parry_poses[k], &shapes.cuboids[k], &ob.pose, &ob.shape, 1.0))
            .map(|c| c.dist)
            .fold(f64::INFINITY, f64::min)
    }

    /// The right hand at its first planned grasp's preshape in the paper's scene: the setup, the
    /// preshape, and the hand's frames and collision boxes there.
    fn at_first_preshape() -> (preshape_config::Setup, crate::grasp::preshape::Preshape, Frames, HandShapes) {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(&setup), &GraspPlanner::new(&setup));
        let (_, pre) = p.preshapes[0].clone().expect("the right hand's first grasp");
        let model = &setup.hands[0];
        let mut frames = model.new_frames();
        model.forward(&pre.base, &pre.q, &mut frames);
        let mut shapes = HandShapes::new(model);
        shapes.update(model, &frames);
        (setup, pre, frames, shapes)
    }

    /// The paper's first problem: the thumb and the other fingers at equal distances from
    /// obstacles on opposite sides (the antipodal faces of a grasp). Per group, the reciprocal
    /// force is averaged over the tied minima, so the two groups push the hand base by equal and
    /// opposite amounts, although two fingertips tie against one thumb.
    #[test]
    fn grouped_repulsion_cancels_between_thumb_and_fingers() {
        let (setup, pre, frames, shapes) = at_first_preshape();
        let model = &setup.hands[0];
        let thumb = model.fingertip(&frames, Finger::Thumb);
        let fingers =
            Point3::from((model.fingertip(&frames, Finger::Index).coords + model.fingertip(&frames, Finger::Middle).coords) * 0.5);
        let u = (thumb - fingers).normalize();
        // Two thin plates across the grasp axis, beyond the thumb tip and beyond the fingertips,
        // placed so that each group's nearest link is 6 mm away.
        let plate = |at: Point3<f64>| {
            let r = UnitQuaternion::from_rotation_matrix(&Rotation3::rotation_between(&Vector3::z(), &u).expect("rotation"));
            Obstacle::new(&Vector3::new(0.05, 0.05, 0.002), &Isometry3::from_parts(Translation3::from(at.coords), r))
        };
        let (mut a, mut b) = (thumb + u * 0.02, fingers - u * 0.02);
        for _ in 0..3 {
            let (da, db) = (dist(&shapes, &plate(a), Group::Thumb), dist(&shapes, &plate(b), Group::Fingers));
            a += u * (0.006 - da);
            b -= u * (0.006 - db);
        }
        let obstacles = [plate(a), plate(b)];
        let options = FieldOptions { influence_m: 0.02, tie_eps_m: 2e-3, ..FieldOptions::default() };
        let mut field = VectorField::new(options, shapes.links.len());
        let mut m = Motion::default();
        let r =
            field.step(model, &frames, &shapes, &pre.q, &pre.base, &pre.q, Stage::Approach, Contact::None, &obstacles, 0..0, false, &mut m);
        assert!((r.min_distance_m[1] - 0.006).abs() < 5e-4 && (r.min_distance_m[2] - 0.006).abs() < 5e-4, "{:?}", r.min_distance_m);
        let push = |g| {
            let f = field.group_force(g);
            Vector3::new(f[0], f[1], f[2]).dot(&u)
        };
        let (pt, pf) = (push(Group::Thumb), push(Group::Fingers));
        assert!(pt < 0.0 && pf > 0.0, "each group is pushed away from its plate: thumb {pt}, fingers {pf}");
        assert!(r.ties[2] >= 2, "index and middle fingertips tie: {:?}", r.ties);
        // The base, at the goal, moves only by the repulsion: the two groups cancel along the axis.
        let net = m.base_linear.dot(&u);
        assert!(net.abs() < 0.2 * pt.abs(), "net push {net} along the grasp axis (thumb {pt}, fingers {pf})");
    }
    /// The desired collision of the opening (the thumb may touch the target) holds at the object,
    /// not on the way there: in the approach the thumb keeps clear of the target like every link.
    #[test]
    fn the_thumb_may_touch_the_target_in_the_preshape_not_on_the_way() {
        let (setup, pre, frames, shapes) = at_first_preshape();
        let model = &setup.hands[0];
        // A plate 6 mm beyond the thumb tip, across the grasp axis: the target.
        let thumb = model.fingertip(&frames, Finger::Thumb);
        let u = (thumb - model.fingertip(&frames, Finger::Middle)).normalize();
        let r = UnitQuaternion::from_rotation_matrix(&Rotation3::rotation_between(&Vector3::z(), &u).expect("rotation"));
        let plate =
            |at: Point3<f64>| Obstacle::new(&Vector3::new(0.05, 0.05, 0.002), &Isometry3::from_parts(Translation3::from(at.coords), r));
        let mut at = thumb + u * 0.02;
        for _ in 0..3 {
            at += u * (0.006 - dist(&shapes, &plate(at), Group::Thumb));
        }
        let target = [plate(at)];
        let mut field = VectorField::new(FieldOptions { influence_m: 0.02, ..FieldOptions::default() }, shapes.links.len());
        let mut m = Motion::default();
        let mut thumb_distance = |stage| {
            let r =
                field.step(model, &frames, &shapes, &pre.q, &pre.base, &pre.q, stage, Contact::ThumbTouches, &target, 0..1, false, &mut m);
            r.min_distance_m[Group::Thumb.index()]
        };
        let on_the_way = thumb_distance(Stage::Approach);
        assert!((on_the_way - 0.006).abs() < 5e-4, "in the approach the thumb is repelled by the target 6 mm away: {on_the_way}");
        let at_it = thumb_distance(Stage::Preshape);
        assert!(at_it.is_infinite(), "in the preshape the thumb may touch the target: repelled from {at_it} m");
    }

    /// The hand pressed toward a plate by a goal far behind it, the field run on its own
    /// commanded state. Without the velocity damper the attraction and the repulsion trade places
    /// every tick (the base velocity reverses, the hand chatters by millimetres); with it the
    /// hand settles just outside the safety distance.
    #[test]
    fn the_velocity_damper_stops_chatter_at_an_obstacle() {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
        let model = &setup.hands[0];
        let start = setup.config.hands.right.base_pose.to_isometry();
        let run = |options: FieldOptions| {
            let (mut base, mut q) = (start, model.open());
            let goal_q = q;
            let mut frames = model.new_frames();
            let mut shapes = HandShapes::new(model);
            model.forward(&base, &q, &mut frames);
            // A plate 5 cm beyond the middle fingertip, across the fingers' direction; the goal 1 m on.
            let tip = model.fingertip(&frames, Finger::Middle).coords - base.translation.vector;
            let dir = tip.normalize();
            let r = UnitQuaternion::from_rotation_matrix(&Rotation3::rotation_between(&Vector3::z(), &dir).expect("rotation"));
            let at = base.translation.vector + tip + dir * 0.06;
            let plate = Obstacle::new(&Vector3::new(0.4, 0.4, 0.02), &Isometry3::from_parts(Translation3::from(at), r));
            let goal = Isometry3::from_parts(Translation3::from(base.translation.vector + dir), base.rotation);
            let mut field = VectorField::new(options, model.collision_links().len());
            let mut m = Motion::default();
            let (mut reversals, mut last, mut lo, mut hi, mut closest) = (0, 0.0f64, f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
            for tick in 0..4000 {
                model.forward(&base, &q, &mut frames);
                shapes.update(model, &frames);
                let rep =
                    field.step(model, &frames, &shapes, &q, &goal, &goal_q, Stage::Preshape, Contact::None, &[plate], 0..0, false, &mut m);
                closest = rep.min_distance_m.iter().fold(closest, |a, &b| a.min(b));
                let v = m.base_linear.dot(&dir);
                if tick >= 3000 {
                    // A reversal between speeds above 1 mm/s (not numerical noise at rest).
                    reversals += usize::from(v * last < 0.0 && v.abs().min(last.abs()) > 1e-3);
                    let p = base.translation.vector.dot(&dir);
                    (lo, hi) = (lo.min(p), hi.max(p));
                }
                last = v;
                base = Isometry3::from_parts(
                    Translation3::from(base.translation.vector + m.base_linear * 1e-3),
                    UnitQuaternion::from_scaled_axis(m.base_angular * 1e-3) * base.rotation,
                );
                for &i in model.actuated() {
                    q[i] += m.qd[i] * 1e-3;
                }
                model.clamp_to_limits(&mut q);
            }
            (reversals, hi - lo, closest)
        };
        let (plain_rev, plain_p2p, _) = run(FieldOptions { damper_speed_m_s: f64::INFINITY, ..FieldOptions::default() });
        assert!(plain_rev > 500 && plain_p2p > 1e-4, "the scene makes a plain field chatter: {plain_rev} reversals, {plain_p2p} m");
        let o = FieldOptions::default();
        let (rev, p2p, closest) = run(o);
        assert!(rev < 5 && p2p < 1e-5, "damped: {rev} reversals in 1000 ticks, {p2p} m peak to peak");
        assert!(closest > o.safety_m - 5e-4, "damped: settles outside the safety distance ({closest} m)");
    }
}

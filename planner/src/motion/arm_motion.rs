//! The arms under the hands: each tick, the hand base motion the modes command becomes arm joint
//! commands by the differential IK ([`super::arm_ik`]).
//!
//! The paper's "hand base motion corresponds to arm motion. We derive arm motion so that its tip,
//! namely hand base can converge to its desired position and orientation." Every mode (reach,
//! grasp, task) writes each hand's `base_target` as for a floating base; for a hand on an arm,
//! [`ArmMotion::tick`] then asks the hand base for the twist `V = k e` toward that target (`e` its
//! position and orientation error, `k` [`ArmMotion::GAIN`], scaled down as a whole to `[limits]`'
//! base speeds, so its direction is kept) and has the IK turn it into joint speeds within the arm's
//! position, speed and acceleration limits, clear of the table, the obstacles, the box, the other
//! arm and the other hand by [`crate::motion::arm_ik::DiffIkSettings::min_clearance_m`].
//!
//! The IK runs on the joint angles it commanded (integrated tick by tick, as a position-controlled
//! arm is driven), taken again from the measured ones when the arm was held or when they part by
//! more than [`ArmMotion::RESYNC_RAD`] (a restarted bridge, an arm that did not follow).
//!
//! # Real-time
//! After [`ArmMotion::new`], [`ArmMotion::tick`] does not allocate.

use nalgebra::{Isometry3, Point3, Vector3, Vector6};
use preshape_config::{Arm, Setup};
use preshape_interfaces::{ARM_JOINTS, ArmCommand, ArmJointState, Command, CommandMode, HANDS, HandCommand, JointStates};
use preshape_model::arm::{ArmFrames, ArmShapes, MAX_ARM_JOINTS};
use preshape_model::geometry::HandShapes;
use preshape_model::parry::math::Pose;
use preshape_model::parry::query;
use preshape_model::parry::shape::Shape;
use preshape_model::wire::iso_from_pose;

use super::arm_ik::{Clearance, DiffIk, DiffIkSettings, IkEnd, IkStep, MAX_CLEARANCE_ROWS};
use super::distance::Obstacle;

/// What an arm keeps clear of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Body {
    #[default]
    Table,
    /// A fixed body other than the table: an obstacle or the camera's body.
    Fixed,
    Box,
    OtherHand,
    OtherArm,
}

impl Body {
    /// In a sentence: "the table", "the other arm".
    pub fn name(self) -> &'static str {
        match self {
            Self::Table => "the table",
            Self::Fixed => "an obstacle",
            Self::Box => "the box",
            Self::OtherHand => "the other hand",
            Self::OtherArm => "the other arm",
        }
    }
}

/// What one arm's tick did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmTick {
    /// The arm frame and the body of the nearest clearance row.
    pub nearest: (usize, Body),
    /// The hand base's position error to its target, m (from the commanded joints).
    pub error_m: f64,
    /// The share of the asked motion done (1 in the clear).
    pub alpha: f64,
    /// The nearest clearance of any arm shape to anything it keeps clear of, m.
    pub min_clearance_m: f64,
    /// The arm frame and the body of the clearance row that held the motion back, if one did.
    pub held_by: Option<(usize, Body)>,
    /// The smallest singular value of the weighted Jacobian, m per rad (small near a singularity).
    pub min_singular_value_m: f64,
    /// The joint (0-based) nearest one of its position limits, and how near, rad.
    pub nearest_limit: (usize, f64),
    /// Whether the IK's QP ran out of iterations (its speeds feasible, not optimal).
    pub unsettled: bool,
}

/// The bodies an arm keeps clear of, as the planner measures them this tick.
#[derive(Debug, Clone, Copy)]
pub struct ArmSurroundings<'a> {
    /// The table first, then the obstacles and the camera's body.
    pub fixed: &'a [Obstacle],
    /// The box where the planner believes it.
    pub the_box: &'a Obstacle,
    /// The other hand's links, where known (a plan-time rehearsal of the motion may not know them).
    pub other_hand: Option<&'a HandShapes>,
    /// The other arm, if the other hand has one (its shapes where its last tick put them).
    pub other_arm: Option<&'a ArmMotion>,
}

/// One arm's motion.
#[derive(Debug, Clone)]
pub struct ArmMotion {
    arm: Arm,
    ik: DiffIk,
    frames: ArmFrames,
    shapes: ArmShapes,
    /// Each shape's bounding radius about its centre, m.
    radii: Vec<f64>,
    q_cmd: [f64; MAX_ARM_JOINTS],
    v_prev: [f64; MAX_ARM_JOINTS],
    tracking: bool,
    max_speed_m_s: f64,
    max_speed_rad_s: f64,
    clearances: [Clearance; MAX_CLEARANCE_ROWS],
    bodies: [Body; MAX_CLEARANCE_ROWS],
    rows: usize,
}

impl ArmMotion {
    /// The gain of the hand base's approach to its target, 1/s.
    pub const GAIN: f64 = 40.0;
    /// Commanded and measured joints further apart than this restart the IK from the measured, rad.
    pub const RESYNC_RAD: f64 = 0.05;

    /// The arm of hand `h` in `setup` (`None` for a floating hand), ticking at the setup's
    /// period; allocates, at setup.
    pub fn new(setup: &Setup, h: usize) -> Option<Self> {
        Self::with_period(setup, h, setup.period_ns() as f64 * 1e-9)
    }

    /// The same arm ticking every `dt_s` s (a plan-time rehearsal of the motion takes longer
    /// steps).
    pub fn with_period(setup: &Setup, h: usize, dt_s: f64) -> Option<Self> {
        let arm = setup.arms[h].clone()?;
        let settings = DiffIkSettings { dt_s, ..DiffIkSettings::default() };
        let radii = arm.model.shapes().iter().map(|s| s.geometry.bounding_radius()).collect();
        let c = &setup.config.limits;
        let empty = Clearance { frame: 0, point: Point3::origin(), normal: Vector3::z(), distance_m: f64::INFINITY };
        Some(Self {
            ik: DiffIk::new(settings),
            frames: ArmFrames::default(),
            shapes: ArmShapes::new(&arm.model),
            radii,
            q_cmd: arm.start,
            v_prev: [0.0; MAX_ARM_JOINTS],
            tracking: false,
            max_speed_m_s: c.base_speed_m_s,
            max_speed_rad_s: c.base_angular_speed_rad_s,
            clearances: [empty; MAX_CLEARANCE_ROWS],
            bodies: [Body::Table; MAX_CLEARANCE_ROWS],
            rows: 0,
            arm,
        })
    }

    /// The arm as configured.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The arm's shapes where the last tick commanded them (or where it was measured).
    pub fn shapes(&self) -> &ArmShapes {
        &self.shapes
    }

    /// Places the arm's shapes at the measured joints (before any tick of the loop reads them).
    pub fn measure(&mut self, measured: &ArmJointState) {
        if measured.valid == 1 && measured.joints as usize == self.arm.model.dof() && !self.tracking {
            self.arm.model.forward(&self.arm.base, &measured.position_rad, &mut self.frames);
            self.shapes.update(&self.arm.model, &self.frames);
        }
    }

    /// This tick's command of the arm under a hand commanded `hc`, from the arm's measured
    /// state, kept clear of `around`.
    pub fn tick(&mut self, measured: &ArmJointState, hc: &HandCommand, around: &ArmSurroundings<'_>, ac: &mut ArmCommand) -> ArmTick {
        let n = self.arm.model.dof();
        ac.joints = n as u32;
        let target = (hc.mode == CommandMode::Position as u32).then(|| iso_from_pose(&hc.base_target)).flatten();
        let Some(target) = target.filter(|_| measured.valid == 1 && measured.joints as usize == n) else {
            ac.mode = CommandMode::Hold as u32;
            self.tracking = false;
            self.v_prev = [0.0; MAX_ARM_JOINTS];
            return ArmTick { alpha: 0.0, ..ArmTick::default() };
        };
        let apart = (0..n).any(|k| (self.q_cmd[k] - measured.position_rad[k]).abs() > Self::RESYNC_RAD);
        if !self.tracking || apart {
            self.q_cmd = measured.position_rad;
            self.v_prev = measured.velocity_rad_s;
            self.tracking = true;
        }
        let base = self.arm.hand_base(&self.q_cmd, &mut self.frames);
        self.shapes.update(&self.arm.model, &self.frames);
        let twist = self.twist_toward(&base, &target);
        self.find_clearances(around);
        let step: IkStep = self.ik.step(
            &self.arm.model,
            &self.frames,
            &self.q_cmd,
            &self.v_prev,
            &self.arm.posture,
            &Point3::from(base.translation.vector),
            &twist,
            &self.clearances[..self.rows],
        );
        self.q_cmd = step.position;
        self.v_prev = step.velocity;
        ac.mode = CommandMode::Position as u32;
        ac.position_rad[..ARM_JOINTS].copy_from_slice(&step.position);
        ac.velocity_rad_s[..ARM_JOINTS].copy_from_slice(&step.velocity);
        let nearest = (0..self.rows).min_by(|&a, &b| self.clearances[a].distance_m.total_cmp(&self.clearances[b].distance_m));
        ArmTick {
            nearest: nearest.map_or((0, Body::Table), |i| (self.clearances[i].frame, self.bodies[i])),
            error_m: (target.translation.vector - base.translation.vector).norm(),
            alpha: step.alpha,
            min_clearance_m: nearest.map_or(f64::INFINITY, |i| self.clearances[i].distance_m),
            held_by: step.held_by.map(|i| (self.clearances[i].frame, self.bodies[i])),
            min_singular_value_m: step.min_singular_value,
            nearest_limit: self.arm.model.nearest_limit(&self.q_cmd),
            unsettled: step.end == IkEnd::Unsettled,
        }
    }

    /// `k e` toward `target` from `base`, scaled down as a whole to the base speed limits.
    fn twist_toward(&self, base: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
        let dp = (target.translation.vector - base.translation.vector) * Self::GAIN;
        let dphi = (target.rotation * base.rotation.inverse()).scaled_axis() * Self::GAIN;
        let scale = (self.max_speed_m_s / dp.norm().max(1e-12)).min(self.max_speed_rad_s / dphi.norm().max(1e-12)).min(1.0);
        let (v, w) = (dp * scale, dphi * scale);
        Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
    }

    /// The nearest (at most [`MAX_CLEARANCE_ROWS`]) pairs of an arm shape and a body within the
    /// IK's influence distance. The shapes that turn in place about the base (frames 0 and 1)
    /// stand on the table and are left out of it; the wrist's (the last three frames), beside the
    /// hand, are left to the hand's own planning for the box it grasps or holds.
    fn find_clearances(&mut self, around: &ArmSurroundings<'_>) {
        self.rows = 0;
        let reach = self.ik.settings().influence_m;
        let wrist = self.arm.model.dof().saturating_sub(2);
        for i in 0..self.arm.model.shapes().len() {
            let frame = self.arm.model.shapes()[i].frame;
            let (pose, centre, radius) = (self.shapes.poses[i], self.shapes.isometries[i].translation.vector, self.radii[i]);
            // A copy (a few numbers): `consider` needs `self` while the shape is in use.
            let own = self.arm.model.shapes()[i].geometry;
            let geometry = own.shape();
            for (k, o) in around.fixed.iter().enumerate() {
                if (k > 0 || frame > 1) && (o.center - centre).norm() - o.radius - radius <= reach {
                    let body = if k == 0 { Body::Table } else { Body::Fixed };
                    self.consider(frame, body, &pose, geometry, &o.pose, &o.shape, reach);
                }
            }
            let b = around.the_box;
            if frame < wrist && (b.center - centre).norm() - b.radius - radius <= reach {
                self.consider(frame, Body::Box, &pose, geometry, &b.pose, &b.shape, reach);
            }
            if let Some(other) = around.other_hand {
                for (p, c) in other.parry_poses.iter().zip(&other.cuboids) {
                    if (from_parry(p) - centre).norm() - c.half_extents.length() - radius <= reach {
                        self.consider(frame, Body::OtherHand, &pose, geometry, p, c, reach);
                    }
                }
            }
            if let Some(arm) = around.other_arm {
                for (j, s) in arm.arm.model.shapes().iter().enumerate() {
                    if (arm.shapes.isometries[j].translation.vector - centre).norm() - radius - arm.radii[j] <= reach {
                        self.consider(frame, Body::OtherArm, &pose, geometry, &arm.shapes.poses[j], s.geometry.shape(), reach);
                    }
                }
            }
        }
    }

    /// Keeps the pair of an arm shape on `frame` and a body among the nearest rows.
    #[allow(clippy::too_many_arguments)]
    fn consider(&mut self, frame: usize, body: Body, pose: &Pose, shape: &dyn Shape, at: &Pose, other: &dyn Shape, reach: f64) {
        let Ok(Some(c)) = query::contact(pose, shape, at, other, reach) else { return };
        let row = Clearance {
            frame,
            point: Point3::new(c.point1.x, c.point1.y, c.point1.z),
            normal: -Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z),
            distance_m: c.dist,
        };
        if self.rows < MAX_CLEARANCE_ROWS {
            self.clearances[self.rows] = row;
            self.bodies[self.rows] = body;
            self.rows += 1;
        } else if let Some(worst) = (0..self.rows).max_by(|&a, &b| self.clearances[a].distance_m.total_cmp(&self.clearances[b].distance_m))
            && self.clearances[worst].distance_m > row.distance_m
        {
            self.clearances[worst] = row;
            self.bodies[worst] = body;
        }
    }
}

/// Both hands' arms (none for a floating hand): the one place every loop (the planner daemon's,
/// the test rig's) turns the modes' hand commands into arm commands.
#[derive(Debug, Clone)]
pub struct Arms {
    arms: [Option<ArmMotion>; HANDS],
    ticks: [ArmTick; HANDS],
}

impl Arms {
    /// The arms `setup` configures (allocates; setup only).
    pub fn new(setup: &Setup) -> Self {
        Self { arms: [ArmMotion::new(setup, 0), ArmMotion::new(setup, 1)], ticks: [ArmTick::default(); HANDS] }
    }

    /// Which hands are on an arm.
    pub fn present(&self) -> [bool; HANDS] {
        [self.arms[0].is_some(), self.arms[1].is_some()]
    }

    /// What each arm's last moving tick did (a default for a floating hand or an arm that held).
    pub fn ticks(&self) -> [ArmTick; HANDS] {
        self.ticks
    }

    /// Places the arms that are not tracking at their measured joints (read before a tick).
    pub fn measure(&mut self, joints: &JointStates) {
        for (arm, measured) in self.arms.iter_mut().zip(&joints.arms) {
            if let Some(arm) = arm {
                arm.measure(measured);
            }
        }
    }

    /// Each arm-mounted hand's command in `cmd` (its base target, or a hold) as its arm's joint
    /// command, clear of `fixed`, `the_box`, the other hand (`hands`, both placed) and the other
    /// arm.
    pub fn drive(&mut self, joints: &JointStates, fixed: &[Obstacle], the_box: &Obstacle, hands: &[HandShapes; HANDS], cmd: &mut Command) {
        let (right, left) = self.arms.split_at_mut(1);
        for h in 0..HANDS {
            let (mine, other) = if h == 0 { (&mut right[0], &left[0]) } else { (&mut left[0], &right[0]) };
            let Some(arm) = mine else { continue };
            let around = ArmSurroundings { fixed, the_box, other_hand: Some(&hands[1 - h]), other_arm: other.as_ref() };
            let tick = arm.tick(&joints.arms[h], &cmd.hands[h], &around, &mut cmd.arms[h]);
            // What the arm last did while it moved (a hold says nothing new).
            if cmd.arms[h].mode == CommandMode::Position as u32 {
                self.ticks[h] = tick;
            }
        }
    }
}

fn from_parry(p: &Pose) -> Vector3<f64> {
    Vector3::new(p.translation.x, p.translation.y, p.translation.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::distance::FixedObstacles;
    use preshape_model::wire::pose_from_iso;

    /// The shipped UR5 arms, the scene's fixed bodies and its box, and the left hand's links at its
    /// start.
    struct Rig {
        setup: Setup,
        fixed: FixedObstacles,
        the_box: Obstacle,
        left: HandShapes,
    }

    fn rig() -> Rig {
        let setup = Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let c = &setup.config;
        let model = &setup.hands[1];
        let mut frames = model.new_frames();
        model.forward(&c.hands.left.base_pose.to_isometry(), &model.open(), &mut frames);
        let mut left = HandShapes::new(model);
        left.update(model, &frames);
        Rig { fixed: FixedObstacles::of(c), the_box: Obstacle::new(&Vector3::from(c.scene.box_.size_m), &c.scene.box_pose()), left, setup }
    }

    /// Runs the right arm toward `target` for `ticks`, the arm following its commands exactly;
    /// checks every tick's joints against their ranges and speeds. Returns the last tick and the
    /// hand base reached.
    fn drive(r: &Rig, target: &Isometry3<f64>, ticks: usize) -> (ArmTick, Isometry3<f64>) {
        let mut motion = ArmMotion::new(&r.setup, 0).expect("the right hand has an arm");
        let arm = motion.arm().clone();
        let n = arm.model.dof();
        let mut measured = ArmJointState { position_rad: arm.start, joints: n as u32, valid: 1, ..ArmJointState::default() };
        let hc = HandCommand { base_target: pose_from_iso(target), mode: CommandMode::Position as u32, ..HandCommand::default() };
        let around = ArmSurroundings { fixed: r.fixed.all(), the_box: &r.the_box, other_hand: Some(&r.left), other_arm: None };
        let (mut ac, mut last) = (ArmCommand::default(), ArmTick::default());
        for _ in 0..ticks {
            last = motion.tick(&measured, &hc, &around, &mut ac);
            assert_eq!((ac.mode, ac.joints), (CommandMode::Position as u32, n as u32));
            for (k, j) in arm.model.joints().iter().enumerate() {
                let step = (ac.position_rad[k] - measured.position_rad[k]).abs();
                assert!(step <= j.max_speed_rad_s * 1e-3 + 1e-9, "joint {} stepped {step} rad in a tick", j.name);
                assert!((j.lower_rad..=j.upper_rad).contains(&ac.position_rad[k]), "joint {} in its range", j.name);
            }
            measured.position_rad = ac.position_rad;
            measured.velocity_rad_s = ac.velocity_rad_s;
        }
        (last, arm.hand_base(&measured.position_rad, &mut ArmFrames::default()))
    }

    #[test]
    fn the_hand_base_converges_to_its_target_within_the_arms_limits() {
        let r = rig();
        let start = r.setup.config.hands.right.base_pose.to_isometry();
        let target = Isometry3::from_parts(
            (start.translation.vector + Vector3::new(0.05, 0.08, -0.06)).into(),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2) * start.rotation,
        );
        let (_, reached) = drive(&r, &target, 3000);
        let (dp, dr) =
            ((reached.translation.vector - target.translation.vector).norm(), (reached.rotation * target.rotation.inverse()).angle());
        assert!(dp < 1e-3 && dr < 0.01, "{dp} m and {dr} rad from the target");
    }

    /// A target inside the table: the arm's links keep their least clearance from it (the hand's
    /// own links are the vector field's business, not the arm's), and the hand stops short.
    #[test]
    fn an_arm_asked_into_the_table_stops_short_of_it() {
        let r = rig();
        let start = r.setup.config.hands.right.base_pose.to_isometry();
        let target = Isometry3::from_parts((start.translation.vector - Vector3::new(0.0, 0.0, 0.6)).into(), start.rotation);
        let (last, _) = drive(&r, &target, 4000);
        assert!(last.min_clearance_m >= 0.005 - 1e-4, "nearest {:?} at {} m", last.nearest, last.min_clearance_m);
        assert!(last.error_m > 0.1, "stopped short: {} m from the target", last.error_m);
    }

    /// A hand held (or reported without its arm) holds the arm, and the next move starts again
    /// from the measured joints.
    #[test]
    fn a_hold_holds_the_arm() {
        let r = rig();
        let mut motion = ArmMotion::new(&r.setup, 0).expect("an arm");
        let n = motion.arm().model.dof();
        let measured = ArmJointState { position_rad: motion.arm().start, joints: n as u32, valid: 1, ..ArmJointState::default() };
        let around = ArmSurroundings { fixed: r.fixed.all(), the_box: &r.the_box, other_hand: Some(&r.left), other_arm: None };
        let mut ac = ArmCommand::default();
        motion.tick(&measured, &HandCommand::default(), &around, &mut ac);
        assert_eq!(ac.mode, CommandMode::Hold as u32);
        let lost = ArmJointState { valid: 0, ..measured };
        let hc = HandCommand { mode: CommandMode::Position as u32, ..HandCommand::default() };
        motion.tick(&lost, &hc, &around, &mut ac);
        assert_eq!(ac.mode, CommandMode::Hold as u32, "an arm reported absent holds");
    }
}

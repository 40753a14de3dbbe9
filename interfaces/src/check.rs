//! What a reader refuses: every payload field whose value no writer of this layout may send.
//!
//! Any bit pattern is a value of the `#[repr(C)]` payloads (they hold only integers and floats),
//! so a reader cannot trust a message because it arrived: a writer with a bug, a torn foreign
//! writer or a stray process can put anything in shared memory. [`Check::check`] names the first
//! field that is out of its domain (not finite, not a unit quaternion, not one of the values its
//! documentation lists, negative where only a magnitude makes sense) and the value found, e.g.
//! `hands[1].position_rad[3] = NaN: not finite`.
//!
//! The [`crate::transport::Subscriber`] drops every state, status and heartbeat message that fails
//! its check and counts it ([`crate::transport::Subscriber::invalid`], with the last
//! [`Invalid`]), so a planner or a monitor never computes with one. A [`Command`] is checked hand
//! by hand by the bridge's safety layer instead: a hand whose command fails holds at once (rather
//! than following the previous command until the command timeout), and the other hand goes on.
//!
//! # Real-time
//! No allocation: an [`Invalid`] is a `Copy` value; only its `Display` formats.

use core::fmt;

use crate::msg::{
    ARM_JOINTS, ArmCommand, ArmJointState, BaseKind, Command, CommandMode, HandBasePoses, HandCommand, HandJointState, Heartbeat,
    JointStates, LifeState, MotionStage, ObjectPoses, PlannerStatus, Pose, Role, Twist, opening_state,
};

/// The largest deviation of a wire quaternion's norm from 1 that a reader accepts (the same
/// bound as the planner's and the bridge's pose conversion).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The largest magnitudes a reader accepts: far beyond any hand, box or table, but small enough
/// that geometry on them stays well-conditioned (a 1e300 m box is finite and still nonsense).
pub mod bounds {
    /// Positions and lengths, m.
    pub const LENGTH_M: f64 = 1e3;
    /// The smallest box edge, m.
    pub const MIN_SIZE_M: f64 = 1e-4;
    /// Joint angles, rad.
    pub const ANGLE_RAD: f64 = 1e3;
    /// Linear speeds, m/s.
    pub const SPEED_M_S: f64 = 1e3;
    /// Angular and joint speeds, rad/s.
    pub const SPEED_RAD_S: f64 = 1e4;
    /// Joint torques and torque limits, N m.
    pub const TORQUE_NM: f64 = 1e4;
    /// Fingertip forces, N.
    pub const FORCE_N: f64 = 1e5;
}

/// What is wrong with a field's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Problem {
    /// NaN or infinite.
    NotFinite,
    /// NaN (a distance may be infinite, never NaN).
    NotANumber,
    /// A quaternion whose norm is not 1 (the value is the norm).
    NotUnit,
    /// Negative where the field is a magnitude or a size.
    Negative,
    /// Finite but beyond the field's bound ([`bounds`]).
    OutOfRange,
    /// Not one of the values the field's documentation lists.
    Unknown,
}

impl Problem {
    fn words(self) -> &'static str {
        match self {
            Problem::NotFinite => "not finite",
            Problem::NotANumber => "not a number",
            Problem::NotUnit => "not a unit quaternion (its norm is the value)",
            Problem::Negative => "negative",
            Problem::OutOfRange => "beyond any value a robot cell has",
            Problem::Unknown => "not a value this field takes",
        }
    }
}

/// The first field of a message that is out of its domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Invalid {
    /// The field's path in the message; each `[]` stands for the index in `index`, in order
    /// (e.g. `hands[].position_rad[]`).
    pub field: &'static str,
    /// The indices of the path's `[]`, in order.
    pub index: [u16; 2],
    /// The value found (integers as their value).
    pub value: f64,
    pub problem: Problem,
}

impl Invalid {
    const fn new(field: &'static str, index: [u16; 2], value: f64, problem: Problem) -> Self {
        Self { field, index, value, problem }
    }

    /// A hand's finding as a finding in the message: its path under `hands[h].`.
    pub fn under_hand(self, h: usize) -> Self {
        self.under("hands", h)
    }

    /// The same with the path put under `outer[i].` (filling the first index with `i` and moving
    /// the others on).
    pub fn under(mut self, outer: &'static str, i: usize) -> Self {
        // The paths are static: the outer path is prefixed where the value is displayed.
        self.index = [i as u16, self.index[0]];
        self.field = match (outer, self.field) {
            ("hands", f) => prefixed_hands(f),
            ("poses", f) => prefixed_poses(f),
            ("twists", f) => prefixed_twists(f),
            ("arms", f) => prefixed_arms(f),
            (_, f) => f,
        };
        self
    }
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = self.field.split("[]");
        let mut index = self.index.iter();
        if let Some(first) = parts.next() {
            f.write_str(first)?;
        }
        for part in parts {
            write!(f, "[{}]{part}", index.next().copied().unwrap_or(0))?;
        }
        write!(f, " = {}: {}", self.value, self.problem.words())
    }
}

impl std::error::Error for Invalid {}

/// Field paths of a hand's joint state, command, pose and twist, once per array they sit in (the
/// paths are `&'static str`, so the combinations are spelled out).
macro_rules! prefix_table {
    ($name:ident, $prefix:literal, [$($f:literal),* $(,)?]) => {
        fn $name(f: &'static str) -> &'static str {
            match f {
                $($f => concat!($prefix, "[].", $f),)*
                _ => f,
            }
        }
    };
}
prefix_table!(
    prefixed_hands,
    "hands",
    [
        "position_rad[]",
        "velocity_rad_s[]",
        "torque_nm[]",
        "fingertip_force_n[]",
        "contact_groups",
        "valid",
        "joint_position_rad[]",
        "joint_velocity_rad_s[]",
        "base_target.position_m[]",
        "base_target.orientation_xyzw",
        "base_twist.linear_m_s[]",
        "base_twist.angular_rad_s[]",
        "max_torque_nm",
        "mode",
    ]
);
prefix_table!(prefixed_arms, "arms", ["position_rad[]", "velocity_rad_s[]", "effort_nm[]", "joints", "valid", "mode"]);
prefix_table!(prefixed_poses, "poses", ["position_m[]", "orientation_xyzw"]);
prefix_table!(prefixed_twists, "twists", ["linear_m_s[]", "angular_rad_s[]"]);

/// A payload a reader can check field by field.
pub trait Check {
    /// The first field out of its domain, if any.
    fn check(&self) -> Result<(), Invalid>;
}

fn finite(field: &'static str, v: &[f64], bound: f64) -> Result<(), Invalid> {
    for (i, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(Invalid::new(field, [i as u16, 0], x, Problem::NotFinite));
        }
        if x.abs() > bound {
            return Err(Invalid::new(field, [i as u16, 0], x, Problem::OutOfRange));
        }
    }
    Ok(())
}

fn one_of(field: &'static str, v: u32, allowed: &[u32]) -> Result<(), Invalid> {
    if allowed.contains(&v) { Ok(()) } else { Err(Invalid::new(field, [0; 2], f64::from(v), Problem::Unknown)) }
}

fn flag(field: &'static str, v: u32) -> Result<(), Invalid> {
    one_of(field, v, &[0, 1])
}

/// A pose under the path `prefix` (`position_m[]`, `orientation_xyzw` follow it).
fn pose(pos: &'static str, rot: &'static str, p: &Pose) -> Result<(), Invalid> {
    finite(pos, &p.position_m, bounds::LENGTH_M)?;
    let q = &p.orientation_xyzw;
    if let Some(i) = q.iter().position(|x| !x.is_finite()) {
        return Err(Invalid::new(rot, [0; 2], q[i], Problem::NotFinite));
    }
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Invalid::new(rot, [0; 2], norm, Problem::NotUnit));
    }
    Ok(())
}

fn twist(lin: &'static str, ang: &'static str, t: &Twist) -> Result<(), Invalid> {
    finite(lin, &t.linear_m_s, bounds::SPEED_M_S)?;
    finite(ang, &t.angular_rad_s, bounds::SPEED_RAD_S)
}

impl Check for HandJointState {
    /// A hand reported absent (`valid = 0`) is checked too: its values mean nothing, but a
    /// reader computes with them until it sees the flag, and no driver needs a NaN to say so.
    fn check(&self) -> Result<(), Invalid> {
        flag("valid", self.valid)?;
        finite("position_rad[]", &self.position_rad, bounds::ANGLE_RAD)?;
        finite("velocity_rad_s[]", &self.velocity_rad_s, bounds::SPEED_RAD_S)?;
        finite("torque_nm[]", &self.torque_nm, bounds::TORQUE_NM)?;
        finite("fingertip_force_n[]", self.fingertip_force_n.as_flattened(), bounds::FORCE_N)?;
        if self.contact_groups >> crate::msg::GROUPS != 0 {
            return Err(Invalid::new("contact_groups", [0; 2], f64::from(self.contact_groups), Problem::Unknown));
        }
        Ok(())
    }
}

/// An arm's joint count: 0 (no arm) or what an arm has (at most [`ARM_JOINTS`]).
fn arm_joints(joints: u32) -> Result<(), Invalid> {
    if joints as usize > ARM_JOINTS || (1..6).contains(&joints) {
        return Err(Invalid::new("joints", [0; 2], f64::from(joints), Problem::Unknown));
    }
    Ok(())
}

impl Check for ArmJointState {
    fn check(&self) -> Result<(), Invalid> {
        flag("valid", self.valid)?;
        arm_joints(self.joints)?;
        finite("position_rad[]", &self.position_rad, bounds::ANGLE_RAD)?;
        finite("velocity_rad_s[]", &self.velocity_rad_s, bounds::SPEED_RAD_S)?;
        finite("effort_nm[]", &self.effort_nm, bounds::TORQUE_NM)
    }
}

impl Check for ArmCommand {
    /// Like a hand's: a held arm's targets are ignored.
    fn check(&self) -> Result<(), Invalid> {
        arm_joints(self.joints)?;
        match CommandMode::from_wire(self.mode) {
            None => Err(Invalid::new("mode", [0; 2], f64::from(self.mode), Problem::Unknown)),
            Some(CommandMode::Hold) => Ok(()),
            Some(CommandMode::Position) => {
                finite("position_rad[]", &self.position_rad, bounds::ANGLE_RAD)?;
                finite("velocity_rad_s[]", &self.velocity_rad_s, bounds::SPEED_RAD_S)
            }
        }
    }
}

/// Each arm's check, its finding put under `arms[h].`.
fn each_arm<A: Check>(arms: &[A]) -> Result<(), Invalid> {
    for (h, arm) in arms.iter().enumerate() {
        arm.check().map_err(|e| e.under("arms", h))?;
    }
    Ok(())
}

/// Each hand's check, its finding put under `hands[h].`.
fn each_hand<H: Check>(hands: &[H]) -> Result<(), Invalid> {
    for (h, hand) in hands.iter().enumerate() {
        hand.check().map_err(|e| e.under_hand(h))?;
    }
    Ok(())
}

impl Check for JointStates {
    fn check(&self) -> Result<(), Invalid> {
        each_hand(&self.hands)?;
        each_arm(&self.arms)
    }
}

impl Check for HandBasePoses {
    fn check(&self) -> Result<(), Invalid> {
        for h in 0..self.poses.len() {
            pose("position_m[]", "orientation_xyzw", &self.poses[h]).map_err(|e| e.under("poses", h))?;
            twist("linear_m_s[]", "angular_rad_s[]", &self.twists[h]).map_err(|e| e.under("twists", h))?;
            one_of("kind[]", self.kind[h], &[BaseKind::Floating as u32, BaseKind::ArmFlange as u32])
                .map_err(|e| Invalid { index: [h as u16, 0], ..e })?;
        }
        Ok(())
    }
}

impl Check for ObjectPoses {
    /// The box's poses (the camera's and the bridge's), twist and size are checked while the
    /// camera sees it (a camera that does not see the box may report anything there).
    fn check(&self) -> Result<(), Invalid> {
        let c = &self.camera;
        flag("camera.box_visible", c.box_visible)?;
        flag("camera.opening_visible", c.opening_visible)?;
        flag("on_table", self.on_table)?;
        if !(-1..=5).contains(&c.opening_face) {
            return Err(Invalid::new("camera.opening_face", [0; 2], f64::from(c.opening_face), Problem::Unknown));
        }
        let states = [opening_state::INTACT, opening_state::CRUSHED, opening_state::OPEN];
        one_of("camera.opening_state", c.opening_state, &states)?;
        one_of("opening_state", self.opening_state, &states)?;
        if !(-1..=1).contains(&self.held_by) {
            return Err(Invalid::new("held_by", [0; 2], f64::from(self.held_by), Problem::Unknown));
        }
        finite("camera.opening_center_box_m[]", &c.opening_center_box_m, bounds::LENGTH_M)?;
        if c.box_visible == 1 {
            pose("camera.box_pose.position_m[]", "camera.box_pose.orientation_xyzw", &c.box_pose)?;
            pose("box_pose.position_m[]", "box_pose.orientation_xyzw", &self.box_pose)?;
            twist("box_twist.linear_m_s[]", "box_twist.angular_rad_s[]", &self.box_twist)?;
            finite("box_size_m[]", &self.box_size_m, bounds::LENGTH_M)?;
            if let Some(i) = self.box_size_m.iter().position(|&s| s < bounds::MIN_SIZE_M) {
                let problem = if self.box_size_m[i] < 0.0 { Problem::Negative } else { Problem::OutOfRange };
                return Err(Invalid::new("box_size_m[]", [i as u16, 0], self.box_size_m[i], problem));
            }
        }
        Ok(())
    }
}

impl Check for HandCommand {
    /// A held hand's targets are ignored, so only its mode is checked; a position command needs
    /// finite targets, a unit base quaternion and a torque limit of at least 0.
    fn check(&self) -> Result<(), Invalid> {
        match CommandMode::from_wire(self.mode) {
            None => Err(Invalid::new("mode", [0; 2], f64::from(self.mode), Problem::Unknown)),
            Some(CommandMode::Hold) => Ok(()),
            Some(CommandMode::Position) => {
                finite("joint_position_rad[]", &self.joint_position_rad, bounds::ANGLE_RAD)?;
                finite("joint_velocity_rad_s[]", &self.joint_velocity_rad_s, bounds::SPEED_RAD_S)?;
                pose("base_target.position_m[]", "base_target.orientation_xyzw", &self.base_target)?;
                twist("base_twist.linear_m_s[]", "base_twist.angular_rad_s[]", &self.base_twist)?;
                finite("max_torque_nm", &[self.max_torque_nm], bounds::TORQUE_NM)?;
                if self.max_torque_nm < 0.0 {
                    return Err(Invalid::new("max_torque_nm", [0; 2], self.max_torque_nm, Problem::Negative));
                }
                Ok(())
            }
        }
    }
}

impl Check for Command {
    fn check(&self) -> Result<(), Invalid> {
        each_hand(&self.hands)?;
        each_arm(&self.arms)
    }
}

impl Check for PlannerStatus {
    fn check(&self) -> Result<(), Invalid> {
        let d = self.min_distance_m.as_flattened();
        if let Some(i) = d.iter().position(|x| x.is_nan()) {
            return Err(Invalid::new("min_distance_m[][]", [(i / 3) as u16, (i % 3) as u16], d[i], Problem::NotANumber));
        }
        finite("base_error_m[]", &self.base_error_m, f64::MAX)?;
        finite("joint_error_rad[]", &self.joint_error_rad, f64::MAX)?;
        if self.task_step > 7 {
            return Err(Invalid::new("task_step", [0; 2], f64::from(self.task_step), Problem::Unknown));
        }
        one_of(
            "motion_stage",
            self.motion_stage,
            &[
                MotionStage::Idle as u32,
                MotionStage::Approach as u32,
                MotionStage::Preshape as u32,
                MotionStage::Grasp as u32,
                MotionStage::Done as u32,
            ],
        )?;
        if self.lost_hands >> crate::msg::HANDS != 0 {
            return Err(Invalid::new("lost_hands", [0; 2], f64::from(self.lost_hands), Problem::Unknown));
        }
        Ok(())
    }
}

impl Check for Heartbeat {
    fn check(&self) -> Result<(), Invalid> {
        one_of("role", self.role, &[Role::Bridge as u32, Role::Planner as u32])?;
        one_of("state", self.state, &[LifeState::Starting as u32, LifeState::Running as u32, LifeState::Stopping as u32])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_default_message_passes_and_a_bad_field_is_named_with_its_indices() {
        assert_eq!(JointStates::default().check(), Ok(()));
        assert_eq!(Command::default().check(), Ok(()));
        assert_eq!(HandBasePoses::default().check(), Ok(()));
        assert_eq!(ObjectPoses::default().check(), Ok(()));
        let mut js = JointStates::default();
        js.hands[1].valid = 1;
        js.hands[1].position_rad[3] = f64::NAN;
        assert_eq!(js.check().expect_err("a bad field").to_string(), "hands[1].position_rad[3] = NaN: not finite");
        let mut cmd = Command::default();
        cmd.hands[0].mode = 1;
        cmd.hands[0].base_target.orientation_xyzw = [0.0; 4];
        assert_eq!(
            cmd.check().expect_err("a bad field").to_string(),
            "hands[0].base_target.orientation_xyzw = 0: not a unit quaternion (its norm is the value)"
        );
        let mut js = JointStates::default();
        js.arms[0].joints = 6;
        js.arms[0].effort_nm[5] = f64::INFINITY;
        assert_eq!(js.check().expect_err("a bad field").to_string(), "arms[0].effort_nm[5] = inf: not finite");
        let mut cmd = Command::default();
        cmd.arms[1].joints = 3;
        assert_eq!(cmd.check().expect_err("a bad field").to_string(), "arms[1].joints = 3: not a value this field takes");
        let mut bases = HandBasePoses::default();
        bases.kind[1] = 7;
        assert_eq!(bases.check().expect_err("a bad field").to_string(), "kind[1] = 7: not a value this field takes");
    }
}

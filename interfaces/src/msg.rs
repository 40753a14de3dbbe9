//! Zero-copy payloads. All lengths in metres, angles in radians, times in nanoseconds of
//! `CLOCK_MONOTONIC`, torques in newton metres; quaternions are unit and stored `[x, y, z, w]`;
//! poses and twists are expressed in the world frame (z up, the table top's normal) unless a field
//! says otherwise.
//!
//! Hand index 0 is the right hand, 1 the left hand. The joint order of a hand is [`JOINT_NAMES`].

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

/// Version of the payload layouts below; bumped on any change of a field, size or meaning.
pub const LAYOUT_VERSION: u32 = 4;
/// Hands per robot: index 0 is the right hand, 1 the left.
pub const HANDS: usize = 2;
/// Index of the right hand in every per-hand array.
pub const RIGHT: usize = 0;
/// Index of the left hand in every per-hand array.
pub const LEFT: usize = 1;
/// Joints per hand on the wire: the SAH's 17 joints (13 actuated, 4 distal joints coupled 1:1 to the
/// middle joints). Coupled joints are reported in states; in commands their entry is ignored.
pub const JOINTS_PER_HAND: usize = 17;
/// Motion groups of a hand, as in the paper's section IV: palm, thumb, other fingers.
pub const GROUPS: usize = 3;
/// Fingers of a hand with a fingertip force sensor, in wire order: thumb, index, middle, ring
/// (the order of their joints in [`JOINT_NAMES`]).
pub const FINGERS: usize = 4;
/// Joints per arm on the wire: room for a 7-joint arm; an arm of fewer joints fills the first
/// `joints` entries (in the chain's order from base to flange) and leaves the rest zero.
pub const ARM_JOINTS: usize = 7;
/// The finger names of [`HandJointState::fingertip_force_n`]'s rows.
pub const FINGER_NAMES: [&str; FINGERS] = ["thumb", "index", "middle", "ring"];

/// The wire joint order of one hand (also the joint names of the shipped URDFs, without the
/// `right_`/`left_` prefix).
pub const JOINT_NAMES: [&str; JOINTS_PER_HAND] = [
    "thumb_palm_joint",
    "thumb_abd_joint",
    "thumb_flex_joint",
    "thumb_pip_joint",
    "thumb_dip_joint",
    "index_abd_joint",
    "index_flex_joint",
    "index_pip_joint",
    "index_dip_joint",
    "middle_abd_joint",
    "middle_flex_joint",
    "middle_pip_joint",
    "middle_dip_joint",
    "ring_abd_joint",
    "ring_flex_joint",
    "ring_pip_joint",
    "ring_dip_joint",
];

/// Common to every message.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct Header {
    /// Incremented by one per message of this service and publisher; a gap means a lost message.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time at which the content was sampled or computed, ns.
    pub stamp_ns: u64,
    /// [`LAYOUT_VERSION`] of the sender; a receiver rejects any other value.
    pub layout_version: u32,
    /// Process id of the writer (the transport's publisher fills it in; 0 from a writer that does
    /// not say). The bridge applies a command only when this is the pid that the fresh planner
    /// heartbeat names (command authority); it guards against a second or forgotten writer, not
    /// against a malicious one (anyone who can map the shared memory can write anything).
    pub writer_pid: u32,
}

impl Header {
    /// A header of the current layout version.
    pub const fn new(seq: u64, stamp_ns: u64) -> Self {
        Self { seq, stamp_ns, layout_version: LAYOUT_VERSION, writer_pid: 0 }
    }
}

impl Default for Header {
    fn default() -> Self {
        Self::new(0, 0)
    }
}

/// A rigid pose.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct Pose {
    /// Position, m.
    pub position_m: [f64; 3],
    /// Unit quaternion `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
}

impl Default for Pose {
    fn default() -> Self {
        Self { position_m: [0.0; 3], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] }
    }
}

/// A rigid-body velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct Twist {
    /// Linear velocity of the frame origin, m/s.
    pub linear_m_s: [f64; 3],
    /// Angular velocity, rad/s.
    pub angular_rad_s: [f64; 3],
}

/// Joint state of one hand, in [`JOINT_NAMES`] order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct HandJointState {
    /// Joint angles, rad.
    pub position_rad: [f64; JOINTS_PER_HAND],
    /// Joint speeds, rad/s.
    pub velocity_rad_s: [f64; JOINTS_PER_HAND],
    /// Measured joint torques, N m: what each joint exerts on its link, positive in the joint's
    /// positive direction (closing a finger). The SAH's strain gauges; the embedded simulator
    /// reports what holds its contacts' load, MuJoCo its servos' torques.
    pub torque_nm: [f64; JOINTS_PER_HAND],
    /// The force the world exerts on each fingertip ([`FINGER_NAMES`] order), N, in the frame of
    /// the finger's fingertip link (`<finger>_tip` in the URDFs, fixed to the distal link), as the
    /// SAH's fingertip sensors measure it; zero where nothing touches.
    pub fingertip_force_n: [[f64; 3]; FINGERS],
    /// Simulator truth, for tests and monitors (the planner never decides on it): bit `i` set, a
    /// link of motion group `i` (0 palm, 1 thumb, 2 other fingers) touches something. A real
    /// hand reports 0.
    pub contact_groups: u32,
    /// 1 when this hand is present and its values are meaningful, 0 otherwise.
    pub valid: u32,
}

impl Default for HandJointState {
    fn default() -> Self {
        Self {
            position_rad: [0.0; JOINTS_PER_HAND],
            velocity_rad_s: [0.0; JOINTS_PER_HAND],
            torque_nm: [0.0; JOINTS_PER_HAND],
            fingertip_force_n: [[0.0; 3]; FINGERS],
            contact_groups: 0,
            valid: 0,
        }
    }
}

/// Joint state of the arm a hand is mounted on, joints in the arm's chain order (base to flange).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct ArmJointState {
    /// Joint angles, rad.
    pub position_rad: [f64; ARM_JOINTS],
    /// Joint speeds, rad/s.
    pub velocity_rad_s: [f64; ARM_JOINTS],
    /// Measured joint torques, N m (what each joint's drive exerts; MuJoCo's servo torques).
    pub effort_nm: [f64; ARM_JOINTS],
    /// Joints of this arm (6 or 7); 0 when the hand has no arm (its base floats).
    pub joints: u32,
    /// 1 when this arm is present and its values are meaningful, 0 otherwise.
    pub valid: u32,
}

/// Service `state/joints`, bridge -> planner, once per bridge cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::JointStates::v3")]
#[repr(C)]
pub struct JointStates {
    pub header: Header,
    /// Per hand, index [`RIGHT`] then [`LEFT`].
    pub hands: [HandJointState; HANDS],
    /// The arm each hand is mounted on, same index as `hands`.
    pub arms: [ArmJointState; HANDS],
}

/// What a hand base is mounted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum BaseKind {
    /// A free-floating base (no arm configured: the backend moves the base as a free pose).
    Floating = 0,
    /// Carried by an arm's flange: the pose is the hand base the arm's forward kinematics puts
    /// there (flange pose times the configured mount).
    ArmFlange = 1,
}

/// Service `state/bases`, bridge -> planner, once per bridge cycle, same `seq` as `state/joints`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::HandBasePoses::v1")]
#[repr(C)]
pub struct HandBasePoses {
    pub header: Header,
    /// Pose of each hand's base frame (the URDF root link) in the world.
    pub poses: [Pose; HANDS],
    /// Velocity of each hand's base frame.
    pub twists: [Twist; HANDS],
    /// [`BaseKind`] of each hand, as `u32`.
    pub kind: [u32; HANDS],
}

/// The camera's latest report: what it saw in its latest image, delivered late. A camera reports
/// at its own rate (tens of hertz, slower than the bridge's cycle); between images the bridge
/// repeats the latest report, so a new image shows as a new `stamp_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct CameraReport {
    /// 1 when the latest image showed the box (in view, not hidden by the hands, detected):
    /// `box_pose` is then its measurement.
    pub box_visible: u32,
    /// 1 when the latest image showed the opening area and detected it.
    pub opening_visible: u32,
    /// Face of the box (box frame) that carries the opening area when detected: 0 +x, 1 -x, 2 +y,
    /// 3 -y, 4 +z, 5 -z; -1 while unknown.
    pub opening_face: i32,
    /// State of the opening area as the latest image showed it: [`opening_state`]; meaningful
    /// only while `opening_visible` is 1.
    pub opening_state: u32,
    /// Centre of the detected opening area in the box frame, m.
    pub opening_center_box_m: [f64; 3],
    /// The box's centre frame as measured in the latest image (with the camera's error); valid
    /// while `box_visible` is 1.
    pub box_pose: Pose,
    /// When the latest image was taken, ns of the bridge's clock (the header's): the report
    /// describes the world at this time, not at the header's.
    pub stamp_ns: u64,
}

/// Values of [`CameraReport::opening_state`].
pub mod opening_state {
    /// Untouched.
    pub const INTACT: u32 = 0;
    /// Pressed in (its perforation gave): the flap can be pinched.
    pub const CRUSHED: u32 = 1;
    /// The flap is open: the box is open.
    pub const OPEN: u32 = 2;
}

/// Service `state/objects`, bridge -> planner, once per bridge cycle, same `seq` as `state/joints`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::ObjectPoses::v1")]
#[repr(C)]
pub struct ObjectPoses {
    pub header: Header,
    /// Pose of the box's centre frame in the world now: a simulator's truth, for tests and
    /// monitors (the planner reads the box only from `camera`; a real robot copies the camera's
    /// latest measurement here).
    pub box_pose: Pose,
    /// Velocity of the box's centre frame (truth like `box_pose`).
    pub box_twist: Twist,
    /// Full edge lengths of the box along its own x, y, z axes, m.
    pub box_size_m: [f64; 3],
    /// Simulator truth, for tests and monitors (the planner never decides on it): the hand
    /// holding the box with opposing contacts, 0 right, 1 left, -1 none (a real robot reports -1).
    pub held_by: i32,
    /// Simulator truth like `held_by`: 1 while the box rests on the table.
    pub on_table: u32,
    pub camera: CameraReport,
    /// Simulator truth like `held_by`: the opening area's state ([`opening_state`]), open once
    /// the flap stands past its open angle (a real robot copies the camera's last seen state).
    pub opening_state: u32,
    pub reserved: u32,
}

/// How the bridge applies a [`HandCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandMode {
    /// Keep the current joint angles and base pose; targets are ignored.
    Hold = 0,
    /// Track `joint_position_rad` and `base_target`, within the bridge's speed limits.
    Position = 1,
}

impl CommandMode {
    /// The mode of a wire value, `None` for an unknown one.
    pub const fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Hold),
            1 => Some(Self::Position),
            _ => None,
        }
    }
}

/// Command for one hand.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct HandCommand {
    /// Joint angle targets in [`JOINT_NAMES`] order, rad; entries of coupled joints are ignored.
    pub joint_position_rad: [f64; JOINTS_PER_HAND],
    /// Feed-forward joint speeds, rad/s (0 when unused).
    pub joint_velocity_rad_s: [f64; JOINTS_PER_HAND],
    /// Target pose of the hand base.
    pub base_target: Pose,
    /// Feed-forward velocity of the hand base (0 when unused).
    pub base_twist: Twist,
    /// Joint torque limit while closing, N m; 0 means the bridge's default.
    pub max_torque_nm: f64,
    /// [`CommandMode`] as `u32`.
    pub mode: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Default for HandCommand {
    fn default() -> Self {
        Self {
            joint_position_rad: [0.0; JOINTS_PER_HAND],
            joint_velocity_rad_s: [0.0; JOINTS_PER_HAND],
            base_target: Pose::default(),
            base_twist: Twist::default(),
            max_torque_nm: 0.0,
            mode: CommandMode::Hold as u32,
            reserved: 0,
        }
    }
}

/// Command for the arm a hand is mounted on, joints in the arm's chain order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[repr(C)]
pub struct ArmCommand {
    /// Joint angle targets, rad.
    pub position_rad: [f64; ARM_JOINTS],
    /// Feed-forward joint speeds, rad/s (the speeds the targets were integrated with).
    pub velocity_rad_s: [f64; ARM_JOINTS],
    /// Joints the command carries (the arm's count; 0 when the hand has no arm, and then the
    /// hand's `base_target` moves its floating base).
    pub joints: u32,
    /// [`CommandMode`] as `u32`: hold keeps the arm's current angles.
    pub mode: u32,
}

impl Default for ArmCommand {
    fn default() -> Self {
        Self { position_rad: [0.0; ARM_JOINTS], velocity_rad_s: [0.0; ARM_JOINTS], joints: 0, mode: CommandMode::Hold as u32 }
    }
}

/// Service `command`, planner -> bridge, once per planner tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::Command::v2")]
#[repr(C)]
pub struct Command {
    pub header: Header,
    /// `header.seq` of the `state/joints` message this command answers.
    pub state_seq: u64,
    pub hands: [HandCommand; HANDS],
    /// Task step of the procedure (1-based, 0 before the first), for logs.
    pub task_step: u32,
    /// [`MotionStage`] as `u32`.
    pub motion_stage: u32,
    /// The arm of each hand, same index as `hands`; an arm-mounted hand's base goes where its
    /// arm's joints put it (its `base_target` is then what the arm's targets aim at).
    pub arms: [ArmCommand; HANDS],
}

/// Stage of the motion of the current task step (paper section IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum MotionStage {
    Idle = 0,
    Approach = 1,
    Preshape = 2,
    Grasp = 3,
    Done = 4,
}

/// Flags of [`PlannerStatus::flags`].
pub mod status_flags {
    /// The planner has received at least one complete state.
    pub const HAVE_STATE: u32 = 1 << 0;
    /// The commanded target is reached within tolerance.
    pub const TARGET_REACHED: u32 = 1 << 1;
    /// The bridge's heartbeat is missing.
    pub const PEER_LOST: u32 = 1 << 2;
    /// The last state was older than one period when the tick ran.
    pub const STALE_STATE: u32 = 1 << 3;
    /// A task or target is infeasible; the planner holds.
    pub const INFEASIBLE: u32 = 1 << 4;
    /// The motion stalled at least once and escaped (see the planner's logs).
    pub const ESCAPED_STALL: u32 = 1 << 5;
    /// The grasp holds: the thumb and the other fingers (or palm) touch the object.
    pub const GRASPED: u32 = 1 << 6;
    /// Task mode: a step of the sequence failed; the planner holds (its log says why).
    pub const TASK_FAILED: u32 = 1 << 7;
    /// A hand that was present (`valid = 1`) is reported `valid = 0` (its driver lost it: an
    /// error, a finger that stopped following, frozen data, a port gone); the planner holds both
    /// hands from then on, until it is restarted. [`super::PlannerStatus::lost_hands`] says which.
    pub const HAND_LOST: u32 = 1 << 8;
    /// Task mode: a violation was detected (the box dropped, the bridge restarted); both hands
    /// hold, and the task starts over from what is observed (the planner's log says what was
    /// detected and what was done).
    pub const RECOVERING: u32 = 1 << 9;
}

/// Service `status`, planner -> anyone, once per planner tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::PlannerStatus::v1")]
#[repr(C)]
pub struct PlannerStatus {
    pub header: Header,
    /// `header.seq` of the state the last command answered.
    pub state_seq: u64,
    /// Minimum distance of each motion group (palm, thumb, other fingers) of each hand to any
    /// obstacle, m; negative while penetrating, `f64::INFINITY` when nothing is near.
    pub min_distance_m: [[f64; GROUPS]; HANDS],
    /// Remaining error to the target: base position error of each hand, m.
    pub base_error_m: [f64; HANDS],
    /// Remaining error to the target: largest joint angle error of each hand, rad.
    pub joint_error_rad: [f64; HANDS],
    /// Ticks whose compute time exceeded the period.
    pub overruns: u64,
    /// States that never reached the planner (gaps in `state/joints` sequence numbers).
    pub missed_states: u64,
    /// Compute time of the last tick, ns.
    pub compute_ns: u64,
    /// Task step (1-based, 0 before the first).
    pub task_step: u32,
    /// [`MotionStage`] as `u32`.
    pub motion_stage: u32,
    /// Bit set of [`status_flags`].
    pub flags: u32,
    /// Bit `h` set: hand `h` (0 right, 1 left) was present and is lost
    /// ([`status_flags::HAND_LOST`]).
    pub lost_hands: u32,
}

/// Who sends a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Role {
    Bridge = 1,
    Planner = 2,
}

/// Life-cycle state in a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LifeState {
    Starting = 0,
    Running = 1,
    Stopping = 2,
}

/// Services `heartbeat/bridge` and `heartbeat/planner`, each side at 10 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Pod, Zeroable)]
#[type_name("preshape::Heartbeat::v1")]
#[repr(C)]
pub struct Heartbeat {
    pub header: Header,
    /// [`Role`] as `u32`.
    pub role: u32,
    /// [`LifeState`] as `u32`.
    pub state: u32,
    /// Process id of the sender.
    pub pid: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Loop cycles completed since start.
    pub cycles: u64,
    /// Cycles that overran their deadline since start.
    pub overruns: u64,
    /// Messages this side found missing from its peer (sequence gaps) since start.
    pub missed: u64,
}

// Frozen sizes and alignments: a change here is a new LAYOUT_VERSION and a docs/wire.md update.
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<Header>() == 24 && align_of::<Header>() == 8);
    assert!(size_of::<Pose>() == 56);
    assert!(size_of::<Twist>() == 48);
    assert!(size_of::<HandJointState>() == 512);
    assert!(size_of::<ArmJointState>() == 176);
    assert!(size_of::<JointStates>() == 1400);
    assert!(size_of::<HandBasePoses>() == 240);
    assert!(size_of::<CameraReport>() == 104);
    assert!(size_of::<ObjectPoses>() == 272);
    assert!(size_of::<HandCommand>() == 392);
    assert!(size_of::<ArmCommand>() == 120);
    assert!(size_of::<Command>() == 1064);
    assert!(size_of::<PlannerStatus>() == 152);
    assert!(size_of::<Heartbeat>() == 64);
    assert!(align_of::<JointStates>() == 8 && align_of::<Command>() == 8);
};

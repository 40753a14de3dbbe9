"""The payloads of the preshape wire contract as ctypes structures.

Sizes, offsets and type names are those of `preshape-interfaces` (Rust): the project's test suite
compares every offset here with the Rust types (``python -m preshape_wire.layout`` prints them).
Units: metres, radians, nanoseconds of CLOCK_MONOTONIC, newton metres; quaternions ``[x, y, z, w]``;
per-hand arrays index 0 right, 1 left; per-group arrays 0 palm, 1 thumb, 2 other fingers.
"""

import ctypes
from ctypes import c_double, c_int32, c_uint32, c_uint64

LAYOUT_VERSION = 4
HANDS = 2
RIGHT = 0
LEFT = 1
JOINTS_PER_HAND = 17
GROUPS = 3
FINGERS = 4
FINGER_NAMES = ("thumb", "index", "middle", "ring")
ARM_JOINTS = 7

JOINT_NAMES = (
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
)

# CommandMode
HOLD = 0
POSITION = 1
# BaseKind
FLOATING = 0
ARM_FLANGE = 1
# Role and LifeState of a heartbeat
ROLE_BRIDGE = 1
ROLE_PLANNER = 2
STARTING = 0
RUNNING = 1
STOPPING = 2

# PlannerStatus.flags
HAVE_STATE = 1 << 0
TARGET_REACHED = 1 << 1
PEER_LOST = 1 << 2
STALE_STATE = 1 << 3
INFEASIBLE = 1 << 4
ESCAPED_STALL = 1 << 5
GRASPED = 1 << 6
TASK_FAILED = 1 << 7
HAND_LOST = 1 << 8

F64_JOINTS = c_double * JOINTS_PER_HAND
F64_ARM = c_double * ARM_JOINTS


class Header(ctypes.Structure):
    _fields_ = [("seq", c_uint64), ("stamp_ns", c_uint64), ("layout_version", c_uint32), ("writer_pid", c_uint32)]


class Pose(ctypes.Structure):
    _fields_ = [("position_m", c_double * 3), ("orientation_xyzw", c_double * 4)]


class Twist(ctypes.Structure):
    _fields_ = [("linear_m_s", c_double * 3), ("angular_rad_s", c_double * 3)]


class HandJointState(ctypes.Structure):
    _fields_ = [
        ("position_rad", F64_JOINTS),
        ("velocity_rad_s", F64_JOINTS),
        ("torque_nm", F64_JOINTS),
        ("fingertip_force_n", (c_double * 3) * FINGERS),
        ("contact_groups", c_uint32),
        ("valid", c_uint32),
    ]


class ArmJointState(ctypes.Structure):
    _fields_ = [
        ("position_rad", F64_ARM),
        ("velocity_rad_s", F64_ARM),
        ("effort_nm", F64_ARM),
        ("joints", c_uint32),
        ("valid", c_uint32),
    ]


class ArmCommand(ctypes.Structure):
    _fields_ = [
        ("position_rad", F64_ARM),
        ("velocity_rad_s", F64_ARM),
        ("joints", c_uint32),
        ("mode", c_uint32),
    ]


class CameraReport(ctypes.Structure):
    _fields_ = [
        ("box_visible", c_uint32),
        ("opening_visible", c_uint32),
        ("opening_face", c_int32),
        ("opening_state", c_uint32),
        ("opening_center_box_m", c_double * 3),
        ("box_pose", Pose),
        ("stamp_ns", c_uint64),
    ]


class HandCommand(ctypes.Structure):
    _fields_ = [
        ("joint_position_rad", F64_JOINTS),
        ("joint_velocity_rad_s", F64_JOINTS),
        ("base_target", Pose),
        ("base_twist", Twist),
        ("max_torque_nm", c_double),
        ("mode", c_uint32),
        ("reserved", c_uint32),
    ]


class _Message(ctypes.Structure):
    """A payload with a header and an iceoryx2 type name."""

    TYPE_NAME = ""

    @classmethod
    def type_name(cls):
        # iceoryx2's Python bindings take the type name from here: it must equal the Rust
        # `#[type_name(...)]`, or opening the service fails with incompatible types.
        return cls.TYPE_NAME


class JointStates(_Message):
    TYPE_NAME = "preshape::JointStates::v3"
    _fields_ = [("header", Header), ("hands", HandJointState * HANDS), ("arms", ArmJointState * HANDS)]


class HandBasePoses(_Message):
    TYPE_NAME = "preshape::HandBasePoses::v1"
    _fields_ = [("header", Header), ("poses", Pose * HANDS), ("twists", Twist * HANDS), ("kind", c_uint32 * HANDS)]


class ObjectPoses(_Message):
    TYPE_NAME = "preshape::ObjectPoses::v1"
    _fields_ = [
        ("header", Header),
        ("box_pose", Pose),
        ("box_twist", Twist),
        ("box_size_m", c_double * 3),
        ("held_by", c_int32),
        ("on_table", c_uint32),
        ("camera", CameraReport),
        ("opening_state", c_uint32),
        ("reserved", c_uint32),
    ]


class Command(_Message):
    TYPE_NAME = "preshape::Command::v2"
    _fields_ = [
        ("header", Header),
        ("state_seq", c_uint64),
        ("hands", HandCommand * HANDS),
        ("task_step", c_uint32),
        ("motion_stage", c_uint32),
        ("arms", ArmCommand * HANDS),
    ]


class PlannerStatus(_Message):
    TYPE_NAME = "preshape::PlannerStatus::v1"
    _fields_ = [
        ("header", Header),
        ("state_seq", c_uint64),
        ("min_distance_m", (c_double * GROUPS) * HANDS),
        ("base_error_m", c_double * HANDS),
        ("joint_error_rad", c_double * HANDS),
        ("overruns", c_uint64),
        ("missed_states", c_uint64),
        ("compute_ns", c_uint64),
        ("task_step", c_uint32),
        ("motion_stage", c_uint32),
        ("flags", c_uint32),
        ("lost_hands", c_uint32),
    ]


class Heartbeat(_Message):
    TYPE_NAME = "preshape::Heartbeat::v1"
    _fields_ = [
        ("header", Header),
        ("role", c_uint32),
        ("state", c_uint32),
        ("pid", c_uint32),
        ("reserved", c_uint32),
        ("cycles", c_uint64),
        ("overruns", c_uint64),
        ("missed", c_uint64),
    ]


def _identity(pose):
    pose.orientation_xyzw[3] = 1.0
    return pose


def default(cls):
    """A zeroed message with the current layout version and identity quaternions (as Rust's
    `Default`)."""
    m = cls()
    if hasattr(m, "header"):
        m.header.layout_version = LAYOUT_VERSION
    if cls is HandBasePoses:
        for p in m.poses:
            _identity(p)
    elif cls is ObjectPoses:
        _identity(m.box_pose)
        m.held_by = -1
        m.camera.opening_face = -1
    elif cls is Command:
        for h in m.hands:
            _identity(h.base_target)
    return m


PAYLOADS = (JointStates, HandBasePoses, ObjectPoses, Command, PlannerStatus, Heartbeat)
STRUCTURES = (Header, Pose, Twist, HandJointState, ArmJointState, CameraReport, HandCommand, ArmCommand) + PAYLOADS

//! Service names. Every name is relative to the iceoryx2 *domain* (the global prefix of the
//! iceoryx2 config), which the configuration's `transport.domain` sets; two domains never see each
//! other's services.

/// `JointStates`, bridge -> planner, every bridge cycle.
pub const JOINT_STATES: &str = "preshape/state/joints";
/// `HandBasePoses`, bridge -> planner, every bridge cycle.
pub const HAND_BASE_POSES: &str = "preshape/state/bases";
/// `ObjectPoses`, bridge -> planner, every bridge cycle.
pub const OBJECT_POSES: &str = "preshape/state/objects";
/// Event, bridge -> planner: notified once after the three state services of a cycle are sent.
pub const STATE_READY: &str = "preshape/event/state";
/// `Command`, planner -> bridge, every planner tick.
pub const COMMAND: &str = "preshape/command";
/// Event, planner -> bridge: notified after each command.
pub const COMMAND_READY: &str = "preshape/event/command";
/// `PlannerStatus`, planner -> anyone, every planner tick.
pub const PLANNER_STATUS: &str = "preshape/status";
/// `Heartbeat` of the bridge, 10 Hz.
pub const HEARTBEAT_BRIDGE: &str = "preshape/heartbeat/bridge";
/// `Heartbeat` of the planner, 10 Hz.
pub const HEARTBEAT_PLANNER: &str = "preshape/heartbeat/planner";

/// Notifiers allowed per event service: one live one, plus one slot for a crashed predecessor
/// that has not been cleaned up yet.
pub const MAX_PUBLISHERS: usize = 2;
/// Readers allowed per message service (the peer, a monitor, a test, a recorder...).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Messages a message service keeps (see `transport`): a reader may fall this many behind
/// before it misses one.
pub const RING: usize = 32;

/// Heartbeats are sent at this period.
pub const HEARTBEAT_PERIOD: core::time::Duration = core::time::Duration::from_millis(100);

/// How long a subscriber of a per-cycle service waits in silence before it looks for a restarted
/// publisher: five cycles, and at least 20 ms.
pub fn stale_after(period_ns: u64) -> core::time::Duration {
    core::time::Duration::from_nanos((5 * period_ns).max(20_000_000))
}

/// The same for heartbeats: three heartbeat periods.
pub const HEARTBEAT_STALE_AFTER: core::time::Duration = core::time::Duration::from_millis(300);

"""Service names and the iceoryx2 settings every participant uses (as `preshape_interfaces::services`)."""

JOINT_STATES = "preshape/state/joints"
HAND_BASE_POSES = "preshape/state/bases"
OBJECT_POSES = "preshape/state/objects"
STATE_READY = "preshape/event/state"
COMMAND = "preshape/command"
COMMAND_READY = "preshape/event/command"
PLANNER_STATUS = "preshape/status"
HEARTBEAT_BRIDGE = "preshape/heartbeat/bridge"
HEARTBEAT_PLANNER = "preshape/heartbeat/planner"

# Writers of a message service, and notifiers of an event service, a restart may need: one live
# one plus one left by a crashed predecessor.
MAX_PUBLISHERS = 2
# Readers per message service (the peer, monitors, tests, recorders); listeners per event service.
MAX_SUBSCRIBERS = 8
# Messages a message service keeps: keys 0..RING hold the ring, key RING the head.
RING = 32
# Generations <service>/g<N> a restarted writer can move to.
GENERATIONS = 8

# Event services: notifiers, listeners and nodes they allow.
EVENT_MAX_NOTIFIERS = MAX_PUBLISHERS + 2
EVENT_MAX_LISTENERS = MAX_SUBSCRIBERS
EVENT_MAX_NODES = MAX_PUBLISHERS + MAX_SUBSCRIBERS + 2
# Blackboard (message) services: readers and nodes they allow.
BLACKBOARD_MAX_READERS = MAX_SUBSCRIBERS
BLACKBOARD_MAX_NODES = MAX_SUBSCRIBERS + 2

HEARTBEAT_PERIOD_NS = 100_000_000
HEARTBEAT_STALE_AFTER_NS = 300_000_000


def stale_after_ns(period_ns):
    """How long a reader of a per-cycle service waits in silence before it looks for a restarted
    writer: five cycles, and at least 20 ms."""
    return max(5 * period_ns, 20_000_000)

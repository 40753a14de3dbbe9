"""The preshape wire contract for Python.

A bridge, a monitor or a test in Python joins a preshape domain with the same services, payloads
and ring as the Rust daemons (`preshape-interfaces`):

    from preshape_wire import Endpoint, msg, services
    ep = Endpoint("preshape", "my-monitor")
    status = ep.reader(services.PLANNER_STATUS, msg.PlannerStatus, services.stale_after_ns(1_000_000))
    s = status.take_newest()   # a msg.PlannerStatus, or None

See docs/wire.md of the repository for every field, and
examples/python-bridge/bridge.py for a whole bridge.
"""

from . import msg, services
from .transport import Endpoint, Heartbeats, Listener, Notifier, RingReader, RingWriter, TransportError, domain_config

__all__ = [
    "Endpoint",
    "Heartbeats",
    "Listener",
    "Notifier",
    "RingReader",
    "RingWriter",
    "TransportError",
    "domain_config",
    "msg",
    "services",
]

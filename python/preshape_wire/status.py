"""A status monitor: ``python -m preshape_wire.status --domain NAME [--count N] [--timeout-s S]``
prints one JSON line per planner status it reads (a reader like any other: it takes one of the
service's reader slots and writes nothing). Exits 0 after ``--count`` statuses, 1 on a timeout."""

import argparse
import json
import sys
import time

from . import msg, services
from .transport import Endpoint


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--domain", default="preshape")
    p.add_argument("--count", type=int, default=10)
    p.add_argument("--timeout-s", type=float, default=10.0)
    a = p.parse_args(argv)
    ep = Endpoint(a.domain, "py-status-monitor")
    status = ep.reader(services.PLANNER_STATUS, msg.PlannerStatus, services.stale_after_ns(1_000_000))
    printed, deadline = 0, time.monotonic() + a.timeout_s
    while printed < a.count:
        if time.monotonic() > deadline:
            print(f"no more statuses after {a.timeout_s} s ({printed} read)", file=sys.stderr)
            return 1
        s = status.take_newest()
        if s is None:
            time.sleep(0.005)
            continue
        line = {
            "seq": s.header.seq,
            "stamp_ns": s.header.stamp_ns,
            "state_seq": s.state_seq,
            "flags": s.flags,
            "task_step": s.task_step,
            "motion_stage": s.motion_stage,
            "base_error_m": list(s.base_error_m),
            "compute_ns": s.compute_ns,
            "generation": status.generation,
            "missed": status.missed,
        }
        print(json.dumps(line), flush=True)
        printed += 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

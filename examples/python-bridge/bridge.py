#!/usr/bin/env python3
"""A preshape bridge in Python: the mirror backend (commanded joints become measured ones after a
first-order lag within the speed limits; coupled joints follow their masters; the bases follow
their targets; no physics, no box), written only from the wire contract with `preshape_wire`.

    python examples/python-bridge/bridge.py [--config FILE] [--domain NAME] [--rate-hz HZ] [--cycles N]

It does what docs/wire.md "Behaviour a bridge must have" asks: it owns the clock (absolute
deadlines), publishes the three state messages of a cycle with one `seq` (objects last) and then
notifies `event/state`, applies the newest command and holds when it is older than
`bridge.command_timeout_ms` (counted from its arrival), or has an unknown mode or a value that is
not finite; keeps targets within the joint limits and moves at most at the speed limits; sends a
heartbeat every 100 ms; stops cleanly on SIGTERM/SIGINT with a summary line.
"""

import argparse
import math
import os
import signal
import sys
import time
import tomllib
import xml.etree.ElementTree as ET

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "python"))

from preshape_wire import Endpoint, Heartbeats, msg, services  # noqa: E402

DEFAULT_CONFIG = os.path.join(HERE, "..", "..", "config", "preshape.toml")


# ---- the hand model: limits and coupling from the URDF, narrowed by the configuration ----


class Hand:
    def __init__(self, urdf_path, prefix, config):
        joints = {j.get("name"): j for j in ET.parse(urdf_path).getroot().iter("joint")}
        cap = config["limits"]["joint_speed_rad_s"]
        narrow = {j["name"]: (j["lower_rad"], j["upper_rad"]) for j in config["limits"].get("joint", [])}
        self.lower, self.upper, self.speed, self.mimic = [], [], [], []
        for name in msg.JOINT_NAMES:
            j = joints.get(prefix + name)
            if j is None:
                raise SystemExit(f"{urdf_path}: no joint {prefix + name}")
            lim = j.find("limit")
            lo, hi = float(lim.get("lower")), float(lim.get("upper"))
            lo, hi = narrow.get(name, (lo, hi))
            self.lower.append(lo)
            self.upper.append(hi)
            self.speed.append(min(float(lim.get("velocity", cap)), cap))
            m = j.find("mimic")
            if m is None:
                self.mimic.append(None)
            else:
                master = msg.JOINT_NAMES.index(m.get("joint")[len(prefix) :])
                self.mimic.append((master, float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0))))

    def couple(self, q):
        for i, m in enumerate(self.mimic):
            if m is not None:
                q[i] = m[1] * q[m[0]] + m[2]

    def open(self):
        q = [min(max(lo, 0.0), hi) for lo, hi in zip(self.lower, self.upper)]
        self.couple(q)
        return q


# ---- quaternions [x, y, z, w] ----


def quat_from_rpy(r, p, y):
    """URDF roll-pitch-yaw (fixed axes x, y, z): q = qz(y) * qy(p) * qx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2), math.sin(y / 2)
    return [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy]


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]


def qconj(a):
    return [-a[0], -a[1], -a[2], a[3]]


def rotvec(q):
    """The rotation vector (axis times angle) of a unit quaternion, the short way round."""
    if q[3] < 0:
        q = [-c for c in q]
    s = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2)
    if s < 1e-12:
        return [0.0, 0.0, 0.0]
    angle = 2 * math.atan2(s, q[3])
    return [c / s * angle for c in q[:3]]


def quat_from_rotvec(v):
    angle = math.sqrt(sum(c * c for c in v))
    if angle < 1e-12:
        return [0.0, 0.0, 0.0, 1.0]
    s = math.sin(angle / 2) / angle
    return [v[0] * s, v[1] * s, v[2] * s, math.cos(angle / 2)]


def capped(v, limit):
    n = math.sqrt(sum(c * c for c in v))
    return [c * limit / n for c in v] if n > limit else v


# ---- the bridge ----


def finite(values):
    return all(math.isfinite(v) for v in values)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=DEFAULT_CONFIG)
    ap.add_argument("--domain")
    ap.add_argument("--rate-hz", type=float)
    ap.add_argument("--cycles", type=int)
    a = ap.parse_args()
    with open(a.config, "rb") as f:
        config = tomllib.load(f)
    domain = a.domain or config["transport"]["domain"]
    rate = a.rate_hz or config["loop"]["rate_hz"]
    period_ns = round(1e9 / rate)
    dt = period_ns * 1e-9
    mirror = config.get("bridge", {}).get("mirror", {})
    joint_tau = mirror.get("joint_time_constant_s", 0.02)
    base_tau = mirror.get("base_time_constant_s", 0.03)
    timeout_ns = int(config["bridge"]["command_timeout_ms"] * 1e6)
    base_speed = config["limits"]["base_speed_m_s"]
    base_turn = config["limits"]["base_angular_speed_rad_s"]
    cfg_dir = os.path.dirname(os.path.abspath(a.config))
    sides = [config["hands"]["right"], config["hands"]["left"]]
    hands = [Hand(os.path.join(cfg_dir, s["urdf"]), s["prefix"], config) for s in sides]

    # The state: joints open, bases at their configured start poses.
    q = [h.open() for h in hands]
    base_p = [list(s["base_pose"]["position_m"]) for s in sides]
    base_q = [quat_from_rpy(*s["base_pose"].get("rpy_rad", [0.0, 0.0, 0.0])) for s in sides]

    ep = Endpoint(domain, "python-bridge")
    # Writers first (the planner's readers find them), then the command reader.
    joints_w = ep.writer(services.JOINT_STATES, msg.JointStates)
    bases_w = ep.writer(services.HAND_BASE_POSES, msg.HandBasePoses)
    objects_w = ep.writer(services.OBJECT_POSES, msg.ObjectPoses)
    state_ready = ep.notifier(services.STATE_READY)
    commands = ep.reader(services.COMMAND, msg.Command, services.stale_after_ns(period_ns))
    peer_timeout_ns = int(config["loop"].get("peer_timeout_ms", 500.0) * 1e6)
    beats = Heartbeats(ep, services.HEARTBEAT_BRIDGE, services.HEARTBEAT_PLANNER, msg.ROLE_BRIDGE, peer_timeout_ns)

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))

    js, bp, ob = msg.default(msg.JointStates), msg.default(msg.HandBasePoses), msg.default(msg.ObjectPoses)
    for h in range(msg.HANDS):
        js.hands[h].valid = 1
        bp.kind[h] = msg.FLOATING
    cmd, cmd_ns = None, None
    cycles = overruns = holds = 0
    planner_alive = False
    print(
        f"python bridge (mirror) running: domain={domain} rate_hz={rate} state generation={joints_w.generation}",
        file=sys.stderr,
        flush=True,
    )
    beats.send(msg.STARTING, time.monotonic_ns())
    deadline = time.monotonic_ns() + period_ns
    while not stop and (a.cycles is None or cycles < a.cycles):
        now = time.monotonic_ns()
        if now < deadline:
            time.sleep((deadline - now) * 1e-9)
            now = time.monotonic_ns()
        if now - deadline >= period_ns:
            overruns += 1
            deadline += (now - deadline) // period_ns * period_ns
        stamp = deadline
        deadline += period_ns

        c = commands.take_newest()
        if c is not None:
            cmd, cmd_ns = c, now
        fresh = cmd is not None and now - cmd_ns <= timeout_ns
        if not fresh:
            holds += 1
        for h, hand in enumerate(hands):
            hc = cmd.hands[h] if fresh else None
            ok = (
                hc is not None
                and hc.mode == msg.POSITION
                and finite(hc.joint_position_rad)
                and finite(hc.base_target.position_m)
                and finite(hc.base_target.orientation_xyzw)
                and abs(math.sqrt(sum(x * x for x in hc.base_target.orientation_xyzw)) - 1.0) < 1e-3
            )
            qh, state = q[h], js.hands[h]
            prev = list(qh)
            if ok:
                # Joints: a lag toward the target, clamped into the limits, at most at the speed limits.
                for i in range(msg.JOINTS_PER_HAND):
                    if hand.mimic[i] is not None:
                        continue
                    goal = min(max(hc.joint_position_rad[i], hand.lower[i]), hand.upper[i])
                    v = max(-hand.speed[i], min(hand.speed[i], (goal - qh[i]) / joint_tau))
                    qh[i] = min(max(qh[i] + v * dt, hand.lower[i]), hand.upper[i])
                hand.couple(qh)
                # Base: the same lag, within the base speed limits.
                target_p, target_q = list(hc.base_target.position_m), list(hc.base_target.orientation_xyzw)
                lin = capped([(t - p) / base_tau for t, p in zip(target_p, base_p[h])], base_speed)
                ang = capped([c / base_tau for c in rotvec(qmul(target_q, qconj(base_q[h])))], base_turn)
                base_p[h] = [p + v * dt for p, v in zip(base_p[h], lin)]
                base_q[h] = qmul(quat_from_rotvec([w * dt for w in ang]), base_q[h])
            else:
                lin = ang = [0.0, 0.0, 0.0]
            for i in range(msg.JOINTS_PER_HAND):
                state.position_rad[i] = qh[i]
                state.velocity_rad_s[i] = (qh[i] - prev[i]) / dt
            pose, twist = bp.poses[h], bp.twists[h]
            for k in range(3):
                pose.position_m[k] = base_p[h][k]
                twist.linear_m_s[k] = lin[k]
                twist.angular_rad_s[k] = ang[k]
            for k in range(4):
                pose.orientation_xyzw[k] = base_q[h][k]

        cycles += 1
        for m in (js, bp, ob):
            m.header.stamp_ns = stamp
        joints_w.send(js, cycles)
        bases_w.send(bp, cycles)
        objects_w.send(ob, cycles)  # objects last: the planner triggers on them
        state_ready.notify()
        beats.cycles = cycles
        alive = beats.update(now, missed=commands.missed, overruns=overruns)
        if alive != planner_alive:
            print("planner connected" if alive else "planner heartbeat lost; holding when commands stop", file=sys.stderr, flush=True)
            planner_alive = alive

    beats.send(msg.STOPPING, time.monotonic_ns(), missed=commands.missed, overruns=overruns)
    print(
        f"bridge summary: backend=python-mirror cycles={cycles} overruns={overruns} commands={commands.received} "
        f"missed_commands={commands.missed} watchdog_holds={holds}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

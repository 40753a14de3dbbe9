#!/usr/bin/env python3
"""Writes ur5.urdf (6 joints) and panda.urdf (7 joints): two arms as preshape models them, each from its
maker's published kinematic parameters, with primitive collision geometry of its own.

Sources (facts, not files):
- UR5: Universal Robots' "DH parameters for calculations of kinematics and dynamics" (standard DH:
  d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823; alpha pi/2, 0, 0, pi/2, -pi/2, 0),
  joint ranges +-2 pi (the elbow +-pi, as the joint-limited description ships it), 3.15 rad/s, 150/28 Nm.
- Franka Emika Panda: the "Robot and interface specifications" page (Craig's modified DH: d1 0.333,
  d3 0.316, a4 0.0825, a5 -0.0825, d5 0.384, a7 0.088, flange d 0.107), its joint ranges, speeds and torques.

Run `python3 gen_arm_urdf.py` in this folder after changing a number; the generated files are committed
so no build step needs Python.

Frames. The root link `<name>_base` is the arm's base (placed in the world by the configuration); every
revolute joint turns about its frame's z axis, as DH conventions put it; the last link `<name>_flange` is
the tool flange, z out of the flange, where the configuration mounts the hand.

Collision geometry: each link's segments between joint axes as cylinders (radius per link, from the arms'
published outer dimensions rounded up), and a sphere at each wrist joint; what the planner keeps clear of
the table, the obstacles, the box and the other arm. Masses are rough (per link, from the makers' totals),
inertias those of the cylinders: enough for a simulator with joint servos, not a dynamics identification.
"""
import math
import os

HALF_PI = math.pi / 2.0

# --- numbers -----------------------------------------------------------------------------------
# (alpha, a, d, radius, mass) per joint; standard DH for the UR5: joint i turns, then Tz(d) Tx(a) Rx(alpha)
UR5 = dict(
    convention="standard",
    joints=[
        (HALF_PI, 0.0, 0.089159, 0.060, 3.7),
        (0.0, -0.425, 0.0, 0.054, 8.4),
        (0.0, -0.39225, 0.0, 0.045, 2.3),
        (HALF_PI, 0.0, 0.10915, 0.040, 1.2),
        (-HALF_PI, 0.0, 0.09465, 0.040, 1.2),
        (0.0, 0.0, 0.0823, 0.040, 0.2),
    ],
    lower=[-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi],
    upper=[2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi],
    velocity=[3.15] * 6,
    effort=[150.0, 150.0, 150.0, 28.0, 28.0, 28.0],
    base_radius=0.075,
    base_height=0.09,
)

# (alpha, a, d, radius, mass) per joint; modified DH for the Panda: Tx(a) Rx(alpha) Tz(d), then joint i turns
PANDA = dict(
    convention="modified",
    joints=[
        (0.0, 0.0, 0.333, 0.065, 4.0),
        (-HALF_PI, 0.0, 0.0, 0.065, 4.0),
        (HALF_PI, 0.0, 0.316, 0.060, 3.0),
        (HALF_PI, 0.0825, 0.0, 0.060, 2.7),
        (-HALF_PI, -0.0825, 0.384, 0.055, 1.7),
        (HALF_PI, 0.0, 0.0, 0.050, 1.2),
        (HALF_PI, 0.088, 0.0, 0.045, 0.7),
    ],
    flange=(0.0, 0.0, 0.107),
    lower=[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
    upper=[2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
    velocity=[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
    effort=[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0],
    base_radius=0.08,
    base_height=0.10,
)


def f(x):
    return f"{x + 0.0:.10g}"


def xyz_rpy(xyz, rpy):
    return f'<origin xyz="{" ".join(f(v) for v in xyz)}" rpy="{" ".join(f(v) for v in rpy)}"/>'


def cylinder_along(start, end, radius):
    """A collision cylinder from `start` to `end` (link frame), or None when they coincide."""
    d = [e - s for s, e in zip(start, end)]
    length = math.sqrt(sum(v * v for v in d))
    if length < 1e-6:
        return None
    mid = [(s + e) / 2 for s, e in zip(start, end)]
    # the cylinder's z onto d: pitch then yaw
    yaw = math.atan2(d[1], d[0])
    pitch = math.acos(max(-1.0, min(1.0, d[2] / length)))
    return (f'    <collision>{xyz_rpy(mid, (0, pitch, yaw))}'
            f'<geometry><cylinder radius="{f(radius)}" length="{f(length)}"/></geometry></collision>')


def sphere_at(point, radius):
    return f'    <collision>{xyz_rpy(point, (0, 0, 0))}<geometry><sphere radius="{f(radius)}"/></geometry></collision>'


def inertial(mass, radius, length):
    length = max(length, radius)
    ixx = mass * (3 * radius * radius + length * length) / 12
    izz = mass * radius * radius / 2
    return (f'    <inertial><origin xyz="0 0 0"/><mass value="{f(mass)}"/>'
            f'<inertia ixx="{f(ixx)}" ixy="0" ixz="0" iyy="{f(ixx)}" iyz="0" izz="{f(izz)}"/></inertial>')


def offset(alpha, a, d, convention):
    """The fixed transform of one DH row as a URDF origin (xyz, rpy)."""
    if convention == "standard":  # Tz(d) Tx(a) Rx(alpha)
        return (a, 0.0, d), (alpha, 0.0, 0.0)
    # modified: Tx(a) Rx(alpha) Tz(d)
    return (a, -math.sin(alpha) * d, math.cos(alpha) * d), (alpha, 0.0, 0.0)


def link(name, collisions, mass, radius, length):
    body = "\n".join(c for c in collisions if c)
    return f'  <link name="{name}">\n{inertial(mass, radius, length)}\n{body}\n  </link>'


def arm(name, spec):
    conv = spec["convention"]
    rows = spec["joints"]
    n = len(rows)
    out = [f'<?xml version="1.0"?>', f"<!-- generated by gen_arm_urdf.py: do not edit -->", f'<robot name="{name}">']
    base_h = spec["base_height"]
    out.append(link(f"{name}_base", [cylinder_along((0, 0, 0), (0, 0, base_h), spec["base_radius"])], 4.0,
                    spec["base_radius"], base_h))
    # The origin of joint i (i = 0..n-1) in its parent link, and each link's segments to the next joint.
    origins = []
    for i in range(n):
        if conv == "standard":
            origins.append(((0, 0, 0), (0, 0, 0)) if i == 0 else offset(*rows[i - 1][:3], conv))
        else:
            origins.append(offset(*rows[i][:3], conv))
    if conv == "standard":
        flange = offset(*rows[n - 1][:3], conv)
    else:
        flange = offset(*spec["flange"], conv)
    for i in range(n):
        parent = f"{name}_base" if i == 0 else f"{name}_link{i}"
        child = f"{name}_link{i + 1}"
        nxt = origins[i + 1] if i + 1 < n else flange
        (x, y, z), _ = nxt
        radius, mass = rows[i][3], rows[i][4]
        # along the next joint's offset: first its part along z, then the rest (DH's d, then a)
        corner = (0.0, 0.0, z) if conv == "standard" else (x, 0.0, 0.0)
        segs = [cylinder_along((0, 0, 0), corner, radius), cylinder_along(corner, (x, y, z), radius),
                sphere_at((0, 0, 0), radius)]
        length = math.sqrt(x * x + y * y + z * z)
        out.append(link(child, segs, mass, radius, length))
        xyz, rpy = origins[i]
        out.append(f'  <joint name="{name}_joint{i + 1}" type="revolute">\n'
                   f'    <parent link="{parent}"/><child link="{child}"/>\n'
                   f'    {xyz_rpy(xyz, rpy)}<axis xyz="0 0 1"/>\n'
                   f'    <limit lower="{f(spec["lower"][i])}" upper="{f(spec["upper"][i])}" '
                   f'velocity="{f(spec["velocity"][i])}" effort="{f(spec["effort"][i])}"/>\n'
                   f"  </joint>")
    out.append(f'  <link name="{name}_flange"/>')
    xyz, rpy = flange
    out.append(f'  <joint name="{name}_flange_joint" type="fixed">\n'
               f'    <parent link="{name}_link{n}"/><child link="{name}_flange"/>\n'
               f"    {xyz_rpy(xyz, rpy)}\n  </joint>")
    out.append("</robot>\n")
    return "\n".join(out)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    for name, spec in (("ur5", UR5), ("panda", PANDA)):
        with open(os.path.join(here, f"{name}.urdf"), "w") as fh:
            fh.write(arm(name, spec))


if __name__ == "__main__":
    main()

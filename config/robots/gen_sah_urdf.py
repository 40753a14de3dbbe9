#!/usr/bin/env python3
"""Writes sah_right.urdf and sah_left.urdf: the SCHUNK Anthropomorphic Hand (SAH) as preshape models it.

Numbers come from ../../../shared/reference/sah-hand.md ([M] = third-party kinematic models, [S] = vendor,
[?] = unknown, chosen here). Run `python3 gen_sah_urdf.py` in this folder after changing a number; the
generated files are committed so no build step needs Python.

Frames. The root link `<side>_palm` is the hand base: z runs from the wrist along the fingers, x is the palm
normal pointing out of the palm (the side the fingers curl toward), y points from the ring finger to the index
finger for the right hand (and from index to ring for the left hand, which mirrors y).

Every finger frame has its z along the finger and its x toward the side it curls to: abduction turns about x,
flexion, PIP and DIP about y. The DIP joint is coupled 1:1 to PIP (<mimic>).

One collision box per link, as the paper's 18 bounding boxes: palm (group B1), thumb base + 4 thumb links
(B2), 3 fingers x 4 links (B3). The `<finger>_tip` links are frames (no geometry, no mass) on fixed joints:
the fingertip points used by the planner.
"""
import math
import os

DEG = math.pi / 180.0

# --- numbers -----------------------------------------------------------------------------------
PROXIMAL = 0.0678  # MCP -> PIP [M]
MIDDLE = 0.0300  # PIP -> DIP [M]
DISTAL = 0.0300  # DIP -> fingertip [?] (about 30 mm in one model, 40 in DLR-II)
LINK_WIDTH = 0.020  # finger link cross-section [?] (SAH fingers are about 20 mm wide)
DISTAL_WIDTH = 0.018  # [?]
KNUCKLE = 0.016  # the short link between the intersecting MCP axes [?]
FINGERS = {  # finger base in the palm frame [M], splay about the palm x axis [M, about +-2 deg]
    "index": ((-0.003, 0.04025, 0.15584), 2.0),
    "middle": ((-0.003, 0.0, 0.16056), 0.0),
    "ring": ((-0.003, -0.04025, 0.15584), -2.0),
}
ABD = (-15.0, 15.0)  # [M]
FLEX = (-4.0, 75.0)  # [M]
PIP = (4.0, 75.0)  # [M]
THUMB_PALM = (0.0, 90.0)  # [?] commonly quoted 0..90 deg; 0 = thumb beside the palm, 90 = opposed
THUMB_PIVOT = (-0.003, 0.0271, 0.0)  # [M] pivot of the thumb's palm segment, axis -z (right hand)
# [?] The thumb MCP base relative to the pivot and the thumb's direction: chosen so that the opposed
# thumb (90 deg) points out of the palm, tilted 17 deg toward the fingers, and curls toward them. The
# third-party models' placement (0, 85.5, -102.82) mm with rpy (-179.3, 35, 90) deg did not give an
# opposable thumb in this frame convention, so it is not used.
THUMB_MCP = (0.0, 0.030, 0.030)
THUMB_TILT = 17.0
PALM_BOX = ((-0.015, 0.0, 0.075), (0.040, 0.100, 0.150))  # centre, size [?] (about 100 mm wide)
MAX_SPEED = 2.0 * math.pi  # rad/s, about 360 deg/s [DLR-II]
MAX_TORQUE = 3.0  # N m [?] (30 N at the fingertip of DLR-II, about 0.1 m lever)
MASS_PALM = 0.70  # kg, 1.8 kg hand minus four 0.275 kg fingers [DLR-II, approximated]
MASS_LINK = 0.07  # kg per finger link [?]


def mat_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return [[1, 0, 0], [0, c, -s], [0, s, c]]


def rpy_of(r):
    pitch = math.asin(max(-1.0, min(1.0, -r[2][0])))
    roll = math.atan2(r[2][1], r[2][2])
    yaw = math.atan2(r[1][0], r[0][0])
    return (roll, pitch, yaw)


IDENTITY = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
MIRROR = [[1, 0, 0], [0, -1, 0], [0, 0, 1]]


def fmt(v):
    return " ".join(f"{x:.6g}" if abs(x) > 1e-12 else "0" for x in v)


class Writer:
    def __init__(self, side):
        self.side = side
        self.left = side == "left"
        self.out = []

    # mirroring for the left hand: positions y -> -y, rotations R -> S R S, axes a -> -S a
    def pos(self, p):
        return (p[0], -p[1], p[2]) if self.left else p

    def rot(self, r):
        return mat_mul(mat_mul(MIRROR, r), MIRROR) if self.left else r

    def axis(self, a):
        return (-a[0], a[1], -a[2]) if self.left else a

    def link(self, name, box=None, mass=0.0):
        n = f"{self.side}_{name}"
        if box is None:
            self.out.append(f'  <link name="{n}"/>')
            return
        (c, size) = box
        c = self.pos(c)
        ix = mass / 12.0 * (size[1] ** 2 + size[2] ** 2)
        iy = mass / 12.0 * (size[0] ** 2 + size[2] ** 2)
        iz = mass / 12.0 * (size[0] ** 2 + size[1] ** 2)
        self.out.append(f'  <link name="{n}">')
        self.out.append("    <inertial>")
        self.out.append(f'      <origin xyz="{fmt(c)}" rpy="0 0 0"/>')
        self.out.append(f'      <mass value="{mass:.6g}"/>')
        self.out.append(f'      <inertia ixx="{ix:.6g}" ixy="0" ixz="0" iyy="{iy:.6g}" iyz="0" izz="{iz:.6g}"/>')
        self.out.append("    </inertial>")
        for tag in ("visual", "collision"):
            self.out.append(f"    <{tag}>")
            self.out.append(f'      <origin xyz="{fmt(c)}" rpy="0 0 0"/>')
            self.out.append(f'      <geometry><box size="{fmt(size)}"/></geometry>')
            self.out.append(f"    </{tag}>")
        self.out.append("  </link>")

    def joint(self, name, parent, child, xyz, r, axis=None, limits=None, mimic=None, note=None):
        kind = "fixed" if axis is None else "revolute"
        if note:
            self.out.append(f"  <!-- {note} -->")
        self.out.append(f'  <joint name="{self.side}_{name}" type="{kind}">')
        self.out.append(f'    <parent link="{self.side}_{parent}"/>')
        self.out.append(f'    <child link="{self.side}_{child}"/>')
        self.out.append(f'    <origin xyz="{fmt(self.pos(xyz))}" rpy="{fmt(rpy_of(self.rot(r)))}"/>')
        if axis is not None:
            self.out.append(f'    <axis xyz="{fmt(self.axis(axis))}"/>')
            lo, hi = limits
            self.out.append(
                f'    <limit lower="{lo * DEG:.6f}" upper="{hi * DEG:.6f}" effort="{MAX_TORQUE}" velocity="{MAX_SPEED:.6f}"/>'
            )
        if mimic:
            self.out.append(f'    <mimic joint="{self.side}_{mimic}" multiplier="1" offset="0"/>')
        self.out.append("  </joint>")

    def finger(self, f, parent, base_xyz, base_rot, abd_limits, note=None):
        self.joint(f"{f}_abd_joint", parent, f"{f}_knuckle", base_xyz, base_rot, (1, 0, 0), abd_limits, note=note)
        self.link(f"{f}_knuckle", ((0, 0, 0), (KNUCKLE, KNUCKLE, KNUCKLE)), MASS_LINK / 2)
        self.joint(f"{f}_flex_joint", f"{f}_knuckle", f"{f}_proximal", (0, 0, 0), IDENTITY, (0, 1, 0), FLEX)
        self.link(f"{f}_proximal", ((0, 0, PROXIMAL / 2), (LINK_WIDTH, LINK_WIDTH, PROXIMAL)), MASS_LINK)
        self.joint(f"{f}_pip_joint", f"{f}_proximal", f"{f}_middle", (0, 0, PROXIMAL), IDENTITY, (0, 1, 0), PIP)
        self.link(f"{f}_middle", ((0, 0, MIDDLE / 2), (LINK_WIDTH, LINK_WIDTH, MIDDLE)), MASS_LINK)
        self.joint(
            f"{f}_dip_joint", f"{f}_middle", f"{f}_distal", (0, 0, MIDDLE), IDENTITY, (0, 1, 0), PIP,
            mimic=f"{f}_pip_joint", note="distal joint coupled 1:1 to the middle joint [S]",
        )
        self.link(f"{f}_distal", ((0, 0, DISTAL / 2), (DISTAL_WIDTH, DISTAL_WIDTH, DISTAL)), MASS_LINK)
        self.joint(f"{f}_tip_joint", f"{f}_distal", f"{f}_tip", (0, 0, DISTAL), IDENTITY, note="fingertip frame")
        self.link(f"{f}_tip")

    def write(self):
        s = self.side
        self.out.append('<?xml version="1.0"?>')
        self.out.append(f"<!-- Generated by gen_sah_urdf.py: SCHUNK Anthropomorphic Hand, {s} hand. Do not edit by hand. -->")
        self.out.append("<!-- Sources and the values chosen where the hand's numbers are unknown: see gen_sah_urdf.py. -->")
        self.out.append(f'<robot name="sah_{s}">')
        self.link("palm", PALM_BOX, MASS_PALM)
        # thumb: the palm segment rotates about -z (right hand), then a finger like the others
        self.joint(
            "thumb_palm_joint", "palm", "thumb_base", THUMB_PIVOT, IDENTITY, (0, 0, -1), THUMB_PALM,
            note="thumb base rotation in the palm; range [?] chosen 0..90 deg",
        )
        seg = (0.0, THUMB_MCP[1] / 2, THUMB_MCP[2] / 2)
        self.link("thumb_base", (seg, (LINK_WIDTH, abs(THUMB_MCP[1]) + LINK_WIDTH, abs(THUMB_MCP[2]) + LINK_WIDTH)), MASS_LINK)
        c, sn = math.cos(THUMB_TILT * DEG), math.sin(THUMB_TILT * DEG)
        # columns: x = curl direction, y = flexion axis, z = along the thumb
        thumb_rot = [[0, 1, 0], [-sn, 0, c], [c, 0, sn]]
        self.finger("thumb", "thumb_base", THUMB_MCP, thumb_rot, ABD)
        for f, (xyz, splay) in FINGERS.items():
            self.finger(f, "palm", xyz, rot_x(-splay * DEG), ABD)
        self.out.append("</robot>")
        return "\n".join(self.out) + "\n"


if __name__ == "__main__":
    here = os.path.dirname(os.path.abspath(__file__))
    for side in ("right", "left"):
        with open(os.path.join(here, f"sah_{side}.urdf"), "w") as f:
            f.write(Writer(side).write())

"""MJCF of a 6-DOF Kinova Gen3 with a two-finger parallel gripper, written from the public kinematic
numbers (reference-facts §3: Kinova's `kortex_description` 6-DOF URDF). No mesh, no download:
capsules for the links, boxes for the gripper.

Frames. Every joint turns about its local z axis. Each link frame is placed on its parent by the
URDF offset `xyz` and fixed `rpy`; the flange frame's +z points out of the wrist, along the tool.
The tool-centre-point (TCP) site `tcp` sits between the finger pads, `GRIPPER.tcp_offset` along
the flange +z; its frame follows `ilsa.geometry`: x along the fingers (approach), y across them (the
direction the fingers close along), z = x cross y (up when the tool is level and points forward).

Collision classes (contype / conaffinity bits, so that only pairs that matter are tested):
bit 0 static scene (table, shelf, housing, bowl), bit 1 arm and gripper, bit 2 free objects (cup,
bottle), bit 3 the drawer. Arm links never collide with each other (the real arm has no
self-collision check either; the IK keeps it in sensible postures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PI = np.pi

ARM_CONTYPE = 2
"""Collision bit of the arm and gripper geoms (see the module docstring)."""

GEN3_JOINT_SPEED_LIMIT = 0.8727
"""Joint velocity limit [rad/s] of every Gen3 joint (reference-facts §3)."""

GEN3_EFFORT = (39.0, 39.0, 39.0, 9.0, 9.0, 9.0)
"""Joint torque limits [N m] J1..J6 (reference-facts §3)."""


@dataclass(frozen=True)
class LinkSpec:
    """One Gen3 link: its joint's placement on the parent frame and the joint range."""

    name: str
    xyz: tuple[float, float, float]  # [m] parent -> this joint
    rpy: tuple[float, float, float]  # [rad] fixed rotation parent -> this joint frame
    limit: float | None  # [rad] symmetric range, None = continuous
    radius: float  # [m] capsule radius of the link body
    mass: float  # [kg]


GEN3_LINKS: tuple[LinkSpec, ...] = (
    # xyz, rpy and ranges: reference-facts §3. Radii and masses: rounded from Kinova's Gen3 user
    # guide drawings (link diameters 80-100 mm; arm 8.2 kg in total with the base).
    LinkSpec("shoulder", (0.0, 0.0, 0.15643), (PI, 0.0, 0.0), None, 0.050, 1.38),
    LinkSpec("bicep", (0.0, 0.005375, -0.12838), (PI / 2, 0.0, 0.0), 2.41, 0.045, 1.16),
    LinkSpec("forearm", (0.0, -0.41, 0.0), (PI, 0.0, 0.0), 2.66, 0.040, 0.93),
    LinkSpec("wrist1", (0.0, 0.20843, -0.006375), (PI / 2, 0.0, 0.0), None, 0.036, 0.68),
    LinkSpec("wrist2", (0.0, -0.00017505, -0.10593), (-PI / 2, 0.0, 0.0), 2.23, 0.036, 0.68),
    LinkSpec("bracelet", (0.0, 0.10593, -0.00017505), (PI / 2, 0.0, 0.0), None, 0.036, 0.50),
)
FLANGE_OFFSET = (0.0, 0.0, -0.061525)
"""[m] bracelet frame -> flange (tool interface) (reference-facts §3)."""
BASE_HEIGHT = 0.15643
"""[m] height of the base's mounting face to J1 (reference-facts §3)."""

ARM_JOINTS = tuple(f"j{i + 1}" for i in range(6))
"""Names of the six arm joints (J1 at the base)."""


@dataclass(frozen=True)
class GripperSpec:
    """Two-finger parallel gripper, sized like a Robotiq 2F-85 (85 mm stroke), in the flange frame.

    All lengths in [m] along the flange +z (the approach axis) unless said otherwise.
    """

    coupling_len: float = 0.03  # cylinder flange -> palm
    coupling_radius: float = 0.036
    palm_len: float = 0.045  # palm box length along the approach axis
    palm_half_width: float = 0.048  # across the fingers (tool y)
    palm_half_thick: float = 0.022  # tool z
    finger_len: float = 0.065  # palm face -> fingertip
    finger_half_thick: float = 0.006  # tool y
    finger_half_height: float = 0.011  # tool z
    open_gap: float = 0.085  # gap between the finger pads when open (Robotiq 2F-85 stroke)
    tip_beyond_tcp: float = 0.01  # fingertip ahead of the TCP
    stroke_time: float = 0.6
    """[s] for a full open -> closed stroke (2F-85 at its 150 mm/s top speed: 85 mm in ~0.57 s)."""
    finger_force: float = 20.0  # [N] finger actuator force limit (2F-85 grips with 20-235 N)
    mass: float = 0.9  # [kg] (2F-85 mass)

    @property
    def palm_face(self) -> float:
        return self.coupling_len + self.palm_len

    @property
    def tip(self) -> float:
        return self.palm_face + self.finger_len

    @property
    def tcp_offset(self) -> float:
        """Flange -> TCP along the approach axis [m]."""
        return self.tip - self.tip_beyond_tcp


GRIPPER = GripperSpec()


def rpy_quat(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed rpy (R = Rz Ry Rx) -> MuJoCo quaternion (w, x, y, z)."""
    r, p, y = rpy
    cr, sr = np.cos(r / 2), np.sin(r / 2)
    cp, sp = np.cos(p / 2), np.sin(p / 2)
    cy, sy = np.cos(y / 2), np.sin(y / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def _f(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def arm_body_xml(base_pos: tuple[float, float, float], g: GripperSpec = GRIPPER) -> str:
    """The `<body>` tree of the arm (base at `base_pos` [m], world-aligned) with the gripper."""
    out = [f'<body name="base" pos="{_f(base_pos)}">',
           f'<geom class="arm" type="cylinder" size="0.05 {BASE_HEIGHT / 2:.6f}" '
           f'pos="0 0 {BASE_HEIGHT / 2:.6f}" mass="1.7"/>']
    depth = 1
    links = list(GEN3_LINKS)
    for i, link in enumerate(links):
        nxt = links[i + 1].xyz if i + 1 < len(links) else FLANGE_OFFSET
        rng = (f'range="{-link.limit} {link.limit}" limited="true"' if link.limit is not None
               else 'limited="false"')
        out.append(f'<body name="{link.name}" pos="{_f(link.xyz)}" quat="{_f(rpy_quat(link.rpy))}" gravcomp="1">')
        out.append(f'<joint name="{ARM_JOINTS[i]}" class="arm" armature="{ARM_ARMATURE[i]}" {rng} '
                   f'actuatorfrcrange="{-GEN3_EFFORT[i]} {GEN3_EFFORT[i]}" actuatorfrclimited="true"/>')
        out.append(f'<geom class="arm" name="{link.name}_geom" type="capsule" fromto="0 0 0 {_f(nxt)}" '
                   f'size="{link.radius}" mass="{link.mass}"/>')
        depth += 1
    # flange frame: +z out of the wrist (URDF end_effector_link: bracelet offset with rpy (pi, 0, 0))
    out.append(f'<body name="hand" pos="{_f(FLANGE_OFFSET)}" quat="0 1 0 0" gravcomp="1">')
    depth += 1
    out.append(f'<geom class="arm" name="coupling" type="cylinder" size="{g.coupling_radius} {g.coupling_len / 2}" '
               f'pos="0 0 {g.coupling_len / 2}" mass="{0.3 * g.mass:.4f}"/>')
    out.append(f'<geom class="arm" name="palm" type="box" size="{g.palm_half_thick} {g.palm_half_width} {g.palm_len / 2}" '
               f'pos="0 0 {g.coupling_len + g.palm_len / 2}" mass="{0.6 * g.mass:.4f}"/>')
    # tool frame: x_tool = flange z, y_tool = flange y, z_tool = -flange x
    out.append(f'<site name="tcp" pos="0 0 {g.tcp_offset}" xyaxes="0 0 1 0 1 0" size="0.006" rgba="1 0 0 1"/>')
    half_open = g.open_gap / 2
    zc = g.palm_face + g.finger_len / 2
    for side, sign in (("left", 1.0), ("right", -1.0)):
        y0 = sign * (half_open + g.finger_half_thick)
        out.append(f'<body name="finger_{side}" pos="0 {y0:.6f} {zc:.6f}" gravcomp="1">')
        out.append(f'<joint name="finger_{side}" class="finger" axis="0 {-sign:g} 0" range="0 {half_open:.6f}"/>')
        out.append(f'<geom class="arm" name="finger_{side}_geom" type="box" '
                   f'size="{g.finger_half_height} {g.finger_half_thick} {g.finger_len / 2}" mass="{0.05 * g.mass:.4f}" '
                   f'friction="1.5 0.01 0.001"/>')
        out.append("</body>")
    out.append("</body>" * depth)
    return "\n".join(out)


ARM_KP = (4000.0, 4000.0, 3000.0, 1000.0, 1000.0, 1000.0)
"""Position-servo stiffness per joint [N m/rad]: stiff enough that a held cup deflects the TCP
well under WINDUP_POS (ilsa.sim.env; with 1500/300 the arm crept ~1 mm per step under a 0.15 kg
cup), and stable at the 2 ms physics step with the armature below (omega * dt < 0.3)."""
ARM_KV = (90.0, 90.0, 70.0, 15.0, 15.0, 15.0)
"""Velocity-servo gain per joint [N m s/rad] (about critical damping with `ARM_ARMATURE` and the
link inertia); its setpoint is the ramp's joint speed (velocity feed-forward)."""
ARM_ARMATURE = (0.3, 0.3, 0.2, 0.05, 0.05, 0.05)
"""Reflected rotor inertia [kg m^2] (harmonic-drive actuators; order of magnitude for the Gen3's
large / small actuators)."""
FINGER_KP = 400.0
"""Finger position servo [N/m]."""
FINGER_KV = 6.0
"""Finger damping [N s/m]."""


def arm_actuators_xml(g: GripperSpec = GRIPPER) -> str:
    """`<actuator>` children: per arm joint a position servo `a_j*` (stiffness) and a velocity
    servo `v_j*` (damping toward the commanded joint velocity, i.e. velocity feed-forward), their sum
    clamped at the joint's torque limit (`actuatorfrcrange` on the joint); two finger servos."""
    out = []
    for i, name in enumerate(ARM_JOINTS):
        out.append(f'<position name="a_{name}" joint="{name}" kp="{ARM_KP[i]}" ctrllimited="false"/>')
    for i, name in enumerate(ARM_JOINTS):
        out.append(f'<velocity name="v_{name}" joint="{name}" kv="{ARM_KV[i]}" ctrllimited="false"/>')
    for side in ("left", "right"):
        out.append(f'<position name="a_finger_{side}" joint="finger_{side}" kp="{FINGER_KP}" kv="{FINGER_KV}" '
                   f'forcerange="{-g.finger_force} {g.finger_force}" forcelimited="true" '
                   f'ctrlrange="0 {g.open_gap / 2:.6f}" ctrllimited="true"/>')
    return "\n".join(out)


def arm_defaults_xml() -> str:
    """`<default>` classes used by the arm: joint armature/damping, collision bits."""
    return (
        '<default class="arm"><joint axis="0 0 1" damping="0.5"/>'
        f'<geom contype="{ARM_CONTYPE}" conaffinity="1" rgba="0.55 0.57 0.6 1" condim="3" friction="0.8 0.01 0.001"/></default>'
        '<default class="finger"><joint type="slide" damping="1" armature="0.01"/></default>'
    )

"""MJCF scenes of the two tasks, built from a task `Layout` (object positions come from the same
layout sampler the kinematic data use; obstacles from `TaskSpec.obstacles`).

Cereal: table, shelf board held by a back panel (`task.obstacles(layout)`), a free cup standing
under the board, a bowl fixed on the board (static: it never moves in the task; its position is
still reported).
Pill: table, a drawer housing (top plate, side walls, back wall, a lintel above the drawer; all
named `housing_*`), a drawer body on a slide joint (floor, four walls, a post handle sticking out
of the front panel), a free pill bottle standing on the housing's top plate.

Each scene names which geoms belong to which obstacle (`SceneSpec.obstacle_of_geom`) and what can
be grasped (`Graspable`), so the robot can count contacts and switch grasp welds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


from ilsa.registry import Registry
from ilsa.sim.gen3 import _f, arm_actuators_xml, arm_body_xml, arm_defaults_xml
from ilsa.tasks import cereal, pill
from ilsa.tasks.base import Layout, TaskSpec

TABLE_NAME = "table"
"""Contact label of the table top (z = 0)."""


@dataclass(frozen=True)
class Graspable:
    """Something the gripper can take: `name` is what `Observation.grasped` reports."""

    name: str
    body: str  # body the grasp weld attaches to the hand
    site: str  # grasp point (it must lie between the finger pads)
    width: float  # [m] extent across the fingers at the grasp point
    half_height: float  # [m] how far (tool z) the grasp point may sit off the pads' centre line
    origin_support: tuple[str, ...] = ()
    """Geoms it rests on at the start: touching them while held is not counted until first lift-off."""
    target_support: tuple[str, ...] = ()
    """Geoms it is meant to touch while held (its destination, the table): never counted."""


@dataclass(frozen=True)
class SceneSpec:
    """A compiled-to-be scene: the MJCF text plus the names the robot needs."""

    xml: str
    obstacle_of_geom: dict[str, str]  # geom name -> obstacle/contact label
    graspables: tuple[Graspable, ...]
    object_bodies: dict[str, str]  # observation name -> body whose position is reported
    object_sites: dict[str, str]  # observation name -> site whose position is reported
    drawer_joint: str | None = None


@dataclass(frozen=True)
class SceneOptions:
    """Physics options written into the MJCF (filled from `SimConfig`)."""

    timestep: float = 0.002
    iterations: int = 8
    ls_iterations: int = 6
    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sleep: bool = True
    """Let resting objects sleep (MuJoCo islands): their contacts are skipped until touched."""


SCENES: Registry[Callable[[TaskSpec, Layout], tuple[str, dict[str, str], tuple[Graspable, ...], dict, dict, str | None]]] = Registry("scene")

STATIC = 'contype="1" conaffinity="0"'
FREE = 'contype="4" conaffinity="3" condim="6"'
"""Free objects (cup, bottle): their contacts also resist spinning and rolling (condim 6, with the
geoms' torsional 0.01 and rolling 0.001 friction). Measured with condim 3: a cup squeezed out of a
failed grasp rocked on its rim at about 3 rad/s, untouched, for 63 s (its spin about the vertical
never slowed), moving 2-4 mm every step beside the hand; the participant took each wobble for a
push and the trial ran to the 300 s time-out. With condim 6 the same state is at rest within 2 s."""
DRAWER = 'contype="8" conaffinity="6"'


def _box(name: str, center, half, cls: str = STATIC, rgba: str = "0.75 0.6 0.45 1") -> str:
    return f'<geom name="{name}" type="box" pos="{_f(center)}" size="{_f(half)}" {cls} rgba="{rgba}"/>'


@SCENES.decorator("cereal")
def cereal_scene(task: TaskSpec, layout: Layout):
    """Shelf board + back panel (as `task.obstacles`), free cup, bowl fixed on the board."""
    parts = []
    labels: dict[str, str] = {}
    for box in task.obstacles(layout):
        parts.append(_box(box.name, box.center, box.half))
        labels[box.name] = box.name
    bowl = layout.obj("bowl")
    parts.append(f'<geom name="bowl" type="cylinder" pos="{_f(bowl)}" size="{cereal.BOWL_RADIUS} '
                 f'{cereal.BOWL_HALF_HEIGHT}" {STATIC} rgba="0.9 0.9 0.85 1"/>')
    parts.append('<site name="bowl_site" pos="{}" size="0.005"/>'.format(_f(bowl)))
    cup = layout.obj("cup")
    parts.append(f'<body name="cup" pos="{_f(cup)}"><freejoint name="cup_free"/>'
                 f'<geom name="cup_geom" type="cylinder" size="{cereal.CUP_RADIUS} {cereal.CUP_HALF_HEIGHT}" '
                 f'mass="0.15" {FREE} rgba="0.2 0.45 0.8 1" friction="1 0.01 0.001"/>'
                 f'<site name="cup_site" size="0.005"/></body>')
    grasp = (Graspable("cup", "cup", "cup_site", 2 * cereal.CUP_RADIUS, cereal.CUP_HALF_HEIGHT - 0.01,
                       origin_support=(TABLE_NAME,), target_support=(TABLE_NAME, "bowl")),)
    return "\n".join(parts), labels, grasp, {"cup": "cup"}, {"bowl": "bowl_site"}, None


WALL = 0.01
"""Wall / plate thickness of the housing and drawer [m]."""
HANDLE_HALF = (0.0225, 0.012, 0.012)
"""Post handle half extents [m] (out of the panel, across the fingers, vertical)."""


@SCENES.decorator("pill")
def pill_scene(task: TaskSpec, layout: Layout):
    """Drawer housing, drawer on a slide joint with a post handle, free pill bottle on the housing."""
    hx, hy, hz = layout.objects["housing"]
    hh = pill.HOUSING_HALF
    front = hx - hh[0]
    top = 2 * hh[2]
    dh = pill.DRAWER_HALF
    drawer_top = pill.DRAWER_FLOOR_Z + 2 * dh[2] - 0.01  # drawer box spans z 0 .. 0.09 (task.obstacles)
    parts = [
        _box("housing_top", (hx, hy, top - WALL / 2), (hh[0], hh[1], WALL / 2)),
        _box("housing_left", (hx, hy + hh[1] - WALL / 2, (top - WALL) / 2), (hh[0], WALL / 2, (top - WALL) / 2)),
        _box("housing_right", (hx, hy - hh[1] + WALL / 2, (top - WALL) / 2), (hh[0], WALL / 2, (top - WALL) / 2)),
        _box("housing_back", (hx + hh[0] - WALL / 2, hy, (top - WALL) / 2), (WALL / 2, hh[1] - WALL, (top - WALL) / 2)),
    ]
    lintel_lo = drawer_top + 0.005
    parts.append(_box("housing_lintel", (front + WALL / 2, hy, (lintel_lo + top - WALL) / 2),
                      (WALL / 2, hh[1] - WALL, (top - WALL - lintel_lo) / 2)))
    labels = {n: "housing" for n in ("housing_top", "housing_left", "housing_right", "housing_back", "housing_lintel")}
    # drawer body frame = centre of the drawer box when closed
    dc = (front + dh[0], hy, drawer_top / 2)
    dz = drawer_top / 2
    d_parts = [
        f'<body name="drawer" pos="{_f(dc)}">',
        f'<joint name="drawer_slide" type="slide" axis="-1 0 0" range="0 {pill.MAX_OPENING}" limited="true" '
        f'damping="4" frictionloss="0.5" armature="0.2"/>',
        _box("drawer_floor", (0, 0, -dz + pill.DRAWER_FLOOR_Z / 2), (dh[0], dh[1], pill.DRAWER_FLOOR_Z / 2), DRAWER, "0.6 0.45 0.3 1"),
        _box("drawer_front", (-dh[0] + WALL / 2, 0, 0), (WALL / 2, dh[1], dz), DRAWER, "0.6 0.45 0.3 1"),
        _box("drawer_back", (dh[0] - WALL / 2, 0, 0), (WALL / 2, dh[1], dz), DRAWER, "0.6 0.45 0.3 1"),
        _box("drawer_left", (0, dh[1] - WALL / 2, 0), (dh[0] - WALL, WALL / 2, dz), DRAWER, "0.6 0.45 0.3 1"),
        _box("drawer_right", (0, -dh[1] + WALL / 2, 0), (dh[0] - WALL, WALL / 2, dz), DRAWER, "0.6 0.45 0.3 1"),
        _box("handle_geom", (-dh[0] - HANDLE_HALF[0], 0, pill.HANDLE_Z - dz), HANDLE_HALF, DRAWER, "0.2 0.2 0.2 1"),
        f'<site name="handle_site" pos="{_f((-dh[0] - pill.HANDLE_OFFSET, 0, pill.HANDLE_Z - dz))}" size="0.005"/>',
        '<inertial pos="0 0 0" mass="0.6" diaginertia="0.003 0.003 0.004"/>',
        "</body>",
    ]
    parts.extend(d_parts)
    for n in ("drawer_floor", "drawer_front", "drawer_back", "drawer_left", "drawer_right"):
        labels[n] = "drawer"
    b = layout.obj("bottle")
    parts.append(f'<body name="bottle" pos="{_f(b)}"><freejoint name="bottle_free"/>'
                 f'<geom name="bottle_geom" type="cylinder" size="{pill.BOTTLE_RADIUS} {pill.BOTTLE_HALF_HEIGHT}" '
                 f'mass="0.08" {FREE} rgba="0.95 0.55 0.1 1" friction="1 0.01 0.001"/>'
                 f'<site name="bottle_site" size="0.005"/></body>')
    grasp = (
        Graspable("handle", "drawer", "handle_site", 2 * HANDLE_HALF[1], HANDLE_HALF[2] + 0.004),
        Graspable("bottle", "bottle", "bottle_site", 2 * pill.BOTTLE_RADIUS, pill.BOTTLE_HALF_HEIGHT - 0.01,
                  origin_support=("housing_top",), target_support=(TABLE_NAME, "drawer_floor")),
    )
    return ("\n".join(parts), labels, grasp, {"bottle": "bottle", "drawer": "drawer"},
            {"handle": "handle_site"}, "drawer_slide")


def build_scene(task: TaskSpec, layout: Layout, options: SceneOptions = SceneOptions()) -> SceneSpec:
    """The full MJCF (arm + table + the task's objects) for `layout`."""
    body, labels, grasp, bodies, sites, drawer_joint = SCENES.get(task.name)(task, layout)
    labels = {**labels, "table": TABLE_NAME}
    welds = "\n".join(
        f'<weld name="grasp_{g.name}" body1="hand" body2="{g.body}" active="false" '
        f'relpose="0 0 0 1 0 0 0" solref="0.01 1" solimp="0.95 0.99 0.001"/>'
        for g in grasp
    )
    xml = f"""<mujoco model="gen3_{task.name}">
<compiler angle="radian" autolimits="true"/>
<option timestep="{options.timestep}" integrator="implicitfast" solver="Newton" iterations="{options.iterations}"
        ls_iterations="{options.ls_iterations}" cone="pyramidal">
  <flag energy="disable" sleep="{'enable' if options.sleep else 'disable'}"/>
</option>
<visual><global offwidth="1280" offheight="960"/><quality shadowsize="1024"/></visual>
<default>{arm_defaults_xml()}</default>
<asset>
  <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.8 0.76" rgb2="0.76 0.74 0.7" width="256" height="256"/>
  <material name="table" texture="grid" texrepeat="8 8"/>
</asset>
<worldbody>
<light pos="0.3 -0.6 1.6" dir="0 0.3 -1" diffuse="0.8 0.8 0.8"/>
<light pos="0.3 0.8 1.4" dir="0 -0.4 -1" diffuse="0.4 0.4 0.4"/>
<geom name="table" type="plane" pos="0.3 0 0" size="0.7 0.6 0.01" {STATIC} material="table"/>
<camera name="overview" pos="1.35 -0.55 0.75" xyaxes="0.4 0.92 0 -0.35 0.15 0.92"/>
<camera name="side" pos="0.45 -1.2 0.45" xyaxes="1 0 0 0 0.2 0.98"/>
{arm_body_xml(options.base_pos)}
{body}
</worldbody>
<equality>
{welds}
</equality>
<actuator>
{arm_actuators_xml()}
</actuator>
</mujoco>"""
    return SceneSpec(xml=xml, obstacle_of_geom=labels, graspables=grasp, object_bodies=bodies,
                     object_sites=sites, drawer_joint=drawer_joint)


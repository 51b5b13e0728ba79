"""Pill bottle storage: open a drawer, pick the pill bottle behind it, place it in the drawer.

The drawer housing (and, once opened, the drawer itself) is the obstacle the pretraining data never
show: the straight lines from the pulled handle to the bottle on top of the housing, and from the
bottle down into the drawer, pass through the housing's front edge.

Progress rule (shared by every robot backend):
  reach_handle -> pull_drawer  when the handle is grasped;
  pull_drawer  -> reach_bottle when the drawer is open by >= `OPEN_THRESHOLD` and the gripper is open;
  reach_bottle -> place_bottle when the bottle is grasped;
  place_bottle -> success      when the bottle is released inside the drawer's open part.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ilsa.geometry import Box
from ilsa.tasks.base import WORKSPACE_X, WORKSPACE_Y, Layout, Phase, Progress, TaskSpec, WorldState

HOUSING_HALF = (0.10, 0.13, 0.07)
"""Drawer housing half extents [m]; it stands on the table."""
HOUSING_X_RANGE = (0.56, 0.62)
HOUSING_Y_RANGE = (-0.18, 0.18)
DRAWER_HALF = (0.09, 0.11, 0.045)
"""Drawer box half extents [m] (open top)."""
DRAWER_FLOOR_Z = 0.01
"""Height of the drawer's floor [m]."""
HANDLE_OFFSET = 0.03
"""How far the handle's grasp point stands in front of the drawer's front panel [m]."""
HANDLE_Z = 0.06
"""Handle height [m]."""
OPEN_TARGET = 0.14
"""How far the kinematic data pull the drawer open [m]."""
OPEN_THRESHOLD = 0.12
"""Opening [m] at which the drawer counts as open."""
MAX_OPENING = 0.16
"""Slide joint range [m]."""
BOTTLE_RADIUS, BOTTLE_HALF_HEIGHT = 0.025, 0.045
"""Pill bottle cylinder [m]."""
PRETRAIN_HOUSING_X = (0.45, 0.65)
"""Housing centre x in the pretraining layouts [m] (the handle then stands at 0.32-0.52 m and is pulled
to 0.18-0.38 m: the kinematic data pull toward the arm's base, as in the study scene)."""
PRETRAIN_HOUSING_Y = (-0.25, 0.25)
"""Housing centre y in the pretraining layouts [m]."""
PLACE_CLEARANCE = 0.085
"""Height of the bottle's bottom above the drawer floor when released [m]: high enough that the hand
(which reaches 0.13 m behind the tool point) clears the drawer's front panel; the bottle then drops in."""


class PillTask(TaskSpec):
    name = "pill"
    subtasks = ("open", "pick", "place")
    phase_names = ("reach_handle", "pull_drawer", "reach_bottle", "place_bottle")
    object_names = ("handle", "bottle")

    def sample_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        start = self._start(rng)
        hx = rng.uniform(*HOUSING_X_RANGE)
        hy = rng.uniform(*HOUSING_Y_RANGE)
        front = hx - HOUSING_HALF[0]
        bottle = (hx + rng.uniform(-0.02, 0.05), hy + rng.uniform(-0.07, 0.07), 2 * HOUSING_HALF[2] + BOTTLE_HALF_HEIGHT)
        handle = (front - HANDLE_OFFSET, hy, HANDLE_Z)
        return Layout(
            task=self.name,
            seed=seed,
            start_pos=start,
            objects={"handle": tuple(map(float, handle)), "bottle": tuple(map(float, bottle)),
                     "housing": (float(hx), float(hy), HOUSING_HALF[2])},
        )

    def sample_pretraining_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        """The drawer housing and the bottle anywhere in the workspace, independently (paper §III-B:
        object positions "randomly sampled within the workspace"): the bottle's bottom at any height
        from the table up to the housing's top beside the housing, or standing on the housing's
        top, where the study scene puts it; never in the housing, on its edge or in the pulled-out
        drawer's way."""
        start = self._start(rng)
        hx, hy = rng.uniform(*PRETRAIN_HOUSING_X), rng.uniform(*PRETRAIN_HOUSING_Y)
        front, back, top = hx - HOUSING_HALF[0], hx + HOUSING_HALF[0], 2 * HOUSING_HALF[2]
        while True:
            b = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y),
                          rng.uniform(BOTTLE_HALF_HEIGHT, top + BOTTLE_HALF_HEIGHT)])
            dy = abs(b[1] - hy)
            if front + BOTTLE_RADIUS <= b[0] <= back - BOTTLE_RADIUS and dy <= HOUSING_HALF[1] - BOTTLE_RADIUS:
                b[2] = top + BOTTLE_HALF_HEIGHT  # on the housing's top
                break
            inside_x = front - MAX_OPENING - BOTTLE_RADIUS <= b[0] <= back + BOTTLE_RADIUS
            if not (inside_x and dy <= HOUSING_HALF[1] + BOTTLE_RADIUS):
                break
        handle = (front - HANDLE_OFFSET, hy, HANDLE_Z)
        return Layout(task=self.name, seed=seed, start_pos=start,
                      objects={"handle": tuple(map(float, handle)), "bottle": tuple(map(float, b)),
                               "housing": (float(hx), float(hy), HOUSING_HALF[2])},
                      params={"pretraining": 1.0})

    def front_x(self, layout: Layout) -> float:
        return layout.objects["housing"][0] - HOUSING_HALF[0]

    def place_pos(self, layout: Layout) -> np.ndarray:
        hy = layout.objects["housing"][1]
        z = DRAWER_FLOOR_Z + PLACE_CLEARANCE + BOTTLE_HALF_HEIGHT
        return np.array([self.front_x(layout) - OPEN_TARGET / 2, hy, z])

    def phases(self, layout: Layout) -> list[Phase]:
        level = np.zeros(3)
        handle = layout.obj("handle")
        return [
            Phase("reach_handle", "open", handle, level, 1.0),
            Phase("pull_drawer", "open", handle - np.array([OPEN_TARGET, 0, 0]), level, 0.0),
            Phase("reach_bottle", "pick", layout.obj("bottle"), level, 1.0),
            Phase("place_bottle", "place", self.place_pos(layout), level, 0.0),
        ]

    def obstacles(self, layout: Layout, drawer_opening: float | None = None) -> list[Box]:
        hx, hy, hz = layout.objects["housing"]
        opening = OPEN_TARGET if drawer_opening is None else drawer_opening
        front = self.front_x(layout)
        drawer_c = (front + DRAWER_HALF[0] - opening, hy, DRAWER_FLOOR_Z + DRAWER_HALF[2] - 0.01)
        return [
            Box("housing", (hx, hy, hz), HOUSING_HALF),
            Box("drawer", drawer_c, DRAWER_HALF),
        ]

    def safe_route(self, layout: Layout, phase: int, start: np.ndarray) -> list[np.ndarray]:
        safe_z = 2 * HOUSING_HALF[2] + 0.17  # high enough to carry the bottle over the housing
        if phase == 2:
            b = layout.obj("bottle")
            return [np.array([start[0], start[1], safe_z]), np.array([b[0] - 0.06, b[1], safe_z]),
                    np.array([b[0] - 0.06, b[1], b[2]])]
        if phase == 3:
            p = self.place_pos(layout)
            return [np.array([start[0], start[1], safe_z]), np.array([p[0], p[1], safe_z])]
        return []

    def update_progress(self, layout: Layout, progress: Progress, world: WorldState) -> Progress:
        if progress.success:
            return progress
        if progress.phase == 0 and world.grasped == "handle":
            return replace(progress, phase=1)
        if progress.phase == 1 and world.drawer_opening >= OPEN_THRESHOLD and world.grasped is None:
            return replace(progress, phase=2)
        if progress.phase == 2 and world.grasped == "bottle":
            return replace(progress, phase=3)
        if progress.phase == 3 and world.grasped is None:
            b = world.objects.get("bottle")
            if b is not None and self.bottle_in_drawer(layout, b, world.drawer_opening):
                return replace(progress, success=True)
        return progress

    def bottle_in_drawer(self, layout: Layout, bottle: np.ndarray, opening: float) -> bool:
        """True if the bottle centre lies within the open part of the drawer, below its rim."""
        front = self.front_x(layout)
        hy = layout.objects["housing"][1]
        x_ok = front - opening <= bottle[0] <= front
        y_ok = abs(bottle[1] - hy) <= DRAWER_HALF[1]
        z_ok = bottle[2] <= DRAWER_FLOOR_Z + 2 * DRAWER_HALF[2] + BOTTLE_HALF_HEIGHT
        return bool(x_ok and y_ok and z_ok)

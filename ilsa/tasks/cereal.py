"""Cereal pouring: grasp the cup under a shelf, bring it next to the bowl on the shelf, pour.

The shelf (a board held by a back panel) is the obstacle the pretraining data never show: the
straight line from the cup up to the bowl passes through the board.

Progress rule (shared by every robot backend):
  reach_cup  -> carry_cup  when the cup is grasped;
  carry_cup  -> pour       when the tool centre point is within `reach_tol` of the pour position
                           while holding the cup;
  pour       -> success    when the cup is rolled past `POUR_ROLL_THRESHOLD` with its centre within
                           `POUR_XY_TOL` (horizontally) of the bowl, held for `POUR_HOLD_S`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ilsa.geometry import Box
from ilsa.tasks.base import WORKSPACE_X, WORKSPACE_Y, Layout, Phase, Progress, TaskSpec, WorldState

SHELF_HALF = (0.15, 0.20, 0.01)
"""Shelf board half extents [m] (x depth, y width, z thickness)."""
SHELF_X_RANGE = (0.56, 0.62)
"""Shelf centre x [m]."""
SHELF_Y_RANGE = (-0.18, 0.18)
"""Shelf centre y [m]."""
SHELF_TOP_RANGE = (0.24, 0.28)
"""Height of the shelf's top surface [m]; the cup (0.10 m tall) stands beneath it."""
CUP_RADIUS, CUP_HALF_HEIGHT = 0.035, 0.05
"""Cup cylinder [m]."""
CUP_DEPTH_RANGE = (0.08, 0.13)
"""How far the cup centre stands behind the shelf's front edge [m]."""
CUP_Y_JITTER = 0.08
"""Cup y offset from the shelf centre, uniform in +-this [m]."""
BOWL_RADIUS, BOWL_HALF_HEIGHT = 0.06, 0.03
"""Bowl cylinder [m]."""
CLEARANCE_LINE = 0.10
"""[m] in front of the shelf's front edge: where the participant's route to and from the cup under
the board runs at the cup's height, clear of the board with the hand."""
POUR_OFFSET = np.array([0.0, -0.11, 0.12])
"""Tool-centre-point position for pouring, relative to the bowl centre [m]."""
POUR_ROLL = -2.0
"""Target roll for pouring [rad] (tips the cup's mouth toward +y, into the bowl)."""
POUR_ROLL_THRESHOLD = -1.6
"""Roll past which cereal flows [rad]."""
POUR_XY_TOL = 0.14
"""Max horizontal distance cup -> bowl while pouring [m]."""
POUR_HOLD_S = 1.0
"""Pouring must be held this long [s]."""
PRETRAIN_BOWL_Z = (BOWL_HALF_HEIGHT, SHELF_TOP_RANGE[1] + BOWL_HALF_HEIGHT)
"""Bowl centre height in the pretraining layouts [m]: from on the table up to on the highest shelf."""
PRETRAIN_GAP = 0.02
"""[m] horizontal gap kept between cup and bowl in a pretraining layout when the bowl stands lower
than the cup's top (they would overlap)."""


class CerealTask(TaskSpec):
    name = "cereal"
    subtasks = ("pick", "transport", "pour")
    phase_names = ("reach_cup", "carry_cup", "pour")
    object_names = ("cup", "bowl")

    def sample_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        start = self._start(rng)
        sx = rng.uniform(*SHELF_X_RANGE)
        sy = rng.uniform(*SHELF_Y_RANGE)
        top = rng.uniform(*SHELF_TOP_RANGE)
        front = sx - SHELF_HALF[0]
        cup = (front + rng.uniform(*CUP_DEPTH_RANGE), sy + rng.uniform(-CUP_Y_JITTER, CUP_Y_JITTER), CUP_HALF_HEIGHT)
        bowl = (sx + rng.uniform(-0.04, 0.06), sy + rng.uniform(0.0, 0.10), top + BOWL_HALF_HEIGHT)
        return Layout(
            task=self.name,
            seed=seed,
            start_pos=start,
            objects={"cup": tuple(map(float, cup)), "bowl": tuple(map(float, bowl)),
                     "shelf": (float(sx), float(sy), float(top - SHELF_HALF[2]))},
            params={"shelf_top": float(top)},
        )

    def sample_pretraining_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        """Cup on the table and bowl anywhere in the workspace, independently (paper §III-B: "the
        container and bowl positions are randomly sampled within the workspace"); no shelf. The
        carries of these layouts run in every direction, so the policy's heads have produced motion
        toward the user (-x) before its first update; in the study scene the bowl always stands
        behind and above the cup."""
        start = self._start(rng)
        cup = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y), CUP_HALF_HEIGHT])
        while True:
            bowl = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y), rng.uniform(*PRETRAIN_BOWL_Z)])
            below_rim = bowl[2] - BOWL_HALF_HEIGHT < 2 * CUP_HALF_HEIGHT
            if not below_rim or np.hypot(*(bowl - cup)[:2]) >= CUP_RADIUS + BOWL_RADIUS + PRETRAIN_GAP:
                break
        return Layout(task=self.name, seed=seed, start_pos=start,
                      objects={"cup": tuple(map(float, cup)), "bowl": tuple(map(float, bowl))},
                      params={"pretraining": 1.0})

    def pour_pos(self, layout: Layout) -> np.ndarray:
        return layout.obj("bowl") + POUR_OFFSET

    def phases(self, layout: Layout) -> list[Phase]:
        level = np.zeros(3)
        pour_pos = self.pour_pos(layout)
        return [
            Phase("reach_cup", "pick", layout.obj("cup"), level, 1.0),
            Phase("carry_cup", "transport", pour_pos, level, 1.0),
            Phase("pour", "pour", pour_pos, np.array([POUR_ROLL, 0.0, 0.0]), 1.0),
        ]

    def held_object_goal(self, layout: Layout, phase: int) -> tuple[np.ndarray, float] | None:
        """Pouring counts with the cup's centre within `POUR_XY_TOL` of the bowl's, horizontally."""
        return (layout.obj("bowl"), POUR_XY_TOL) if phase == 2 else None

    def obstacles(self, layout: Layout, drawer_opening: float | None = None) -> list[Box]:
        """The shelf's board and back panel; none on a layout without a shelf (a pretraining-style
        open table, `sample_pretraining_layout`: the cup and the bowl only)."""
        if "shelf" not in layout.objects:
            return []
        sx, sy, sz = layout.objects["shelf"]
        top = layout.params["shelf_top"]
        back_half = (0.01, SHELF_HALF[1], (top - 2 * SHELF_HALF[2]) / 2)
        return [
            Box("shelf_board", (sx, sy, sz), SHELF_HALF),
            Box("shelf_back", (sx + SHELF_HALF[0] - back_half[0], sy, back_half[2]), back_half),
        ]

    def safe_route(self, layout: Layout, phase: int, start: np.ndarray) -> list[np.ndarray]:
        if "shelf" not in layout.objects:  # an open table: the straight way is clear
            return []
        sx, sy, _ = layout.objects["shelf"]
        top = layout.params["shelf_top"]
        front = sx - SHELF_HALF[0]
        cup = layout.obj("cup")
        out_x = front - CLEARANCE_LINE
        board = self.obstacles(layout)[0].inflated(0.07)
        if phase == 0:
            # down and forward to the clearance line in front of the shelf, at the cup's height,
            # then in under the board (the shortest clear way; it was straight down first from a
            # start in front of that line, which the robot's own forward approach fought:
            # docs/bench/e2e.md, round 12)
            if board.segment_hits(start, cup):
                return [np.array([out_x, cup[1], cup[2]])]
            return []
        if phase == 1:
            pour = self.pour_pos(layout)
            return [np.array([out_x, cup[1], cup[2]]),
                    np.array([out_x, pour[1], top + 0.15])]
        return []

    def update_progress(self, layout: Layout, progress: Progress, world: WorldState) -> Progress:
        if progress.success:
            return progress
        if progress.phase == 0 and world.grasped == "cup":
            return replace(progress, phase=1)
        if progress.phase == 1 and world.grasped == "cup":
            if np.linalg.norm(world.ee_pos - self.pour_pos(layout)) <= self.reach_tol:
                return replace(progress, phase=2)
        if progress.phase == 2:
            cup = world.objects.get("cup", world.ee_pos)
            bowl, tol = self.held_object_goal(layout, 2)
            near = np.linalg.norm((cup - bowl)[:2]) <= tol
            if world.grasped == "cup" and near and world.ee_rpy[0] <= POUR_ROLL_THRESHOLD:
                hold = progress.hold_s + world.dt
                return replace(progress, hold_s=hold, success=hold >= POUR_HOLD_S - 1e-9)
            return replace(progress, hold_s=0.0)
        return progress

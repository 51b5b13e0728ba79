"""Test doubles for the trial loop: a kinematic point robot, an obstacle-unaware oracle policy and
an arbiter that follows the paper's rule. They are independent of `ilsa.sim` and the learning core
so the trial runner and the operators can be tested on their own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ilsa.records import Executed
from ilsa.robot import Command, Observation, StepEvents
from ilsa.state import POS_STEP, ROT_STEP, SLICES
from ilsa.tasks.base import Layout, Progress, TaskSpec, WorldState
from ilsa.tasks.pill import DRAWER_FLOOR_Z, BOTTLE_HALF_HEIGHT, MAX_OPENING

GRASP_RADIUS = 0.02  # [m] the gripper closes on an object whose centre is this close to the TCP
TCP_RADIUS = 0.02  # [m] the hand, as a ball around the TCP, for contacts


class KinematicRobot:
    """The TCP moves by exactly the commanded delta unless that would enter an obstacle (then it
    stays and the obstacle is reported as a contact). Objects in hand follow the TCP; the drawer
    follows the handle along -x."""

    def __init__(self, task: TaskSpec, control_dt: float = 0.05) -> None:
        self.task = task
        self.control_dt = control_dt
        self.commands: list[Command] = []

    def reset(self, layout: Layout) -> Observation:
        self.layout = layout
        self.pos = np.asarray(layout.start_pos, dtype=float)
        self.rpy = np.zeros(3)
        self.grip = 0.0
        self.t = 0.0
        self.objects = {k: np.asarray(v, dtype=float) for k, v in layout.objects.items()}
        self.grasped: str | None = None
        self.opening = 0.0
        self.progress = Progress()
        self.prev_contacts: tuple[str, ...] = ()
        self.commands = []
        return self._obs()

    def _obs(self) -> Observation:
        return Observation(time_s=self.t, ee_pos=self.pos.copy(), ee_rpy=self.rpy.copy(), gripper=self.grip,
                           objects={k: v.copy() for k, v in self.objects.items()}, phase=self.progress.phase,
                           grasped=self.grasped, drawer_opening=self.opening, joints=np.zeros(6))

    def _colliding(self, p: np.ndarray) -> tuple[str, ...]:
        r = TCP_RADIUS + (0.035 if self.grasped == "cup" else 0.0)
        boxes = [b for b in self.task.obstacles(self.layout, self.opening) if b.name != "drawer"]
        return tuple(b.name for b in boxes if b.inflated(r).contains(p))

    def step(self, command: Command) -> tuple[Observation, StepEvents]:
        self.commands.append(command)
        new = self.pos + np.asarray(command.delta_pos, dtype=float)
        if self.grasped == "handle":  # the drawer only slides along x
            new = np.array([new[0], self.pos[1], self.pos[2]])
            hx0 = self.layout.obj("handle")[0]
            new[0] = np.clip(new[0], hx0 - MAX_OPENING, hx0)
        contacts = self._colliding(new)
        if not contacts:
            self.pos = new
        self.rpy = self.rpy + np.asarray(command.delta_rpy, dtype=float)
        grasped = released = None
        want = 1.0 if command.gripper >= 0.5 else 0.0
        if want == 1.0 and self.grip == 0.0:
            names = [n for n in ("cup", "handle", "bottle") if n in self.objects]
            near = [n for n in names if np.linalg.norm(self.objects[n] - self.pos) <= GRASP_RADIUS]
            if near:
                self.grasped = grasped = near[0]
        elif want == 0.0 and self.grip == 1.0 and self.grasped is not None:
            released, self.grasped = self.grasped, None
            if released == "bottle" and self.task.bottle_in_drawer(self.layout, self.objects["bottle"], self.opening):
                self.objects["bottle"][2] = DRAWER_FLOOR_Z + BOTTLE_HALF_HEIGHT
        self.grip = want
        if self.grasped in ("cup", "bottle"):
            self.objects[self.grasped] = self.pos.copy()
        if self.grasped == "handle":
            self.objects["handle"] = self.pos.copy()
            self.opening = float(self.layout.obj("handle")[0] - self.pos[0])
        self.t = round(self.t + self.control_dt, 9)
        before = self.progress.phase
        self.progress = self.task.update_progress(self.layout, self.progress, WorldState(
            ee_pos=self.pos, ee_rpy=self.rpy, gripper=self.grip, grasped=self.grasped,
            objects=self.objects, drawer_opening=self.opening, dt=self.control_dt))
        new_contacts = tuple(c for c in contacts if c not in self.prev_contacts)
        self.prev_contacts = contacts
        done = self.task.phase_names[before] if self.progress.phase != before or self.progress.success else None
        return self._obs(), StepEvents(contacts=contacts, new_contacts=new_contacts, grasped=grasped,
                                       released=released, phase_done=done, success=self.progress.success)

    def close(self) -> None:
        pass


class OraclePolicy:
    """Obstacle-unaware straight-line policy: a_m = a_f = the kinematic step toward the phase
    target (what the pretraining data show), ignoring the user."""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def act(self, state: np.ndarray, user: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.calls += 1
        s = np.asarray(state, dtype=float)
        dp = s[SLICES["target_pos"]] - s[SLICES["ee_pos"]]
        n = np.linalg.norm(dp)
        dp = dp / POS_STEP if n <= POS_STEP else dp / n
        dr = np.clip((s[SLICES["target_rpy"]] - s[SLICES["ee_rpy"]]) / ROT_STEP, -1, 1)
        a = np.concatenate([dp, dr]).astype(np.float32)
        return a.copy(), a.copy()


@dataclass(frozen=True)
class FakeDecision:
    executed: Executed
    action: np.ndarray
    cosine: float


class PaperArbiter:
    """cos(a_u, a_f[:3]) >= threshold: execute a_f; otherwise pause for `pause_steps`, then execute
    the user's translation if the user is still pushing (paper §III-D). Zero input: idle."""

    def __init__(self, threshold: float = 0.5, pause_steps: int = 10) -> None:
        self.threshold, self.pause_steps = threshold, pause_steps
        self.resets = 0
        self.count = 0

    def reset(self) -> None:
        self.resets += 1
        self.count = 0

    def step(self, a_u: np.ndarray, a_f: np.ndarray) -> FakeDecision:
        u, f = np.asarray(a_u, float), np.asarray(a_f, float)
        nu, nf = np.linalg.norm(u), np.linalg.norm(f[:3])
        if nu == 0:
            self.count = 0
            return FakeDecision(Executed.IDLE, np.zeros(6), float("nan"))
        cos = float(u @ f[:3] / (nu * nf)) if nf > 0 else 0.0
        if cos >= self.threshold:
            self.count = 0
            return FakeDecision(Executed.ROBOT, f.copy(), cos)
        if self.count < self.pause_steps:
            self.count += 1
            return FakeDecision(Executed.PAUSED, np.zeros(6), cos)
        return FakeDecision(Executed.USER, np.concatenate([u, np.zeros(3)]), cos)


def replace_layout(layout: Layout, **kw) -> Layout:
    return replace(layout, **kw)

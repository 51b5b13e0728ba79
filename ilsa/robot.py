"""The robot interface the study runner talks to. The MuJoCo simulator (`ilsa.sim`) implements it;
a real-arm backend would implement the same Protocol.

What a real-arm backend must provide (e.g. a Kinova Gen3 through Kortex):
- `reset(layout)`: move to the layout's start pose (the coordinator arranges the objects as the
  layout says and confirms), return the first observation.
- `step(command)`: execute one control period: a Cartesian delta of the tool centre point
  (translation [m], extrinsic X-Y-Z angle deltas [rad]) and an absolute gripper command, blocking
  until the period has elapsed; return the observation and the step's events.
- Observation: the tool pose from forward kinematics, the gripper state, object poses (motion
  capture or fiducials; for objects in hand, the hand pose), the drawer opening (encoder or marker).
- Events: contacts with named obstacles (force/torque threshold or skin), grasp/release (gripper
  closed on an object), and the task progress rule of `ilsa.tasks` applied to the observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ilsa.tasks.base import Layout, TaskSpec


@dataclass(frozen=True)
class Command:
    """One control period's command."""

    delta_pos: np.ndarray  # (3,) [m] tool-centre-point translation this period
    delta_rpy: np.ndarray  # (3,) [rad] change of the tool's X-Y-Z angles this period
    gripper: float  # desired gripper state: 0 open, 1 closed


@dataclass(frozen=True)
class Observation:
    """What the robot reports after a reset or a step."""

    time_s: float  # simulated (or wall) time since reset [s]
    ee_pos: np.ndarray  # (3,) [m]
    ee_rpy: np.ndarray  # (3,) [rad]
    gripper: float  # 0 open .. 1 closed
    objects: dict[str, np.ndarray]  # current object positions (3,) [m]
    phase: int  # current phase index (see the task spec)
    grasped: str | None = None  # object in hand, if any
    drawer_opening: float = 0.0  # [m], pill task only
    joints: np.ndarray | None = None  # (6,) [rad], for logging


@dataclass(frozen=True)
class StepEvents:
    """What happened during one step."""

    contacts: tuple[str, ...] = ()  # obstacles touched by the arm, hand or held object this step
    new_contacts: tuple[str, ...] = ()  # of those, the ones not touched on the previous step
    grasped: str | None = None  # object grasped this step
    released: str | None = None  # object released this step
    phase_done: str | None = None  # name of the phase completed this step
    success: bool = False  # the task succeeded this step
    extras: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Robot(Protocol):
    """A robot backend for one task."""

    task: TaskSpec
    control_dt: float  # control period [s]

    def reset(self, layout: Layout) -> Observation: ...

    def step(self, command: Command) -> tuple[Observation, StepEvents]: ...

    def close(self) -> None: ...

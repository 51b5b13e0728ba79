"""Records a trial produces: the per-step record and the trial summary.

These are the contract between the trial loop (`ilsa.trial`), the loggers (`study.logs`) and the
analysis (`analysis`), which reads them back from the MCAP logs.
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field

import numpy as np


class Executed(str, enum.Enum):
    """What the robot executed in a control step."""

    ROBOT = "robot"  # the policy's final action a_f (shared autonomy, agreement)
    PAUSED = "paused"  # disagreement: the robot pauses to alert the user
    USER = "user"  # the user's action: an override in shared autonomy, or teleoperation
    IDLE = "idle"  # zero user input: nothing moves


@dataclass
class StepRecord:
    """One control step. Vectors are plain lists so the record serialises as is."""

    t: float  # simulated time since the trial start [s]
    state: list[float]  # raw state (ilsa.state layout)
    user_action: list[float]  # a_u (3,) in [-1, 1]
    a_m: list[float]  # intermediate action (6,), zeros under teleoperation
    a_f: list[float]  # final action (6,), zeros under teleoperation
    cosine: float  # cos(a_u, a_f) over xyz; nan when undefined (teleop, zero input)
    executed: Executed
    executed_action: list[float]  # the normalised 6-D action actually sent
    gripper: float  # commanded gripper 0/1
    rotation_mode: bool  # the user was commanding rotation directly
    phase: int
    ee_pos: list[float]
    ee_rpy: list[float]
    contacts: list[str] = field(default_factory=list)
    joints: list[float] = field(default_factory=list)
    objects: dict[str, list[float]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["executed"] = self.executed.value
        return d


@dataclass
class TrialSummary:
    """A trial's outcome."""

    completion_time_s: float  # simulated time to success, or the time-out [s]
    success: bool
    overrides: int  # number of user-override episodes
    pauses: int  # number of pause episodes
    contacts: int  # number of new obstacle contacts (contact onsets)
    steps: int
    override_steps: int = 0
    pause_steps: int = 0
    robot_steps: int = 0
    contact_steps: int = 0
    timed_out: bool = False
    aborted: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def count_episodes(flags: np.ndarray) -> int:
    """Number of runs of True in a boolean sequence (e.g. override episodes)."""
    f = np.asarray(flags, dtype=bool)
    if f.size == 0:
        return 0
    return int(f[0]) + int(np.count_nonzero(f[1:] & ~f[:-1]))

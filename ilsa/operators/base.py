"""The operator interface: whatever produces the participant's input each control step.

An operator is a person at a gamepad or keyboard, or the simulated participant. The trial loop
(`ilsa.trial.run_trial`) calls `reset` once per trial and `act` once per control step; `act` returns
a `UserInput` in the device-independent form below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from ilsa.exceptions import ConfigError

if TYPE_CHECKING:
    from ilsa.records import StepRecord
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import Layout, TaskSpec

DEAD_ZONE = 0.25
"""Joystick dead zone: an axis with |value| below this reads as 0 (the authors' released code)."""


def apply_dead_zone(axes: np.ndarray, dead_zone: float = DEAD_ZONE) -> np.ndarray:
    """Per-axis dead zone: entries with |value| < `dead_zone` become 0, the rest pass unchanged.

    `axes`: (n,) stick values in [-1, 1]; returns a new (n,) float array (the input is not modified).
    """
    a = np.array(axes, dtype=float, copy=True)
    a[np.abs(a) < dead_zone] = 0.0
    return a


@dataclass(frozen=True)
class UserInput:
    """One control step of operator input (device independent).

    `translation` and `rotation` are stick values in [-1, 1] (x, y, z and roll, pitch, yaw);
    `rotation_mode` is the operator's current mode (True: the sticks command rotation, which is
    executed directly and bypasses the policy); `gripper_toggle` and `quit` are one-step events.
    """

    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) in [-1, 1]
    rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) in [-1, 1]
    rotation_mode: bool = False
    gripper_toggle: bool = False
    quit: bool = False

    def __post_init__(self) -> None:
        for name in ("translation", "rotation"):
            v = np.array(getattr(self, name), dtype=float, copy=True).reshape(-1)
            if v.shape != (3,):
                raise ConfigError(f"UserInput.{name} must have 3 entries, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ConfigError(f"UserInput.{name} must be finite, got {v.tolist()}")
            object.__setattr__(self, name, np.clip(v, -1.0, 1.0))

    @property
    def active(self) -> np.ndarray:
        """The stick values that command motion in the current mode (3,)."""
        return self.rotation if self.rotation_mode else self.translation


@runtime_checkable
class Operator(Protocol):
    """Produces `UserInput` each control step. `kind` is recorded with every trial."""

    kind: str  # "simulated", "keyboard" or "gamepad"

    def reset(self, task: TaskSpec, layout: Layout, condition: str, control_dt: float,
              rng: np.random.Generator | None = None) -> None:
        """Start a trial of `task` on `layout` under `condition`; `control_dt` is the period [s];
        `rng`: the trial's randomness (operators without randomness ignore it)."""
        ...

    def act(self, obs: Observation, events: StepEvents, last: StepRecord | None) -> UserInput:
        """Input for the next control step, given the latest observation, the events of the last
        step and the record of the last step (None before the first step)."""
        ...

    def close(self) -> None:
        """Release devices and restore the terminal."""
        ...

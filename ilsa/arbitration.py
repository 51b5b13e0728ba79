"""Arbitration between the user and the policy (paper §III-D), as a per-step state machine.

Each control step, with user action a_u (3,) and the policy's final action a_f (6,):

1. ||a_u|| < `zero_eps`                      -> IDLE: nothing moves; any pause/override ends.
2. cos(a_u, a_f[:3]) >= `threshold` (0.5)    -> ROBOT: execute a_f; any pause/override ends.
3. otherwise (disagreement):
   - first disagreeing step                  -> PAUSED (the robot stands still to alert the user);
   - while paused, if the user keeps pushing the same way (cos(a_u,t, a_u,t-1) >= `persist_cos`)
     the pause runs on; after `pause_steps` paused steps the next step is a USER override;
     a change of direction restarts the pause;
   - while overriding                        -> USER: execute the user's translation
     (a_u, clipped to [-1, 1], i.e. |a_u,i| * POS_STEP per step: full-scale joystick = full speed)
     with zero rotation (an override moves the hand, it keeps the orientation; the policy's rotation
     is not trusted while the user disagrees with it). The override lasts until cos >= threshold
     again (the robot resumes, rule 2) or the input drops to zero (rule 1).

When the policy proposes no translation (||a_f[:3]|| < `zero_eps`, e.g. pure pouring rotation) it
has no direction to disagree with: the cosine is defined as 1 and a_f is executed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ilsa.exceptions import ConfigError
from ilsa.records import Executed

COSINE_THRESHOLD = 0.5
"""Agreement threshold on cos(a_u, a_f) over xyz (paper §III-D, released code)."""
PAUSE_S = 0.5
"""How long the robot pauses on a disagreement before a persisting user takes over [s] (project
choice: the paper says "briefly"; the released code has no fixed rate)."""
PERSIST_COS = 0.8
"""Successive user inputs count as "the same input" at or above this cosine (project choice)."""
ZERO_EPS = 1e-3
"""Norms below this count as zero input (the joystick dead zone is applied before, by the operator)."""


@dataclass(frozen=True)
class ArbitrationConfig:
    """Parameters of the arbitration state machine."""

    threshold: float = COSINE_THRESHOLD  # cos(a_u, a_f[:3]) at or above: the robot executes a_f (paper)
    pause_s: float = PAUSE_S  # pause before a persisting user overrides [s]
    persist_cos: float = PERSIST_COS  # successive a_u at or above this cosine are "the same input"
    zero_eps: float = ZERO_EPS  # user / policy translation norms below this count as zero

    def __post_init__(self) -> None:
        if not -1.0 <= self.threshold <= 1.0:
            raise ConfigError(f"arbitration threshold must be in [-1, 1]; got {self.threshold!r}")
        if not self.pause_s >= 0:
            raise ConfigError(f"arbitration pause_s must be >= 0 [s]; got {self.pause_s!r}")
        if not -1.0 <= self.persist_cos <= 1.0:
            raise ConfigError(f"arbitration persist_cos must be in [-1, 1]; got {self.persist_cos!r}")
        if not self.zero_eps > 0:
            raise ConfigError(f"arbitration zero_eps must be > 0; got {self.zero_eps!r}")


@dataclass(frozen=True)
class Decision:
    """What to do in one step."""

    executed: Executed
    action: np.ndarray  # (6,) normalised action to execute (zeros when PAUSED / IDLE)
    cosine: float  # cos(a_u, a_f[:3]); nan for zero user input


def cosine(a: np.ndarray, b: np.ndarray, eps: float = ZERO_EPS) -> float:
    """cos between two 3-vectors; nan if `a` is ~0, 1.0 if only `b` is ~0 (no direction to disagree)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < eps:
        return float("nan")
    if nb < eps:
        return 1.0
    return float(np.dot(a, b) / (na * nb))


class Arbiter:
    """The arbitration state machine; `control_dt` [s] converts `pause_s` to steps."""

    NORMAL, PAUSING, OVERRIDE = "normal", "pausing", "override"

    def __init__(self, config: ArbitrationConfig | None = None, control_dt: float = 0.05) -> None:
        if not control_dt > 0:
            raise ConfigError(f"control_dt must be > 0 [s]; got {control_dt!r}")
        self.config = config or ArbitrationConfig()
        self.control_dt = control_dt
        self.pause_steps = max(1, math.ceil(self.config.pause_s / control_dt - 1e-9))
        self.reset()

    def reset(self) -> None:
        self.mode = self.NORMAL
        self._paused = 0
        self._prev_u: np.ndarray | None = None

    def step(self, a_u: np.ndarray, a_f: np.ndarray) -> Decision:
        """a_u (3,) in [-1, 1], a_f (6,) normalised -> Decision for this step."""
        cfg = self.config
        u = np.asarray(a_u, dtype=np.float64).reshape(3)
        f = np.asarray(a_f, dtype=np.float64).reshape(6)
        zero = np.zeros(6, dtype=np.float32)
        if float(np.linalg.norm(u)) < cfg.zero_eps:
            self.reset()
            return Decision(Executed.IDLE, zero, float("nan"))
        c = cosine(u, f[:3], cfg.zero_eps)
        prev, self._prev_u = self._prev_u, u
        if c >= cfg.threshold:
            self.mode, self._paused = self.NORMAL, 0
            return Decision(Executed.ROBOT, f.astype(np.float32), c)
        if self.mode == self.OVERRIDE:
            return Decision(Executed.USER, self._user_action(u), c)
        same = prev is not None and cosine(u, prev, cfg.zero_eps) >= cfg.persist_cos
        if self.mode == self.PAUSING and same:
            if self._paused >= self.pause_steps:
                self.mode = self.OVERRIDE
                return Decision(Executed.USER, self._user_action(u), c)
            self._paused += 1
            return Decision(Executed.PAUSED, zero, c)
        self.mode, self._paused = self.PAUSING, 1  # a new disagreement (or a change of direction)
        return Decision(Executed.PAUSED, zero, c)

    @staticmethod
    def _user_action(u: np.ndarray) -> np.ndarray:
        a = np.zeros(6, dtype=np.float32)
        a[:3] = np.clip(u, -1.0, 1.0)
        return a

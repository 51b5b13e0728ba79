"""Arbitration between the user and the policy (paper §III-D), as a per-step state machine.

Each control step, with user action a_u (3,) and the policy's final action a_f (6,):

1. ||a_u|| < `zero_eps`                      -> IDLE: nothing moves; any pause/override ends.
2. no disagreement episode running and cos(a_u, a_f[:3]) >= `threshold` (0.5)
                                             -> ROBOT: execute a_f.
3. otherwise a *disagreement episode* runs:
   - its first step                          -> PAUSED (the robot stands still to alert the user);
   - while the user keeps pushing the same way the pause runs on; after `pause_steps` paused steps
     the next steps are a USER override for `obey_s`, then the robot stops for `repause_s`, and so
     on while the user persists (the released code's cycle: 0.3 s obeyed, 0.4 s stopped). In an
     override the user's translation is executed (a_u clipped to [-1, 1], i.e. USER_SPEED *
     |a_u,i| * POS_STEP per step, the released code's user speed) with zero rotation (an override
     moves the hand, it keeps the orientation; the policy's rotation is not trusted while the user
     disagrees with it);
   - "the same way" is judged against the user's input over the episode, not the previous noisy
     step: the current a_u must be within `persist_cos` of the mean a_u over the episode's last
     `pause_steps` steps; a real change of direction ends the episode: the robot resumes if the
     new input agrees with a_f (cos >= `threshold`), else the pause restarts;
   - agreement during an episode is also judged over that window: the episode ends (the robot
     resumes, ROBOT) when cos(mean a_u, mean a_f[:3]) over the window reaches `threshold`.

Why windows (measured, docs/bench/e2e.md): a_f depends on a_u, and with the simulated participant's
stick noise (SD 0.03-0.15 per axis) the per-step cosine of a disagreeing policy wanders across 0.5
(e.g. 0.43, 0.45, 0.47, 0.34, 0.51, 0.38, ...). Judged per step, every crossing ended the pause and
the next step began a new one: 100-500 pause episodes per trial and almost no overrides, so the user
could neither let the robot drive nor take over. Over the window the noise averages out; the user's
intent (the mean) decides.

When the policy proposes no motion while the user pushes, it does not move the way the user asks:
the cosine is defined as 0 (a disagreement), so the user gets a pause and then an override. "No
motion" is a translation ||a_f[:3]|| and a rotation ||a_f[3:]|| both below `still` (0.25 of full
speed, the joystick dead zone: a deflection the device itself reads as no motion command). A
proposal that rotates in place (translation below `still`, rotation not) is the robot's
orientation work (the paper: the robot generates the orientation, e.g. the pour): it has no
translation to disagree with, the cosine is 1 and a_f is executed.

Measured reasons (docs/bench/e2e.md): with a zero-translation proposal always followed (cos 1),
a zero action was executed on every step while the user pushed (nothing moved, no pause, no
override); and a pretrained policy facing a user who pushes against its kinematic path (never
seen in training: the synthetic user always agrees in sign) answers a_f ~ 0.03 *in the user's
direction*, so the per-direction cosine was ~1 and the robot crawled at ~3 mm/s for 15 s at a
time instead of handing over. Treating every translation below `still` as a disagreement instead
stopped the policy's pour (the cereal task's last phase: the participant's small re-alignment pushes paused the
rotation every time; trials took 90-175 s instead of 65 s), hence the rotation exception.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ilsa.exceptions import ConfigError
from ilsa.records import Executed
from ilsa.state import USER_SPEED

COSINE_THRESHOLD = 0.5
"""Agreement threshold on cos(a_u, a_f) over xyz (paper §III-D, released code)."""
PAUSE_S = 0.5
"""How long the robot pauses on a disagreement before a persisting user takes over [s] (project
choice: the paper says "briefly"; the released code has no fixed rate)."""
OBEY_S = 0.3
"""How long a persisting user's input is executed before the robot stops again [s] (released code:
`obey_seconds`)."""
REPAUSE_S = 0.4
"""How long the robot stops between two such stretches while the user keeps disagreeing [s]
(released code: `fight_seconds_after_obey`). 0 with `obey_s` 0: one continuous override."""
PERSIST_COS = 0.8
"""A user input counts as "the same input" as the episode's mean input at or above this cosine
(project choice)."""
ZERO_EPS = 1e-3
"""Norms below this count as zero input (the joystick dead zone is applied before, by the operator)."""
POLICY_STILL = 0.25
"""A policy translation ||a_f[:3]|| or rotation ||a_f[3:]|| below this (normalised, 1 = full speed)
counts as none: the joystick dead zone (`ilsa.operators.base.DEAD_ZONE`, released code), applied to
the robot's side."""


@dataclass(frozen=True)
class ArbitrationConfig:
    """Parameters of the arbitration state machine."""

    threshold: float = COSINE_THRESHOLD  # cos(a_u, a_f[:3]) at or above: the robot executes a_f (paper)
    pause_s: float = PAUSE_S  # pause before a persisting user overrides [s]
    persist_cos: float = PERSIST_COS  # a_u at or above this cosine to the episode's mean a_u is "the same input"
    obey_s: float = OBEY_S  # an override runs this long, then the robot stops again [s]; 0: no limit
    repause_s: float = REPAUSE_S  # ... for this long before the next override stretch [s]
    zero_eps: float = ZERO_EPS  # user translation norms below this count as zero input
    still: float = POLICY_STILL  # policy translation / rotation norms below this count as none

    def __post_init__(self) -> None:
        if not -1.0 <= self.threshold <= 1.0:
            raise ConfigError(f"arbitration threshold must be in [-1, 1]; got {self.threshold!r}")
        if not self.pause_s >= 0:
            raise ConfigError(f"arbitration pause_s must be >= 0 [s]; got {self.pause_s!r}")
        if not (self.obey_s >= 0 and self.repause_s >= 0):
            raise ConfigError(f"arbitration obey_s and repause_s must be >= 0 [s]; got {self.obey_s!r}, {self.repause_s!r}")
        if not -1.0 <= self.persist_cos <= 1.0:
            raise ConfigError(f"arbitration persist_cos must be in [-1, 1]; got {self.persist_cos!r}")
        if not self.zero_eps > 0:
            raise ConfigError(f"arbitration zero_eps must be > 0; got {self.zero_eps!r}")
        if not 0 < self.still <= 1.0:
            raise ConfigError(f"arbitration still must be in (0, 1]; got {self.still!r}")


@dataclass(frozen=True)
class Decision:
    """What to do in one step."""

    executed: Executed
    action: np.ndarray  # (6,) normalised action to execute (zeros when PAUSED / IDLE)
    cosine: float  # cos(a_u, a_f[:3]); 0 / 1 for a policy without motion / rotating in place; nan for zero input


def cosine(a: np.ndarray, b: np.ndarray, eps: float = ZERO_EPS) -> float:
    """cos between two 3-vectors; nan if `a` is ~0, 0.0 if only `b` is ~0 (no motion along `a`)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < eps:
        return float("nan")
    if nb < eps:
        return 0.0
    return float(np.dot(a, b) / (na * nb))


def agreement(u: np.ndarray, f: np.ndarray, still: float = POLICY_STILL, zero_eps: float = ZERO_EPS) -> float:
    """The arbitration's agreement of a user input u (3,) with a policy action f (6,): cos(u, f[:3]);
    1.0 when f rotates in place and 0.0 when it neither translates nor rotates (both norms below
    `still`). The robot drives f when this reaches the threshold."""
    if float(np.linalg.norm(f[:3])) < still:
        return 1.0 if float(np.linalg.norm(f[3:])) >= still else 0.0
    return cosine(u, f[:3], zero_eps)


class Arbiter:
    """The arbitration state machine; `control_dt` [s] converts `pause_s` to steps."""

    NORMAL, PAUSING, OVERRIDE = "normal", "pausing", "override"

    def __init__(self, config: ArbitrationConfig | None = None, control_dt: float = 0.05) -> None:
        if not control_dt > 0:
            raise ConfigError(f"control_dt must be > 0 [s]; got {control_dt!r}")
        self.config = config or ArbitrationConfig()
        self.control_dt = control_dt
        self.pause_steps = max(1, math.ceil(self.config.pause_s / control_dt - 1e-9))
        self.obey_steps = math.ceil(self.config.obey_s / control_dt - 1e-9)  # 0: no limit
        self.repause_steps = max(1, math.ceil(self.config.repause_s / control_dt - 1e-9))
        self.reset()

    def reset(self) -> None:
        self.mode = self.NORMAL
        self._paused = 0
        self._obeyed = 0
        self._pause_len = self.pause_steps
        self._win_u: deque[np.ndarray] = deque(maxlen=self.pause_steps)
        self._win_f: deque[np.ndarray] = deque(maxlen=self.pause_steps)

    def _start_episode(self, u: np.ndarray, f: np.ndarray) -> None:
        self.mode, self._paused, self._pause_len = self.PAUSING, 1, self.pause_steps
        self._win_u.clear()
        self._win_f.clear()
        self._win_u.append(u)
        self._win_f.append(f)

    def step(self, a_u: np.ndarray, a_f: np.ndarray) -> Decision:
        """a_u (3,) in [-1, 1], a_f (6,) normalised -> Decision for this step."""
        cfg = self.config
        u = np.asarray(a_u, dtype=np.float64).reshape(3)
        f = np.asarray(a_f, dtype=np.float64).reshape(6)
        zero = np.zeros(6, dtype=np.float32)
        if float(np.linalg.norm(u)) < cfg.zero_eps:
            self.reset()
            return Decision(Executed.IDLE, zero, float("nan"))
        c = self._agreement(u, f)
        if self.mode == self.NORMAL:
            if c >= cfg.threshold:
                return Decision(Executed.ROBOT, f.astype(np.float32), c)
            self._start_episode(u, f)
            return Decision(Executed.PAUSED, zero, c)
        # a disagreement episode runs: judge persistence and agreement over its window
        mean_u = np.mean(self._win_u, axis=0)
        if cosine(u, mean_u, cfg.zero_eps) < cfg.persist_cos:  # the user changed direction:
            if c >= cfg.threshold:  # ... to the policy's way: the robot resumes
                self.reset()
                return Decision(Executed.ROBOT, f.astype(np.float32), c)
            self._start_episode(u, f)  # ... to another disagreeing one: pause again
            return Decision(Executed.PAUSED, zero, c)
        self._win_u.append(u)
        self._win_f.append(f)
        if self._agreement(np.mean(self._win_u, axis=0), np.mean(self._win_f, axis=0)) >= cfg.threshold:
            self.reset()  # the policy now goes the user's way: the robot resumes
            return Decision(Executed.ROBOT, f.astype(np.float32), c)
        if self.mode == self.OVERRIDE:
            if self.obey_steps and self._obeyed >= self.obey_steps:  # the stretch is over: stop again
                self.mode, self._paused, self._pause_len = self.PAUSING, 1, self.repause_steps
                return Decision(Executed.PAUSED, zero, c)
            self._obeyed += 1
            return Decision(Executed.USER, self._user_action(u), c)
        if self._paused >= self._pause_len:
            self.mode, self._obeyed = self.OVERRIDE, 1
            return Decision(Executed.USER, self._user_action(u), c)
        self._paused += 1
        return Decision(Executed.PAUSED, zero, c)

    def _agreement(self, u: np.ndarray, f: np.ndarray) -> float:
        return agreement(u, f, self.config.still, self.config.zero_eps)

    @staticmethod
    def _user_action(u: np.ndarray) -> np.ndarray:
        a = np.zeros(6, dtype=np.float32)
        a[:3] = USER_SPEED * np.clip(u, -1.0, 1.0)
        return a

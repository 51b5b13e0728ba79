"""The task-specification base class shared by kinematic data generation, the simulator and the
simulated participant.

A task is a fixed sequence of *phases*. Each phase belongs to one of the paper's subtasks and ends
at a target end-effector pose (the tool-centre-point pose of `ilsa.geometry`). The pretraining data
know only these targets (straight lines between them, obstacle-unaware by design); the obstacles
and the collision-free `safe_route` are known only to the simulator and to the simulated
participant.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from ilsa.geometry import Box

HOME_POS = np.array([0.30, 0.0, 0.35])
"""Nominal start position of the tool centre point [m] (in front of and above both scenes)."""
HOME_RPY = np.zeros(3)
"""Nominal start orientation [rad]: gripper level, pointing forward (+x)."""
HOME_JITTER = 0.03
"""Half-width [m] of the uniform jitter applied to the start position per layout."""
WORKSPACE_X = (0.35, 0.70)
"""[m] the part of the table in front of the arm where the pretraining data place objects (both
scenes' objects stand within it; the Gen3 reaches 0.90 m)."""
WORKSPACE_Y = (-0.30, 0.30)
"""[m] the same, across."""


@dataclass(frozen=True)
class Phase:
    """One phase of a task: reach `target_pos`/`target_rpy`, then set the gripper to `gripper_after`."""

    name: str
    subtask: str
    target_pos: np.ndarray  # (3,) [m]
    target_rpy: np.ndarray  # (3,) [rad]
    gripper_after: float  # 1.0 closed, 0.0 open, at the end of the phase


@dataclass(frozen=True)
class Layout:
    """A sampled scene: named object positions [m] plus task parameters, all from one seed."""

    task: str
    seed: int
    start_pos: tuple[float, float, float]
    objects: dict[str, tuple[float, float, float]]
    params: dict[str, float] = field(default_factory=dict)

    def obj(self, name: str) -> np.ndarray:
        return np.asarray(self.objects[name], dtype=float)

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "seed": self.seed,
            "start_pos": list(self.start_pos),
            "objects": {k: list(v) for k, v in self.objects.items()},
            "params": dict(self.params),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Layout:
        return cls(
            task=d["task"],
            seed=int(d["seed"]),
            start_pos=tuple(float(x) for x in d["start_pos"]),  # type: ignore[arg-type]
            objects={k: tuple(float(x) for x in v) for k, v in d["objects"].items()},  # type: ignore[misc]
            params={k: float(v) for k, v in d.get("params", {}).items()},
        )


@dataclass
class Progress:
    """Where a trial stands: the current phase index, and whether the task has succeeded."""

    phase: int = 0
    success: bool = False
    hold_s: float = 0.0  # time the current success condition has been held [s]


@dataclass(frozen=True)
class WorldState:
    """What `TaskSpec.update_progress` needs from a robot backend each control step."""

    ee_pos: np.ndarray  # (3,) [m]
    ee_rpy: np.ndarray  # (3,) [rad]
    gripper: float  # 0 open .. 1 closed
    grasped: str | None  # name of the object held, if any
    objects: dict[str, np.ndarray]  # current object positions (3,) [m]
    drawer_opening: float = 0.0  # [m], pill task only
    dt: float = 0.05  # control period [s]


class TaskSpec(abc.ABC):
    """Abstract base of a task: layout sampler, phases, obstacles, progress rule."""

    name: str
    subtasks: tuple[str, ...]
    phase_names: tuple[str, ...]
    object_names: tuple[str, str]
    """The two objects whose *initial* positions enter the state vector (see `ilsa.state`)."""
    reach_tol: float = 0.03
    """[m] distance at which a pure-motion phase counts as reached."""

    @abc.abstractmethod
    def sample_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        """Sample object poses in the workspace from `rng` (`seed` is recorded only)."""

    @abc.abstractmethod
    def phases(self, layout: Layout) -> list[Phase]:
        """The task's phases with their target poses for `layout`."""

    @abc.abstractmethod
    def obstacles(self, layout: Layout, drawer_opening: float | None = None) -> list[Box]:
        """Static obstacles the arm must not touch (unknown to the pretraining data)."""

    @abc.abstractmethod
    def safe_route(self, layout: Layout, phase: int, start: np.ndarray) -> list[np.ndarray]:
        """Collision-free via points [m] (excluding the phase target) from `start` in `phase`."""

    @abc.abstractmethod
    def update_progress(self, layout: Layout, progress: Progress, world: WorldState) -> Progress:
        """Advance `progress` (a new object is returned) from one control step's `world`."""

    def held_object_goal(self, layout: Layout, phase: int) -> tuple[np.ndarray, float] | None:
        """Where the object held in `phase` must be for the phase to count, as (point (3,) [m],
        horizontal tolerance [m]), or None when only the hand's pose counts. A person sees this
        (the cereal falling beside the bowl); the progress rule applies the same bound."""
        return None

    def sample_pretraining_layout(self, rng: np.random.Generator, seed: int = 0) -> Layout:
        """A layout for the kinematic pretraining data (paper §III-B: the objects' positions "randomly
        sampled within the workspace"); the deployment scene's layout (`sample_layout`) unless a task
        says otherwise. Only `phases` and the state's objects are read from it: no obstacles."""
        return self.sample_layout(rng, seed)

    def sample_layouts(self, seed: int, n: int, pretraining: bool = False) -> list[Layout]:
        """`n` layouts from one seed; layout k uses the child seed `SeedSequence(seed).spawn(n)[k]`.
        `pretraining`: from `sample_pretraining_layout` instead of `sample_layout`."""
        children = np.random.SeedSequence(seed).spawn(n)
        sample = self.sample_pretraining_layout if pretraining else self.sample_layout
        return [sample(np.random.default_rng(c), seed=int(c.generate_state(1)[0])) for c in children]

    @staticmethod
    def _start(rng: np.random.Generator) -> tuple[float, float, float]:
        return tuple(float(v) for v in HOME_POS + rng.uniform(-HOME_JITTER, HOME_JITTER, 3))  # type: ignore[return-value]

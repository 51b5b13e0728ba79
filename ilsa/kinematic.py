"""Simulated kinematic trajectories (paper §III-B): straight lines between phase target poses.

A trajectory is a sequence of (s_t, a_u,t, a_r,t) triplets:

- `states`  (T, 23) float32, the raw state of `ilsa.state` (physical units);
- `user`    (T, 3)  float32, the synthetic user action a_u in [-1, 1];
- `actions` (T, 6)  float32, the robot action a_r normalised by `POS_STEP` / `ROT_STEP`
  (`ilsa.state.delta_to_action`): the motion from s_t to s_t+1;
- `phase`   (T,)    int64, the phase index of every step.

Generation (`generate_kinematic`) starts each layout at `layout.start_pos` with the home
orientation and an open gripper, then goes to each phase target in order. Every phase is a straight
line (position and rpy linearly interpolated, `interpolate_segment`) with as many steps as the larger
of ceil(|dpos| / POS_STEP) and ceil(|drpy| / ROT_STEP), so no step exceeds full scale. The last
sample of each phase is a *hold* step at the target (a_r = 0): it teaches the policy to stop at the
target while it waits for the gripper/phase change. The gripper in the state flips to
`phase.gripper_after` once the phase is over, and the phase index advances. The data are
obstacle-unaware by design.

File format (`TrajectorySet.save`): one NumPy `.npz` archive (written to a temporary file, fsync'ed,
renamed) with the arrays of all trajectories concatenated along time:
``states`` (N, 23) float32, ``user`` (N, 3) float32, ``actions`` (N, 6) float32, ``phase`` (N,) int64,
``lengths`` (K,) int64 (length of each of the K trajectories), and ``meta``, a 0-d unicode array
holding JSON ``{"format": "ilsa-trajectories", "version": 1, "task": ..., "seed": ...,
"sources": [...], "content_hash": ...}``. `load` recomputes the content hash and refuses a file
whose arrays do not match it.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ilsa.atomic import atomic_open
from ilsa.exceptions import ConfigError, DataError
from ilsa.geometry import wrap_angle
from ilsa.state import ACTION_DIM, POS_STEP, ROT_STEP, STATE_DIM, USER_DIM, build_state, delta_to_action
from ilsa.tasks.base import HOME_RPY, Layout, TaskSpec

FORMAT_NAME = "ilsa-trajectories"
FORMAT_VERSION = 1
SOURCES = ("kinematic", "corrected", "raw")
N_TRAJECTORIES = 50
"""Kinematic trajectories per task (paper §III-B, released code)."""
GRIPPER_OPEN = 0.0
"""Gripper value at the start of every trajectory (open)."""


@dataclass
class Trajectory:
    """One trajectory of T steps (see the module docstring for the arrays' meaning)."""

    states: np.ndarray  # (T, 23) float32, raw state
    user: np.ndarray  # (T, 3) float32, a_u in [-1, 1]
    actions: np.ndarray  # (T, 6) float32, normalised a_r
    phase: np.ndarray  # (T,) int64
    source: str = "kinematic"  # "kinematic" | "corrected" | "raw"

    def __post_init__(self) -> None:
        self.states = np.ascontiguousarray(self.states, dtype=np.float32).reshape(-1, STATE_DIM)
        t = len(self.states)
        self.user = np.ascontiguousarray(self.user, dtype=np.float32).reshape(t, USER_DIM)
        self.actions = np.ascontiguousarray(self.actions, dtype=np.float32).reshape(t, ACTION_DIM)
        self.phase = np.ascontiguousarray(self.phase, dtype=np.int64).reshape(t)
        if self.source not in SOURCES:
            raise ConfigError(f"unknown trajectory source {self.source!r}; valid: {', '.join(SOURCES)}")

    def __len__(self) -> int:
        return len(self.states)


@dataclass
class TrajectorySet:
    """A list of trajectories of one task, generated (or collected) from one seed."""

    trajectories: list[Trajectory]
    task: str
    seed: int
    meta: dict = field(default_factory=dict)  # free-form extra information (JSON-serialisable)

    def __len__(self) -> int:
        return len(self.trajectories)

    def __iter__(self):
        return iter(self.trajectories)

    @property
    def n_samples(self) -> int:
        """Total number of (s, a_u, a_r) triplets."""
        return sum(len(t) for t in self.trajectories)

    def _arrays(self) -> dict[str, np.ndarray]:
        trajs = self.trajectories
        return {
            "states": np.concatenate([t.states for t in trajs]) if trajs else np.zeros((0, STATE_DIM), np.float32),
            "user": np.concatenate([t.user for t in trajs]) if trajs else np.zeros((0, USER_DIM), np.float32),
            "actions": np.concatenate([t.actions for t in trajs]) if trajs else np.zeros((0, ACTION_DIM), np.float32),
            "phase": np.concatenate([t.phase for t in trajs]) if trajs else np.zeros(0, np.int64),
            "lengths": np.array([len(t) for t in trajs], dtype=np.int64),
        }

    def content_hash(self) -> str:
        """sha256 (hex) over the task name, the sources and the bytes of every array."""
        return _hash_arrays(self.task, [t.source for t in self.trajectories], self._arrays())

    def save(self, path: str | Path) -> str:
        """Write the set atomically to `path` (.npz, format in the module docstring); returns the hash."""
        path = Path(path)
        arrays = self._arrays()
        digest = _hash_arrays(self.task, [t.source for t in self.trajectories], arrays)
        meta = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "task": self.task,
            "seed": int(self.seed),
            "sources": [t.source for t in self.trajectories],
            "content_hash": digest,
            "extra": self.meta,
        }
        with atomic_open(path) as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        return digest

    @classmethod
    def load(cls, path: str | Path) -> TrajectorySet:
        """Read a set written by `save`; a missing, foreign or damaged file raises `DataError`."""
        path = Path(path)
        if path.is_dir():
            raise DataError(f"trajectory file {str(path)!r} is a folder; give a .npz file written by TrajectorySet.save (pretrain --save-data)")
        if not path.is_file():
            raise DataError(f"trajectory file {str(path)!r} does not exist")
        if not zipfile.is_zipfile(path):  # numpy would call it pickled data, which it is not either
            raise DataError(f"trajectory file {str(path)!r} is not a .npz archive; give one written by TrajectorySet.save (pretrain --save-data)")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ("states", "user", "actions", "phase", "lengths")}
        except (OSError, KeyError, ValueError) as e:
            raise DataError(f"trajectory file {str(path)!r} is not a readable {FORMAT_NAME} archive: {e}") from None
        if meta.get("format") != FORMAT_NAME or meta.get("version") != FORMAT_VERSION:
            raise DataError(
                f"trajectory file {str(path)!r} has format {meta.get('format')!r} v{meta.get('version')}; "
                f"expected {FORMAT_NAME!r} v{FORMAT_VERSION}"
            )
        digest = _hash_arrays(meta["task"], meta["sources"], arrays)
        if digest != meta["content_hash"]:
            raise DataError(f"trajectory file {str(path)!r} is damaged: content hash {digest} != recorded {meta['content_hash']}")
        bounds = np.concatenate([[0], np.cumsum(arrays["lengths"])])
        trajs = [
            Trajectory(arrays["states"][a:b], arrays["user"][a:b], arrays["actions"][a:b], arrays["phase"][a:b], src)
            for a, b, src in zip(bounds[:-1], bounds[1:], meta["sources"], strict=True)
        ]
        return cls(trajs, task=meta["task"], seed=int(meta["seed"]), meta=meta.get("extra", {}))


def _hash_arrays(task: str, sources: Sequence[str], arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"task": task, "sources": list(sources)}).encode())
    for k in ("states", "user", "actions", "phase", "lengths"):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def synthetic_user_action(rng: np.random.Generator, delta_pos: np.ndarray) -> np.ndarray:
    """Synthetic user action (3,) in [-1, 1] (paper §III-B).

    Per axis i: U(0, 1) if the target coordinate is greater than the current one
    (`delta_pos[i] = target - current > 0`), else U(-1, 0). `delta_pos`: (3,) [m].
    """
    d = np.asarray(delta_pos, dtype=float).reshape(3)
    u = rng.uniform(0.0, 1.0, 3)
    return np.where(d > 0, u, -u).astype(np.float32)


def segment_steps(dpos: np.ndarray, drpy: np.ndarray) -> int:
    """Number of control steps for a straight move: max(ceil(|dpos|/POS_STEP), ceil(|drpy|/ROT_STEP)).

    `dpos` [m] (3,), `drpy` [rad] (3,) (already wrapped). Tiny residues (below 1e-9 of a step) do
    not add a step.
    """
    n_pos = math.ceil(float(np.linalg.norm(dpos)) / POS_STEP - 1e-9)
    n_rot = math.ceil(float(np.linalg.norm(drpy)) / ROT_STEP - 1e-9)
    return max(n_pos, n_rot, 0)


def interpolate_segment(
    pos0: np.ndarray, rpy0: np.ndarray, pos1: np.ndarray, rpy1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses of a straight move from (pos0, rpy0) to (pos1, rpy1), *including both ends*.

    Returns (pos (n+1, 3) [m], rpy (n+1, 3) [rad]) with n = `segment_steps`; the rpy difference is
    wrapped to (-pi, pi] so the move takes the short way. n = 0 gives the single start pose.
    """
    pos0, pos1 = np.asarray(pos0, float), np.asarray(pos1, float)
    rpy0 = np.asarray(rpy0, float)
    drpy = wrap_angle(np.asarray(rpy1, float) - rpy0)
    n = segment_steps(pos1 - pos0, drpy)
    frac = np.linspace(0.0, 1.0, n + 1)[:, None] if n > 0 else np.zeros((1, 1))
    return pos0 + frac * (pos1 - pos0), rpy0 + frac * drpy


def interpolate_path(poses: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Chain straight moves through a sequence of (pos (3,), rpy (3,)) poses at the fixed step.

    Returns (pos (M, 3), rpy (M, 3)) including the first and the last pose (each via pose once).
    """
    if len(poses) == 0:
        raise ConfigError("interpolate_path needs at least one pose; got 0")
    out_p = [np.asarray(poses[0][0], float)[None]]
    out_r = [np.asarray(poses[0][1], float)[None]]
    for (p0, r0), (p1, r1) in zip(poses[:-1], poses[1:]):
        p, r = interpolate_segment(out_p[-1][-1], out_r[-1][-1], p1, r1)
        out_p.append(p[1:])
        out_r.append(r[1:])
    return np.concatenate(out_p), np.concatenate(out_r)


def kinematic_trajectory(task: TaskSpec, layout: Layout, rng: np.random.Generator) -> Trajectory:
    """One kinematic trajectory for `layout` (see the module docstring); a_u drawn from `rng`."""
    phases = task.phases(layout)
    pos = np.asarray(layout.start_pos, float)
    rpy = np.asarray(HOME_RPY, float)
    gripper = GRIPPER_OPEN
    states, users, actions, phase_idx = [], [], [], []
    for k, ph in enumerate(phases):
        p, r = interpolate_segment(pos, rpy, ph.target_pos, ph.target_rpy)
        n = len(p) - 1
        for i in range(n + 1):  # n moving steps, then one hold step at the target
            states.append(build_state(task, layout, phases, k, p[i], r[i], gripper))
            users.append(synthetic_user_action(rng, np.asarray(ph.target_pos) - p[i]))
            if i < n:
                actions.append(delta_to_action(p[i + 1] - p[i], r[i + 1] - r[i]))
            else:
                actions.append(np.zeros(ACTION_DIM, np.float32))
            phase_idx.append(k)
        pos, rpy = p[-1], r[-1]
        gripper = float(ph.gripper_after)
    return Trajectory(np.stack(states), np.stack(users), np.stack(actions), np.array(phase_idx), "kinematic")


def generate_kinematic(task: TaskSpec, n: int = N_TRAJECTORIES, seed: int = 0) -> TrajectorySet:
    """`n` kinematic trajectories on `task.sample_layouts(seed, n, pretraining=True)` (the objects
    anywhere in the workspace, `TaskSpec.sample_pretraining_layout`); a_u from `SeedSequence(seed)`.

    The user-action stream is seeded separately from the layouts (child 1 of
    `SeedSequence([seed, 1])`) so the layouts stay those of `sample_layouts(seed, n, pretraining=True)`.
    """
    if n < 1:
        raise ConfigError(f"number of kinematic trajectories must be >= 1; got {n}")
    layouts = task.sample_layouts(seed, n, pretraining=True)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    trajs = [kinematic_trajectory(task, lay, rng) for lay in layouts]
    return TrajectorySet(trajs, task=task.name, seed=seed, meta={"layout_seeds": [lay.seed for lay in layouts]})

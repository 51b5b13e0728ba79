"""The state and action vectors: the one place their layout is defined.

State s_t (raw, physical units; `STATE_DIM` = 23), built by `build_state`:

| slice  | name        | size | meaning                                                             |
|--------|-------------|------|---------------------------------------------------------------------|
| 0:3    | ee_pos      | 3    | tool-centre-point position [m] (world frame, see `ilsa.geometry`)    |
| 3:6    | ee_rpy      | 3    | tool orientation, extrinsic X-Y-Z [rad]                             |
| 6      | gripper     | 1    | 0 open .. 1 closed                                                  |
| 7:10   | target_pos  | 3    | current phase's target position [m]                                 |
| 10:13  | target_rpy  | 3    | current phase's target orientation [rad]                            |
| 13:17  | phase       | 4    | one-hot of the current phase (tasks have at most `MAX_PHASES`)       |
| 17:20  | obj_a       | 3    | initial position of the task's first object [m] (cup / handle)      |
| 20:23  | obj_b       | 3    | initial position of the task's second object [m] (bowl / bottle)    |

The released code uses [x, y, z, θx, θz, gripper] plus the current subtask's target pose; this
layout keeps all three angles (the paper's 6-DoF action) and adds the phase and the two objects
(the paper: "the full task state ... the poses of all relevant objects"). Obstacles are *not* in
the state: the pretraining data know nothing of them.

Robot action a_r (and the model's a_m, a_f), 6-D, normalised to [-1, 1]:
  [dx, dy, dz] / POS_STEP and [droll, dpitch, dyaw] / ROT_STEP per control step.
User action a_u, 3-D in [-1, 1]: intended translation direction/speed (x, y, z).
"""

from __future__ import annotations

import numpy as np

from ilsa.tasks.base import Layout, Phase, TaskSpec

STATE_DIM = 23
ACTION_DIM = 6
USER_DIM = 3
MAX_PHASES = 4
POS_STEP = 0.005
"""Kinematic interpolation step and full-scale translation per control step [m] (released code)."""
ROT_STEP = 0.04
"""Full-scale rotation per control step [rad] (0.8 rad/s at 20 Hz, within the Gen3's 0.87 rad/s)."""
USER_SPEED = 0.8
"""Translation speed of the user's full-scale stick, as a fraction of the policy's full-scale action,
wherever the user's input is executed (teleoperation, overrides). The authors' released code moves
the arm at stick x 0.04 m/s per axis for the user (`move_speed`) and at the policy's delta x 10 per
second, at least 0.05 m/s (`fast_speed`, the speed of a full-scale kinematic step): 0.04 / 0.05."""


SLICES = {
    "ee_pos": slice(0, 3),
    "ee_rpy": slice(3, 6),
    "gripper": slice(6, 7),
    "target_pos": slice(7, 10),
    "target_rpy": slice(10, 13),
    "phase": slice(13, 17),
    "obj_a": slice(17, 20),
    "obj_b": slice(20, 23),
}


def build_state(
    task: TaskSpec,
    layout: Layout,
    phases: list[Phase],
    phase: int,
    ee_pos: np.ndarray,
    ee_rpy: np.ndarray,
    gripper: float,
) -> np.ndarray:
    """One raw state vector (STATE_DIM,) for the given phase index and end-effector pose."""
    s = np.zeros(STATE_DIM, dtype=np.float32)
    p = phases[min(phase, len(phases) - 1)]
    s[SLICES["ee_pos"]] = ee_pos
    s[SLICES["ee_rpy"]] = ee_rpy
    s[SLICES["gripper"]] = gripper
    s[SLICES["target_pos"]] = p.target_pos
    s[SLICES["target_rpy"]] = p.target_rpy
    s[SLICES["phase"].start + min(phase, MAX_PHASES - 1)] = 1.0
    s[SLICES["obj_a"]] = layout.obj(task.object_names[0])
    s[SLICES["obj_b"]] = layout.obj(task.object_names[1])
    return s


def action_to_delta(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised action (6,) -> (delta_pos [m] (3,), delta_rpy [rad] (3,)), clipped to [-1, 1]."""
    a = np.clip(np.asarray(a, dtype=float), -1.0, 1.0)
    return a[:3] * POS_STEP, a[3:6] * ROT_STEP


def delta_to_action(dpos: np.ndarray, drpy: np.ndarray) -> np.ndarray:
    """(delta_pos [m], delta_rpy [rad]) -> normalised action (6,) (not clipped)."""
    return np.concatenate([np.asarray(dpos) / POS_STEP, np.asarray(drpy) / ROT_STEP]).astype(np.float32)

"""Damped-least-squares inverse kinematics of the tool-centre-point site (`mj_jacSite`).

One solve maps a target TCP pose (position [m], rotation matrix) to joint positions [rad] of the
six arm joints, starting from given joint positions; joint limits are respected by clipping every
iterate into the range (minus `limit_margin`). The robot uses it once per control step with a
target one command delta away from the measured pose (a few iterations suffice), and at reset with
many iterations from a fixed seed posture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ilsa.exceptions import ConfigError


@dataclass(frozen=True)
class IKConfig:
    """Settings of the damped-least-squares solver."""

    damping: float = 0.01
    """lambda of DLS [m]: dq = J^T (J J^T + lambda^2 I)^-1 e; keeps steps bounded near singularities."""
    rot_weight: float = 0.25
    """[m/rad] weight of the orientation error against the position error (0.25 m: 1 rad ~ 25 cm)."""
    iterations: int = 3
    """Iterations per control step (a 5 mm / 0.04 rad step converges in 1-2)."""
    reset_iterations: int = 400
    """Iterations for a reset solve from the seed posture."""
    tol_pos: float = 2e-5
    """[m] stop when the position error is below this ... (well below the smallest command that
    matters: a tolerance is also a dead band for tiny deltas)"""
    tol_rot: float = 2e-4
    """[rad] ... and the orientation error below this."""
    max_iter_step: float = 0.25
    """[rad] largest joint change in one iteration (keeps long reset solves on one branch)."""
    limit_margin: float = 0.02
    """[rad] distance kept from each joint limit."""

    def __post_init__(self) -> None:
        if self.damping < 0 or self.rot_weight <= 0 or self.iterations < 1 or self.reset_iterations < 1:
            raise ConfigError(
                f"IKConfig needs damping >= 0, rot_weight > 0, iterations >= 1, reset_iterations >= 1; got "
                f"damping={self.damping}, rot_weight={self.rot_weight}, iterations={self.iterations}, "
                f"reset_iterations={self.reset_iterations}")


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector w (3,) [rad], world frame, |w| <= pi, with expm([w]x) @ current = target
    (both (3, 3) rotation matrices). Computed on quaternions with MuJoCo's mju_* helpers (fast)."""
    qt, qc, q, w = np.empty(4), np.empty(4), np.empty(4), np.empty(3)
    mujoco.mju_mat2Quat(qt, np.ascontiguousarray(target, dtype=float).ravel())
    mujoco.mju_mat2Quat(qc, np.ascontiguousarray(current, dtype=float).ravel())
    mujoco.mju_negQuat(qc, qc)
    mujoco.mju_mulQuat(q, qt, qc)  # target * current^-1
    if q[0] < 0.0:  # the same rotation the short way round
        q *= -1.0
    mujoco.mju_quat2Vel(w, q, 1.0)
    return w


def rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad] -> rotation matrix (3, 3) (Rodrigues)."""
    a = float(np.linalg.norm(w))
    if a < 1e-12:
        return np.eye(3)
    k = np.asarray(w, dtype=float) / a
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(a) * kx + (1.0 - np.cos(a)) * (kx @ kx)


class DampedLeastSquaresIK:
    """DLS IK for one site of `model` over the given hinge joints (their qpos/dof addresses).

    It owns a private `MjData`, so solving never disturbs the simulation state.
    """

    def __init__(self, model: mujoco.MjModel, site: str, joints: tuple[str, ...], config: IKConfig = IKConfig()):
        self.model = model
        self.config = config
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        self.qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
        self.dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in joints])
        limited = np.array([bool(model.jnt_limited[model.joint(j).id]) for j in joints])
        rng = np.array([model.jnt_range[model.joint(j).id] for j in joints])
        m = config.limit_margin
        self.lo = np.where(limited, rng[:, 0] + m, -np.inf)
        self.hi = np.where(limited, rng[:, 1] - m, np.inf)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._w = np.array([1.0, 1.0, 1.0, config.rot_weight, config.rot_weight, config.rot_weight])
        self._lam2 = config.damping ** 2
        self._jac = np.zeros((6, len(joints)))  # weighted Jacobian (6, 6)
        self._a = np.zeros((6, 6))  # J J^T + lambda^2 I, factorised in place
        self._e = np.zeros(6)  # pose error: position [m], rotation vector [rad]
        self._x = np.zeros(6)
        self.n_iterations = 0  # total iterations done (for benchmarks)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (6,) [rad] -> TCP position (3,) [m] and rotation matrix (3, 3)."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site_id].copy(), self.data.site_xmat[self.site_id].reshape(3, 3).copy()

    def solve(self, q0: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray,
              iterations: int | None = None) -> tuple[np.ndarray, float, float]:
        """Joint positions (6,) reaching (target_pos (3,) [m], target_rot (3, 3)) from q0 (6,).

        Returns (q, position error [m], orientation error [rad]) of the last evaluated iterate
        (the final one if the tolerances stopped the loop, else the one before the last update).
        """
        cfg = self.config
        n = cfg.iterations if iterations is None else iterations
        m, d, sid = self.model, self.data, self.site_id
        q = np.minimum(np.maximum(np.asarray(q0, dtype=float), self.lo), self.hi)
        tp = np.asarray(target_pos, dtype=float)
        tr = np.ascontiguousarray(target_rot, dtype=float)
        jac, a, e, x = self._jac, self._a, self._e, self._x
        w = self._w
        ep = er = math.inf
        for _ in range(n):
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, d)
            e[:3] = tp - d.site_xpos[sid]
            e[3:] = rotation_error(tr, d.site_xmat[sid].reshape(3, 3))
            ep = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            er = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
            if ep < cfg.tol_pos and er < cfg.tol_rot:
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, sid)
            jac[:3] = self._jacp[:, self.dadr]
            jac[3:] = self._jacr[:, self.dadr]
            jac *= w[:, None]  # (6, 6) weighted
            np.matmul(jac, jac.T, out=a)
            a.flat[::7] += self._lam2
            mujoco.mju_cholFactor(a, 0.0)
            mujoco.mju_cholSolve(x, a, e * w)
            dq = jac.T @ x
            big = float(np.max(np.abs(dq)))
            if big > cfg.max_iter_step:
                dq *= cfg.max_iter_step / big
            q = np.minimum(np.maximum(q + dq, self.lo), self.hi)
            self.n_iterations += 1
        return q, ep, er

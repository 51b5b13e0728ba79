"""Small geometry helpers shared by data generation, the simulator and the operators.

Orientation convention (used everywhere in this project): a pose is `(pos, rpy)` with `pos` in [m]
in the world frame (origin: a reference point on the table top in front of the robot; x forward,
y left, z up; the table top is z = 0; the simulated arm's base stands at `SimConfig.base_pos`) and `rpy`
in [rad] the extrinsic X-Y-Z (roll, pitch, yaw) angles of the *tool frame*, whose x axis points
along the fingers (the approach direction) and whose z axis points up when `rpy = 0`. With the
gripper pointing forward and level, `rpy = (0, 0, 0)`; pouring is a roll about the approach axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle or object: `center` and `half` extents in [m]."""

    name: str
    center: tuple[float, float, float]
    half: tuple[float, float, float]

    def inflated(self, margin: float) -> Box:
        """The same box grown by `margin` [m] on every side."""
        return Box(self.name, self.center, tuple(h + margin for h in self.half))  # type: ignore[arg-type]

    def contains(self, p: np.ndarray) -> bool:
        """True if point `p` (3,) lies inside the box."""
        return bool(np.all(np.abs(np.asarray(p) - np.asarray(self.center)) <= np.asarray(self.half)))

    def segment_hits(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True if the segment a -> b (each (3,)) passes through the box (slab test)."""
        a = np.asarray(a, dtype=float)
        d = np.asarray(b, dtype=float) - a
        lo = np.asarray(self.center) - np.asarray(self.half)
        hi = np.asarray(self.center) + np.asarray(self.half)
        t0, t1 = 0.0, 1.0
        for i in range(3):
            if abs(d[i]) < 1e-12:
                if a[i] < lo[i] or a[i] > hi[i]:
                    return False
                continue
            ta, tb = (lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 > t1:
                return False
        return True


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles [rad] to (-pi, pi]."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """(3,) extrinsic X-Y-Z angles [rad] -> (3, 3) rotation matrix R = Rz @ Ry @ Rx."""
    r, p, y = np.asarray(rpy, dtype=float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_to_rpy(m: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) extrinsic X-Y-Z angles [rad] (inverse of `rpy_to_matrix`)."""
    m = np.asarray(m, dtype=float)
    pitch = np.arcsin(np.clip(-m[2, 0], -1.0, 1.0))
    roll = np.arctan2(m[2, 1], m[2, 2])
    yaw = np.arctan2(m[1, 0], m[0, 0])
    return np.array([roll, pitch, yaw])

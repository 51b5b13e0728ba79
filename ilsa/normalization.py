"""State normalisation: per-dimension min-max scaling to [-1, 1] (released code), fitted on the
pretraining (kinematic) states and kept fixed through every incremental update.

A dimension that is constant in the fitting data (range below `MIN_RANGE`) is only shifted (scale 1),
so it maps to 0 there and keeps its physical deviation elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ilsa.exceptions import DataError
from ilsa.state import STATE_DIM

MIN_RANGE = 1e-6
"""Ranges below this (in the state's units) count as constant."""


@dataclass
class Normalizer:
    """x_norm = (x - center) / half_range, with center/half_range (23,) float32."""

    center: np.ndarray  # (23,)
    half_range: np.ndarray  # (23,)

    @classmethod
    def fit(cls, states: np.ndarray) -> Normalizer:
        """Fit on raw states (N, 23); N must be >= 1."""
        s = np.asarray(states, dtype=np.float64).reshape(-1, STATE_DIM)
        if len(s) == 0:
            raise DataError("cannot fit a state normaliser on 0 states")
        lo, hi = s.min(0), s.max(0)
        half = (hi - lo) / 2
        half = np.where(half < MIN_RANGE / 2, 1.0, half)
        return cls(((hi + lo) / 2).astype(np.float32), half.astype(np.float32))

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float32).reshape(STATE_DIM)
        self.half_range = np.asarray(self.half_range, dtype=np.float32).reshape(STATE_DIM)
        self._inv = (1.0 / self.half_range).astype(np.float32)

    def normalize(self, states: np.ndarray) -> np.ndarray:
        """Raw states (..., 23) -> normalised float32 (..., 23)."""
        return ((np.asarray(states, dtype=np.float32) - self.center) * self._inv).astype(np.float32, copy=False)

    def normalize_torch(self, states: torch.Tensor) -> torch.Tensor:
        """Raw states tensor (..., 23) -> normalised tensor (same dtype/device)."""
        c = torch.as_tensor(self.center, dtype=states.dtype, device=states.device)
        return (states - c) * torch.as_tensor(self._inv, dtype=states.dtype, device=states.device)

    def to_dict(self) -> dict:
        return {"kind": "minmax", "center": self.center.tolist(), "half_range": self.half_range.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        if d.get("kind") != "minmax":
            raise DataError(f"unknown normaliser kind {d.get('kind')!r}; valid: minmax")
        return cls(np.asarray(d["center"]), np.asarray(d["half_range"]))

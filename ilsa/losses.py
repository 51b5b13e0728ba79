"""The training losses (paper appendix A).

    L = alpha * L_demo,m + beta * L_demo,f + gamma * L_direc + delta * L_order

with alpha = beta = 1 and gamma = delta = 100 (paper; the released code used 200 and 200).
`direction_loss` and `order_loss` follow the paper's equations exactly; every loss returns the batch
mean of the per-sample value (or a masked / weighted mean, see `ilsa_loss`).

Two details of the released code that the paper's equations leave out, both applied by `ilsa_loss`
(measured reasons in docs/bench/e2e.md):

- **Units.** The released code un-normalises a_f to robot units (metres per step) before the
  direction and ordering losses, while the demonstration MSE is on the [-1, 1] actions. The weights
  100/100 therefore multiply losses of size ~POS_STEP (0.005 m), not ~1. `LossWeights.user_unit`
  (default `POS_STEP`) is that conversion: both terms are homogeneous of degree 1 in a_f, so
  evaluating them on a_f * POS_STEP equals multiplying them by POS_STEP. Evaluated on the normalised
  action instead (user_unit = 1), gamma = delta = 100 outweigh the demonstration term ~100:1, and
  with the synthetic user's random magnitudes (U(0, 1) per axis, unrelated to the true delta) the
  cheapest fit shrinks a_f to ~0.2 x the user's input in the user's random magnitude order: measured
  on the pretrained cereal policy, a_f error 0.38 vs a_m 0.05, and the robot only ever copies the
  user slowly (no disagreement, nothing for an update to learn).
- **Significant axes.** Only user axes with |a_u,i| >= `USER_AXIS_MIN` (the joystick dead zone,
  0.25) count: in the direction loss an axis below it is ignored; in the ordering loss a pair
  counts only when the larger user magnitude of the two reaches it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ilsa.state import POS_STEP

USER_AXIS_MIN = 0.25
"""User axes with |a_u,i| below this do not count in the direction and ordering losses (the released
code's `xbox_threshold`, equal to the joystick dead zone)."""
PAIRS = ((0, 1), (0, 2), (1, 2))
"""Axis pairs (x, y), (x, z), (y, z) of the order loss."""


@dataclass(frozen=True)
class LossWeights:
    """Weights of the four loss terms."""

    alpha: float = 1.0  # L_demo,m (paper appendix A)
    beta: float = 1.0  # L_demo,f (paper appendix A)
    gamma: float = 100.0  # L_direc (paper; released code 200)
    delta: float = 100.0  # L_order (paper; released code 200)
    user_unit: float = POS_STEP  # [m / normalised unit] a_f scale in L_direc, L_order (released code: metres)
    user_axis_min: float = USER_AXIS_MIN  # user axes below this |a_u,i| are ignored there (released code)


def direction_per_sample(a_f: torch.Tensor, a_u: torch.Tensor, axis_min: float = 0.0) -> torch.Tensor:
    """a_f (B, >=3), a_u (B, 3) -> (B,): sum_i |a_f,i| * 1[a_f,i * a_u,i < 0] over x, y, z,
    counting only axes with |a_u,i| >= `axis_min` (0: every axis, the paper's equation)."""
    f = a_f[:, :3]
    return (f.abs() * ((f * a_u) < 0) * (a_u.abs() >= axis_min)).sum(dim=1)


def order_per_sample(a_f: torch.Tensor, a_u: torch.Tensor, axis_min: float = 0.0) -> torch.Tensor:
    """a_f (B, >=3), a_u (B, 3) -> (B,): sum over (x,y),(x,z),(y,z) of ||f_i|-|f_j|| * 1[(|f_i|-|f_j|)(|u_i|-|u_j|) < 0],
    counting a pair only when max(|u_i|, |u_j|) >= `axis_min` (0: every pair, the paper's equation)."""
    f = a_f[:, :3].abs()
    u = a_u.abs()
    i = torch.tensor([p[0] for p in PAIRS], device=a_f.device)
    j = torch.tensor([p[1] for p in PAIRS], device=a_f.device)
    df = f[:, i] - f[:, j]  # (B, 3)
    du = u[:, i] - u[:, j]  # (B, 3)
    significant = torch.maximum(u[:, i], u[:, j]) >= axis_min
    return (df.abs() * ((df * du) < 0) * significant).sum(dim=1)


def direction_loss(a_f: torch.Tensor, a_u: torch.Tensor, axis_min: float = 0.0) -> torch.Tensor:
    """Batch mean of the paper's direction loss (eq. direc); a_f (B, >=3), a_u (B, 3) -> scalar."""
    return direction_per_sample(a_f, a_u, axis_min).mean()


def order_loss(a_f: torch.Tensor, a_u: torch.Tensor, axis_min: float = 0.0) -> torch.Tensor:
    """Batch mean of the paper's order loss (eq. order); a_f (B, >=3), a_u (B, 3) -> scalar."""
    return order_per_sample(a_f, a_u, axis_min).mean()


def demo_per_sample(a: torch.Tensor, a_r: torch.Tensor) -> torch.Tensor:
    """(B, 6), (B, 6) -> (B,): squared L2 error ||a - a_r||^2."""
    return ((a - a_r) ** 2).sum(dim=1)


def _masked_mean(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """sum(w * x) / (number of samples with w > 0), 0 when no sample has w > 0."""
    n = (w > 0).sum().clamp(min=1)
    return (w * x).sum() / n


def ilsa_loss(
    a_m: torch.Tensor,
    a_f: torch.Tensor,
    a_r: torch.Tensor,
    a_u: torch.Tensor,
    w_m: torch.Tensor,
    w_f: torch.Tensor,
    weights: LossWeights = LossWeights(),
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss with per-sample supervision weights (layered supervision, paper §III-C-2).

    a_m, a_f, a_r: (B, 6); a_u: (B, 3); w_m, w_f: (B,) >= 0. A sample supervises a_m with weight
    w_m (0 = not at all) and a_f (its demo, direction and order terms) with weight w_f. Each term is
    the weighted sum over the batch divided by the number of samples that supervise that output
    (plain batch mean when all weights are 1). The direction and order terms are evaluated on
    a_f * `weights.user_unit` and count only user axes with |a_u,i| >= `weights.user_axis_min`
    (module docstring). Returns (loss, parts) with the unweighted terms `demo_m`, `demo_f`,
    `direc`, `order` (detached; direc and order in those units).
    """
    demo_m = _masked_mean(demo_per_sample(a_m, a_r), w_m)
    demo_f = _masked_mean(demo_per_sample(a_f, a_r), w_f)
    f_user = a_f[:, :3] * weights.user_unit
    direc = _masked_mean(direction_per_sample(f_user, a_u, weights.user_axis_min), w_f)
    order = _masked_mean(order_per_sample(f_user, a_u, weights.user_axis_min), w_f)
    loss = weights.alpha * demo_m + weights.beta * demo_f + weights.gamma * direc + weights.delta * order
    parts = {"demo_m": demo_m.detach(), "demo_f": demo_f.detach(), "direc": direc.detach(), "order": order.detach()}
    return loss, parts

"""The run-time policy: the action model + its state normaliser + a context buffer.

`Policy.act(state_raw, user)` pushes the newest raw state into a buffer of the last `context`
normalised states (after `reset()` the first state fills the whole buffer, as in the released code)
and returns (a_m, a_f) as numpy arrays (6,). Everything is preallocated: the buffer, the torch views
on it and on the user input share memory, and the forward pass runs under `torch.inference_mode`
with one torch thread (batch 1 gains nothing from more and loses to thread wake-ups; see
docs/bench/learning.md).

The forward pass runs as a TorchScript trace of the model, made at the first `act`: for a model this
small, batch 1, most of an eager step is Python dispatching 45 tensor operations (233 with the
ones they call, `torch.profiler`) one by one, and the trace runs the same operations from C++
(`bench/bench_policy.py` on the 2-core sandbox: p50 0.45 ms per step, against 0.93 ms for the eager
model; docs/bench/learning.md).
It calls the same kernels on the model's own parameters, so an update that changes the weights in
place is seen, and its outputs are those of the eager model bit for bit: the first step checks this
and, on any difference, or where tracing is unavailable, the policy runs the eager model instead.
`torch.jit.trace` is deprecated in favour of `torch.compile`/`torch.export`; here those are no
substitute (`torch.compile` fuses operations, so its outputs differ in the last bits and change the
closed loop; an exported program runs slower than the eager model at batch 1).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from ilsa.exceptions import ConfigError
from ilsa.model import ActionModel
from ilsa.normalization import Normalizer
from ilsa.state import STATE_DIM, USER_DIM

POLICY_THREADS = 1
"""torch threads used by `Policy.act` (measured fastest for batch 1 on the 2-core sandbox)."""


class Policy:
    """Batch-1 inference wrapper around an `ActionModel` (put in eval mode; not modified)."""

    def __init__(self, model: ActionModel, normalizer: Normalizer, checkpoint_hash: str | None = None,
                 threads: int = POLICY_THREADS, model_hash: str | None = None, traced: bool = True) -> None:
        self.model = model.eval()
        self.traced = traced  # run the forward pass as a TorchScript trace (see the module docstring)
        self._forward = None  # the trace, or the eager model; chosen at the first `act`
        self.normalizer = normalizer
        self.checkpoint_hash = checkpoint_hash  # the checkpoint file's sha256 (the manifest's)
        self.model_hash = model_hash  # `ilsa.checkpoint.model_sha256`: weights, config, normaliser
        self.threads = threads
        self.context = model.config.context
        self._buf = np.zeros((self.context, STATE_DIM), dtype=np.float32)  # normalised, oldest first
        self._user = np.zeros(USER_DIM, dtype=np.float32)
        self._states_t = torch.from_numpy(self._buf).unsqueeze(0)  # (1, T, 23) view on _buf
        self._user_t = torch.from_numpy(self._user).unsqueeze(0)  # (1, 3) view on _user
        self._c = normalizer.center
        self._inv = normalizer._inv
        self._started = False

    @classmethod
    def from_checkpoint(cls, path: str | Path, threads: int = POLICY_THREADS) -> Policy:
        """Load a checkpoint written by `ilsa.checkpoint.save_checkpoint`."""
        from ilsa.checkpoint import file_sha256, load_checkpoint, model_sha256

        ck = load_checkpoint(path)
        return cls(ck.model, ck.normalizer, checkpoint_hash=file_sha256(path), threads=threads,
                   model_hash=model_sha256(ck.model, ck.config, ck.normalizer))

    def reset(self) -> None:
        """Forget the context: the next `act` fills the buffer with its state."""
        self._started = False

    def _push(self, state_raw: np.ndarray) -> None:
        s = np.asarray(state_raw, dtype=np.float32)
        if s.shape != (STATE_DIM,):
            raise ConfigError(f"policy state must have shape ({STATE_DIM},); got {s.shape}")
        if self._started:
            self._buf[:-1] = self._buf[1:]  # numpy handles the overlapping copy
            np.subtract(s, self._c, out=self._buf[-1])
            self._buf[-1] *= self._inv
        else:
            np.subtract(s, self._c, out=self._buf[0])
            self._buf[0] *= self._inv
            self._buf[1:] = self._buf[0]
            self._started = True

    def act(self, state_raw: np.ndarray, user: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """state_raw (23,) raw, user (3,) in [-1, 1] -> (a_m (6,), a_f (6,)) normalised actions."""
        self._push(state_raw)
        u = np.asarray(user, dtype=np.float32)
        if u.shape != (USER_DIM,):
            raise ConfigError(f"policy user action must have shape ({USER_DIM},); got {u.shape}")
        self._user[:] = u
        old = torch.get_num_threads()
        if old != self.threads:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                if self._forward is None:
                    self._forward = self._choose_forward()
                a_m, a_f = self._forward(self._states_t, self._user_t)
        finally:
            if old != self.threads:
                torch.set_num_threads(old)
        return a_m[0].numpy().copy(), a_f[0].numpy().copy()

    def _choose_forward(self):
        """The trace of the model on this policy's input tensors if tracing works here and gives the
        eager model's outputs bit for bit on the current input; the eager model otherwise."""
        if not self.traced:
            return self.model
        args = (self._states_t, self._user_t)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the deprecation notice (module docstring) and tracer warnings
                trace = torch.jit.trace(self.model, args, check_trace=False)
            same = all(torch.equal(a, b) for a, b in zip(trace(*args), self.model(*args)))
        except Exception:  # no TorchScript in this torch build, or a model it cannot trace
            return self.model
        return trace if same else self.model

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_forward"] = None  # a trace does not pickle; the copy traces again at its first `act`
        del state["_states_t"], state["_user_t"]  # views on the buffers: made again on the copy's own
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._states_t = torch.from_numpy(self._buf).unsqueeze(0)
        self._user_t = torch.from_numpy(self._user).unsqueeze(0)


def kinematic_rollout(
    policy: Policy,
    task,
    layout,
    rng: np.random.Generator,
    reach_pos: float = 0.03,
    reach_rot: float = 0.15,
    max_steps_per_phase: int = 400,
) -> list[float]:
    """Roll `policy` out open-loop in a pure kinematic integration (no simulator, no obstacles).

    Each step the synthetic user (`ilsa.kinematic.synthetic_user_action`) pushes toward the
    current phase target, the policy's a_f is executed exactly (pose += a_f * (POS_STEP, ROT_STEP)),
    and the phase advances (gripper set to `gripper_after`) once the pose is within `reach_pos` [m]
    and `reach_rot` [rad] of the target. A phase not reached within `max_steps_per_phase` stops the
    rollout. Returns, per phase, the closest distance [m] to its target (inf for phases never begun).
    """
    from ilsa.geometry import wrap_angle
    from ilsa.kinematic import GRIPPER_OPEN, synthetic_user_action
    from ilsa.state import build_state, action_to_delta
    from ilsa.tasks.base import HOME_RPY

    phases = task.phases(layout)
    pos = np.asarray(layout.start_pos, float)
    rpy = np.asarray(HOME_RPY, float)
    gripper = GRIPPER_OPEN
    best = [float("inf")] * len(phases)
    policy.reset()
    for k, ph in enumerate(phases):
        reached = False
        for _ in range(max_steps_per_phase):
            dp = np.asarray(ph.target_pos) - pos
            dist = float(np.linalg.norm(dp))
            best[k] = min(best[k], dist)
            if dist <= reach_pos and float(np.max(np.abs(wrap_angle(np.asarray(ph.target_rpy) - rpy)))) <= reach_rot:
                reached = True
                break
            s = build_state(task, layout, phases, k, pos, rpy, gripper)
            _, a_f = policy.act(s, synthetic_user_action(rng, dp))
            d_pos, d_rpy = action_to_delta(a_f)
            pos, rpy = pos + d_pos, rpy + d_rpy
        if not reached:
            break
        gripper = float(ph.gripper_after)
    return best

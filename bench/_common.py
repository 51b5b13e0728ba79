"""Shared by the benchmark scripts (run as `python bench/<name>.py`, so this imports as `_common`)."""

from __future__ import annotations

import json

import numpy as np
import torch

from ilsa.arbitration import COSINE_THRESHOLD, POLICY_STILL


def emit(result: dict, json_path: str | None) -> None:
    """Print the result as indented JSON and, if `json_path` is given, write it there too."""
    print(json.dumps(result, indent=2))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)


def drives(a_f: np.ndarray, a_r: np.ndarray) -> np.ndarray:
    """(N,) bool: a_f moves the way a_r does by the arbitration's rule, cos(a_f, a_r) >=
    `COSINE_THRESHOLD` over xyz with a translation of at least `POLICY_STILL` (0.5 and 0.25): the
    robot would drive it for a user who pushes along a_r."""
    f, r = a_f[:, :3], a_r[:, :3]
    nf = np.linalg.norm(f, axis=1)
    c = (f * r).sum(1) / np.maximum(nf * np.linalg.norm(r, axis=1), 1e-9)
    return (c >= COSINE_THRESHOLD) & (nf >= POLICY_STILL)


def predict_a_f(model, normalizer, traj) -> np.ndarray:
    """a_f (N, 6) of `model` (in eval mode) on every state of the trajectory `traj`, with its own user
    input, in one batch (windows as the session policy's context buffer: the first state repeated)."""
    from ilsa.training import build_windows

    windows = build_windows([traj], normalizer, model.config.context)
    with torch.no_grad():
        return model.eval()(windows, torch.from_numpy(traj.user))[1].numpy()


def simulated_sessions(study):
    """(participant state, operator) for every participant of `study` (`study.management.open_study`)
    run by the simulated participant, the operator built as its session built it: in an ablation
    the one simulated researcher of the study seed, in a user study the participant's own seed."""
    from study.management import participant_states
    from study.session import make_operator

    ablation = study.protocol.study.kind == "ablation"
    for state in participant_states(study):
        if state.get("operator") == "sim":
            yield state, make_operator("sim", study.seed if ablation else state["seed"])


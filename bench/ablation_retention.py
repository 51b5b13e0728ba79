"""How much of the pretrained assistance each ablation variant keeps after its updates (docs/bench/e2e.md).

The paper explains why updating only on new data (B1), the whole model (C1) or everything but the
transformer (C2) adapts worse than ILSA: they "performed poorly on task layouts that are highly
dissimilar to previously seen scenarios" (§IV-B). The simulated ablation's 20 layouts all come from
the study scene's sampler, so its completion times may never meet such a layout. This script
measures the loss directly, on the checkpoints an ablation study (`ilsa-study ablation DIR`) wrote:
every variant's model after update k (k = 0: the base model; 1-3: after trials 1-3) of every
experiment is scored on held-out kinematic trajectories, `generate_kinematic(task, n, seed)` with a
seed no model trained on, i.e. straight-line assistance between objects anywhere in the workspace,
the pretraining data's distribution:

- `drives`: the share of moving steps on which a_f, given the trajectory's own synthetic user
  input, agrees with the kinematic action a_r by the arbitration's rule and moves (cos(a_f, a_r)
  >= 0.5 over xyz and |a_f[:3]| >= 0.25, `_common.drives`, as in `bench/update_proxy.py`): the
  robot would drive it for a user who pushes along a_r;
- `mse`: a_f's mean squared error against a_r over xyz (normalised units, 1 = full speed);
- `follows`: with the user input replaced by a push in a random direction (uniform on the sphere,
  magnitude `PUSH`, seeded from the held-out seed), the share of moving steps on which a_f goes
  along that push by the same rule: the robot would drive wherever the user pushes;
- `follows_against`: the same share over the steps whose random push points against the kinematic
  action (cos(push, a_r) < 0), the way the task does not go. A model that obeys any push there has
  turned into an echo of the user's stick (docs/bench/e2e.md, round 14).

    python bench/ablation_retention.py ABLATION_DIR [--task T] [--heldout-seed 1000] [--n 50] [--json OUT.json]

Prints, per variant and update, the mean and SD over experiments.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict

import numpy as np
import torch

from _common import at_least, drives, output_file, run_script
from ilsa.checkpoint import load_checkpoint
from ilsa.exceptions import ConfigError, IlsaError
from ilsa.kinematic import generate_kinematic
from ilsa.tasks import get_task
from ilsa.training import build_windows
from study.management import open_study, participant_states
from study.session import model_dir_name, updates_model


PUSH = 0.75
"""Magnitude of the random pushes of `follows` (the simulated participant's stick: 0.55-0.95)."""


def random_pushes(n: int, seed: int) -> np.ndarray:
    """(n, 3) float32 pushes of magnitude `PUSH` in directions uniform on the sphere."""
    u = np.random.default_rng(seed).normal(size=(n, 3))
    return (PUSH * u / np.linalg.norm(u, axis=1, keepdims=True)).astype(np.float32)


def heldout_arrays(trajs: list, context: int, normalizer, seed: int = 0) -> tuple:
    """Windows, user input, a_r and random pushes (`random_pushes(., seed)`) of the moving steps of
    the held-out kinematic trajectories."""
    states = build_windows(trajs, normalizer, context)  # windows never cross a trajectory's start
    user = torch.from_numpy(np.concatenate([t.user for t in trajs]))
    a_r = np.concatenate([t.actions for t in trajs])
    moving = np.linalg.norm(a_r[:, :3], axis=1) > 1e-6
    return states[moving], user[moving], a_r[moving], torch.from_numpy(random_pushes(int(moving.sum()), seed))


def score(path, data: dict) -> dict:
    """`drives` and `mse` of the checkpoint at `path` on the held-out trajectories `data["trajs"]`
    (their arrays cached per context and state normaliser)."""
    ck = load_checkpoint(path)
    key = (ck.model.config.context, ck.normalizer.center.tobytes(), ck.normalizer.half_range.tobytes())
    if key not in data["cache"]:
        data["cache"][key] = heldout_arrays(data["trajs"], key[0], ck.normalizer, data.get("seed", 0))
    states, user, a_r, push = data["cache"][key]
    with torch.no_grad():
        model = ck.model.eval()
        a_f, a_p = model(states, user)[1].numpy(), model(states, push)[1].numpy()
    along = drives(a_p, push.numpy())
    against = (push.numpy() * a_r[:, :3]).sum(1) < 0
    return {"drives": float(drives(a_f, a_r).mean()),
            "mse": float(np.mean((a_f[:, :3] - a_r[:, :3]) ** 2)),
            "follows": float(along.mean()),
            "follows_against": float(along[against].mean()) if against.any() else float("nan")}


METRICS = ("drives", "mse", "follows", "follows_against")


def retention(root: str, heldout_seed: int = 1000, n: int = 50, task: str | None = None) -> tuple[str, dict, list[dict]]:
    """(task, the base model's score, one row per update checkpoint: variant, experiment, update,
    `drives`, `mse`) for `task` (default: the protocol's first) of the study at `root`. ConfigError
    if `heldout_seed` is negative or the pretraining seed, or `task` is not one of the study's."""
    study = open_study(root)
    if heldout_seed < 0 or study.protocol.pretrain.seed == heldout_seed:
        raise ConfigError(f"held-out seed {heldout_seed} must be >= 0 and not the pretraining seed "
                          f"({study.protocol.pretrain.seed})")
    names = list(study.protocol.tasks.names)
    task = names[0] if task is None else task
    if task not in names:
        raise ConfigError(f"task {task!r} is not one of the study's: {', '.join(names)}")
    trajs = list(generate_kinematic(get_task(task), n=n, seed=heldout_seed))
    data = {"trajs": trajs, "cache": {}, "seed": heldout_seed}
    base = score(study.paths.base_model(task), data)
    rows = []
    for state in participant_states(study):
        for block in state["blocks"]:
            if block["task"] != task or not updates_model(block):
                continue
            for k in range(1, block["updates_done"] + 1):
                path = study.paths.update_checkpoint(state["participant"], model_dir_name(block), task, k)
                rows.append({"variant": block["variant"], "experiment": block["experiment"], "update": k,
                             **score(path, data)})
    return task, base, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--task", default=None, help="default: the protocol's first task")
    ap.add_argument("--heldout-seed", type=at_least(0), default=1000)
    ap.add_argument("--n", type=at_least(1), default=50, help="held-out kinematic trajectories")
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args()
    try:
        task, base, rows = retention(args.study, args.heldout_seed, args.n, args.task)
    except IlsaError as e:  # not a study, an unusable seed or task, a damaged checkpoint
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    by = defaultdict(list)
    for r in rows:
        by[(r["variant"], r["update"])].append(r)
    print(f"{task}: held-out kinematic trajectories (seed {args.heldout_seed}, n {args.n}); base model "
          + ", ".join(f"{m} {base[m]:.3f}" for m in METRICS))
    print("| variant | update | n | " + " | ".join(METRICS) + " |\n|---|---|---|" + "---|" * len(METRICS))
    for (v, k), rs in sorted(by.items()):
        cells = []
        for m in METRICS:
            x = np.array([r[m] for r in rs])
            cells.append(f"{x.mean():.3f} ± {x.std(ddof=1) if len(rs) > 1 else 0:.3f}")
        print(f"| {v} | {k} | {len(rs)} | " + " | ".join(cells) + " |")
    if args.json:  # its path was checked when parsed, before the scoring
        with open(args.json, "w") as out:
            json.dump({"task": task, "heldout_seed": args.heldout_seed, "n": args.n, "base": base, "rows": rows}, out, indent=1)


if __name__ == "__main__":
    run_script(main)

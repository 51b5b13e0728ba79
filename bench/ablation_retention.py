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
- `mse`: a_f's mean squared error against a_r over xyz (normalised units, 1 = full speed).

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

from _common import drives
from ilsa.checkpoint import load_checkpoint
from ilsa.exceptions import ConfigError, IlsaError
from ilsa.kinematic import generate_kinematic
from ilsa.tasks import get_task
from ilsa.training import build_windows
from study.management import open_study, participant_states
from study.session import model_dir_name, updates_model


def heldout_arrays(trajs: list, context: int, normalizer) -> tuple:
    """Windows, user input and a_r of the moving steps of the held-out kinematic trajectories."""
    states = build_windows(trajs, normalizer, context)  # windows never cross a trajectory's start
    user = torch.from_numpy(np.concatenate([t.user for t in trajs]))
    a_r = np.concatenate([t.actions for t in trajs])
    moving = np.linalg.norm(a_r[:, :3], axis=1) > 1e-6
    return states[moving], user[moving], a_r[moving]


def score(path, data: dict) -> dict:
    """`drives` and `mse` of the checkpoint at `path` on the held-out trajectories `data["trajs"]`
    (their arrays cached per context and state normaliser)."""
    ck = load_checkpoint(path)
    key = (ck.model.config.context, ck.normalizer.center.tobytes(), ck.normalizer.half_range.tobytes())
    if key not in data["cache"]:
        data["cache"][key] = heldout_arrays(data["trajs"], key[0], ck.normalizer)
    states, user, a_r = data["cache"][key]
    with torch.no_grad():
        a_f = ck.model.eval()(states, user)[1].numpy()
    return {"drives": float(drives(a_f, a_r).mean()),
            "mse": float(np.mean((a_f[:, :3] - a_r[:, :3]) ** 2))}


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
    data = {"trajs": trajs, "cache": {}}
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
    ap.add_argument("--heldout-seed", type=int, default=1000)
    ap.add_argument("--n", type=int, default=50, help="held-out kinematic trajectories")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    try:
        out = open(args.json, "w") if args.json else None  # before the scoring, which takes a while
    except OSError as e:
        print(f"error: cannot write --json {args.json!r}: {e.strerror}", file=sys.stderr)
        sys.exit(2)
    try:
        task, base, rows = retention(args.study, args.heldout_seed, args.n, args.task)
    except IlsaError as e:  # not a study, an unusable seed or task, a damaged checkpoint
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    by = defaultdict(list)
    for r in rows:
        by[(r["variant"], r["update"])].append(r)
    print(f"{task}: held-out kinematic trajectories (seed {args.heldout_seed}, n {args.n}); "
          f"base model drives {base['drives']:.3f}, mse {base['mse']:.3f}")
    print("| variant | update | n | drives | mse |\n|---|---|---|---|---|")
    for (v, k), rs in sorted(by.items()):
        d, m = np.array([r["drives"] for r in rs]), np.array([r["mse"] for r in rs])
        print(f"| {v} | {k} | {len(rs)} | {d.mean():.3f} ± {d.std(ddof=1) if len(rs) > 1 else 0:.3f} "
              f"| {m.mean():.3f} ± {m.std(ddof=1) if len(rs) > 1 else 0:.3f} |")
    if out is not None:
        with out:
            json.dump({"task": task, "heldout_seed": args.heldout_seed, "n": args.n, "base": base, "rows": rows}, out, indent=1)


if __name__ == "__main__":
    main()

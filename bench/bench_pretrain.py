"""Benchmark: pretraining wall time and open-loop reach of the pretrained policy, per task.

For each task: `ilsa.training.pretrain` with the named recipe and model config on the 50 default
kinematic trajectories (seed 0), then `ilsa.policy.kinematic_rollout` on 20 held-out layouts
(seed 999) with the synthetic user; a phase counts as reached at <= `--reach` m and <= 0.15 rad.

    python bench/bench_pretrain.py [--config default] [--recipe default] [--tasks cereal,pill]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ilsa.model import get_model_config
from ilsa.policy import Policy, kinematic_rollout
from ilsa.tasks import TASKS, get_task
from ilsa.training import get_train_config, pretrain

from _common import emit, names_of, output_file, positive, run_script


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="default")
    ap.add_argument("--recipe", default="default")
    ap.add_argument("--tasks", type=names_of(TASKS), default="cereal,pill")
    ap.add_argument("--reach", type=positive, default=0.03)
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args()
    out = {}
    for name in args.tasks.split(","):
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        model, norm, st = pretrain(name, get_model_config(args.config), seed=0, train_config=get_train_config(args.recipe))
        wall = time.perf_counter() - t0
        task = get_task(name)
        pol = Policy(model, norm)
        dist = np.array([kinematic_rollout(pol, task, lay, np.random.default_rng(i), reach_pos=args.reach)
                         for i, lay in enumerate(task.sample_layouts(999, 20))])
        ok = dist <= args.reach
        out[name] = {"wall_s": wall, "threads": st["threads"], "load_avg_1min_at_start": load, "steps": st["steps"],
                     "loss_first": st["loss_first"], "loss_last": st["loss_last"], "parts_mean": st["parts_mean"],
                     "all_phases_reached": float(np.mean(np.all(ok, axis=1))),
                     "per_phase_reached": np.mean(ok, axis=0).tolist()}
    emit(out, args.json)


if __name__ == "__main__":
    run_script(main)

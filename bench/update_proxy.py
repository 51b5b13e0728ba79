"""How well one incremental-update recipe fixes what the pretrained policy gets wrong (docs/bench/e2e.md).

An offline proxy for the closed loop of `e2e_check.py`, fast enough to compare update recipes. For
each task and simulated participant p (profile from seed 1000 + p, layouts
`task.sample_layouts(500 + p, 4)`, operator seed 7 + k: the trials of `e2e_check.py`), the four
trials are run once under static shared autonomy with the pretrained model, and each trial's
corrected trajectory is built. Then, per recipe (variant x model config), the model is updated as
in a session (after trial k on the corrected trajectories of trials 1..k, k = 1..3) and scored on
trial 4's corrected trajectory, which it never saw:

- *hard* states: the moving states of trial 4's corrected trajectory where the pretrained a_f does
  not "drive it" (cos(a_f, a_r) < 0.5 over xyz or |a_f[:3]| < 0.25, i.e. the arbitration would
  pause or hand over); `fixed` = the fraction of them the updated a_f drives;
- `kept` = the fraction of the other moving states the updated a_f still drives (forgetting);
- `|a_f| hard` = the updated a_f's translation magnitude there (1 = full speed);
- `fit` = the updated a_f's squared xyz error on its own training trajectories.

The user input at each state is the trajectory's own (synthetic along corrected segments, as in
training). Model names are `ilsa.model.MODEL_CONFIGS` (`default-linear`: the default model with
the released code's linear a_m decoder and user encoder). Pretrained checkpoints are cached as in
`e2e_check.py`.

    python bench/update_proxy.py [--tasks cereal,pill] [--participants 5] [--variants ilsa,C2]
        [--models default,default-linear] [--lr LR] [--epochs N] [--cache DIR]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from _common import at_least, drives, names_of, positive, predict_a_f, run_script
from e2e_check import add_common_args, participant_trials, pretrained, trial_operator
from ilsa.arbitration import POLICY_STILL
from ilsa.correction import correct_trajectory
from ilsa.kinematic import generate_kinematic
from ilsa.policy import Policy
from ilsa.sim import MujocoRobot, SimConfig
from ilsa.tasks import get_task
from ilsa.training import TrainConfig, get_train_config, incremental_update
from ilsa.trial import run_trial
from ilsa.variants import VARIANTS


def corrected_trials(task, model, normalizer, participants: int) -> list[list]:
    """Per participant, the corrected trajectories of its 4 static trials."""
    robot = MujocoRobot(task, SimConfig())
    out = []
    for p in range(participants):
        profile, layouts = participant_trials(task, p)
        row = []
        for k, layout in enumerate(layouts):
            res = run_trial(robot, task, layout, "static", trial_operator(profile, k),
                            policy=Policy(model, normalizer), seed=k)
            row.append(correct_trajectory(res.records, task, layout))
        out.append(row)
    return out


def score(model, norm, kin, variant: str, data: list[list], train_config: TrainConfig | None = None) -> dict:
    """The proxy's scores of `variant` updates of the pretrained (`model`, `norm`) on `data`
    (`corrected_trials`), with the kinematic set `kin` and the update recipe `train_config` (None:
    the default); means over participants."""
    fixed, kept, mag, fit = [], [], [], []
    for row in data:
        test = row[3]
        moving = np.linalg.norm(test.actions[:, :3], axis=1) > POLICY_STILL
        ok0 = drives(predict_a_f(model, norm, test), test.actions)
        m, new = model, []
        for k in range(3):
            new.append(row[k])
            m, _ = incremental_update(m, norm, kin, new, variant, seed=k, train_config=train_config)
        a_f = predict_a_f(m, norm, test)
        ok1 = drives(a_f, test.actions)
        hard, easy = moving & ~ok0, moving & ok0
        if hard.any():
            fixed.append(ok1[hard].mean())
            mag.append(np.linalg.norm(a_f[hard, :3], axis=1).mean())
        if easy.any():
            kept.append(ok1[easy].mean())
        fit.append(np.mean([((predict_a_f(m, norm, t) - t.actions)[:, :3] ** 2).sum(1).mean() for t in new]))
    return {"fixed": float(np.mean(fixed)), "kept": float(np.mean(kept)), "mag": float(np.mean(mag)),
            "fit": float(np.mean(fit)), "n": len(data)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common_args(ap, participants=5)
    ap.add_argument("--variants", type=names_of(VARIANTS), default="ilsa,C2")
    ap.add_argument("--models", default="default,default-linear")
    ap.add_argument("--lr", type=positive, default=None, help="fine-tuning learning rate (default: the train config's)")
    ap.add_argument("--epochs", type=at_least(1), default=None, help="update epochs (default: the train config's)")
    args = ap.parse_args()
    cfg = get_train_config("default")
    cfg = replace(cfg, finetune_lr=args.lr or cfg.finetune_lr, finetune_epochs=args.epochs or cfg.finetune_epochs)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    cache = Path(args.cache)
    print("| task | model | variant | hard fixed | easy kept | \\|a_f\\| hard | fit | n |")
    print("|---|---|---|---|---|---|---|---|")
    for task_name in args.tasks.split(","):
        task = get_task(task_name)
        kin = generate_kinematic(task, seed=0)
        for model_name in args.models.split(","):
            model, norm = pretrained(task_name, cache, model_name)
            data = corrected_trials(task, model, norm, args.participants)  # each model's own static trials
            for variant in args.variants.split(","):
                r = score(model, norm, kin, variant, data, cfg)
                print(f"| {task_name} | {model_name} | {variant} | {r['fixed']:.2f} | {r['kept']:.2f} | "
                      f"{r['mag']:.2f} | {r['fit']:.3f} | {r['n']} |", flush=True)
    print(f"\nwall {time.perf_counter() - t0:.0f} s, torch threads 1, load {os.getloadavg()[0]:.1f}, "
          f"fine-tuning lr {cfg.finetune_lr:g}, {cfg.finetune_epochs} epochs")


if __name__ == "__main__":
    run_script(main)

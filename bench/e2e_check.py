"""End-to-end check of the paper's mechanism in simulation (docs/bench/e2e.md).

For each task: pretrain the obstacle-unaware policy on the kinematic trajectories (default recipe,
seed 0; cached as a checkpoint under --cache), then for each simulated participant p (profile from
seed 1000 + p, layouts `task.sample_layouts(500 + p, 4)`, trial k's operator noise from seed 7 + k)
run 4 trials per condition: `teleop`, `static` (the pretrained policy throughout) and `ilsa` (an
incremental update after each of trials 1-3 with that trial's corrected trajectory plus the earlier
ones, variant `ilsa`: layered supervision, transformer only, 10 epochs). The same layouts and seeds
are used in every condition, so static and ILSA trial 1 are the same trial.

Prints per task and condition the mean completion time per trial, the % change trial 1 -> 4, and
ILSA vs teleop over all four trials pooled (mean difference, Wilcoxon signed-rank), plus mean
pauses / overrides / contacts per trial and, per trial, how fast the robot drove where it followed the
policy (`driven_speeds`). `--json OUT` writes every trial's numbers.

    python bench/e2e_check.py [--tasks cereal,pill] [--participants 4] [--cache DIR]
        [--conditions teleop,static,ilsa] [--variant ilsa] [--model default[:field=value...]] [--epochs N] [--finetune-lr LR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from _common import at_least, names_of, output_file, positive, run_script
from ilsa.arbitration import POLICY_STILL
from ilsa.checkpoint import load_checkpoint, save_checkpoint
from ilsa.conditions import CONDITIONS as CONDITION_NAMES
from ilsa.exceptions import IlsaError
from ilsa.kinematic import generate_kinematic
from ilsa.model import model_config_from_spec
from ilsa.operators.simulated import ParticipantProfile, SimulatedParticipant
from ilsa.policy import Policy
from ilsa.records import Executed
from ilsa.sim import MujocoRobot, SimConfig
from ilsa.state import POS_STEP
from ilsa.tasks import TASKS, get_task
from ilsa.training import clone_config, get_train_config, incremental_update, pretrain
from ilsa.trial import run_trial
from ilsa.variants import VARIANTS, get_variant

CONDITIONS = ("teleop", "static", "ilsa")
DEFAULT_CACHE = os.path.join(tempfile.gettempdir(), "ilsa-e2e")


def participant_trials(task, p: int) -> tuple[ParticipantProfile, list]:
    """Simulated participant p of the e2e benchmarks: its profile (seed 1000 + p) and its 4 layouts
    (`task.sample_layouts(500 + p, 4)`); trial k's operator comes from `trial_operator`."""
    return ParticipantProfile.sample(np.random.default_rng(1000 + p)), task.sample_layouts(500 + p, 4)


def trial_operator(profile: ParticipantProfile, k: int) -> SimulatedParticipant:
    """The participant for trial k (0-based) of the e2e benchmarks: operator noise from seed 7 + k."""
    return SimulatedParticipant(profile, np.random.default_rng(7 + k))


def parse_profile_over(text: str) -> dict[str, float]:
    """`--profile` "field=value,..." -> {field: float}; exits 2 with one line naming a bad entry."""
    names = {f.name for f in dataclasses.fields(ParticipantProfile)}
    out = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, _, value = item.partition("=")
        try:
            if key not in names:
                raise ValueError
            out[key] = float(value)
        except ValueError:
            print(f"error: --profile entry {item!r}: expected FIELD=NUMBER with FIELD one of {', '.join(sorted(names))}",
                  file=sys.stderr)
            sys.exit(2)
    try:
        dataclasses.replace(ParticipantProfile(), **out)
    except IlsaError as e:
        print(f"error: --profile: {e}", file=sys.stderr)
        sys.exit(2)
    return out


def add_common_args(ap: argparse.ArgumentParser, participants: int) -> None:
    """--tasks, --participants and --cache, shared by the e2e benchmark scripts."""
    ap.add_argument("--tasks", type=names_of(TASKS), default="cereal,pill")
    ap.add_argument("--participants", type=at_least(1), default=participants)
    ap.add_argument("--cache", default=DEFAULT_CACHE, help="directory of the cached pretrained checkpoints")


def pretrained(task_name: str, cache: Path, model_name: str = "default"):
    """(model, normalizer) pretrained with the default recipe, seed 0; cached at cache/<task>.pt
    (cache/<task>-<model>.pt for another model config)."""
    tag = model_name.replace(":", "-").replace("=", "")
    path = cache / (f"{task_name}.pt" if model_name == "default" else f"{task_name}-{tag}.pt")
    if path.is_file():
        ck = load_checkpoint(path)
        return ck.model, ck.normalizer
    t0 = time.perf_counter()
    cfg = model_config_from_spec(model_name)
    model, norm, stats = pretrain(task_name, cfg, seed=0)
    print(f"[{task_name}] pretrained in {time.perf_counter() - t0:.0f} s, loss {stats['loss_last']:.3f}", flush=True)
    cache.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, model, cfg, norm, {"data_hash": stats["data_hash"], "recipe": "default", "seed": 0})
    return model, norm


def run_task(task_name: str, participants: int, cache: Path, verbose: bool, conditions=CONDITIONS,
             variant: str = "ilsa", model_name: str = "default", epochs: int | None = None,
             finetune_lr: float | None = None, profile_over: dict | None = None) -> list[dict]:
    task = get_task(task_name)
    kin = generate_kinematic(task, seed=0)
    tcfg = get_train_config("default")
    if finetune_lr is not None:
        tcfg = clone_config(tcfg, finetune_lr=finetune_lr)
    model, norm = pretrained(task_name, cache, model_name)
    robot = MujocoRobot(task, SimConfig())
    rows = []
    for p in range(participants):
        profile, layouts = participant_trials(task, p)
        if profile_over:
            profile = dataclasses.replace(profile, **profile_over)
        for cond in conditions:
            m, new = model, []
            for k, layout in enumerate(layouts):
                op = trial_operator(profile, k)
                pol = None if cond == "teleop" else Policy(m, norm)
                res = run_trial(robot, task, layout, cond, op, policy=pol, seed=k)
                s = res.summary
                rows.append({"task": task_name, "participant": p, "condition": cond, "trial": k + 1,
                             "time_s": s.completion_time_s, "success": s.success, "pauses": s.pauses,
                             "overrides": s.overrides, "contacts": s.contacts, **driven_speeds(res.records)})
                if verbose:
                    print(f"  p{p} {cond} t{k + 1}: {s.completion_time_s:.1f} s, pauses {s.pauses}, "
                          f"overrides {s.overrides}, contacts {s.contacts}, success {s.success}", flush=True)
                if cond == "ilsa" and k < 3:
                    new.append(get_variant(variant).prepare(res.records, task, layout))
                    m, _ = incremental_update(m, norm, kin, new, variant, seed=k, epochs=epochs, train_config=tcfg)
    return rows


def driven_speeds(records) -> dict:
    """Means over the steps the robot drove (ROBOT, a translation of at least `POLICY_STILL`) of
    |a_f[:3]|, |a_m[:3]| and the hand's speed, in full-scale units (1 = `POS_STEP` per step); nan
    without such steps (teleoperation)."""
    idx = [i for i, r in enumerate(records[:-1])
           if r.executed is Executed.ROBOT and np.linalg.norm(r.a_f[:3]) >= POLICY_STILL]
    if not idx:
        return {"drive_af": float("nan"), "drive_am": float("nan"), "drive_speed": float("nan")}
    pos = np.array([r.ee_pos for r in records])
    step = np.linalg.norm(pos[1:] - pos[:-1], axis=1) / POS_STEP
    return {"drive_af": float(np.mean([np.linalg.norm(records[i].a_f[:3]) for i in idx])),
            "drive_am": float(np.mean([np.linalg.norm(records[i].a_m[:3]) for i in idx])),
            "drive_speed": float(step[idx].mean())}


def report(rows: list[dict]) -> None:
    from scipy.stats import wilcoxon

    for task_name in sorted({r["task"] for r in rows}):
        print(f"\n{task_name}: mean completion time [s] per trial (n = "
              f"{len({r['participant'] for r in rows if r['task'] == task_name})} participants)")
        pooled = {}
        for cond in [c for c in CONDITIONS if any(r["condition"] == c for r in rows)]:
            sel = [r for r in rows if r["task"] == task_name and r["condition"] == cond]
            t = np.array([[r["time_s"] for r in sel if r["trial"] == k] for k in range(1, 5)])  # (4, P)
            mean = t.mean(axis=1)
            extra = {key: np.mean([r[key] for r in sel]) for key in ("pauses", "overrides", "contacts")}
            fails = sum(not r["success"] for r in sel)
            print(f"  {cond:7s} " + " ".join(f"{v:6.1f}" for v in mean)
                  + f"   t1->t4 {100 * (mean[3] - mean[0]) / mean[0]:+6.1f}%   per trial: pauses {extra['pauses']:.1f}, "
                  f"overrides {extra['overrides']:.1f}, contacts {extra['contacts']:.1f}; failures {fails}")
            if cond != "teleop":
                drive = [[np.nanmean([r[key] for r in sel if r["trial"] == k]) for k in range(1, 5)]
                         for key in ("drive_af", "drive_am", "drive_speed")]
                print("          driven steps, trial 1..4: |a_f| " + " ".join(f"{v:.2f}" for v in drive[0])
                      + ", |a_m| " + " ".join(f"{v:.2f}" for v in drive[1])
                      + ", hand speed " + " ".join(f"{v:.2f}" for v in drive[2]))
            pooled[cond] = t.T.reshape(-1)  # participant-major, trial-minor
        if not {"ilsa", "teleop"} <= set(pooled):
            continue
        d = pooled["ilsa"] - pooled["teleop"]
        p = wilcoxon(pooled["ilsa"], pooled["teleop"]).pvalue if np.any(d != 0) else float("nan")
        print(f"  ILSA - teleop, 4 trials pooled: {d.mean():+.1f} s ({100 * d.mean() / pooled['teleop'].mean():+.1f}%), "
              f"Wilcoxon p = {p:.3g} (n = {len(d)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common_args(ap, participants=4)
    ap.add_argument("--json", type=output_file, default="", help="write every trial's numbers here")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--conditions", type=names_of(CONDITION_NAMES), default=",".join(CONDITIONS),
                    help="subset of teleop,static,ilsa")
    ap.add_argument("--variant", type=names_of(VARIANTS, many=False), default="ilsa", help="the update variant of the 'ilsa' condition")
    ap.add_argument("--model", default="default",
                    help="model config name (ilsa.model.MODEL_CONFIGS), or NAME:field=value:... "
                         "(ilsa.model.model_config_from_spec), e.g. default:embed=128")
    ap.add_argument("--epochs", type=at_least(1), default=None, help="update epochs (default: the train config's)")
    ap.add_argument("--finetune-lr", type=positive, default=None,
                    help="update learning rate (default: the train config's, 1e-4)")
    ap.add_argument("--profile", default="", help="override every participant's profile fields, e.g. "
                    "mapping_error=0.5,mapping_error_s=0.8 (ilsa.operators.simulated.ParticipantProfile)")
    args = ap.parse_args()
    over = parse_profile_over(args.profile)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows = []
    for name in args.tasks.split(","):
        rows += run_task(name, args.participants, Path(args.cache), not args.quiet,
                         tuple(args.conditions.split(",")), args.variant, args.model, args.epochs,
                         args.finetune_lr, over)
    report(rows)
    print(f"\nwall {time.perf_counter() - t0:.0f} s, torch threads 1, load {os.getloadavg()[0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    run_script(main)

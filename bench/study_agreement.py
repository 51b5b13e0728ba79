"""How much a recipe's updates would agree with a study's participants on their own next trials (docs/bench/e2e.md).

An offline probe of the learning side on the closed-loop data of a finished study. For every
participant of a study's ILSA blocks of one task, the logged trials 1..3 are turned into corrected
trajectories (or raw ones, for variant A) and the model is updated after each, as in a session;
each model is then scored on the *next* trial's logged states with the participant's logged input:

    agreement = share of the steps with user input where the robot would drive:
                cos(a_u, a_f[:3]) >= 0.5 and |a_f[:3]| >= 0.25 (`ilsa.arbitration`)

so trial 1 scores the base model and trial 4 the model after three updates. The states are those
the study's own models led to, so the figures compare recipes on the same ground, not closed-loop
times: a recipe that agrees more can still fail in closed loop (docs/bench/e2e.md, round 7).

    python bench/study_agreement.py STUDY [--task cereal] [--model study|SPEC] [--variant ilsa]
        [--participants N] [--finetune-lr LR] [--epochs N]

`--model study` (default) starts from the study's base checkpoint; a model spec
(`ilsa.model.model_config_from_spec`, e.g. `default-linear:embed=128:layers=2:context=1`) is
pretrained first with the study's recipe and seed. Update seeds are fixed (1000 + k); torch runs on
one thread, so a run repeats exactly.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from _common import at_least, fail, positive, run_script
from ilsa.arbitration import COSINE_THRESHOLD, POLICY_STILL, cosine
from ilsa.checkpoint import load_checkpoint
from ilsa.exceptions import IlsaError
from ilsa.model import model_config_from_spec
from ilsa.policy import Policy
from ilsa.tasks import get_task
from ilsa.tasks.base import Layout
from ilsa.training import clone_config, incremental_update, pretrain
from study.logs.mcap_log import read_trial
from study.protocol import load_protocol
from study.session import block_variant, kinematic_data, protocol_train_config, records_from_dicts

def agreement(model, normalizer, steps: list[dict]) -> float:
    """Share of the logged steps with user input on which `model` would drive (module docstring)."""
    pol = Policy(model, normalizer)
    pol.reset()
    ok = n = 0
    for s in steps:
        u = np.asarray(s["user_action"], np.float32)
        _, a_f = pol.act(np.asarray(s["state"], np.float32), u)
        if float(np.linalg.norm(u)) < 1e-3:
            continue
        f = a_f[:3]
        ok += cosine(u, f) >= COSINE_THRESHOLD and float(np.linalg.norm(f)) >= POLICY_STILL
        n += 1
    return ok / max(n, 1)


def agreement_curves(study: str | Path, task_name: str = "cereal", model_spec: str = "study", variant: str = "ilsa",
                     participants: int = 0, finetune_lr: float | None = None, epochs: int | None = None,
                     log=print) -> tuple[np.ndarray, list[float]]:
    """(agreement per participant x trial (P, K), update wall times [s]) for a study's ILSA blocks
    of `task_name` (module docstring)."""
    root = Path(study)
    proto = load_protocol(root / "protocol.toml")
    task = get_task(task_name)
    kin = kinematic_data(proto, task_name)
    tcfg = protocol_train_config(proto)
    if finetune_lr is not None:
        tcfg = clone_config(tcfg, finetune_lr=finetune_lr)
    if model_spec == "study":
        ck = load_checkpoint(root / "models" / "base" / f"{task_name}.pt")
        model, norm = ck.model, ck.normalizer
    else:
        t0 = time.perf_counter()
        model, norm, _ = pretrain(task_name, model_config_from_spec(model_spec), seed=proto.pretrain.seed, data=kin,
                                  train_config=protocol_train_config(proto, pretrain_steps=proto.pretrain.steps))
        log(f"pretrained {model_spec} in {time.perf_counter() - t0:.0f} s")
    v, own_epochs = block_variant(proto, variant)  # a built-in variant or one of the study protocol's own
    n_ep = own_epochs if epochs is None else epochs
    blocks = sorted(root.glob(f"participants/*/trials/ilsa/{task_name}"))[:participants or None]
    if not blocks:
        fail(f"no ILSA trials of task {task_name!r} under {root}")
    rows, walls = [], []
    for block in blocks:
        logs, k = [], 1
        while (block / f"trial{k}.mcap").is_file():  # the completed trials, in order
            logs.append(read_trial(block / f"trial{k}.mcap"))
            k += 1
        m, new, row = model, [], []
        for k, lg in enumerate(logs):
            row.append(agreement(m, norm, lg.steps))
            if k == len(logs) - 1:
                break
            new.append(v.prepare(records_from_dicts(lg.steps), task, Layout.from_dict(lg.metadata["layout"])))
            t0 = time.perf_counter()
            m, _ = incremental_update(m, norm, kin, new, v, seed=1000 + k, epochs=n_ep, train_config=tcfg)
            walls.append(time.perf_counter() - t0)
        log(f"  {block.parts[-4]}  " + "  ".join(f"t{k + 1} {a:.2f}" for k, a in enumerate(row)))
        rows.append(row)
    return np.array(rows), walls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--task", default="cereal")
    ap.add_argument("--model", default="study", help="'study' (its base checkpoint) or a model spec to pretrain")
    ap.add_argument("--variant", default="ilsa")
    ap.add_argument("--participants", type=at_least(0), default=0, help="the first N ILSA participants (0: all)")
    ap.add_argument("--finetune-lr", type=positive, default=None)
    ap.add_argument("--epochs", type=at_least(1), default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    try:
        scores, walls = agreement_curves(args.study, args.task, args.model, args.variant, args.participants,
                                         args.finetune_lr, args.epochs, log=lambda s: print(s, flush=True))
    except IlsaError as e:  # not a study, an unknown task or variant: one line
        fail(str(e))
    lr = "default" if args.finetune_lr is None else f"{args.finetune_lr:g}"
    ep = "default" if args.epochs is None else args.epochs
    print(f"{args.task} model {args.model} variant {args.variant} lr {lr} epochs {ep}, {len(scores)} participants: "
          "agreement " + "  ".join(f"t{k + 1} {a:.3f}" for k, a in enumerate(scores.mean(axis=0)))
          + f"  | update {np.mean(walls):.1f} s")


if __name__ == "__main__":
    run_script(main)

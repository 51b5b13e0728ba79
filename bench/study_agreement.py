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

from ilsa.arbitration import COSINE_THRESHOLD, POLICY_STILL, cosine
from ilsa.checkpoint import load_checkpoint
from ilsa.model import model_config_from_spec
from ilsa.policy import Policy
from ilsa.tasks import get_task
from ilsa.tasks.base import Layout
from ilsa.training import clone_config, incremental_update, pretrain
from ilsa.variants import get_variant
from study.logs.mcap_log import read_trial
from study.protocol import load_protocol
from study.session import _train_config, kinematic_data, records_from_dicts

TRIALS = 4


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


def layout_of(meta: dict) -> Layout:
    d = meta["layout"]
    return Layout(task=d["task"], seed=d["seed"], start_pos=tuple(d["start_pos"]),
                  objects={k: tuple(v) for k, v in d["objects"].items()}, params=d["params"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--task", default="cereal")
    ap.add_argument("--model", default="study", help="'study' (its base checkpoint) or a model spec to pretrain")
    ap.add_argument("--variant", default="ilsa")
    ap.add_argument("--participants", type=int, default=0, help="the first N ILSA participants (0: all)")
    ap.add_argument("--finetune-lr", type=float, default=None)
    ap.add_argument("--epochs", type=int, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    root = Path(args.study)
    proto = load_protocol(root / "protocol.toml")
    task = get_task(args.task)
    kin = kinematic_data(proto, args.task)
    tcfg = _train_config(proto)
    if args.finetune_lr is not None:
        tcfg = clone_config(tcfg, finetune_lr=args.finetune_lr)
    epochs = proto.finetune.epochs if args.epochs is None else args.epochs
    if args.model == "study":
        ck = load_checkpoint(root / "models" / "base" / f"{args.task}.pt")
        model, norm = ck.model, ck.normalizer
    else:
        t0 = time.perf_counter()
        model, norm, _ = pretrain(args.task, model_config_from_spec(args.model), seed=proto.pretrain.seed, data=kin,
                                  train_config=_train_config(proto, pretrain_steps=proto.pretrain.steps))
        print(f"pretrained {args.model} in {time.perf_counter() - t0:.0f} s", flush=True)
    variant = get_variant(args.variant)
    blocks = sorted(root.glob(f"participants/*/trials/ilsa/{args.task}"))
    if args.participants:
        blocks = blocks[:args.participants]
    if not blocks:
        raise SystemExit(f"error: no ILSA trials of task {args.task!r} under {root}")
    scores, walls = np.zeros((len(blocks), TRIALS)), []
    for i, block in enumerate(blocks):
        logs = [read_trial(block / f"trial{k}.mcap") for k in range(1, TRIALS + 1)]
        m, new = model, []
        for k, log in enumerate(logs):
            scores[i, k] = agreement(m, norm, log.steps)
            if k == TRIALS - 1:
                break
            new.append(variant.prepare(records_from_dicts(log.steps), task, layout_of(log.metadata)))
            t0 = time.perf_counter()
            m, _ = incremental_update(m, norm, kin, new, variant, seed=1000 + k, epochs=epochs, train_config=tcfg)
            walls.append(time.perf_counter() - t0)
        print(f"  {block.parts[-4]}  " + "  ".join(f"t{k + 1} {scores[i, k]:.2f}" for k in range(TRIALS)), flush=True)
    print(f"{args.task} model {args.model} variant {args.variant} lr {tcfg.finetune_lr:g} epochs {epochs}, "
          f"{len(blocks)} participants: agreement " + "  ".join(f"t{k + 1} {scores[:, k].mean():.3f}" for k in range(TRIALS))
          + f"  | update {np.mean(walls):.1f} s")


if __name__ == "__main__":
    main()

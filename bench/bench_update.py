"""Benchmark: one incremental update with the paper's recipe, fast path vs a plain PyTorch loop.

Recipe: 10 epochs (paper), lr 1e-4 (released), variant `ilsa` (transformer only trainable), data =
50 kinematic trajectories of the cereal task + 1 new trajectory (a kinematic trajectory of a held-out
layout, relabelled "corrected": the same size and kind of data a real corrected trajectory has).

- fast:  `ilsa.training.incremental_update` (pre-built window tensor, index_select batches, fused
         AdamW over the trainable parameters only);
- plain: the textbook loop on the same model, data, batch size, epochs and thread count: a
         `Dataset` that builds each sample's context window in `__getitem__`, a shuffling
         `DataLoader` with the default collate, `torch.optim.AdamW(model.parameters())`.

Also reports the FLOPs of one training step (`torch.utils.flop_counter.FlopCounterMode`), the
achieved FLOP/s of both loops, and the machine's matmul FLOP/s (square fp32 matmuls, same threads).

    python bench/bench_update.py [--config default] [--epochs 10] [--threads 0] [--skip-plain]
"""

from __future__ import annotations

import argparse
import copy
import platform
import time

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from torch.utils.flop_counter import FlopCounterMode

from ilsa.kinematic import Trajectory, generate_kinematic
from ilsa.losses import ilsa_loss
from ilsa.model import ActionModel, model_config_from_spec
from ilsa.normalization import Normalizer
from ilsa.tasks import get_task
from ilsa.training import auto_threads, get_train_config, incremental_update, set_trainable, update_data
from ilsa.variants import get_variant

from _common import at_least, emit, output_file, run_script


class WindowDataset(Dataset):
    """Per-sample windows built on access (the plain baseline)."""

    def __init__(self, trajs, normalizer, context, w_f_new: int):
        self.items = []
        for ti, t in enumerate(trajs):
            s = normalizer.normalize(t.states)
            for i in range(len(t)):
                self.items.append((s, t.user[i], t.actions[i], 1.0, 1.0 if ti < w_f_new else 0.0, i))
        self.context = context

    def __len__(self):
        return len(self.items)

    def __getitem__(self, k):
        s, u, a, wm, wf, i = self.items[k]
        idx = np.maximum(np.arange(i - self.context + 1, i + 1), 0)
        return (torch.tensor(s[idx]), torch.tensor(u), torch.tensor(a), torch.tensor(wm), torch.tensor(wf))


def plain_update(model, normalizer, kin, new, epochs, batch, lr, wd, seed, loss_weights):
    m = copy.deepcopy(model)
    set_trainable(m, "transformer")
    ds = WindowDataset(list(new) + list(kin), normalizer, m.config.context, w_f_new=len(new))
    g = torch.Generator().manual_seed(seed)
    dl = DataLoader(ds, batch_size=batch, shuffle=True, drop_last=True, generator=g)
    opt = torch.optim.AdamW(m.parameters(), lr=lr, weight_decay=wd)
    m.train()
    steps = 0
    for _ in range(epochs):
        for s, u, a, wm, wf in dl:
            a_m, a_f = m(s, u)
            loss, _ = ilsa_loss(a_m, a_f, a, u, wm, wf, loss_weights)
            opt.zero_grad()
            loss.backward()
            opt.step()
            steps += 1
    return m, steps


def step_flops(model, data, batch):
    m = copy.deepcopy(model)
    set_trainable(m, "transformer")
    m.train()
    s, u, a = data.states[:batch], data.user[:batch], data.actions[:batch]
    with FlopCounterMode(display=False) as fc:
        a_m, a_f = m(s, u)
        loss, _ = ilsa_loss(a_m, a_f, a, u, data.w_m[:batch], data.w_f[:batch])
        loss.backward()
    return fc.get_total_flops()


def matmul_flops(n=512, reps=30):
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 * reps / best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="default", help="model config name or NAME:field=value:... spec")
    ap.add_argument("--epochs", type=at_least(1), default=10)
    ap.add_argument("--threads", type=at_least(0), default=0, help="0 = ilsa.training.auto_threads()")
    ap.add_argument("--skip-plain", action="store_true")
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args()
    threads = args.threads or auto_threads()
    torch.set_num_threads(threads)
    tcfg = get_train_config("default")
    from dataclasses import replace
    tcfg = replace(tcfg, threads=threads)
    task = get_task("cereal")
    kin = generate_kinematic(task, n=50, seed=0)
    nt = generate_kinematic(task, n=1, seed=777).trajectories[0]
    new = [Trajectory(nt.states, nt.user, nt.actions, nt.phase, "corrected")]
    norm = Normalizer.fit(np.concatenate([t.states for t in kin]))
    torch.manual_seed(0)
    model = ActionModel(model_config_from_spec(args.config)).eval()
    load0 = __import__("os").getloadavg()[0]

    t0 = time.perf_counter()
    _, st = incremental_update(model, norm, kin, new, "ilsa", seed=0, epochs=args.epochs, train_config=tcfg)
    fast_s = time.perf_counter() - t0
    data, _ = update_data(norm, model.config.context, kin, new, get_variant("ilsa"), 0)
    flops = step_flops(model, data, tcfg.batch_size)
    res = {"config": args.config, "threads": threads, "load_avg_1min_at_start": load0, "epochs": args.epochs,
           "samples": st["samples"], "steps": st["steps"], "fast_wall_s": fast_s,
           "fast_ms_per_step": 1e3 * fast_s / st["steps"], "flops_per_step": flops,
           "fast_flops_per_s": flops * st["steps"] / fast_s}
    if not args.skip_plain:
        t0 = time.perf_counter()
        _, psteps = plain_update(model, norm, kin, new, args.epochs, tcfg.batch_size, tcfg.finetune_lr,
                                 tcfg.weight_decay, 0, tcfg.loss)
        plain_s = time.perf_counter() - t0
        res.update(plain_wall_s=plain_s, plain_steps=psteps, speedup=plain_s / fast_s,
                   plain_flops_per_s=flops * psteps / plain_s)
    res["matmul_flops_per_s"] = matmul_flops()
    res["fast_fraction_of_matmul"] = res["fast_flops_per_s"] / res["matmul_flops_per_s"]
    res["machine"] = f"{platform.machine()} {__import__('os').cpu_count()} cores, torch {torch.__version__}"
    emit(res, args.json)


if __name__ == "__main__":
    run_script(main)

"""Benchmark: one policy step (batch 1, context 10), `ilsa.policy.Policy.act` vs a plain loop.

- fast:  `Policy.act`: preallocated numpy context buffer shared with torch views, in-place
         normalisation, `torch.inference_mode`, 1 torch thread, last-token-only final block, the
         forward pass as a TorchScript trace of the model (its outputs bit for bit);
- plain: the textbook step: keep a Python list of the last 10 raw states, build the window with
         `torch.tensor(np.stack(...))`, normalise in torch, call the model under `torch.no_grad()`
         with the process's default thread count.

Wall time per step and, for the fast path, the calling thread's CPU time per step
(`time.thread_time`, which excludes time the OS scheduler gives to other processes) are reported.
Both run the same model on the same state sequence (a kinematic cereal trajectory, looped).

    python bench/bench_policy.py [--config default] [--steps 5000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

from ilsa.kinematic import generate_kinematic
from ilsa.model import ActionModel, get_model_config
from ilsa.normalization import Normalizer
from ilsa.policy import Policy
from ilsa.tasks import get_task

from _common import at_least, emit, output_file, run_script


def percentiles(ts):
    a = np.asarray(ts) * 1e3
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean())}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="default")
    ap.add_argument("--steps", type=at_least(1), default=5000)
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args()
    traj = generate_kinematic(get_task("cereal"), n=1, seed=0).trajectories[0]
    norm = Normalizer.fit(traj.states)
    torch.manual_seed(0)
    model = ActionModel(get_model_config(args.config)).eval()
    pol = Policy(model, norm)
    states, users = traj.states, traj.user
    n = len(states)
    default_threads = torch.get_num_threads()

    def run_fast():
        ts, cpu = [], []
        pol.reset()
        for k in range(args.steps):
            i = k % n
            c0 = time.thread_time()
            t0 = time.perf_counter()
            pol.act(states[i], users[i])
            ts.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        return ts, cpu

    c = torch.as_tensor(norm.center)
    h = torch.as_tensor(norm.half_range)

    def run_plain():
        ts = []
        hist = []
        for k in range(args.steps):
            i = k % n
            t0 = time.perf_counter()
            hist.append(states[i])
            hist = hist[-10:]
            window = [hist[0]] * (10 - len(hist)) + hist
            x = (torch.tensor(np.stack(window)) - c) / h
            with torch.no_grad():
                a_m, a_f = model(x.unsqueeze(0), torch.tensor(users[i]).unsqueeze(0))
            a_m.numpy(), a_f.numpy()
            ts.append(time.perf_counter() - t0)
        return ts

    run_fast()  # warm-up
    run_plain()
    fast_wall, fast_cpu = run_fast()
    res = {"config": args.config, "steps": args.steps, "load_avg_1min_at_start": os.getloadavg()[0],
           "fast": percentiles(fast_wall), "fast_thread_cpu": percentiles(fast_cpu), "plain": percentiles(run_plain()),
           "plain_threads": default_threads,
           "machine": f"{platform.machine()} {os.cpu_count()} cores, torch {torch.__version__}"}
    res["speedup_p50"] = res["plain"]["p50_ms"] / res["fast"]["p50_ms"]
    emit(res, args.json)


if __name__ == "__main__":
    run_script(main)

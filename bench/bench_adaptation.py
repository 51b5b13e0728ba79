"""Diagnostic: how far one incremental update moves the policy toward a new trajectory, per variant.

A cereal model is pretrained with the default recipe (seed 0). The "new" trajectory is a held-out
kinematic trajectory whose first phase is replaced by a detour: a_r = straight down at full speed,
a_u = (0, 0, -0.9). After one update (10 epochs, paper recipe) with each variant, the mean squared
error of a_f and a_m against the detour's a_r on the detour's own states is reported (lower = the
variant adopted the correction). Seeds fixed; numbers depend on the thread count recorded.

    python bench/bench_adaptation.py [--variants ilsa,C1,C2,B2]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from ilsa.kinematic import Trajectory, generate_kinematic
from ilsa.model import get_model_config
from ilsa.tasks import get_task
from ilsa.training import build_windows, incremental_update, pretrain
from ilsa.variants import VARIANTS

from _common import emit, names_of, output_file, run_script


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--variants", type=names_of(VARIANTS), default="ilsa,C1,C2,B2")
    ap.add_argument("--json", type=output_file, default=None)
    args = ap.parse_args()
    task = get_task("cereal")
    kin = generate_kinematic(task, seed=0)
    model, norm, _ = pretrain("cereal", get_model_config("default"), seed=0, data=kin)
    nt = generate_kinematic(task, n=1, seed=777).trajectories[0]
    first = nt.phase == 0
    a, u = nt.actions.copy(), nt.user.copy()
    a[first] = np.array([0, 0, -1, 0, 0, 0], np.float32)
    u[first] = np.array([0, 0, -0.9], np.float32)
    new = Trajectory(nt.states, u, a, nt.phase, "corrected")
    w, ut, at = build_windows([new], norm, model.config.context), torch.from_numpy(u), torch.from_numpy(a)
    sel = torch.from_numpy(first)

    def err(m):
        with torch.no_grad():
            a_m, a_f = m(w, ut)
        return {"a_f_mse": float(((a_f - at) ** 2).sum(1)[sel].mean()),
                "a_m_mse": float(((a_m - at) ** 2).sum(1)[sel].mean())}

    out = {"load_avg_1min_at_start": os.getloadavg()[0], "pretrained": err(model)}
    for v in args.variants.split(","):
        t0 = time.perf_counter()
        m2, st = incremental_update(model, norm, kin, [new], v, seed=0)
        out[v] = {**err(m2), "wall_s": time.perf_counter() - t0, "threads": st.get("threads")}
    emit(out, args.json)


if __name__ == "__main__":
    run_script(main)

"""Each ablation variant's last model on layouts unlike the ablation's: does what C1/C2 forget cost
time in closed loop? (docs/bench/e2e.md, round 14)

The paper explains why updating the heads (C1, C2) or dropping the kinematic data (B1) did worse:
those variants "performed poorly on task layouts that are highly dissimilar to previously seen
scenarios" (§IV-B). `bench/ablation_retention.py` measures the forgetting offline (a_f's error on
held-out kinematic trajectories). This script measures it in closed loop. For every experiment and
variant of an ablation it loads the model the variant ran trial 4 with (the update after trial 3;
`static` and trial-1 share the base model) and runs the experiment's simulated researcher on `--n`
held-out layouts of one family, without updating:

- `open`: an open table, no shelf (the pretraining scene: cup and bowl anywhere on the table, the
  bowl clear of the straight way), the kind of layout the base model was trained on and the
  fine-tuning never saw;
- `scene`: new layouts of the study scene (the cup under a shelf), as in the ablation's own trials.

Layout j and its trial seed are the same for every variant of an experiment (common random
numbers), so the variants are compared pairwise on the same trials.

    python bench/ablation_transfer.py ABLATION [--family open|scene] [--n 4] [--seed 7100] [--json OUT]

Prints per variant the mean (± SD over all trials) and median completion time, the successes and
time-outs (a time-out counts its 300 s), and the paired difference to ILSA (mean, median, Wilcoxon
signed-rank p over the experiment x layout pairs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from _common import at_least, output_file, run_script, simulated_sessions
from ilsa.arbitration import Arbiter
from ilsa.exceptions import IlsaError
from ilsa.geometry import Box
from ilsa.policy import Policy
from ilsa.tasks import cereal, get_task
from ilsa.tasks.base import Layout
from ilsa.trial import run_trial
from study.management import open_study
from study.session import make_robot, model_dir_name, updates_model

FAMILIES = ("open", "scene")
HAND = 0.07
"""[m] how far the hand and a held cup reach around the tool point: the margin by which the straight
reach and carry of an `open` layout must miss the bowl (the participant's route keeps the shelf's
board at the same distance, `ilsa.tasks.cereal`)."""


def held_out_layouts(task_name: str, family: str, seed: int, n: int) -> list[Layout]:
    """`n` layouts of `family` from `seed`: `scene` = the task's study scene; `open` = the pretraining
    sampler's cup and bowl with the bowl stood on the table (a pretraining layout may hold it in
    mid-air, where a real bowl cannot stand), kept only where the straight reach from the start to
    the cup and the straight carry from the cup to the pour point clear the bowl by the hand's
    `HAND` (on the table the bowl is an obstacle; the kinematic data go straight through it)."""
    task = get_task(task_name)
    if family == "scene":
        return task.sample_layouts(seed, n)
    if task_name != "cereal":
        raise IlsaError(f"--family open is defined for the cereal task only; got {task_name!r}")
    out = []
    for lay in task.sample_layouts(seed, 50 * n, pretraining=True):
        bowl, cup = np.array(lay.objects["bowl"]), np.array(lay.objects["cup"])
        bowl[2] = cereal.BOWL_HALF_HEIGHT  # on the table
        if np.hypot(*(bowl - cup)[:2]) < cereal.CUP_RADIUS + cereal.BOWL_RADIUS + cereal.PRETRAIN_GAP:
            continue  # they would overlap
        lay = Layout(task=lay.task, seed=lay.seed, start_pos=lay.start_pos,
                     objects={**lay.objects, "bowl": tuple(map(float, bowl))}, params=dict(lay.params))
        r, h = cereal.BOWL_RADIUS, cereal.BOWL_HALF_HEIGHT
        keep_out = Box("bowl", tuple(bowl), (r, r, h)).inflated(HAND)
        if keep_out.segment_hits(np.array(lay.start_pos), cup) or keep_out.segment_hits(cup, task.pour_pos(lay)):
            continue
        out.append(lay)
        if len(out) == n:
            return out
    raise IlsaError(f"could not draw {n} open-table layouts from seed {seed}")


def transfer(root: str, family: str, n: int, seed: int, max_time_s: float | None = None) -> list[dict]:
    """One row per (experiment, variant, held-out layout) trial; `max_time_s`: the time-out of each
    trial (default: the protocol's)."""
    study = open_study(root)
    protocol, paths = study.protocol, study.paths
    if protocol.study.kind != "ablation":
        raise IlsaError(f"{root!r} is a {protocol.study.kind} study; this probe reads an ablation")
    robots: dict = {}
    rows = []
    for state, operator in simulated_sessions(study):
        pid = state["participant"]
        for block in state["blocks"]:
            if max(block["completed"], default=0) < block["trials"]:
                continue  # an unfinished experiment has no trial-4 model yet
            tname, k = block["task"], block["trials"]
            if updates_model(block):
                path = paths.update_checkpoint(pid, model_dir_name(block), tname, k - 1)
            else:
                path = paths.base_model(tname)
            policy = Policy.from_checkpoint(path)
            if tname not in robots:
                robots[tname] = make_robot(protocol, tname)
            robot, task = robots[tname], get_task(tname)
            base_seed = seed + 1000 * int(block["experiment"])
            for j, lay in enumerate(held_out_layouts(tname, family, base_seed, n)):
                res = run_trial(robot, task, lay, block["condition"], operator, policy=policy, seed=base_seed + j,
                                max_time_s=protocol.tasks.timeout_s if max_time_s is None else max_time_s,
                                arbiter=Arbiter(None, float(robot.control_dt)))
                s = res.summary
                rows.append({"experiment": int(block["experiment"]), "variant": block["variant"], "layout": j,
                             "layout_seed": int(lay.seed), "trial_seed": base_seed + j,
                             "model": str(path.relative_to(paths.root)), "completion_time_s": float(s.completion_time_s),
                             "success": bool(s.success), "timed_out": bool(s.timed_out),
                             "pauses": int(s.pauses), "overrides": int(s.overrides)})
    if not rows:
        raise IlsaError(f"no finished experiment of the simulated researcher in {root!r}")
    return rows


def report(rows: list[dict]) -> list[str]:
    by = defaultdict(dict)
    for r in rows:
        by[r["variant"]][(r["experiment"], r["layout"])] = r
    ref = by.get("ilsa", {})
    lines = ["| variant | mean ± SD [s] | median [s] | successes | time-outs | pauses | - ILSA, paired: mean, median [s] | Wilcoxon p | n |",
             "|---|---|---|---|---|---|---|---|---|"]
    for v in sorted(by, key=lambda v: np.mean([r["completion_time_s"] for r in by[v].values()])):
        rs = list(by[v].values())
        t = np.array([r["completion_time_s"] for r in rs])
        keys = sorted(set(by[v]) & set(ref))
        d = np.array([by[v][q]["completion_time_s"] - ref[q]["completion_time_s"] for q in keys])
        if v == "ilsa" or not len(d):
            diff, p = "", ""
        else:
            diff = f"{d.mean():+.1f}, {np.median(d):+.1f}"
            p = f"{wilcoxon(np.round(d, 9)).pvalue:.3g}" if np.any(np.round(d, 9) != 0) else "1"
        lines.append(f"| {v} | {t.mean():.1f} ± {t.std(ddof=1) if len(t) > 1 else 0:.1f} | {np.median(t):.1f} | "
                     f"{sum(r['success'] for r in rs)} of {len(rs)} | {sum(r['timed_out'] for r in rs)} | "
                     f"{np.mean([r['pauses'] for r in rs]):.1f} | {diff} | {p} | {len(rs)} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ablation", help="an ablation directory (`ilsa-study ablation`)")
    ap.add_argument("--family", default="open", choices=FAMILIES)
    ap.add_argument("--n", type=at_least(1), default=4, help="held-out layouts per experiment")
    ap.add_argument("--seed", type=at_least(0), default=7100, help="layouts and trial seeds (not the ablation's)")
    ap.add_argument("--json", type=output_file, default="", help="write every trial here")
    a = ap.parse_args()
    if not 1 <= a.n <= 100:
        print(f"error: --n must be in 1..100; got {a.n}", file=sys.stderr)
        sys.exit(2)
    t0 = time.perf_counter()
    try:
        rows = transfer(a.ablation, a.family, a.n, a.seed)
    except IlsaError as e:  # not an ablation, a damaged state or checkpoint: one line
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print("\n".join(report(rows)))
    print(f"{len(rows)} trials ({a.family}, {a.n} per experiment and variant) in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    run_script(main)

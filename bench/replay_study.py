"""Replay every simulated shared-autonomy trial of a study with the models it used (docs/bench/e2e.md).

A change to the simulated participant, the arbitration or the simulator changes every later trial
of a study twice over: directly, and through the models the changed trials train. Re-running the
study mixes the two, and one study's chaotic course is noise the size of the effect sought. This
script removes the second path: trial k of each block is run again with the checkpoint the study
loaded for it (the base model, or the update after trial k - 1), the same layout, the same trial
seed and the same simulated participant, under whatever code is on `sys.path`. Replayed under the
code that ran the study, the times are the logged ones; under a change, the paired differences
measure the change alone.

    python bench/replay_study.py STUDY [--tasks cereal,pill] [--conditions static,ilsa]
        [--json OUT.json] [--against BASE.json]

To compare a change with the code before it, replay once under the old tree and once under the new:

    git worktree add /tmp/base HEAD && PYTHONPATH=/tmp/base python bench/replay_study.py D --json base.json
    python bench/replay_study.py D --json new.json --against base.json

Prints per task, condition and trial the mean completion time, the % change from trial 1 to the last and, with
`--against`, the paired difference per trial over all trials (mean, median, Wilcoxon signed-rank p)
and the slowest trial of each run. Only trials of the simulated participant can be replayed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from scipy.stats import wilcoxon

from ilsa.arbitration import Arbiter
from ilsa.conditions import CONDITIONS
from ilsa.exceptions import IlsaError
from ilsa.policy import Policy
from ilsa.tasks import TASKS, get_task
from ilsa.trial import run_trial
from _common import fail, names_of, output_file, run_script, simulated_sessions
from study.management import open_study
from study.session import (
    make_robot,
    model_dir_name,
    trial_seed_of,
    updates_model,
)

COUNTS = ("pauses", "overrides", "contacts", "pause_steps", "override_steps")
"""Per-trial counts (`ilsa.records.TrialSummary`) kept beside the completion time."""


def replay(root: str, tasks: set[str], conditions: set[str]) -> list[dict]:
    """One row per replayed trial: participant, task, condition, variant, experiment, trial, the
    model's SHA-256 (`model_hash`, `ilsa.checkpoint.model_sha256`, as in the trial's log),
    completion time, success and `COUNTS`."""
    study = open_study(root)
    protocol, paths = study.protocol, study.paths
    robots: dict = {}
    rows = []
    for state, operator in simulated_sessions(study):
        pid = state["participant"]
        for bi, block in enumerate(state["blocks"]):
            if block["condition"] not in conditions or block["task"] not in tasks:
                continue
            task = get_task(block["task"])
            layouts = task.sample_layouts(block["layout_seed"], block["trials"])
            if block["task"] not in robots:
                robots[block["task"]] = make_robot(protocol, block["task"])
            robot = robots[block["task"]]
            for k in sorted(block["completed"]):
                if updates_model(block) and k > 1:  # the update after trial k - 1
                    path = paths.update_checkpoint(pid, model_dir_name(block), block["task"], k - 1)
                else:
                    path = paths.base_model(block["task"])
                shared = block["condition"] != "teleop"
                policy = Policy.from_checkpoint(path) if shared else None
                res = run_trial(robot, task, layouts[k - 1], block["condition"], operator, policy=policy,
                                seed=trial_seed_of(state, bi, k), max_time_s=protocol.tasks.timeout_s,
                                arbiter=Arbiter(None, float(robot.control_dt)) if shared else None)
                s = res.summary
                rows.append({"participant": pid, "task": block["task"], "condition": block["condition"],
                             "variant": block["variant"], "experiment": block["experiment"], "trial": k,
                             "model_hash": policy.model_hash if policy is not None else None,
                             "completion_time_s": float(s.completion_time_s), "success": bool(s.success),
                             **{f: int(getattr(s, f)) for f in COUNTS}})
    return rows


def _key(r: dict) -> tuple:
    return r["participant"], r["task"], r["condition"], r["variant"], r["experiment"], r["trial"]


def report(rows: list[dict], base: list[dict] | None) -> None:
    old = {_key(r): r["completion_time_s"] for r in base} if base else {}
    groups = sorted({(r["task"], r["condition"], r["variant"]) for r in rows}, key=str)
    for task, cond, variant in groups:
        g = [r for r in rows if (r["task"], r["condition"], r["variant"]) == (task, cond, variant)]
        trials = sorted({r["trial"] for r in g})
        mean = {k: float(np.mean([r["completion_time_s"] for r in g if r["trial"] == k])) for k in trials}
        last = trials[-1]  # the protocol's last trial (the paper's 4)
        change = f"{100 * (mean[last] / mean[1] - 1):+.1f} %" if 1 in mean and last > 1 else ""
        label = cond if cond != "ilsa" or not variant or variant == "ilsa" else f"{cond}/{variant}"
        line = f"{task:7s} {label:10s} " + " ".join(f"{mean[k]:6.1f}" for k in trials) + f"  t1->t{last} {change}"
        line += f"  slowest {max(r['completion_time_s'] for r in g):.1f} s"
        pairs = [(r["completion_time_s"], old[_key(r)]) for r in g if _key(r) in old]
        if pairs:
            new_t, old_t = np.array(pairs).T
            d = new_t - old_t
            p = wilcoxon(new_t, old_t).pvalue if np.any(d != 0) else 1.0
            line += (f"  | vs base (n={len(d)}): mean {d.mean():+.1f} s, median {np.median(d):+.1f} s, "
                     f"Wilcoxon p={p:.3f}, base slowest {old_t.max():.1f} s")
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("study", help="study directory (init + simulate)")
    ap.add_argument("--tasks", type=names_of(TASKS), default="cereal,pill")
    ap.add_argument("--conditions", type=names_of(CONDITIONS), default="static,ilsa", help="subset of teleop,static,ilsa")
    ap.add_argument("--json", type=output_file, default="", help="write every replayed trial here")
    ap.add_argument("--against", default="", help="a --json file of the same study replayed under other code")
    a = ap.parse_args()
    base = None
    if a.against:
        try:
            with open(a.against) as f:
                base = json.load(f)
        except OSError as e:  # a file-system refusal (missing, unreadable): exit 1, as the ilsa-study CLI's
            print(f"error: cannot read --against {a.against!r}: {e.strerror or e}", file=sys.stderr)
            sys.exit(1)
        except ValueError as e:  # not JSON: a project error, exit 2
            fail(f"cannot read --against {a.against!r}: {e}")
    t0 = time.perf_counter()
    try:
        rows = replay(a.study, set(a.tasks.split(",")), set(a.conditions.split(",")))
    except IlsaError as e:  # not a study, a damaged state file, an unknown name: one line
        fail(str(e))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    report(rows, base)
    print(f"{len(rows)} trials replayed in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    run_script(main)

"""Where a study's trial time goes: seconds per phase, region and executed mode, from the logs (docs/bench/e2e.md).

For each task, condition and trial number, the mean over participants of the seconds spent in each
phase with the robot executing the policy (robot), standing paused (paused), executing the user's
override (user) or without input (idle), split by where the tool centre point was:

- `under`: below an obstacle box and within its x-y footprint (cereal: under the shelf's board);
- `target`: within `--near` of the phase target (the final approach: grasps, the pour);
- `transit`: anywhere else.

Reads only the MCAP trial logs (`study.logs.mcap_log`), so it works on any finished study. A log
that had to be recovered (cut by a crash or damaged) is skipped and named on stderr: its steps may
be incomplete (`analyze` still counts one whose summary survived).
The time is the sum of the logged steps' intervals: within a step or two of `completion_time_s`.

    python bench/study_time_budget.py STUDY [--tasks cereal,pill] [--conditions static,ilsa]
        [--trials 1,4] [--near 0.06] [--summary]

`--summary` prints one row per task, condition and trial instead: the mean time and the seconds
per mode, with the paused seconds split by region.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from _common import fail, names_of, positive, run_script
from ilsa.conditions import CONDITIONS
from ilsa.exceptions import DataError
from ilsa.tasks import TASKS, get_task
from ilsa.state import SLICES
from ilsa.tasks.base import Layout
from study.logs.mcap_log import iter_trial_logs, read_trial

MODES = ("robot", "paused", "user", "idle")
REGIONS = ("under", "target", "transit")


def region(pos: np.ndarray, target: np.ndarray, boxes: list, near: float) -> str:
    for b in boxes:
        c, h = np.asarray(b.center, float), np.asarray(b.half, float)
        if pos[2] < c[2] - h[2] and np.all(np.abs(pos[:2] - c[:2]) <= h[:2]):
            return "under"
    return "target" if float(np.linalg.norm(pos - target)) < near else "transit"


def budget(study: str | Path, tasks: list[str], conditions: list[str], trials: list[int],
           near: float = 0.06) -> tuple[dict, collections.Counter]:
    """(seconds summed over trials per (task, condition, trial, phase, region, mode), number of
    trials per (task, condition, trial)) over the study's user-study trial logs."""
    secs: dict = collections.defaultdict(float)
    n: collections.Counter = collections.Counter()
    for path in iter_trial_logs(Path(study)):
        try:
            log = read_trial(path)
        except DataError as e:
            print(f"skipped: {e}", file=sys.stderr)
            continue
        if log.recovered or log.summary is None:  # its steps may be incomplete
            print(f"skipped: {path} (cut or damaged: its steps may be incomplete)", file=sys.stderr)
            continue
        m = log.metadata
        if (m["task"] not in tasks or m["condition"] not in conditions or m["trial"] not in trials
                or m.get("study_kind") == "ablation"):
            continue
        task = get_task(m["task"])
        boxes = task.obstacles(Layout.from_dict(m["layout"]))
        key = (m["task"], m["condition"], m["trial"])
        n[key] += 1
        steps = log.steps
        for prev, s in zip(steps, steps[1:]):
            r = region(np.asarray(s["ee_pos"], float), np.asarray(s["state"][SLICES["target_pos"]], float), boxes, near)
            secs[key + (s["phase"], r, s["executed"])] += s["t"] - prev["t"]
    return secs, n


def trial_numbers(text: str) -> list[int]:
    """`--trials 1,4` as [1, 4]; anything but comma-separated trial numbers >= 1 is a usage error."""
    try:
        trials = [int(k) for k in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated trial numbers, e.g. 1,4") from None
    if any(k < 1 for k in trials):
        raise argparse.ArgumentTypeError(f"{text!r}: trial numbers start at 1")
    return trials


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--tasks", type=names_of(TASKS), default="cereal,pill")
    ap.add_argument("--conditions", type=names_of(CONDITIONS), default="static,ilsa")
    ap.add_argument("--trials", type=trial_numbers, default="1,4", help="trial numbers, comma-separated")
    ap.add_argument("--near", type=positive, default=0.06, help="[m] distance to the phase target counted as 'target'")
    ap.add_argument("--summary", action="store_true", help="one row per task, condition and trial")
    args = ap.parse_args()
    if not (Path(args.study) / "study.json").is_file():
        fail(f"{args.study!r} is not a study directory (no study.json)")
    secs, n = budget(args.study, args.tasks.split(","), args.conditions.split(","),
                     args.trials, args.near)
    if not n:
        fail(f"no user-study trials of tasks {args.tasks} under conditions {args.conditions} in "
                         f"{args.study} (ablation trials are not counted)")
    if args.summary:
        print("| task | condition | trial | n | time | " + " | ".join(MODES) + " | "
              + " | ".join(f"paused {r}" for r in REGIONS) + " |")
        print("|---" * (5 + len(MODES) + len(REGIONS)) + "|")
        for key in sorted(n):
            k = n[key]

            def tot(mode=None, reg=None):
                return sum(v for p, v in secs.items() if p[:3] == key and (mode is None or p[5] == mode)
                           and (reg is None or p[4] == reg)) / k
            print(f"| {key[0]} | {key[1]} | {key[2]} | {k} | {tot():.1f} | "
                  + " | ".join(f"{tot(m):.1f}" for m in MODES) + " | "
                  + " | ".join(f"{tot('paused', r):.1f}" for r in REGIONS) + " |")
        return
    print("mean seconds per trial; columns: " + ", ".join(f"{r}: " + "/".join(MODES) for r in REGIONS))
    for key in sorted(n):
        k = n[key]
        phases = sorted({p[3] for p in secs if p[:3] == key})
        total = sum(v for p, v in secs.items() if p[:3] == key) / k
        print(f"\n{key[0]} {key[1]} trial {key[2]} (n = {k}, {total:.1f} s)")
        print("| phase | " + " | ".join(f"{r} {m}" for r in REGIONS for m in MODES) + " |")
        print("|---" * (1 + len(REGIONS) * len(MODES)) + "|")
        for ph in phases:
            cells = [f"{secs[key + (ph, r, m)] / k:.1f}" for r in REGIONS for m in MODES]
            print(f"| {ph} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    run_script(main)

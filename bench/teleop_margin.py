"""How much slower teleoperation would have to be for the pooled ILSA-vs-teleoperation test to find
ILSA faster, ILSA's trials unchanged (docs/bench/e2e.md, round 21).

Reads an analysis's trials.csv (`ilsa-study analyze`), pairs every participant's ILSA and
teleoperation trials of one task by trial number (the participants who ran both), adds a shift in
seconds to every teleoperation time, and prints for each shift the mean ILSA - teleop difference
and the pooled Wilcoxon signed-rank p that `analyze` would report (`analysis.stats.wilcoxon_arrays`),
then the smallest shift on the grid at which ILSA is faster with p < --alpha.

    python bench/teleop_margin.py data/full_study/analysis/trials.csv [--task cereal] [--max-shift 20] [--step 1]
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from _common import at_least, fail, names_of, positive, run_script
from analysis.stats import paired_table, wilcoxon_arrays
from ilsa.tasks import TASKS

NEEDED = ("participant", "condition", "task", "trial", "completion_time_s")


def paired_times(trials: pd.DataFrame, task: str) -> tuple[np.ndarray, np.ndarray]:
    """(ILSA, teleop) completion times (n,) each, paired by participant and trial as `analyze` pairs
    them (`analysis.stats.paired_table`), in participant then trial order."""
    wide = paired_table(trials[trials["task"] == task], "completion_time_s", "condition", "participant",
                        "ilsa", "teleop", pair_by=["trial"]).sort_index()
    return wide["ilsa"].to_numpy(float), wide["teleop"].to_numpy(float)


def margin_rows(ilsa: np.ndarray, teleop: np.ndarray, shifts: np.ndarray) -> list[dict]:
    """One row per shift [s]: the mean ILSA - (teleop + shift) and the pooled test's p."""
    rows = []
    for s in shifts:
        row = wilcoxon_arrays(ilsa, teleop + s, comparison=f"ilsa vs teleop + {s:g} s")
        rows.append({"shift_s": float(s), "mean_diff_s": float(np.mean(ilsa - teleop - s)), "p": row["p_value"]})
    return rows


def first_met(rows: list[dict], alpha: float) -> dict | None:
    """The first row (smallest shift) where ILSA is faster with p < alpha, or None."""
    return next((r for r in rows if r["mean_diff_s"] < 0 and r["p"] < alpha), None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials_csv", help="an analysis's trials.csv")
    ap.add_argument("--task", type=names_of(TASKS, many=False), default="cereal")
    ap.add_argument("--max-shift", type=at_least(0.0, float), default=20.0, help="[s] the largest shift tried")
    ap.add_argument("--step", type=positive, default=1.0, help="[s] the grid's step")
    ap.add_argument("--alpha", type=positive, default=0.001, help="the check's level (issue 5: 0.001)")
    args = ap.parse_args()
    trials = pd.read_csv(args.trials_csv)
    missing = [c for c in NEEDED if c not in trials.columns]
    if missing:
        fail(f"{args.trials_csv} has no column {', '.join(map(repr, missing))}; is it an analysis's trials.csv?")
    ilsa, teleop = paired_times(trials, args.task)
    if not ilsa.size:
        fail(f"no participant of {args.trials_csv} ran both ilsa and teleop on {args.task}")
    print(f"{args.task}: {ilsa.size} pairs; ILSA {ilsa.mean():.2f} s, teleop {teleop.mean():.2f} s")
    rows = margin_rows(ilsa, teleop, np.arange(0.0, args.max_shift + args.step / 2, args.step))
    for r in rows:
        print(f"teleop + {r['shift_s']:5.1f} s: ILSA - teleop {r['mean_diff_s']:+7.2f} s, pooled Wilcoxon p = {r['p']:.2g}")
    met = first_met(rows, args.alpha)
    print(f"smallest shift with ILSA faster at p < {args.alpha:g}: "
          + (f"{met['shift_s']:g} s ({100 * met['shift_s'] / teleop.mean():.0f} % of teleop's mean)" if met
             else f"none up to {args.max_shift:g} s"))


if __name__ == "__main__":
    run_script(main)

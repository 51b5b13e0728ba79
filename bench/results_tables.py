"""Per condition x task x trial: completion time (mean, median), pauses, overrides, contacts, the
share of steps paused and unsuccessful trials, from an analysis's trials.csv (the mechanism table
of docs/results.md).

    python bench/results_tables.py data/full_study/analysis/trials.csv
"""

from __future__ import annotations

import argparse

import pandas as pd

from _common import fail, run_script


def mechanism_table(trials: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Means of the interaction counts and the completion time per group of `by` (a new frame)."""
    g = trials.groupby(by)
    out = g[["completion_time_s", "pauses", "overrides", "contacts"]].mean().round(1)
    out.columns = ["mean time [s]", "pauses", "overrides", "contacts"]
    if "pause_steps" in trials and trials["pause_steps"].notna().all():
        share = (100 * trials["pause_steps"] / trials["steps"]).rename("share")
        out["paused [% of steps]"] = share.groupby([trials[c] for c in by]).mean().round(1)
    out["median time [s]"] = g["completion_time_s"].median().round(1)
    out["unsuccessful"] = g["success"].apply(lambda s: int((~s.astype(bool)).sum()))
    out["n"] = g.size()
    return out.reset_index()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials_csv")
    ap.add_argument("--by", default="task,condition,trial", help="grouping columns (ablation: task,variant,trial)")
    args = ap.parse_args()
    trials = pd.read_csv(args.trials_csv)
    by = [c.strip() for c in args.by.split(",")]
    missing = [c for c in by if c not in trials.columns]
    if missing:
        fail(f"--by {args.by!r}: no column {', '.join(map(repr, missing))} in {args.trials_csv}; "
             f"columns: {', '.join(trials.columns)}")
    print(mechanism_table(trials, by).to_markdown(index=False))


if __name__ == "__main__":
    run_script(main)

"""The same study under several seeds, side by side: how far each acceptance check and key finding
moves when only the participants and layouts are drawn again (the replicates of docs/results.md).

    python bench/replicates.py data/full_study data/study_seed2 data/study_seed3
    python bench/replicates.py data/ablation data/ablation_seed2 --ablation

Each argument is a study directory whose `analysis/` `ilsa-study analyze` wrote (or an analysis
directory itself). A column per study, labelled with its folder and seed; the last column counts
the studies where the check is met. It reads only what `analyze` wrote and changes nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from _common import run_script


def usage_error(msg: str) -> None:
    """One line on stderr, exit code 2."""
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(2)


NEEDED = {"checks.csv": ("check", "task", "value", "met"), "key_findings.csv": ("finding", "task", "paper", "study", "unit")}
"""The files of an analysis this script reads, with the columns it needs."""
ABLATION = ("summary_ablation.csv", ("task", "variant", "trial", "mean"))


def analysis_dir(path: Path) -> Path:
    """`path/analysis` when it holds one, else `path` itself; a usage error when neither has checks.csv."""
    for cand in (path / "analysis", path):
        if (cand / "checks.csv").is_file():
            return cand
    usage_error(f"no checks.csv in {str(path)!r} or its analysis/ (run `ilsa-study analyze` on the study first)")
    raise AssertionError("unreachable")


def check_files(out: Path, needed: dict[str, tuple[str, ...]]) -> None:
    """A usage error naming the first file of `needed` that is missing, unreadable or lacks a column."""
    for name, columns in needed.items():
        try:
            header = pd.read_csv(out / name, nrows=0).columns
        except (OSError, ValueError) as e:
            usage_error(f"cannot read {str(out / name)!r}: {e}")
        missing = [c for c in columns if c not in header]
        if missing:
            usage_error(f"{str(out / name)!r} lacks the column(s) {', '.join(missing)} (written by another version?)")


def label(path: Path, out: Path) -> str:
    """The study folder's name and the study's seed (study.json next to or above the analysis):
    given an analysis directory itself, the name of the study above it, not of `analysis/`."""
    for cand in (path / "study.json", out.parent / "study.json"):
        try:
            seed = json.loads(cand.read_text())["seed"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        return f"{cand.parent.resolve().name} (seed {seed})"
    return path.name


def _met(v: object) -> bool | None:
    s = str(v).strip().lower()
    return {"true": True, "false": False}.get(s)


def checks_table(outs: dict[str, Path]) -> pd.DataFrame:
    """Rows: (check, task); a column per study with 'value (met/not)'; 'met' = k of n."""
    cols, met = {}, {}
    for name, out in outs.items():
        c = pd.read_csv(out / "checks.csv", dtype=str, keep_default_na=False)
        key = list(zip(c["check"], c["task"]))
        cols[name] = pd.Series([f"{v} ({'met' if _met(m) else 'not met' if _met(m) is False else '?'})"
                                for v, m in zip(c["value"], c["met"])], index=pd.MultiIndex.from_tuples(key))
        met[name] = pd.Series([_met(m) is True for m in c["met"]], index=pd.MultiIndex.from_tuples(key))
    table = pd.DataFrame(cols)
    hits = pd.DataFrame(met).reindex(table.index).fillna(False)
    table["met"] = [f"{int(r.sum())} of {len(outs)}" for _, r in hits.iterrows()]
    table.index.names = ["check", "task"]
    return table.reset_index()


def findings_table(outs: dict[str, Path]) -> pd.DataFrame:
    """The key findings (paper against study) with a column per study."""
    cols, paper = {}, None
    for name, out in outs.items():
        k = pd.read_csv(out / "key_findings.csv", dtype=str, keep_default_na=False)
        idx = pd.MultiIndex.from_tuples(list(zip(k["finding"], k["task"], k["unit"])))
        cols[name] = pd.Series(list(k["study"]), index=idx)
        if paper is None:
            paper = pd.Series(list(k["paper"]), index=idx)
    table = pd.DataFrame(cols)
    table.insert(0, "paper", paper.reindex(table.index))
    table = table[~(table.drop(columns="paper") == "n/a").all(axis=1)]
    table.index.names = ["finding", "task", "unit"]
    return table.reset_index()


def ablation_table(outs: dict[str, Path]) -> pd.DataFrame:
    """Per study and trial from 2 on (trial 1 runs the same base model for every variant): ILSA's
    mean, its rank among the variants and the fastest variant."""
    rows = []
    for name, out in outs.items():
        s = pd.read_csv(out / "summary_ablation.csv")
        for (task, trial), g in s[s["trial"] >= 2].groupby(["task", "trial"]):
            g = g.sort_values("mean").reset_index(drop=True)
            hit = g.index[g["variant"] == "ilsa"]
            ilsa = float(g.loc[hit[0], "mean"]) if len(hit) else None
            best = g.loc[g["mean"] == g.loc[0, "mean"], "variant"]  # a tie names every variant in it
            rows.append({"study": name, "task": task, "trial": int(trial),
                         "ilsa mean [s]": round(ilsa, 1) if ilsa is not None else None,
                         # as `analyze` ranks (method "min"): tied variants share the best rank
                         "ilsa rank": f"{int((g['mean'] < ilsa).sum()) + 1} of {len(g)}" if ilsa is not None else "n/a",
                         "fastest": f"{', '.join(best)} ({g.loc[0, 'mean']:.1f} s)"})
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="+", type=Path, help="study directories (or their analysis directories)")
    ap.add_argument("--ablation", action="store_true", help="also ILSA's rank among the variants per trial")
    args = ap.parse_args(argv)
    outs: dict[str, Path] = {}
    for p in args.studies:
        out = analysis_dir(p)
        if args.ablation and not (out / ABLATION[0]).is_file():
            usage_error(f"--ablation: no {ABLATION[0]} in {str(out)!r} (not ablation data)")
        check_files(out, {**NEEDED, **(dict([ABLATION]) if args.ablation else {})})  # before printing anything
        name = label(p, out)
        while name in outs:
            name += "'"
        outs[name] = out
    print(checks_table(outs).to_markdown(index=False))
    print()
    print(findings_table(outs).to_markdown(index=False))
    if args.ablation:
        print()
        print(ablation_table(outs).to_markdown(index=False))


if __name__ == "__main__":
    run_script(main)

"""The paper's tables as display frames, and writers for Markdown and LaTeX.

Builders take result frames (`analysis.results.StudyResults`) and return new DataFrames of
strings; `to_markdown` / `to_latex` render any such frame. LaTeX uses booktabs rules.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ilsa.questionnaire import LIKERT_ITEMS

MISSING = "n/a"
COLUMN_ORDER = (("G1", "teleop"), ("G1", "ilsa"), ("G2", "teleop"), ("G2", "static"))
"""(group, condition) column order of the Likert table (the paper's figure order)."""
P_FLOOR = 0.001
"""p-values below this are shown as "< 0.001" (the paper's reporting threshold, §IV-C)."""


def fmt_num(x: object, decimals: int = 1) -> str:
    """A number with `decimals` decimals; NaN/None as 'n/a'."""
    if x is None or (isinstance(x, float) and math.isnan(x)) or x is pd.NA:
        return MISSING
    try:
        return f"{float(x):.{decimals}f}"
    except (TypeError, ValueError):
        return str(x)


def fmt_p(p: object) -> str:
    """A p-value: '< 0.001' below P_FLOOR, else 3 decimals (4 significant below 0.01)."""
    if p is None or p is pd.NA or (isinstance(p, float) and math.isnan(p)):
        return MISSING
    p = float(p)
    if p < P_FLOOR:
        return "< 0.001"
    return f"{p:.3f}" if p >= 0.01 else f"{p:.4f}"


def fmt_mean_sd(mean: object, sd: object, decimals: int = 1) -> str:
    """'mean ± sd' ('mean ± n/a' when there is a single observation)."""
    if fmt_num(mean) == MISSING:
        return MISSING
    return f"{fmt_num(mean, decimals)} ± {fmt_num(sd, decimals)}"


# ---------------------------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------------------------


def _with_cells(desc: pd.DataFrame) -> pd.DataFrame:
    """`desc` (mean, sd, n per row) with a 'cell' column 'mean ± SD', and ' (n=k)' after it in every
    cell when not all rows share one n (a reader must not compare means over different counts)."""
    d = desc.copy()
    d["cell"] = [fmt_mean_sd(m, s) for m, s in zip(d["mean"], d["sd"])]
    if d["n"].nunique() > 1:
        d["cell"] = [f"{c} (n={n})" for c, n in zip(d["cell"], d["n"])]
    return d


def completion_time_table(desc: pd.DataFrame) -> pd.DataFrame:
    """Rows task x group x condition, columns 'trial 1'..'trial 4' as 'mean ± SD' [s] (n in brackets
    when not all cells share one n)."""
    if desc.empty:
        return pd.DataFrame(columns=["task", "group", "condition"])
    d = _with_cells(desc)
    wide = d.pivot_table(index=["task", "group", "condition"], columns="trial", values="cell", aggfunc="first")
    wide.columns = [f"trial {t}" for t in wide.columns]
    return wide.reset_index().fillna(MISSING)


def reduction_table(red: pd.DataFrame) -> pd.DataFrame:
    """Mean at the first and last trial [s] and the reduction [s, %] per task x group x condition."""
    first = int(red["first_trial"].iloc[0]) if len(red) else 1
    last = int(red["last_trial"].iloc[0]) if len(red) else 4
    out = pd.DataFrame(
        {
            "task": red["task"],
            "group": red["group"],
            "condition": red["condition"],
            f"trial {first} mean [s]": [fmt_num(x) for x in red["mean_first"]],
            f"trial {last} mean [s]": [fmt_num(x) for x in red["mean_last"]],
            "reduction [s]": [fmt_num(x) for x in red["reduction"]],
            "reduction [%]": [fmt_num(x) for x in red["reduction_pct"]],
        }
    )
    return out


def difference_table(diff: pd.DataFrame) -> pd.DataFrame:
    """Mean over all trials of a and b, and a - b in s and % of b, per task."""
    return pd.DataFrame(
        {
            "task": diff["task"],
            "comparison": diff["comparison"],
            "mean a [s]": [fmt_num(x) for x in diff["mean_a"]],
            "mean b [s]": [fmt_num(x) for x in diff["mean_b"]],
            "a - b [s]": [fmt_num(x, 2) for x in diff["diff"]],
            "a - b [%]": [fmt_num(x, 2) for x in diff["diff_pct"]],
            "n (a, b)": [f"{a}, {b}" for a, b in zip(diff["n_a"], diff["n_b"])],
        }
    )


def tests_table(tests: pd.DataFrame) -> pd.DataFrame:
    """Compact test table: test, source, task, item, comparison, statistic, p, p (Holm), n, r, note."""
    return pd.DataFrame(
        {
            "test": tests["test"],
            "source": tests["source"],
            "task": tests["task"],
            "item": [x if isinstance(x, str) else "" for x in tests["item"]],
            "comparison": tests["comparison"],
            "statistic": [f"{n} = {fmt_num(s, 1)}" for n, s in zip(tests["statistic_name"], tests["statistic"])],
            "p": [fmt_p(p) for p in tests["p_value"]],
            "p (Holm)": [fmt_p(p) if not (isinstance(p, float) and math.isnan(p)) else "" for p in tests["p_holm"]],
            "n": tests["n"].astype(str),
            "r (rank-biserial)": [fmt_num(x, 2) for x in tests["effect_size"]],
            "note": [x if isinstance(x, str) else "" for x in tests["note"]],
        }
    )


def likert_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Rows task x item (paper order), one column per group/condition: 'median [Q1, Q3]'."""
    if summary.empty:
        return pd.DataFrame(columns=["task", "item"])
    s = summary.copy()
    s["cell"] = [f"{fmt_num(m, 1)} [{fmt_num(a, 1)}, {fmt_num(b, 1)}]" for m, a, b in zip(s["median"], s["q1"], s["q3"])]
    s["column"] = [f"{c} ({g})" if isinstance(g, str) else str(c) for c, g in zip(s["condition"], s["group"])]
    wide = s.pivot_table(index=["task", "item"], columns="column", values="cell", aggfunc="first")
    preferred = [f"{c} ({g})" for g, c in COLUMN_ORDER]
    cols = [c for c in preferred if c in wide.columns] + sorted(c for c in wide.columns if c not in preferred)
    wide = wide[cols].reset_index()
    order = {k: i for i, k in enumerate(LIKERT_ITEMS)}
    wide["_o"] = wide["item"].map(order).fillna(len(order))
    wide = wide.sort_values(["task", "_o", "item"]).drop(columns="_o")
    wide.columns.name = None
    return wide.fillna(MISSING).reset_index(drop=True)


def ablation_table(desc: pd.DataFrame, red: pd.DataFrame) -> pd.DataFrame:
    """Rows task x variant, columns 'trial 1'..'trial 4' as 'mean ± SD' [s] (n in brackets when not
    all cells share one n: an unfinished ablation) and the reduction [%]."""
    if desc.empty:
        return pd.DataFrame(columns=["task", "variant"])
    d = _with_cells(desc)  # n shown in an unfinished ablation: means over different numbers of experiments
    wide = d.pivot_table(index=["task", "variant"], columns="trial", values="cell", aggfunc="first")
    wide.columns = [f"trial {t}" for t in wide.columns]
    wide = wide.reset_index()
    r = red.set_index(["task", "variant"])["reduction_pct"]
    last = int(red["last_trial"].iloc[0]) if len(red) else 4
    wide[f"reduction 1→{last} [%]"] = [fmt_num(r.get((t, v), np.nan)) for t, v in zip(wide["task"], wide["variant"])]
    return wide.fillna(MISSING)


# ---------------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------------


def _cells(frame: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    header = [str(c) for c in frame.columns]
    rows = [["" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in r] for r in frame.itertuples(index=False)]
    return header, rows


def to_markdown(frame: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table of `frame` (all cells as strings; '|' escaped)."""
    header, rows = _cells(frame)
    esc = lambda s: s.replace("|", "\\|").replace("\n", " ")  # noqa: E731
    lines = ["| " + " | ".join(map(esc, header)) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "±": r"$\pm$",
    "→": r"$\rightarrow$",
    "<": r"$<$",
    ">": r"$>$",
}


def latex_escape(text: str) -> str:
    """Escape LaTeX special characters (and map ±, →, <, > to math)."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(
    frame: pd.DataFrame, caption: str, label: str, align: Sequence[str] | None = None, *, caption_is_latex: bool = False
) -> str:
    """A self-contained LaTeX `table` (booktabs) of `frame`, text columns left, the rest centred.
    Cells are escaped; the caption too unless `caption_is_latex`."""
    header, rows = _cells(frame)
    if align is None:
        align = ["l" if i < 2 else "c" for i in range(len(header))]
    body = [" & ".join(latex_escape(c) for c in r) + r" \\" for r in rows]
    lines = [
        r"\begin{table}[htbp]",
        r"\centering",
        rf"\caption{{{caption if caption_is_latex else latex_escape(caption)}}}",
        rf"\label{{{label}}}",
        r"\begin{tabular}{" + "".join(align) + "}",
        r"\toprule",
        " & ".join(latex_escape(h) for h in header) + r" \\",
        r"\midrule",
        *body,
        r"\bottomrule",
        r"\end{tabular}",
        r"\end{table}",
    ]
    return "\n".join(lines) + "\n"

"""The paper's figures, drawn with matplotlib's Agg backend (no display, no pyplot state).

- Fig. 4 (`fig4_completion_times.png`): completion time per trial, bars = mean, error bars = SD,
  one bar per group x condition, one panel per task.
- Fig. 5 (`fig5_likert_medians.png`): median Likert response per item after the last trial, one bar per
  group x condition, whiskers = IQR, one panel per task.
- Fig. 3 (`fig3_ablation.png`): ablation completion time per trial, one line per variant
  (mean, error bars = SD), one panel per task.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ilsa.questionnaire import LIKERT_ITEMS, LIKERT_MAX, LIKERT_MIN

DPI = 150
SERIES_STYLE: dict[tuple[str, str], tuple[str, str]] = {
    ("G1", "teleop"): ("teleop (G1)", "#9ecae1"),  # light blue: teleoperation (paper Fig. 4)
    ("G1", "ilsa"): ("ILSA (G1)", "#08519c"),  # dark blue: ILSA (paper Fig. 4)
    ("G2", "teleop"): ("teleop (G2)", "#fdd0a2"),
    ("G2", "static"): ("static SA (G2)", "#d94801"),
}
"""Legend label and colour per (group, condition), in drawing order."""
VARIANT_PALETTE = ["#e6550d", "#31a354", "#756bb1", "#636363", "#d62728", "#bcbd22", "#17becf", "#8c564b", "#e377c2"]
"""Colours of the ablation variants other than ILSA (none of them blue, which marks ILSA)."""


def _series(frame: pd.DataFrame) -> list[tuple[str, str, str, str]]:
    """(group, condition, label, colour) of the series present, known ones first."""
    present = list(dict.fromkeys(zip(frame["group"].astype(str), frame["condition"].astype(str))))
    known = [k for k in SERIES_STYLE if k in present]
    extra = [k for k in present if k not in SERIES_STYLE]
    palette = ["#636363", "#31a354", "#756bb1", "#e6550d"]
    out = [(g, c, *SERIES_STYLE[(g, c)]) for g, c in known]
    out += [(g, c, f"{c} ({g})", palette[i % len(palette)]) for i, (g, c) in enumerate(extra)]
    return out


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


def fig4_completion_times(desc: pd.DataFrame, path: str | Path) -> Path:
    """Grouped bars of mean completion time [s] per trial with SD error bars, per task.
    `desc`: task, group, condition, trial, mean, sd (analysis.stats.describe)."""
    tasks = sorted(desc["task"].unique())
    fig = Figure(figsize=(5.5 * max(1, len(tasks)), 4.0), layout="constrained")
    axes = fig.subplots(1, max(1, len(tasks)), squeeze=False)[0]
    for ax, task in zip(axes, tasks):
        d = desc.loc[desc["task"] == task]
        series = _series(d)
        trials = sorted(d["trial"].unique())
        width = 0.8 / max(1, len(series))
        for i, (g, c, label, colour) in enumerate(series):
            s = d.loc[(d["group"].astype(str) == g) & (d["condition"].astype(str) == c)].set_index("trial")
            x = np.arange(len(trials)) + (i - (len(series) - 1) / 2) * width
            means = [s["mean"].get(t, np.nan) for t in trials]
            sds = [s["sd"].get(t, np.nan) for t in trials]
            ax.bar(x, means, width, yerr=np.nan_to_num(sds), capsize=2.5, label=label, color=colour, edgecolor="black", linewidth=0.4)
        ax.set_xticks(np.arange(len(trials)), [f"trial {t}" for t in trials])
        ax.set_ylabel("completion time [s]")
        ax.set_title(f"{task} task")
    if not tasks:
        axes[0].text(0.5, 0.5, "no user-study trials", ha="center", va="center", transform=axes[0].transAxes)
    else:  # one legend for both tasks, below the bars (inside an axes it covered the tallest bars)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=max(1, len(labels)), fontsize=8)
    fig.suptitle("Completion time per trial (mean ± SD)")
    return _save(fig, Path(path))


def fig5_likert_medians(summary: pd.DataFrame, path: str | Path) -> Path:
    """Bars of the median Likert response per item with IQR whiskers, per task.
    `summary`: task, group, condition, item, median, q1, q3 (analysis.stats.likert_summary)."""
    tasks = sorted(summary["task"].unique())
    fig = Figure(figsize=(6.5 * max(1, len(tasks)), 4.2), layout="constrained")
    axes = fig.subplots(1, max(1, len(tasks)), squeeze=False)[0]
    for ax, task in zip(axes, tasks):
        d = summary.loc[summary["task"] == task]
        items = [i for i in LIKERT_ITEMS if i in set(d["item"])] + sorted(set(d["item"]) - set(LIKERT_ITEMS))
        series = _series(d)
        width = 0.8 / max(1, len(series))
        for i, (g, c, label, colour) in enumerate(series):
            s = d.loc[(d["group"].astype(str) == g) & (d["condition"].astype(str) == c)].set_index("item")
            x = np.arange(len(items)) + (i - (len(series) - 1) / 2) * width
            med = np.array([s["median"].get(it, np.nan) for it in items], dtype=float)
            lo = med - np.array([s["q1"].get(it, np.nan) for it in items], dtype=float)
            hi = np.array([s["q3"].get(it, np.nan) for it in items], dtype=float) - med
            ax.bar(x, med, width, yerr=np.nan_to_num(np.vstack([lo, hi])), capsize=2, label=label, color=colour, edgecolor="black", linewidth=0.4)
        ax.set_xticks(np.arange(len(items)), [it.replace("_", " ") for it in items], rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, LIKERT_MAX + 1.5)  # headroom for the legend
        ax.set_yticks(range(LIKERT_MIN, LIKERT_MAX + 1))
        ax.axhline(4, color="grey", linewidth=0.6, linestyle="--")  # neutral (paper §IV-C-2)
        ax.set_ylabel("median response (1-7)")
        ax.set_title(f"{task} task")
        ax.legend(fontsize=7, ncol=4, loc="upper center")
    if not tasks:
        axes[0].text(0.5, 0.5, "no questionnaire answers", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle("Median Likert responses after the last trial (whiskers: IQR)")
    return _save(fig, Path(path))


def fig3_ablation(desc: pd.DataFrame, path: str | Path) -> Path:
    """Lines of mean completion time [s] per trial with SD error bars, one per variant, per task.
    `desc`: task, variant, trial, mean, sd."""
    tasks = sorted(desc["task"].unique())
    fig = Figure(figsize=(6.0 * max(1, len(tasks)), 4.2), layout="constrained")
    axes = fig.subplots(1, max(1, len(tasks)), squeeze=False)[0]
    for ax, task in zip(axes, tasks):
        d = desc.loc[desc["task"] == task]
        variants = sorted(d["variant"].unique(), key=lambda v: (v != "ilsa", v))
        offsets = np.linspace(-0.15, 0.15, len(variants)) if len(variants) > 1 else [0.0]
        others = iter(VARIANT_PALETTE * (1 + len(variants) // len(VARIANT_PALETTE)))
        for off, v in zip(offsets, variants):
            s = d.loc[d["variant"] == v].sort_values("trial")
            if v == "ilsa":
                style = {"linewidth": 2.4, "color": SERIES_STYLE[("G1", "ilsa")][1], "zorder": 3}
            else:
                style = {"linewidth": 1.2, "color": next(others)}
            ax.errorbar(s["trial"] + off, s["mean"], yerr=np.nan_to_num(s["sd"]), marker="o", capsize=3, label=v, **style)
        ax.set_xticks(sorted(d["trial"].unique()))
        ax.set_xlabel("trial")
        ax.set_ylabel("completion time [s]")
        ax.set_title(f"ablation, {task} task")
        ax.legend(fontsize=8, ncol=2)
    fig.suptitle("Ablation: completion time per trial (mean ± SD over experiments)")
    return _save(fig, Path(path))

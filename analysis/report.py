"""`OUT/report.md`: the paper's tables, the tests, the figures and what was excluded."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis import stats, tables
from analysis.load import LoadedStudy
from analysis.results import ABLATION_FIRST_LATE_TRIAL, StudyResults

REPORT_SECTIONS = (
    "## Data",
    "## Excluded and recovered files",
    "## Key findings next to the paper",
    "## Completion time (paper Fig. 4)",
    "## Reduction from the first to the last trial",
    "## ILSA vs teleoperation over all trials",
    "## Statistical tests",
    "## Likert responses after the last trial (paper Fig. 5)",
    "## Ablation (paper Fig. 3)",
    "## Methods and software",
)
"""Section headings of the report, in order (every one is always present)."""

METHODS_TEXT = f"""\
- Completion time: simulated time from the trial start to the task's success rule, or the time-out
  (timed-out trials enter with the time-out). SD is the sample SD (ddof = 1).
- Reduction = (mean trial 1 − mean of the last trial, the paper's trial 4) / mean trial 1;
  ILSA − teleop difference = mean over all trials of G1, in s and in % of the teleop mean
  (paper §IV-C-1).
- `time_pooled_wilcoxon` reproduces the paper's test: Wilcoxon signed-rank on participant × trial
  pairs of G1 (four pairs per participant). These pairs are not independent, so
  `time_participant_mean_wilcoxon` repeats the test on one mean per participant (sensitivity test),
  over the trials the participant has under both conditions (the rest are counted in its note).
- Mann-Whitney U at the last trial (the paper's trial 4): teleop G1 vs G2 (familiarity check) and ILSA (G1) vs static (G2).
- Likert: median and IQR (quartiles by linear interpolation) per item, task, group and condition;
  Wilcoxon signed-rank ILSA vs teleop within G1 per item; `p_holm` is Holm-corrected across the
  7 items of a task.
- Wilcoxon p-values: zero differences are dropped first (zero_method='wilcox'); then the exact
  null distribution when the n non-zero differences have no ties (n ≤ {stats.WILCOXON_EXACT_MAX_N}), the
  exact conditional distribution (all 2^n sign assignments of the average ranks, as scipy's
  permutation method) when they have ties (n ≤ {stats.PERMUTATION_MAX_N}), otherwise the tie-corrected
  normal approximation without continuity correction. Mann-Whitney U: exact without ties
  (n ≤ {stats.MWU_EXACT_MAX_N} per group), else the tie-corrected normal approximation with
  continuity correction. All tests two-sided. The exact scipy call of every row is in `tests.csv`
  (`method`).
- Holm: step-down Holm-Bonferroni implemented here (`analysis.stats.holm`), checked against
  pingouin.multicomp in the tests, as the rank-biserial effect sizes are against pingouin's RBC.
- Effect sizes: matched-pairs rank-biserial r = (R+ − R−)/(R+ + R−) of d = a − b (zeros dropped)
  and, for Mann-Whitney, r = 2U/(n_a n_b) − 1; negative when a tends to be smaller.
- Ablation: mean ± SD over experiments per variant and trial; rank of the variant means per trial;
  (beyond the paper) REFERENCE vs each variant from trial {ABLATION_FIRST_LATE_TRIAL} to the last,
  Wilcoxon on experiment × trial pairs, Holm across variants.
"""


def _reference_text(reference: str) -> str:
    return "ILSA" if reference == "ilsa" else f"{reference} (`analyze --reference`)"


def _md(frame: pd.DataFrame, empty: str) -> str:
    return tables.to_markdown(frame) if len(frame) else f"_{empty}_\n"


def computed_findings(kf: pd.DataFrame) -> pd.DataFrame:
    """The key findings these data give (the rows whose study value is not "n/a")."""
    return kf.loc[kf["study"] != "n/a"] if "study" in kf else kf


def data_section(loaded: LoadedStudy) -> list[str]:
    """Bullet lines describing what was read."""
    t = loaded.trials
    lines = [f"- Trial log files found: {loaded.n_files}; included trials: {len(t)}; excluded files or answers: {len(loaded.exclusions)}; recovered files included: {len(loaded.recovered)}."]
    user = t.loc[t["study_kind"] == "user_study"]
    if len(user):
        per_group = user.groupby("group")["participant"].nunique()
        groups = ", ".join(f"{g}: {n}" for g, n in per_group.items())
        lines.append(f"- User study: {user['participant'].nunique()} participants ({groups}); tasks: {', '.join(sorted(user['task'].unique()))}; conditions: {', '.join(sorted(user['condition'].unique()))}.")
        lines.append(f"- Simulated-participant trials: {int(user['simulated'].sum())} of {len(user)}; timed out: {int(user['timed_out'].sum())}; unsuccessful: {int((~user['success']).sum())}.")
    abl = t.loc[t["study_kind"] == "ablation"]
    if len(abl):
        n_exp = abl['experiment'].nunique()
        lines.append(f"- Ablation: {n_exp} experiment{'s' if n_exp != 1 else ''}, variants {', '.join(sorted(abl['variant'].dropna().unique()))}, {len(abl)} trials; timed out: {int(abl['timed_out'].sum())}.")
    envs = t["environment"].dropna().value_counts() if "environment" in t else pd.Series(dtype=int)
    if len(envs) == 1:
        lines.append(f"- Run environment of every trial that records one ({int(envs.iloc[0])} of {len(t)}): {envs.index[0]}.")
    elif len(envs) > 1:
        lines.append(f"- **The trials ran in {len(envs)} environments**; the same seed gives the same trials only within one: "
                     + "; ".join(f"{n} trials under `{e}`" for e, n in envs.items()) + ".")
    lines.append(f"- Likert answers included: {len(loaded.likert)} from {loaded.likert['participant'].nunique()} participants.")
    return lines


def build_report(loaded: LoadedStudy, res: StudyResults, study_dir: str, figures: dict[str, str], tex: dict[str, str]) -> str:
    """The Markdown report. `figures`/`tex` map a key to a path relative to the output dir."""
    out: list[str] = [f"# Analysis of `{study_dir}`", ""]
    out += [REPORT_SECTIONS[0], "", *data_section(loaded), ""]

    out += [REPORT_SECTIONS[1], ""]
    if loaded.exclusions:
        out += ["Left out of the analysis (also printed on stderr and written to `exclusions.csv`):", ""]
        out.append(tables.to_markdown(pd.DataFrame([{"file": e.path, "reason": e.reason} for e in loaded.exclusions])))
    else:
        out += ["_No file or answer was excluded._", ""]
    if loaded.recovered:
        out += ["Read after recovery (footer/index lost or failing its CRC; every complete, CRC-checked record kept) and included:", ""]
        out += [f"- `{p}`" for p in loaded.recovered] + [""]
    else:
        out += ["_No file needed recovery._", ""]

    out += [REPORT_SECTIONS[2], "", "The paper's headline numbers (Tao et al., §IV-B, §IV-C) and this study's; also in `key_findings.csv`.", ""]
    kf = res.key_findings if res.key_findings is not None else pd.DataFrame()
    shown_kf = computed_findings(kf)
    out.append(_md(shown_kf, "none of the paper's findings can be computed from these data"))
    if len(shown_kf) < len(kf):
        out += ["", f"_{len(kf) - len(shown_kf)} findings these data lack (n/a) are left out here; `key_findings.csv` lists them._"]
    checks = res.checks if res.checks is not None else pd.DataFrame()
    if len(checks):
        shown = checks.assign(met=["n/a" if m is None or pd.isna(m) else ("yes" if bool(m) else "no") for m in checks["met"]])
        out += ["", "The simulation's acceptance criteria (issue 5), evaluated on these data (also in `checks.csv`):", ""]
        out.append(tables.to_markdown(shown))
    out += ["", REPORT_SECTIONS[3], "", "Mean ± SD of the completion time [s] per task × group × condition × trial.", ""]
    out.append(_md(tables.completion_time_table(res.time_descriptives), "no user-study trials"))
    if "fig4" in figures:
        out += ["", f"![Completion time per trial]({figures['fig4']})", ""]

    out += [REPORT_SECTIONS[4], ""]
    out.append(_md(tables.reduction_table(res.reductions), "no user-study trials"))
    out += ["", REPORT_SECTIONS[5], ""]
    out.append(_md(tables.difference_table(res.differences), "no G1 trials with both ILSA and teleop"))

    out += ["", REPORT_SECTIONS[6], "", "All tests two-sided; the exact method of each row is in `tests.csv`.", ""]
    out.append(_md(tables.tests_table(res.tests), "no tests could be run"))

    out += ["", REPORT_SECTIONS[7], "", "Median [Q1, Q3] per item; columns are condition (group).", ""]
    out.append(_md(tables.likert_table(res.likert_summary), "no questionnaire answers"))
    if "fig5" in figures:
        out += ["", f"![Median Likert responses]({figures['fig5']})", ""]

    out += ["", REPORT_SECTIONS[8], ""]
    if len(res.ablation_descriptives):
        out += ["Mean ± SD of the completion time [s] over experiments, per variant and trial.", ""]
        out.append(tables.to_markdown(tables.ablation_table(res.ablation_descriptives, res.ablation_reductions)))
        late = res.ablation_ranking.loc[(res.ablation_ranking["trial"] >= ABLATION_FIRST_LATE_TRIAL) & (res.ablation_ranking["rank"] == 1)]
        for task, g in late.groupby("task"):
            per_trial = []
            for t, gt in g.groupby("trial"):
                tied = " (tied)" if len(gt) > 1 else ""
                per_trial.append(f"trial {t}: {', '.join(gt['variant'])} ({gt['mean'].iloc[0]:.1f} s){tied}")
            best = "; ".join(per_trial)
            out += ["", f"Lowest mean per trial ({task}): {best}."]
        if "fig3" in figures:
            out += ["", f"![Ablation curves]({figures['fig3']})", ""]
    else:
        out += ["_No ablation trials in this study directory._", ""]

    out += ["", REPORT_SECTIONS[9], "", METHODS_TEXT.replace("REFERENCE", _reference_text(res.ablation_reference)), f"- Libraries: {stats.library_versions()}.", ""]
    if tex:
        out += ["LaTeX tables: " + ", ".join(f"`{p}`" for p in tex.values()), ""]
    return "\n".join(out) + "\n"


def write_report(text: str, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(text, encoding="utf-8")
    return path

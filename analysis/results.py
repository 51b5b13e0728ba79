"""The paper's result tables computed from the long `trials` and `likert` frames.

User study (§IV-C): completion-time mean and SD per task x group x condition x trial; reduction
from trial 1 to trial 4 (the last trial); the ILSA-vs-teleop mean difference over all trials; the pooled
Wilcoxon (participant x trial pairs, as published) and, beyond the paper, a Wilcoxon on
per-participant means; Mann-Whitney U at trial 4 (teleop G1 vs G2; ILSA vs static); Likert median
and IQR per item and condition, Wilcoxon per item ILSA vs teleop with Holm correction across the 7
items. Ablation (§IV-B): mean and SD per variant per trial, reduction per variant, the variant
with the lowest mean per trial, and (beyond the paper) ILSA (or another reference variant) vs each
variant over trial 2 to the last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis import stats
from analysis.load import ABLATION, USER_STUDY
from ilsa.questionnaire import LIKERT_ITEMS

ILSA, TELEOP, STATIC = "ilsa", "teleop", "static"
G1, G2 = "G1", "G2"
"""Condition and group names (ilsa.conditions; paper §IV-C: G1 = ILSA + teleop, G2 = teleop + static)."""

FIRST_TRIAL, LAST_TRIAL = 1, 4
"""Trials compared by the reduction and the final-trial tests (paper §IV-B/C: 4 trials per task).
`compute_results` uses the last trial present in the data when a protocol has fewer or more."""

ABLATION_FIRST_LATE_TRIAL = 2
"""The paper ranks the ablation variants "from trial 2 to trial 4" (§IV-B): trial 2 to the last."""

DV = "completion_time_s"

TESTS_COLUMNS: list[str] = [
    "test",
    "source",
    "task",
    "item",
    "comparison",
    "procedure",
    "statistic_name",
    "statistic",
    "p_value",
    "p_holm",
    "n",
    "n_a",
    "n_b",
    "effect_size_name",
    "effect_size",
    "mean_a",
    "mean_b",
    "median_a",
    "median_b",
    "method",
    "note",
    "library_versions",
]
"""Columns of `tests.csv` (documented in `analysis.codebook`)."""

PAPER, EXTRA = "paper", "beyond paper"

SIGNIFICANCE = 0.05
"""Level used to list the significant Likert items (the paper's smallest reported level, §IV-C-2)."""

ILSA_MIN_REDUCTION_PCT = 35.0
"""Issue 5: in simulation ILSA's completion time must fall by >= 35 % from trial 1 to trial 4."""
STATIC_MAX_ABS_CHANGE_PCT = 10.0
"""Issue 5: static shared autonomy must stay within +-10 % from trial 1 to trial 4."""
POOLED_P_MAX = 0.001
"""Issue 5 / paper §IV-C-1: ILSA beats teleop with pooled Wilcoxon p < 0.001."""

PAPER_FINDINGS: list[tuple[str, str, str, str]] = [
    # (finding, task, the paper's value, unit) — Tao et al., §IV-B (ablation) and §IV-C-1 (user study)
    ("ILSA mean, trial 1", "cereal", "92.1", "s"),
    ("ILSA mean, last trial", "cereal", "47.9", "s"),
    ("ILSA reduction, trial 1 to last", "cereal", "48.0", "%"),
    ("ILSA mean, trial 1", "pill", "82.0", "s"),
    ("ILSA mean, last trial", "pill", "52.7", "s"),
    ("ILSA reduction, trial 1 to last", "pill", "35.7", "%"),
    ("static reduction, trial 1 to last", "cereal", "not reported (the claim: no adaptation)", "%"),
    ("static reduction, trial 1 to last", "pill", "not reported (the claim: no adaptation)", "%"),
    ("ILSA - teleop, mean over all trials", "cereal", "-10.2", "s"),
    ("ILSA - teleop, mean over all trials", "pill", "-68.375", "s"),
    ("ILSA - teleop, mean over all trials", "cereal", "-12.97", "% of teleop"),
    ("ILSA - teleop, mean over all trials", "pill", "-51.31", "% of teleop"),
    ("pooled Wilcoxon ILSA vs teleop, p", "cereal", "< 0.001", ""),
    ("pooled Wilcoxon ILSA vs teleop, p", "pill", "< 0.001", ""),
    ("Mann-Whitney teleop G1 vs G2 at the last trial, p", "cereal", "> 0.05", ""),
    ("Mann-Whitney teleop G1 vs G2 at the last trial, p", "pill", "> 0.05", ""),
    ("Mann-Whitney ILSA vs static at the last trial, p", "cereal", "< 0.01", ""),
    ("Mann-Whitney ILSA vs static at the last trial, p", "pill", "< 0.001", ""),
    ("Likert items where ILSA > teleop, p < 0.05", "cereal", "low_mental_effort, intuitiveness, ease_of_task_completion, smooth_motions, no_errors", ""),
    ("Likert items where ILSA > teleop, p < 0.05", "pill", "all 7", ""),
    ("ablation: ILSA mean, trial 1", "cereal", "55.2", "s"),
    ("ablation: ILSA mean, last trial", "cereal", "35.6", "s"),
    ("ablation: ILSA reduction, trial 1 to last", "cereal", "35.5", "%"),
    ("ablation: variant with the lowest mean, trials 2 to last", "cereal", "ilsa in every trial", ""),
]
"""The paper's headline numbers, for the side-by-side table (`key_findings`)."""


@dataclass
class StudyResults:
    """Every result table (all new DataFrames; the inputs are not modified)."""

    time_descriptives: pd.DataFrame  # task, group, condition, trial, n, mean, sd, median, min, max
    reductions: pd.DataFrame  # task, group, condition, first_trial, last_trial, mean_first, mean_last, reduction, reduction_pct
    differences: pd.DataFrame  # task, comparison, n_a, n_b, mean_a, mean_b, diff [s], diff_pct [%]
    tests: pd.DataFrame  # TESTS_COLUMNS
    likert_summary: pd.DataFrame  # task, group, condition, item, n, median, q1, q3, iqr
    ablation_descriptives: pd.DataFrame  # task, variant, trial, n, mean, sd, ...
    ablation_reductions: pd.DataFrame  # task, variant, ..., reduction_pct
    ablation_ranking: pd.DataFrame  # task, trial, variant, mean, rank (1 = lowest mean)
    ablation_reference: str = ILSA  # the variant the ablation's paired tests compare with the others
    key_findings: pd.DataFrame | None = None  # finding, task, paper, study, unit (see key_findings)
    checks: pd.DataFrame | None = None  # check, task, value, met (see reproduction_checks)


def _test_rows(frame: pd.DataFrame, test: str, source: str, task: str, item: str | None = None) -> pd.DataFrame:
    out = frame.copy()
    out.insert(0, "test", test)
    out.insert(1, "source", source)
    out.insert(2, "task", task)
    out.insert(3, "item", item)
    out["p_holm"] = np.nan
    return out


def _label(frame: pd.DataFrame, comparison: str) -> pd.DataFrame:
    out = frame.copy()
    out["comparison"] = comparison
    return out


def completion_time_tests(trials: pd.DataFrame, last_trial: int = LAST_TRIAL) -> pd.DataFrame:
    """The completion-time tests per task (see module docstring), TESTS_COLUMNS; the
    Mann-Whitney tests compare `last_trial` (the paper's trial 4)."""
    rows = []
    for task in sorted(trials["task"].unique()):
        t = trials.loc[trials["task"] == task]
        g1 = t.loc[t["group"] == G1]
        span = f"trials {int(t['trial'].min())}-{int(t['trial'].max())}" if len(t) else "all trials"
        pooled = stats.wilcoxon_test(g1, DV, "condition", "participant", ILSA, TELEOP, pair_by=("trial",))
        rows.append(_test_rows(_label(pooled, f"ilsa vs teleop (G1, participant x trial pairs, {span} pooled)"), "time_pooled_wilcoxon", PAPER, task))
        # each participant's means over the trials present under both conditions: a participant
        # mid-session (ILSA trials 1-2, teleop 1-4) must not compare early ILSA trials with all of teleop's
        pairs = g1.loc[g1["condition"].isin([ILSA, TELEOP])]
        matched = pairs.groupby(["participant", "trial"])["condition"].transform("nunique") == 2
        means = stats.per_subject_means(pairs.loc[matched], DV, "participant", ["condition"])
        per_p = stats.wilcoxon_test(means, DV, "condition", "participant", ILSA, TELEOP)
        if n_unmatched := int((~matched).sum()):
            per_p["note"] = "; ".join(x for x in (per_p["note"].iloc[0], f"{n_unmatched} trial(s) without the other "
                                                  "condition's trial of the same number left out of the means") if x)
        rows.append(_test_rows(_label(per_p, f"ilsa vs teleop (G1, per-participant means over {span})"), "time_participant_mean_wilcoxon", EXTRA, task))
        last = t.loc[t["trial"] == last_trial]
        tele = last.loc[last["condition"] == TELEOP]
        mwu_tele = stats.mannwhitney_test(tele, DV, "group", G1, G2)
        rows.append(_test_rows(_label(mwu_tele, f"teleop G1 vs teleop G2 (trial {last_trial})"), "final_trial_teleop_groups_mwu", PAPER, task))
        sa = last.loc[((last["condition"] == ILSA) & (last["group"] == G1)) | ((last["condition"] == STATIC) & (last["group"] == G2))]
        mwu_sa = stats.mannwhitney_test(sa, DV, "condition", ILSA, STATIC)
        rows.append(_test_rows(_label(mwu_sa, f"ilsa (G1) vs static (G2) (trial {last_trial})"), "final_trial_ilsa_vs_static_mwu", PAPER, task))
    if not rows:
        return pd.DataFrame(columns=TESTS_COLUMNS)
    return pd.concat(rows, ignore_index=True)[TESTS_COLUMNS]


def likert_tests(likert: pd.DataFrame) -> pd.DataFrame:
    """Wilcoxon per Likert item ILSA vs teleop (G1 participants) per task; `p_holm` adjusts
    across the items of one task (the paper's 7). TESTS_COLUMNS."""
    rows = []
    for task in sorted(likert["task"].unique()):
        g1 = likert.loc[(likert["task"] == task) & (likert["group"] == G1)]
        items = [i for i in LIKERT_ITEMS if i in set(g1["item"])] + sorted(set(g1["item"]) - set(LIKERT_ITEMS))
        for item in items:
            res = stats.wilcoxon_test(g1.loc[g1["item"] == item], "response", "condition", "participant", ILSA, TELEOP)
            rows.append(_test_rows(_label(res, "ilsa vs teleop (G1, after the last trial)"), "likert_wilcoxon", PAPER, task, item))
    if not rows:
        return pd.DataFrame(columns=TESTS_COLUMNS)
    out = pd.concat(rows, ignore_index=True)
    out = stats.add_holm(out, family=["test", "task"], out_col="p_holm")
    return out[TESTS_COLUMNS]


def ablation_tests(abl: pd.DataFrame, reference: str = ILSA) -> pd.DataFrame:
    """Beyond the paper: the `reference` variant (ILSA) vs each other variant over trials 2 to the
    last, Wilcoxon paired by experiment x trial (same layouts within an experiment, paper §IV-B),
    Holm across variants."""
    rows = []
    for task in sorted(abl["task"].unique()):
        a = abl.loc[(abl["task"] == task) & (abl["trial"] >= ABLATION_FIRST_LATE_TRIAL)]
        span = f"trials {ABLATION_FIRST_LATE_TRIAL}-{int(a['trial'].max())}" if len(a) else "no late trials"
        if reference not in set(a["variant"]):
            continue
        for other in sorted(set(a["variant"]) - {reference}):
            res = stats.wilcoxon_test(a, DV, "variant", "experiment", reference, other, pair_by=("trial",))
            rows.append(_test_rows(_label(res, f"{reference} vs {other} (experiment x trial pairs, {span})"),
                                   "ablation_wilcoxon", EXTRA, task))
    if not rows:
        return pd.DataFrame(columns=TESTS_COLUMNS)
    out = pd.concat(rows, ignore_index=True)
    out = stats.add_holm(out, family=["test", "task"], out_col="p_holm")
    return out[TESTS_COLUMNS]


def ablation_ranking(desc: pd.DataFrame) -> pd.DataFrame:
    """Rank of each variant's mean per task x trial (1 = lowest mean completion time)."""
    out = desc[["task", "trial", "variant", "mean", "sd"]].copy()
    out["rank"] = out.groupby(["task", "trial"])["mean"].rank(method="min").astype("Int64")
    return out.sort_values(["task", "trial", "rank"]).reset_index(drop=True)


def _value(frame: pd.DataFrame, col: str, **where: object) -> float:
    sel = frame
    for k, v in where.items():
        sel = sel.loc[sel[k] == v]
    return float(sel[col].iloc[0]) if len(sel) else float("nan")


ONLY_VARIANT = " (the only variant run: nothing to compare)"
"""Said after an ablation's lowest-mean finding and check when it ran one variant (lowest trivially)."""


def key_findings(res: StudyResults) -> pd.DataFrame:
    """The paper's headline numbers (PAPER_FINDINGS) next to this study's, as text
    (numbers with 1-3 decimals, p-values as computed; 'n/a' where the data lack them)."""
    from analysis.tables import fmt_num, fmt_p

    desc, red, diff, tests = res.time_descriptives, res.reductions, res.differences, res.tests
    last = int(red["last_trial"].iloc[0]) if len(red) else LAST_TRIAL
    out = []
    for finding, task, paper, unit in PAPER_FINDINGS:
        if finding == "ILSA mean, trial 1":
            v = fmt_num(_value(desc, "mean", task=task, group=G1, condition=ILSA, trial=FIRST_TRIAL))
        elif finding == "ILSA mean, last trial":
            v = fmt_num(_value(desc, "mean", task=task, group=G1, condition=ILSA, trial=last))
        elif finding == "ILSA reduction, trial 1 to last":
            v = fmt_num(_value(red, "reduction_pct", task=task, group=G1, condition=ILSA))
        elif finding == "static reduction, trial 1 to last":
            v = fmt_num(_value(red, "reduction_pct", task=task, group=G2, condition=STATIC))
        elif finding == "ILSA - teleop, mean over all trials":
            v = fmt_num(_value(diff, "diff" if unit == "s" else "diff_pct", task=task), 2)
        elif finding.startswith("pooled Wilcoxon"):
            v = fmt_p(_value(tests, "p_value", test="time_pooled_wilcoxon", task=task))
        elif finding.startswith("Mann-Whitney teleop"):
            v = fmt_p(_value(tests, "p_value", test="final_trial_teleop_groups_mwu", task=task))
        elif finding.startswith("Mann-Whitney ILSA"):
            v = fmt_p(_value(tests, "p_value", test="final_trial_ilsa_vs_static_mwu", task=task))
        elif finding == "ablation: ILSA mean, trial 1":
            v = fmt_num(_value(res.ablation_descriptives, "mean", task=task, variant=ILSA, trial=FIRST_TRIAL))
        elif finding == "ablation: ILSA mean, last trial":
            ad = res.ablation_descriptives
            v = fmt_num(_value(ad, "mean", task=task, variant=ILSA, trial=int(ad["trial"].max())) if len(ad) else float("nan"))
        elif finding == "ablation: ILSA reduction, trial 1 to last":
            v = fmt_num(_value(res.ablation_reductions, "reduction_pct", task=task, variant=ILSA))
        elif finding.startswith("Likert items"):
            lk = tests.loc[(tests["test"] == "likert_wilcoxon") & (tests["task"] == task)]
            if lk.empty:
                v = "n/a"
            else:
                sig = lk.loc[(lk["p_value"] < SIGNIFICANCE) & (lk["effect_size"] > 0), "item"].tolist()
                holm_sig = lk.loc[(lk["p_holm"] < SIGNIFICANCE) & (lk["effect_size"] > 0), "item"].tolist()
                v = ("all 7" if len(sig) == len(LIKERT_ITEMS) else (", ".join(sig) or "none")) + f" (after Holm: {len(holm_sig)} of {len(lk)})"
                worse = lk.loc[(lk["p_value"] < SIGNIFICANCE) & (lk["effect_size"] < 0), "item"].tolist()
                if worse:  # the paper's claim is one-sided in wording; the other side is reported, not hidden
                    v += f"; ILSA rated lower, p < 0.05: {', '.join(worse)}"
        else:  # lowest-mean variant per late trial
            rk = res.ablation_ranking
            best = rk.loc[(rk["task"] == task) & (rk["trial"] >= ABLATION_FIRST_LATE_TRIAL) & (rk["rank"] == 1)]
            v = "; ".join(f"trial {t}: {', '.join(g['variant'])}" for t, g in best.groupby("trial")) or "n/a"
            ran = rk.loc[(rk["task"] == task) & (rk["trial"] >= ABLATION_FIRST_LATE_TRIAL), "variant"].nunique()
            if v != "n/a" and ran < 2:
                v += ONLY_VARIANT
        out.append({"finding": finding, "task": task, "paper": paper, "study": v, "unit": unit})
    return pd.DataFrame(out, columns=["finding", "task", "paper", "study", "unit"])


def reproduction_checks(res: StudyResults) -> pd.DataFrame:
    """The simulation's acceptance criteria of issue 5, evaluated on this study: check, task,
    value (text), met (True/False; empty when the data lack it)."""
    from analysis.tables import fmt_num, fmt_p

    rows = []
    red, tests = res.reductions, res.tests
    for task in sorted(red["task"].unique()) if len(red) else []:
        r = _value(red, "reduction_pct", task=task, group=G1, condition=ILSA)
        rows.append(("ILSA reduction trial 1 to last >= 35 %", task, fmt_num(r), None if np.isnan(r) else bool(r >= ILSA_MIN_REDUCTION_PCT)))
        s = _value(red, "reduction_pct", task=task, group=G2, condition=STATIC)
        rows.append(("static reduction trial 1 to last within +-10 %", task, fmt_num(s), None if np.isnan(s) else bool(abs(s) <= STATIC_MAX_ABS_CHANGE_PCT)))
        p = _value(tests, "p_value", test="time_pooled_wilcoxon", task=task)
        d = _value(res.differences, "diff", task=task)
        met = None if np.isnan(p) else bool(p < POOLED_P_MAX and d < 0)
        rows.append(("ILSA faster than teleop, pooled Wilcoxon p < 0.001", task, f"p {fmt_p(p)}, ILSA - teleop {fmt_num(d, 2)} s", met))
    rk = res.ablation_ranking
    for task in sorted(rk["task"].unique()) if len(rk) else []:
        late = rk.loc[(rk["task"] == task) & (rk["trial"] >= ABLATION_FIRST_LATE_TRIAL)]
        best = late.loc[late["rank"] == 1]
        per_trial = {int(t): set(g["variant"]) for t, g in best.groupby("trial")}
        met = bool(per_trial) and all(v == {ILSA} for v in per_trial.values())
        text = "; ".join(f"trial {t}: {', '.join(sorted(v))}" for t, v in per_trial.items()) or "n/a"
        ran_ilsa = bool((late["variant"] == ILSA).any())  # an ablation of other variants only cannot tell
        compared = late["variant"].nunique() > 1  # nor can one of a single variant: it is "lowest" trivially
        if per_trial and not compared:
            text += ONLY_VARIANT
        rows.append(("ablation: ILSA has the lowest mean in every trial from 2 on", task, text,
                     met if per_trial and ran_ilsa and compared else None))
    return pd.DataFrame(rows, columns=["check", "task", "value", "met"])


def compute_results(trials: pd.DataFrame, likert: pd.DataFrame, ablation_reference: str = ILSA) -> StudyResults:
    """Every table of the report from the long frames (`analysis.load` columns); the ablation's
    paired tests compare `ablation_reference` with each other variant."""
    user = trials.loc[trials["study_kind"] == USER_STUDY]
    abl = trials.loc[trials["study_kind"] == ABLATION]
    keys = ["task", "group", "condition"]
    desc = stats.describe(user, DV, [*keys, "trial"])
    last = int(user["trial"].max()) if len(user) else LAST_TRIAL
    red = stats.percent_reduction(user, DV, keys, trial="trial", first=FIRST_TRIAL, last=last)
    g1 = user.loc[user["group"] == G1]
    diff = stats.mean_difference(g1, DV, "condition", ILSA, TELEOP, by=["task"])
    likert_user = likert
    lik = stats.likert_summary(likert_user, "response", ["task", "group", "condition", "item"])
    order = {k: i for i, k in enumerate(LIKERT_ITEMS)}
    lik = lik.sort_values(["task", "group", "condition", "item"], key=lambda s: s.map(order).fillna(len(order)) if s.name == "item" else s)
    lik = lik.reset_index(drop=True)
    abl_desc = stats.describe(abl, DV, ["task", "variant", "trial"])
    abl_last = int(abl["trial"].max()) if len(abl) else LAST_TRIAL
    abl_red = stats.percent_reduction(abl, DV, ["task", "variant"], trial="trial", first=FIRST_TRIAL, last=abl_last)
    parts = [completion_time_tests(user, last), likert_tests(likert_user), ablation_tests(abl, ablation_reference)]
    parts = [p for p in parts if len(p)]
    tests = pd.concat(parts, ignore_index=True)[TESTS_COLUMNS] if parts else pd.DataFrame(columns=TESTS_COLUMNS)
    res = StudyResults(
        time_descriptives=desc,
        reductions=red,
        differences=diff,
        tests=tests,
        likert_summary=lik,
        ablation_descriptives=abl_desc,
        ablation_reductions=abl_red,
        ablation_ranking=ablation_ranking(abl_desc),
        ablation_reference=ablation_reference,
    )
    res.key_findings = key_findings(res)
    res.checks = reproduction_checks(res)
    return res

"""The result tables on a hand-made long frame whose every number is known in advance."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.load import likert_frame, trials_frame
from analysis.results import compute_results
from ilsa.questionnaire import LIKERT_ITEMS

ILSA_TIMES = [100.0, 80.0, 70.0, 60.0]  # trial 1..4: reduction 40 %
STATIC_TIMES = [90.0, 92.0, 88.0, 85.5]  # reduction 5 %
TELEOP_TIMES = [110.0, 108.0, 109.0, 107.0]


def _row(pid, group, cond, task, trial, t, kind="user_study", variant=None, experiment=None):
    return dict(participant=pid, group=group, condition=cond, task=task, trial=trial, completion_time_s=t,
                success=True, overrides=0, pauses=0, contacts=0, timed_out=False, study_kind=kind,
                variant=variant, experiment=experiment, layout=None, seed=0, model_hash=None,
                software_version="test", operator_kind="simulated", simulated=True, recovered=False,
                steps=10, file=f"{pid}-{cond}-{variant}-{experiment}-{task}-{trial}.mcap")


@pytest.fixture(scope="module")
def results():
    rows, answers = [], []
    for i in range(6):  # participant offsets +0..+5 s keep every difference distinct from zero
        for task in ("cereal", "pill"):
            for k in range(4):
                if i % 2 == 0:
                    rows.append(_row(f"A{i}", "G1", "ilsa", task, k + 1, ILSA_TIMES[k] + i))
                    rows.append(_row(f"A{i}", "G1", "teleop", task, k + 1, TELEOP_TIMES[k] + i))
                else:
                    rows.append(_row(f"B{i}", "G2", "static", task, k + 1, STATIC_TIMES[k] + i))
                    rows.append(_row(f"B{i}", "G2", "teleop", task, k + 1, TELEOP_TIMES[k] + i + 0.5))
            pid, group = (f"A{i}", "G1") if i % 2 == 0 else (f"B{i}", "G2")
            for cond in (("ilsa", "teleop") if group == "G1" else ("static", "teleop")):
                for item in LIKERT_ITEMS:
                    answers.append(dict(participant=pid, group=group, condition=cond, task=task, item=item,
                                        response=6 if cond != "teleop" else 3, simulated=True))
    for e in (1, 2, 3):
        for v, times in (("ilsa", [55.0, 45.0, 40.0, 35.0]), ("A", [55.0, 50.0, 48.0, 47.0]), ("static", [55.0, 55.0, 55.0, 55.0])):
            for k in range(4):
                rows.append(_row("PR", "ablation", "static" if v == "static" else "ilsa", "cereal", k + 1, times[k] + e, "ablation", v, e))
    return compute_results(trials_frame(rows), likert_frame(answers))


def test_reduction_is_the_hand_computed_percentage(results):
    red = results.reductions.set_index(["task", "group", "condition"])
    assert red.loc[("cereal", "G1", "ilsa"), "reduction_pct"] == pytest.approx(100 * (102 - 62) / 102)  # mean offset 2 s
    assert red.loc[("pill", "G2", "static"), "reduction_pct"] == pytest.approx(100 * (93 - 88.5) / 93)  # mean offset 3 s


def test_ilsa_minus_teleop_difference_is_the_hand_computed_mean(results):
    d = results.differences.set_index("task").loc["cereal"]
    assert d["diff"] == pytest.approx(np.mean(ILSA_TIMES) - np.mean(TELEOP_TIMES))
    assert d["diff_pct"] == pytest.approx(100 * (np.mean(ILSA_TIMES) - np.mean(TELEOP_TIMES)) / (np.mean(TELEOP_TIMES) + 2))


def test_pooled_test_has_one_pair_per_participant_and_trial_and_ilsa_always_faster(results):
    t = results.tests.set_index(["test", "task"])
    row = t.loc[("time_pooled_wilcoxon", "cereal")]
    assert row["n"] == 3 * 4 and row["statistic"] == 0.0 and row["effect_size"] == -1.0
    assert row["p_value"] == pytest.approx(2 / 2**12)  # exact: all 12 differences negative
    per_p = t.loc[("time_participant_mean_wilcoxon", "cereal")]
    assert per_p["n"] == 3 and per_p["p_value"] == pytest.approx(2 / 2**3)


def test_final_trial_mann_whitney_compares_one_value_per_participant(results):
    t = results.tests.set_index(["test", "task"])
    row = t.loc[("final_trial_ilsa_vs_static_mwu", "pill")]
    # ILSA trial 4: 60, 62, 64; static: 86.5, 88.5, 90.5 -> U = 0, exact p = 2 / C(6, 3) = 0.1
    assert row["n_a"] == 3 and row["n_b"] == 3 and row["statistic"] == 0.0 and row["p_value"] == pytest.approx(0.1)


def test_likert_rows_cover_seven_items_with_holm_and_medians(results):
    lik = results.tests.loc[results.tests["test"] == "likert_wilcoxon"]
    assert len(lik) == 14 and lik["p_holm"].notna().all()
    s = results.likert_summary.set_index(["task", "group", "condition", "item"])
    assert s.loc[("pill", "G1", "ilsa", "no_errors"), "median"] == 6 and s.loc[("pill", "G1", "ilsa", "no_errors"), "iqr"] == 0


def test_ablation_summary_and_ranking_and_checks(results):
    d = results.ablation_descriptives.set_index(["variant", "trial"])
    assert d.loc[("ilsa", 4), "mean"] == pytest.approx(37.0) and d.loc[("ilsa", 4), "sd"] == pytest.approx(1.0)
    r = results.ablation_reductions.set_index("variant")
    assert r.loc["ilsa", "reduction_pct"] == pytest.approx(100 * (57 - 37) / 57)
    checks = results.checks.set_index(["check", "task"])["met"]
    assert checks.loc[("ablation: ILSA has the lowest mean in every trial from 2 on", "cereal")] == True  # noqa: E712 (numpy bool)
    assert checks.loc[("ILSA reduction trial 1 to last >= 35 %", "cereal")] == True  # noqa: E712 (numpy bool)
    assert checks.loc[("static reduction trial 1 to last within +-10 %", "pill")] == True  # noqa: E712 (numpy bool)
    # only 12 pairs: p = 2/4096 = 0.00049 < 0.001 -> met
    assert checks.loc[("ILSA faster than teleop, pooled Wilcoxon p < 0.001", "cereal")] == True  # noqa: E712 (numpy bool)


def test_key_findings_show_the_papers_values_beside_the_computed_ones(results):
    kf = results.key_findings.set_index(["finding", "task", "unit"])
    assert kf.loc[("ILSA mean, trial 1", "cereal", "s"), "paper"] == "92.1"
    assert kf.loc[("ILSA mean, trial 1", "cereal", "s"), "study"] == "102.0"
    assert kf.loc[("ablation: ILSA mean, last trial", "cereal", "s"), "study"] == "37.0"
    assert kf.loc[("Likert items where ILSA > teleop, p < 0.05", "pill", ""), "study"].startswith("none")  # n = 3: p >= 0.25


def test_the_ablation_check_is_undecided_when_ilsa_was_not_run():
    """An ablation of other variants only (`--variants C2,static`) cannot say whether ILSA is the
    fastest: the check is left empty, not 'not met'."""
    rows = [_row("PR", "ablation", "static" if v == "static" else "ilsa", "cereal", k, t + e, "ablation", v, e)
            for e in (1, 2) for v, t in (("C2", 50.0), ("static", 55.0)) for k in (1, 2)]
    res = compute_results(trials_frame(rows), likert_frame([]))
    met = res.checks.set_index(["check", "task"])["met"]
    assert met.loc[("ablation: ILSA has the lowest mean in every trial from 2 on", "cereal")] is None

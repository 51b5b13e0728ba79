"""Review 20 (researcher-facing): the sensitivity test of a study with a participant mid-session,
an ablation of one variant, an unfinished ablation's table, and an --out holding an earlier
analysis without its report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats as ss

import analysis.figures
from analysis import analyze
from analysis.synthetic import write_synthetic_ablation, write_synthetic_study
from analysis.tables import ablation_table


def test_per_participant_means_use_only_the_trials_present_under_both_conditions(tmp_path):
    root = tmp_path / "study"
    write_synthetic_study(root, participants=6, tasks=("cereal",), steps_per_trial=3, seed=1)
    for pid in ("P000000", "P000002"):  # mid-session: ILSA trials 1-2 only, teleop 1-4 done
        for k in (3, 4):
            (root / "participants" / pid / "trials" / "ilsa" / "cereal" / f"trial{k}.mcap").unlink()
    res = analyze(root, tmp_path / "out", log=None)
    row = res.tests.loc[res.tests["test"] == "time_participant_mean_wilcoxon"].iloc[0]
    t = pd.read_csv(tmp_path / "out" / "trials.csv")
    g1 = t.loc[t["group"] == "G1"].pivot_table(index=["participant", "trial"], columns="condition",
                                               values="completion_time_s").dropna()
    means = g1.groupby("participant").mean()  # each participant over its matched trials only
    assert row["mean_b"] == pytest.approx(means["teleop"].mean())
    assert row["mean_a"] == pytest.approx(means["ilsa"].mean())
    assert row["p_value"] == pytest.approx(ss.wilcoxon(means["ilsa"] - means["teleop"]).pvalue)
    assert "4 trial(s) without the other condition's trial of the same number left out" in row["note"]
    full = tmp_path / "full"  # a complete study: the same test as before, no note about it
    write_synthetic_study(full, participants=4, tasks=("cereal",), steps_per_trial=3, seed=1)
    row = analyze(full, tmp_path / "out_full", log=None).tests.iloc[1]
    assert row["test"] == "time_participant_mean_wilcoxon" and "left out of the means" not in str(row["note"])


def test_an_ablation_of_one_variant_does_not_pass_the_lowest_mean_check(tmp_path):
    root = tmp_path / "abl"
    write_synthetic_ablation(root, experiments=2, variants=("ilsa",), steps_per_trial=3)
    out = tmp_path / "out"
    res = analyze(root, out, log=None)
    check = res.results.checks.iloc[0]
    assert check["check"].startswith("ablation: ILSA has the lowest mean") and check["met"] is None
    assert "the only variant run" in check["value"]
    assert pd.isna(pd.read_csv(out / "checks.csv")["met"].iloc[0])
    kf = res.results.key_findings.set_index("finding")
    assert "the only variant run" in kf.loc["ablation: variant with the lowest mean, trials 2 to last", "study"]
    assert "| ablation: ILSA has the lowest mean in every trial from 2 on | cereal |" in (out / "report.md").read_text()
    two = tmp_path / "abl2"  # two variants: the check is decided as before
    write_synthetic_ablation(two, experiments=2, variants=("ilsa", "static"), steps_per_trial=3)
    met = analyze(two, tmp_path / "out2", log=None).results.checks["met"].iloc[0]
    assert met is not None and bool(met) is True


def test_an_unfinished_ablation_table_shows_how_many_experiments_each_mean_has(tmp_path):
    root = tmp_path / "abl"
    write_synthetic_ablation(root, experiments=3, variants=("ilsa", "static"), steps_per_trial=3)
    (root / "participants" / "PABLATE" / "trials" / "exp3" / "static" / "cereal" / "trial4.mcap").unlink()
    res = analyze(root, tmp_path / "out", log=None)
    table = ablation_table(res.results.ablation_descriptives, res.results.ablation_reductions).set_index("variant")
    assert table.loc["static", "trial 4"].endswith("(n=2)") and table.loc["ilsa", "trial 4"].endswith("(n=3)")
    assert "(n=2)" in (tmp_path / "out" / "tables" / "ablation.tex").read_text()
    done = tmp_path / "done"  # every cell with the same n: no annotation
    write_synthetic_ablation(done, experiments=2, variants=("ilsa", "static"), steps_per_trial=3)
    res = analyze(done, tmp_path / "out_done", log=None)
    assert "(n=" not in ablation_table(res.results.ablation_descriptives, res.results.ablation_reductions).to_string()


def test_an_earlier_analysis_without_its_report_leaves_no_stale_outputs(tmp_path, monkeypatch):
    abl, users = tmp_path / "abl", tmp_path / "users"
    write_synthetic_ablation(abl, experiments=2, variants=("ilsa", "C1"), trials=2, steps_per_trial=3)
    write_synthetic_study(users, participants=2, trials=2, tasks=("pill",), steps_per_trial=3, questionnaires=False)
    out = tmp_path / "o"
    analyze(abl, out, log=None)
    stale = [out / "summary_ablation.csv", out / "summary_ablation.json", out / "tables" / "ablation.tex",
             out / "figures" / "fig3_ablation.png"]
    assert all(p.is_file() for p in stale)
    (out / "report.md").unlink()  # an earlier run stopped before its report, or the report was moved away
    analyze(users, out, log=None)
    assert [p for p in stale if p.exists()] == []
    assert (out / "figures" / "fig4_completion_times.png").is_file()

    def broken(*args, **kwargs):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(analysis.figures, "fig3_ablation", broken)  # this run stops after its tables
    with pytest.raises(RuntimeError):
        analyze(abl, out, log=None)
    assert not (out / "report.md").exists()  # the users' report does not sit beside the ablation's tables
    assert set(pd.read_csv(out / "trials.csv")["study_kind"]) == {"ablation"}
    monkeypatch.undo()
    analyze(abl, out, log=None)
    assert (out / "report.md").is_file() and not (out / "figures" / "fig4_completion_times.png").exists()
    assert np.isclose(len(pd.read_csv(out / "trials.csv")), 2 * 2 * 2)

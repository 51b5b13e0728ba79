"""`analyze` on a small study of real MCAP logs: every output written and well-formed, and the
numbers in the outputs recomputed independently from trials.csv / likert.csv."""

from __future__ import annotations

import io
from dataclasses import replace
import json
import re

import numpy as np
import pandas as pd
import pytest
import scipy.stats as ss
from matplotlib.image import imread

from analysis import analyze
from analysis.load import LIKERT_COLUMNS, TRIAL_COLUMNS
from analysis.report import REPORT_SECTIONS
from analysis.results import TESTS_COLUMNS
from analysis.synthetic import write_synthetic_ablation, write_synthetic_study

REQUIRED_TRIAL_COLUMNS = ["participant", "group", "condition", "task", "trial", "completion_time_s", "success", "overrides", "pauses", "contacts"]
REQUIRED_TEST_COLUMNS = ["test", "task", "comparison", "statistic", "p_value", "n", "effect_size", "method", "library_versions"]
TEX_TABLES = ["completion_times", "reductions", "differences", "tests", "likert", "ablation"]
FIGURES = ["fig4_completion_times.png", "fig5_likert_medians.png", "fig3_ablation.png"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    write_synthetic_study(root, participants=6, steps_per_trial=8, seed=2)
    write_synthetic_ablation(root, experiments=3, variants=("ilsa", "A", "C1"), steps_per_trial=8, seed=3)
    bad = root / "participants" / "P000001" / "trials" / "teleop" / "pill" / "trial3.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n garbage")  # valid magic, nothing after it
    out = tmp_path_factory.mktemp("out")
    err = io.StringIO()
    result = analyze(root, out, log=err)
    return result, out, err.getvalue()


def test_every_output_file_is_written(run):
    _, out, _ = run
    for name in ["trials", "likert", "tests", "exclusions", "key_findings"]:
        assert (out / f"{name}.csv").stat().st_size > 0 and (out / f"{name}.json").stat().st_size > 0
    for t in TEX_TABLES:
        assert (out / "tables" / f"{t}.tex").is_file()
    for f in FIGURES:
        assert (out / "figures" / f).is_file()
    assert (out / "report.md").is_file()


def test_csv_columns_are_the_documented_ones(run):
    _, out, _ = run
    trials = pd.read_csv(out / "trials.csv")
    assert list(trials.columns) == TRIAL_COLUMNS and set(REQUIRED_TRIAL_COLUMNS) <= set(trials.columns)
    assert list(pd.read_csv(out / "likert.csv").columns) == LIKERT_COLUMNS
    tests = pd.read_csv(out / "tests.csv")
    assert list(tests.columns) == TESTS_COLUMNS and set(REQUIRED_TEST_COLUMNS) <= set(tests.columns)
    assert len(trials) == 6 * 2 * 2 * 4 - 1 + 3 * 3 * 4


@pytest.mark.parametrize("name", ["trials", "likert", "tests", "exclusions", "key_findings", "summary_completion_time", "summary_likert", "summary_ablation", "checks"])
def test_codebook_documents_every_column_and_every_observed_level(run, name):
    _, out, _ = run
    frame = pd.read_csv(out / f"{name}.csv", dtype=str)
    book = json.loads((out / f"{name}.json").read_text())
    assert list(book) == list(frame.columns)
    for col, entry in book.items():
        assert entry["Description"] and "not documented" not in entry["Description"], col
        assert set(entry) <= {"Description", "Levels", "Units"}
        if "Levels" in entry and name != "exclusions":
            assert "undocumented level" not in entry["Levels"].values(), (col, entry["Levels"])
    if name == "trials":
        assert book["completion_time_s"]["Units"] == "s"
        assert {"G1", "G2"} <= set(book["group"]["Levels"]) and set(book["condition"]["Levels"]) == {"ilsa", "teleop", "static"} and {"A", "C1"} <= set(book["variant"]["Levels"])
    if name == "likert":
        assert set(book["response"]["Levels"]) == {str(i) for i in range(1, 8)}


def test_latex_tables_are_complete_tabulars_with_escaped_text(run):
    _, out, _ = run
    for t in TEX_TABLES:
        tex = (out / "tables" / f"{t}.tex").read_text()
        assert tex.startswith("\\begin{table}") and tex.rstrip().endswith("\\end{table}")
        for token in ("\\begin{tabular}", "\\toprule", "\\midrule", "\\bottomrule", "\\end{tabular}", f"\\label{{tab:{t.replace('_', '-')}}}"):
            assert token in tex, (t, token)
        body = tex.split("\\midrule")[1].split("\\bottomrule")[0]
        assert re.search(r"(?<!\\)_", body) is None, f"unescaped underscore in {t}.tex"
        assert re.search(r"(?<!\\)%", tex) is None, f"unescaped percent in {t}.tex"
        ncols = tex.split("\\begin{tabular}{")[1].split("}")[0]
        for line in body.strip().splitlines():
            assert line.count(" & ") == len(ncols) - 1, (t, line)


def test_figures_are_non_empty_pngs(run):
    _, out, _ = run
    for f in FIGURES:
        p = out / "figures" / f
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 600
        assert float(np.std(img[..., :3])) > 0.05, f"{f} looks blank"


def test_report_has_every_section_in_order_and_links_the_figures(run):
    _, out, _ = run
    text = (out / "report.md").read_text()
    positions = [text.index(h + "\n") for h in REPORT_SECTIONS]
    assert positions == sorted(positions)
    for f in FIGURES:
        assert f"(figures/{f})" in text
    assert "scipy=" in text and "numpy=" in text


def test_unreadable_file_is_reported_on_stderr_in_the_report_and_in_exclusions_csv(run):
    result, out, err = run
    rel = "participants/P000001/trials/teleop/pill/trial3.mcap"
    assert f"excluded: {rel}: unreadable" in err
    assert rel in (out / "report.md").read_text()
    assert list(pd.read_csv(out / "exclusions.csv")["file"]) == [rel]
    assert [e.path for e in result.exclusions] == [rel]


def test_completion_time_table_matches_a_groupby_on_trials_csv(run):
    result, out, _ = run
    trials = pd.read_csv(out / "trials.csv")
    user = trials[trials["study_kind"] == "user_study"]
    g = user.groupby(["task", "group", "condition", "trial"])["completion_time_s"]
    desc = result.results.time_descriptives.set_index(["task", "group", "condition", "trial"])
    assert np.allclose(desc["mean"], g.mean().loc[desc.index])
    assert np.allclose(desc["sd"], g.std(ddof=1).loc[desc.index])
    cell = f"{g.mean().loc[('cereal', 'G1', 'ilsa', 1)]:.1f} ± {g.std().loc[('cereal', 'G1', 'ilsa', 1)]:.1f}"
    assert cell in (out / "report.md").read_text()


def test_pooled_wilcoxon_in_tests_csv_equals_scipy_on_trials_csv(run):
    _, out, _ = run
    trials = pd.read_csv(out / "trials.csv")
    tests = pd.read_csv(out / "tests.csv")
    for task in ("cereal", "pill"):
        g1 = trials[(trials["group"] == "G1") & (trials["task"] == task)]
        wide = g1.pivot_table(index=["participant", "trial"], columns="condition", values="completion_time_s").dropna()
        oracle = ss.wilcoxon(wide["ilsa"], wide["teleop"], method="exact", zero_method="wilcox", correction=False)
        row = tests[(tests["test"] == "time_pooled_wilcoxon") & (tests["task"] == task)].iloc[0]
        assert row["n"] == len(wide) == 12
        assert row["p_value"] == pytest.approx(oracle.pvalue, abs=1e-12)
        assert row["statistic"] == pytest.approx(oracle.statistic)


def test_final_trial_mann_whitney_rows_equal_scipy_on_trials_csv(run):
    _, out, _ = run
    trials = pd.read_csv(out / "trials.csv")
    tests = pd.read_csv(out / "tests.csv")
    last = trials[(trials["trial"] == 4) & (trials["task"] == "cereal") & (trials["study_kind"] == "user_study")]
    x = last[(last["condition"] == "ilsa")]["completion_time_s"]
    y = last[(last["condition"] == "static")]["completion_time_s"]
    row = tests[(tests["test"] == "final_trial_ilsa_vs_static_mwu") & (tests["task"] == "cereal")].iloc[0]
    assert row["p_value"] == pytest.approx(ss.mannwhitneyu(x, y, method="exact").pvalue, abs=1e-12)


def test_likert_tests_cover_seven_items_per_task_with_holm_within_task(run):
    _, out, _ = run
    tests = pd.read_csv(out / "tests.csv")
    lik = tests[tests["test"] == "likert_wilcoxon"]
    assert lik.groupby("task")["item"].nunique().to_dict() == {"cereal": 7, "pill": 7}
    for _, g in lik.groupby("task"):
        p = g["p_value"].to_numpy()
        ok = ~np.isnan(p)
        assert np.all(g["p_holm"].to_numpy()[ok] >= p[ok] - 1e-15)


def test_ablation_is_reported_as_mean_and_sd_per_variant_per_trial(run):
    result, out, _ = run
    trials = pd.read_csv(out / "trials.csv")
    abl = trials[trials["study_kind"] == "ablation"]
    g = abl.groupby(["variant", "trial"])["completion_time_s"]
    d = result.results.ablation_descriptives.set_index(["variant", "trial"])
    assert np.allclose(d["mean"], g.mean().loc[d.index]) and np.allclose(d["sd"], g.std().loc[d.index])
    assert set(d.index.get_level_values("variant")) == {"ilsa", "A", "C1"}
    text = (out / "report.md").read_text()
    assert "Lowest mean per trial (cereal): trial 2:" in text
    assert f"{g.mean().loc[('C1', 3)]:.1f} ± {g.std().loc[('C1', 3)]:.1f}" in (out / "tables" / "ablation.tex").read_text().replace("$\\pm$", "±")


def test_the_ablation_tests_take_another_reference_variant_on_request(run, tmp_path):
    from scipy.stats import wilcoxon

    from analysis import analyze_frames
    from ilsa.exceptions import DataError

    result, _, _ = run
    res = analyze_frames(result.loaded, tmp_path / "ref", ablation_reference="C1").results
    rows = res.tests.loc[res.tests["test"] == "ablation_wilcoxon"]
    assert sorted(rows["comparison"].str.split(" \\(").str[0]) == ["C1 vs A", "C1 vs ilsa"]
    t = result.loaded.trials
    late = t.loc[(t["study_kind"] == "ablation") & (t["trial"] >= 2)].pivot_table(
        index=["experiment", "trial"], columns="variant", values="completion_time_s")
    p = wilcoxon(late["C1"], late["A"]).pvalue  # scipy directly, on the same experiment x trial pairs
    assert np.isclose(rows.loc[rows["comparison"].str.startswith("C1 vs A"), "p_value"].iloc[0], p)
    assert "C1 (`analyze --reference`) vs each variant from trial 2" in (tmp_path / "ref" / "report.md").read_text()
    with pytest.raises(DataError, match="reference variant 'B9' has no ablation trials from trial 2 on for task "
                                        "cereal; variants: A, C1, ilsa"):
        analyze_frames(result.loaded, tmp_path / "bad", ablation_reference="B9")
    assert not (tmp_path / "bad").exists()  # refused before anything was written
    t = result.loaded.trials
    no_ilsa = replace(result.loaded, trials=t.loc[t["variant"] != "ilsa"])
    with pytest.raises(DataError, match="reference variant 'ilsa' has no ablation trials"):
        analyze_frames(no_ilsa, tmp_path / "bad", ablation_reference="ilsa")  # named, so checked
    assert len(analyze_frames(no_ilsa, tmp_path / "default").results.tests.query("test == 'ablation_wilcoxon'")) == 0
    user_only = replace(result.loaded, trials=t.loc[t["study_kind"] == "user_study"])
    with pytest.raises(DataError, match="--reference 'C1': these logs hold no ablation trials to test"):
        analyze_frames(user_only, tmp_path / "bad", ablation_reference="C1")


def test_key_findings_put_the_papers_numbers_next_to_values_recomputed_from_trials_csv(run):
    _, out, _ = run
    kf = pd.read_csv(out / "key_findings.csv", dtype=str, keep_default_na=False).set_index(["finding", "task", "unit"])
    trials = pd.read_csv(out / "trials.csv")
    il = trials[(trials["study_kind"] == "user_study") & (trials["condition"] == "ilsa") & (trials["task"] == "pill")]
    m1, m4 = il[il["trial"] == 1]["completion_time_s"].mean(), il[il["trial"] == 4]["completion_time_s"].mean()
    row = kf.loc[("ILSA reduction, trial 1 to last", "pill", "%")]
    assert row["paper"] == "35.7" and row["study"] == f"{100 * (m1 - m4) / m1:.1f}"
    g1 = trials[(trials["group"] == "G1") & (trials["task"] == "cereal")]
    te = g1[g1["condition"] == "teleop"]["completion_time_s"].mean()
    d = g1[g1["condition"] == "ilsa"]["completion_time_s"].mean() - te
    assert kf.loc[("ILSA - teleop, mean over all trials", "cereal", "s"), "study"] == f"{d:.2f}"
    assert kf.loc[("ILSA - teleop, mean over all trials", "cereal", "% of teleop"), "study"] == f"{100 * d / te:.2f}"
    assert kf.loc[("ablation: ILSA reduction, trial 1 to last", "cereal", "%"), "paper"] == "35.5"
    assert kf.loc[("ablation: variant with the lowest mean, trials 2 to last", "cereal", ""), "study"].startswith("trial 2: ")
    assert "| ILSA reduction, trial 1 to last | pill | 35.7 |" in (out / "report.md").read_text()


def test_output_path_that_is_a_file_is_rejected(tmp_path, run):
    from ilsa.exceptions import DataError

    result, _, _ = run
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(DataError, match="is a file; give a directory"):
        from analysis import analyze_frames

        analyze_frames(result.loaded, f)


def test_an_output_folder_that_cannot_be_made_or_written_is_refused_before_the_logs_are_read(tmp_path, monkeypatch):
    """Before, `analyze` read every log and only then failed to make or write OUT (a helper's review)."""
    import analysis.load
    from ilsa.exceptions import ConfigError, DataError

    def never(*a, **k):
        raise AssertionError("the logs were read before the output folder was checked")

    monkeypatch.setattr(analysis.load, "load_study", never)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ConfigError, match=r"output folder .*file/sub/out lies under .*file, which is a file, not a folder"):
        analyze(tmp_path / "study", f / "sub" / "out", log=None)
    with pytest.raises(DataError, match="is a file; give a directory"):
        analyze(tmp_path / "study", f, log=None)
    monkeypatch.setattr("study.paths.os.access", lambda path, mode: False)  # as root, chmod cannot make a folder unwritable
    with pytest.raises(ConfigError, match=f"the folder {tmp_path} is not writable"):
        analyze(tmp_path / "study", tmp_path / "new" / "out", log=None)
    assert not (tmp_path / "new").exists()


def test_analysis_of_a_study_without_questionnaires_or_ablation_still_writes_every_section(tmp_path):
    root = tmp_path / "s"
    write_synthetic_study(root, participants=2, trials=2, tasks=("pill",), steps_per_trial=3, questionnaires=False)
    out = tmp_path / "o"
    res = analyze(root, out, log=None)
    text = (out / "report.md").read_text()
    assert all(h in text for h in REPORT_SECTIONS)
    assert "_No ablation trials in this study directory._" in text and "_no questionnaire answers_" in text
    assert not (out / "figures" / "fig3_ablation.png").exists()
    findings = text.split("## ")[3]  # the key findings: only those these data give, the rest counted
    kf = pd.read_csv(out / "key_findings.csv", keep_default_na=False)
    assert "| ablation:" not in findings and (kf["finding"].str.startswith("ablation:")).any()
    assert f"_{int((kf['study'] == 'n/a').sum())} findings these data lack (n/a) are left out here" in findings
    # one participant per group: the tests with fewer than 2 units are NaN with a reason, and the
    # pooled test's 2 pairs give p >= 2/2**2 with that smallest attainable p noted; no crash
    t = res.tests.set_index("test")
    assert t.loc["time_pooled_wilcoxon", "p_value"] >= 0.5
    assert "smallest attainable p with n=2 is 0.5 > 0.05" in t.loc["time_pooled_wilcoxon", "note"]
    for name in ("time_participant_mean_wilcoxon", "final_trial_teleop_groups_mwu", "final_trial_ilsa_vs_static_mwu"):
        assert np.isnan(t.loc[name, "p_value"]) and t.loc[name, "note"], name
    # a 2-trial protocol: "last trial" is trial 2, not a missing trial 4
    assert set(res.results.reductions["last_trial"]) == {2} and res.results.reductions["mean_last"].notna().all()
    assert t.loc["final_trial_teleop_groups_mwu", "comparison"] == "teleop G1 vs teleop G2 (trial 2)"
    assert "| trial 1 mean [s] | trial 2 mean [s] |" in text


def test_summary_text_holds_the_key_tables_for_printing(run):
    result, out, _ = run
    text = result.summary_text()
    assert "Completion time [s], mean ± SD:" in text and "This study next to the paper:" in text
    assert "Acceptance checks (issue 5):" in text and "Ablation completion time" in text
    assert str(out) in text


def test_computing_the_results_never_modifies_the_loaded_frames(run):
    from analysis.results import compute_results

    result, _, _ = run
    trials, likert = result.trials.copy(), result.likert.copy()
    compute_results(result.trials, result.likert)
    pd.testing.assert_frame_equal(result.trials, trials)
    pd.testing.assert_frame_equal(result.likert, likert)


def test_an_analysis_into_a_used_directory_leaves_nothing_of_the_earlier_one(tmp_path):
    both, users = tmp_path / "both", tmp_path / "users"
    write_synthetic_study(both, participants=2, trials=2, tasks=("pill",), steps_per_trial=3)
    write_synthetic_ablation(both, experiments=2, variants=("ilsa", "C1"), trials=2, steps_per_trial=3, seed=3)
    write_synthetic_study(users, participants=2, trials=2, tasks=("pill",), steps_per_trial=3, questionnaires=False)
    out = tmp_path / "o"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "mine.png").write_bytes(b"x")  # not the analysis' own: kept
    analyze(both, out, log=None)
    ablation_files = [out / "summary_ablation.csv", out / "summary_ablation.json", out / "tables" / "ablation.tex",
                      out / "figures" / "fig3_ablation.png", out / "figures" / "fig5_likert_medians.png"]
    assert all(p.is_file() for p in ablation_files)
    analyze(users, out, log=None)  # no ablation, no questionnaires
    assert [p for p in ablation_files if p.exists()] == []
    assert not (out / "tables" / "likert.tex").exists()  # no answers: no empty table (nor the earlier one)
    assert (out / "tables" / "completion_times.tex").is_file()
    abl = tmp_path / "abl"
    write_synthetic_ablation(abl, experiments=2, variants=("ilsa", "C1"), trials=2, steps_per_trial=3, seed=3)
    analyze(abl, tmp_path / "o_abl", log=None)
    assert sorted(p.name for p in (tmp_path / "o_abl" / "tables").iterdir()) == ["ablation.tex", "tests.tex"]
    assert "tables/completion_times.tex" not in (tmp_path / "o_abl" / "report.md").read_text()
    assert (out / "figures" / "fig4_completion_times.png").is_file() and (out / "figures" / "mine.png").is_file()
    own = tmp_path / "paper"  # a folder no analysis wrote: its files are never removed
    (own / "figures").mkdir(parents=True)
    (own / "figures" / "fig3_ablation.png").write_bytes(b"the user's own figure")
    analyze(users, own, log=None)
    assert (own / "figures" / "fig3_ablation.png").read_bytes() == b"the user's own figure"

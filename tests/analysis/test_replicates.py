"""bench/replicates.py: the checks and key findings of several analysed studies side by side."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import pandas as pd
import pytest

from analysis import analyze
from analysis.synthetic import write_synthetic_ablation, write_synthetic_study
from tests.bench_scripts import load_bench


def _module():
    return load_bench("replicates")


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    dirs = []
    for seed in (5, 6):
        root = tmp_path_factory.mktemp(f"study{seed}")
        write_synthetic_study(root, participants=4, steps_per_trial=6, seed=seed)
        write_synthetic_ablation(root, experiments=2, variants=("ilsa", "A", "C2"), steps_per_trial=6, seed=seed)
        (root / "study.json").write_text(json.dumps({"seed": 1000 + seed}))
        analyze(root, root / "analysis", log=io.StringIO())
        dirs.append(root)
    return dirs


def test_each_check_is_shown_per_study_and_counted(studies):
    mod = _module()
    outs = {mod.label(d, d / "analysis"): d / "analysis" for d in studies}
    assert list(outs) == [f"{d.name} (seed {1000 + s})" for d, s in zip(studies, (5, 6))]
    table = mod.checks_table(outs)
    for i, (name, out) in enumerate(outs.items()):
        c = pd.read_csv(out / "checks.csv", dtype=str, keep_default_na=False)
        assert list(table[name]) == [f"{v} ({'met' if m == 'True' else 'not met'})" for v, m in zip(c["value"], c["met"])]
    both = [pd.read_csv(o / "checks.csv", dtype=str)["met"].eq("True") for o in outs.values()]
    assert list(table["met"]) == [f"{int(a) + int(b)} of 2" for a, b in zip(*both)]


def test_ablation_ranks_ilsa_among_the_variants_from_trial_2(studies):
    mod = _module()
    outs = {d.name: d / "analysis" for d in studies}
    table = mod.ablation_table(outs)
    assert sorted(set(table["trial"])) == [2, 3, 4]
    for name, out in outs.items():
        s = pd.read_csv(out / "summary_ablation.csv")
        for trial in (2, 3, 4):
            g = s[s["trial"] == trial].sort_values("mean")
            row = table[(table["study"] == name) & (table["trial"] == trial)].iloc[0]
            assert row["ilsa rank"] == f"{list(g['variant']).index('ilsa') + 1} of 3"
            assert row["fastest"].startswith(g["variant"].iloc[0])


def test_the_fastest_variant_is_named_when_it_is_not_ilsa(tmp_path):
    mod = _module()
    out = tmp_path / "analysis"
    out.mkdir()
    rows = [("cereal", v, k, m) for k in (1, 2, 3, 4)
            for v, m in (("ilsa", 40.0 - k), ("C2", 41.0 - 3 * k), ("A", 45.0 - k))]
    pd.DataFrame(rows, columns=["task", "variant", "trial", "mean"]).to_csv(out / "summary_ablation.csv", index=False)
    table = mod.ablation_table({"x": out})
    assert list(table["trial"]) == [2, 3, 4]  # trial 1: the same base model for every variant
    assert list(table["ilsa rank"]) == ["2 of 3"] * 3 and list(table["fastest"]) == ["C2 (35.0 s)", "C2 (32.0 s)", "C2 (29.0 s)"]
    assert list(table["ilsa mean [s]"]) == [38.0, 37.0, 36.0]


def test_main_prints_the_tables_and_refuses_a_folder_without_an_analysis(studies, tmp_path, capsys):
    mod = _module()
    buf = io.StringIO()
    with redirect_stdout(buf):
        mod.main([str(d) for d in studies] + ["--ablation"])
    text = buf.getvalue()
    assert "ILSA reduction trial 1 to last" in text and "ilsa rank" in text
    with pytest.raises(SystemExit) as e:
        mod.main([str(tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path) in err[0]
    # an analysis without key_findings.csv, or a user study under --ablation: one line, nothing printed
    (tmp_path / "checks.csv").write_text((studies[0] / "analysis" / "checks.csv").read_text())
    full = tmp_path / "no_ablation"
    full.mkdir()
    for name in ("checks.csv", "key_findings.csv"):
        (full / name).write_text((studies[0] / "analysis" / name).read_text())
    for argv, words in (([str(tmp_path)], "key_findings.csv"), ([str(full), "--ablation"], "summary_ablation.csv")):
        buf = io.StringIO()
        with redirect_stdout(buf), pytest.raises(SystemExit) as e:
            mod.main(argv)
        assert e.value.code == 2 and buf.getvalue() == ""
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


def test_tied_variants_share_the_rank_and_are_all_named_fastest(tmp_path):
    """As `analyze` ranks them: ilsa tied with C2 for the lowest mean is rank 1, not 1 or 2 by name."""
    mod = _module()
    out = tmp_path / "analysis"
    out.mkdir()
    rows = [("cereal", v, k, m) for k in (1, 2) for v, m in (("C2", 40.0), ("A", 40.0), ("ilsa", 40.0), ("static", 45.0))]
    pd.DataFrame(rows, columns=["task", "variant", "trial", "mean"]).to_csv(out / "summary_ablation.csv", index=False)
    table = mod.ablation_table({"x": out})
    assert list(table["ilsa rank"]) == ["1 of 4"]
    assert sorted(table["fastest"].iloc[0].removesuffix(" (40.0 s)").split(", ")) == ["A", "C2", "ilsa"]


def test_an_analysis_directory_given_itself_is_labelled_with_its_study(studies):
    mod = _module()
    labels = [mod.label(d / "analysis", d / "analysis") for d in studies]
    assert labels == [f"{d.name} (seed {1000 + s})" for d, s in zip(studies, (5, 6))]

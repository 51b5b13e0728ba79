"""The bench scripts the README names for researchers, on a protocol of fewer than 4 trials per
block and with bad arguments (an argparse error, never a traceback)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from tests.bench_scripts import BENCH, load_bench


def _row(variant, trial, t, condition="ilsa"):
    return {"participant": "P1", "task": "cereal", "condition": condition, "variant": variant, "experiment": 1,
            "trial": trial, "completion_time_s": t}


def test_replay_study_reports_the_change_to_the_protocols_last_trial(capsys):
    mod = load_bench("replay_study")
    mod.report([_row("ilsa", 1, 50.0), _row("ilsa", 2, 40.0)], None)  # trials_per_block = 2
    line = capsys.readouterr().out.strip()
    assert "t1->t2 -20.0 %" in line and "t1->t4" not in line, line


@pytest.mark.parametrize("trials", ["x", "1,,4", "0,4"])
def test_study_time_budget_refuses_bad_trial_numbers_as_a_usage_error(tmp_path, trials):
    (tmp_path / "study.json").write_text("{}")
    r = subprocess.run([sys.executable, str(BENCH / "study_time_budget.py"), str(tmp_path), "--trials", trials],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "--trials" in r.stderr.strip().splitlines()[-1] and repr(trials) in r.stderr


BAD_ARGS = [
    ("e2e_check", ["--participants", "0"], "--participants", "'0'"),
    ("e2e_check", ["--tasks", "cereal,soup"], "--tasks", "'soup'"),
    ("e2e_check", ["--conditions", "fly"], "--conditions", "'fly'"),
    ("e2e_check", ["--variant", "ilsa,C2"], "--variant", "one variant only"),
    ("e2e_check", ["--finetune-lr", "nan"], "--finetune-lr", "'nan'"),
    ("trial_breakdown", ["--tasks", "soup"], "--tasks", "'soup'"),
    ("bench_policy", ["--steps", "0"], "--steps", "'0'"),
    ("bench_policy", ["--config", "nope"], "model config", "'nope'"),
    ("bench_trial", ["--repeats", "0"], "--repeats", "'0'"),
    ("bench_update", ["--threads", "-1"], "--threads", "'-1'"),
    ("bench_update", ["--epochs", "x"], "--epochs", "'x' is not an integer"),
    ("bench_sim", ["--seconds", "inf"], "--seconds", "'inf'"),
    ("bench_pretrain", ["--reach", "0"], "--reach", "'0'"),
    ("bench_adaptation", ["--variants", "ilsa,Q"], "--variants", "'Q'"),
    ("bench_analyze", ["--repeats", "0"], "--repeats", "'0'"),
    ("update_proxy", ["--variants", "X"], "--variants", "'X'"),
    ("ablation_retention", ["/nonexistent", "--n", "0"], "--n", "'0'"),
    ("ablation_transfer", ["/nonexistent", "--seed", "-3"], "--seed", "'-3'"),
    ("study_agreement", ["/nonexistent", "--epochs", "0"], "--epochs", "'0'"),
    ("study_time_budget", ["/nonexistent", "--near", "-1"], "--near", "'-1'"),
    ("study_time_budget", ["/nonexistent"], "not a study directory", "/nonexistent"),
    ("replay_study", ["/nonexistent"], "not a study directory", "/nonexistent"),
    ("replay_study", ["/nonexistent", "--conditions", "static,x"], "--conditions", "'x'"),
    ("near_target_probe", ["/nonexistent"], "not a study directory", "/nonexistent"),
    ("teleop_margin", ["/nonexistent.csv", "--step", "0"], "--step", "'0'"),
    ("e2e_check", ["--json", "/"], "--json", "/ is a folder"),
    ("bench_policy", ["--json", "/proc/x.json"], "--json", "the folder /proc refuses a new file"),
    ("ablation_retention", ["/nonexistent", "--json", "/"], "--json", "/ is a folder"),
    ("ablation_transfer", ["/nonexistent", "--json", "/proc/x.json"], "--json", "/proc"),
    ("near_target_probe", ["/nonexistent", "--json", "/"], "--json", "/ is a folder"),
    ("replay_study", ["/nonexistent", "--json", "/"], "--json", "/ is a folder"),
    ("teleop_margin", ["/nonexistent.csv", "--task", "cereal,pill"], "--task", "one task only"),
]


@pytest.mark.parametrize(("script", "argv", "names", "value"), BAD_ARGS, ids=[f"{s}{' '.join(a)}" for s, a, *_ in BAD_ARGS])
def test_bench_scripts_refuse_bad_arguments_in_one_line_before_any_work(monkeypatch, capsys, script, argv, names, value):
    """Every benchmark script checks its numbers and names when it parses them (not after minutes of
    pretraining, as `e2e_check --participants -1` did) and turns a project error or a missing file
    into one line, exit 2 (they gave tracebacks: `bench_policy --steps 0`, `results_tables` on a missing
    file)."""
    mod = load_bench(script)
    common = load_bench("_common")
    monkeypatch.setattr(sys, "argv", [f"{script}.py", *argv])
    with pytest.raises(SystemExit) as e:
        common.run_script(mod.main)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2, err
    last = err.splitlines()[-1]
    assert "Traceback" not in err and "error" in last and names in last and value in last, err


def test_results_tables_names_a_missing_column_file_or_an_unparsable_table(tmp_path, monkeypatch, capsys):
    mod, common = load_bench("results_tables"), load_bench("_common")
    csv = tmp_path / "trials.csv"
    csv.write_text("task,condition,trial,completion_time_s,success,pauses,overrides,contacts,steps\n"
                   "cereal,ilsa,1,50.0,True,3,1,0,1000\n")
    monkeypatch.setattr(sys, "argv", ["results_tables.py", str(csv), "--by", "task,phase"])
    with pytest.raises(SystemExit) as e:
        common.run_script(mod.main)
    assert e.value.code == 2 and "no column 'phase'" in capsys.readouterr().err
    monkeypatch.setattr(sys, "argv", ["results_tables.py", str(tmp_path / "none.csv")])
    with pytest.raises(SystemExit) as e:  # a file-system refusal: exit 1, as the ilsa-study CLI's
        common.run_script(mod.main)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 1 and err == f"error: {tmp_path / 'none.csv'}: No such file or directory", err
    csv.write_text('a,b\n1,2\n"3,4\n')
    monkeypatch.setattr(sys, "argv", ["results_tables.py", str(csv)])
    with pytest.raises(SystemExit) as e:
        common.run_script(mod.main)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err.startswith("error: cannot read the table") and len(err.splitlines()) == 1, err


def test_teleop_margin_finds_the_smallest_teleop_shift_that_makes_ilsa_faster(tmp_path, monkeypatch, capsys):
    """Two participants x 4 trials: ILSA 10 s slower than teleoperation in trial 1, 1-3 s faster after.
    Checked against scipy.stats.wilcoxon (exact, no ties) at each shift, independently of analysis.stats."""
    from scipy.stats import wilcoxon

    mod, common = load_bench("teleop_margin"), load_bench("_common")
    teleop = {("P1", 1): 30.0, ("P1", 2): 31.0, ("P1", 3): 29.5, ("P1", 4): 30.5,
              ("P2", 1): 33.0, ("P2", 2): 32.0, ("P2", 3): 34.0, ("P2", 4): 33.5}
    delta = {1: 10.0, 2: -1.0, 3: -2.0, 4: -3.0}
    rows = []
    for (pid, k), t in teleop.items():
        extra = 0.25 if pid == "P2" else 0.0  # no tied |d|: the exact test applies
        rows.append({"participant": pid, "condition": "teleop", "task": "cereal", "trial": k, "completion_time_s": t})
        rows.append({"participant": pid, "condition": "ilsa", "task": "cereal", "trial": k,
                     "completion_time_s": t + delta[k] + extra})
    rows.append({"participant": "P3", "condition": "static", "task": "cereal", "trial": 1, "completion_time_s": 99.0})
    csv = tmp_path / "trials.csv"
    pd.DataFrame(rows).to_csv(csv, index=False)
    ilsa, tele = mod.paired_times(pd.read_csv(csv), "cereal")
    assert ilsa.size == 8  # P3 (no teleop) left out
    shifts = np.arange(0.0, 12.0, 0.5)
    got = mod.margin_rows(ilsa, tele, shifts)
    for r, s in zip(got, shifts):
        d = ilsa - tele - s
        if np.all(d != 0) and np.unique(np.abs(d)).size == d.size:
            assert r["p"] == pytest.approx(wilcoxon(d, method="exact").pvalue, rel=1e-9)
    expected = next(s for s in shifts if np.mean(ilsa - tele - s) < 0 and wilcoxon(ilsa - tele - s, method="exact").pvalue < 0.05)
    assert mod.first_met(got, 0.05)["shift_s"] == expected
    assert mod.first_met(got, 1e-9) is None  # 8 pairs cannot reach it
    monkeypatch.setattr(sys, "argv", ["teleop_margin.py", str(csv), "--alpha", "0.05", "--max-shift", "11.5", "--step", "0.5"])
    common.run_script(mod.main)
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"smallest shift with ILSA faster at p < 0.05: {expected:g} s")


def test_replay_study_against_a_missing_file_is_a_file_system_refusal_and_one_not_json_a_project_error(
        tmp_path, monkeypatch, capsys):
    """`--against` is read before the replay: a missing file exits 1 (a file-system refusal, as the
    ilsa-study CLI's and results_tables' missing file), a file that is not JSON 2."""
    mod, common = load_bench("replay_study"), load_bench("_common")
    missing = tmp_path / "base.json"
    monkeypatch.setattr(sys, "argv", ["replay_study.py", str(tmp_path), "--against", str(missing)])
    with pytest.raises(SystemExit) as e:
        common.run_script(mod.main)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 1 and err == f"error: cannot read --against {str(missing)!r}: No such file or directory", err
    missing.write_text("{not json")
    with pytest.raises(SystemExit) as e:
        common.run_script(mod.main)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err.startswith(f"error: cannot read --against {str(missing)!r}: ") and "\n" not in err, err

"""The bench scripts the README names for researchers, on a protocol of fewer than 4 trials per
block and with bad arguments (an argparse error, never a traceback)."""

from __future__ import annotations

import subprocess
import sys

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

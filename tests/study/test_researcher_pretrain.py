"""`ilsa-study pretrain` as a researcher runs it: a refusal is one line on stderr."""

from __future__ import annotations

import subprocess
import sys


def test_pretrain_refuses_data_of_another_task_in_one_line_before_any_training(tmp_path):
    npz = tmp_path / "cereal.npz"
    ok = subprocess.run([sys.executable, "-m", "study.cli", "pretrain", "--task", "cereal", "--out",
                         str(tmp_path / "c.pt"), "--config", "test", "--recipe", "test", "--steps", "2",
                         "--save-data", str(npz)], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    r = subprocess.run([sys.executable, "-m", "study.cli", "pretrain", "--task", "pill", "--out",
                        str(tmp_path / "p.pt"), "--config", "test", "--recipe", "test", "--steps", "2",
                        "--data", str(npz)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"error: --data {npz}: the trajectories are for task 'cereal', not 'pill'"]
    assert not (tmp_path / "p.pt").exists()

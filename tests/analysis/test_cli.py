"""`ilsa-study analyze DIR --out OUT` on a small fake study: outputs, stderr reports, exit codes."""

from __future__ import annotations

import subprocess
import sys

import pandas as pd
from typer.testing import CliRunner

from analysis.synthetic import write_synthetic_study
from study.cli import app

runner = CliRunner()


def _invoke(*args: str):
    return runner.invoke(app, ["analyze", *args])


def test_analyze_command_writes_outputs_and_reports_a_damaged_file_on_stderr(tmp_path):
    root = tmp_path / "study"
    write_synthetic_study(root, participants=2, trials=2, steps_per_trial=4)
    bad = root / "participants" / "P000000" / "trials" / "ilsa" / "cereal" / "trial2.mcap"
    bad.write_bytes(bad.read_bytes()[:200])
    out = tmp_path / "out"
    res = _invoke(str(root), "--out", str(out))
    assert res.exit_code == 0, res.output
    assert "excluded: participants/P000000/trials/ilsa/cereal/trial2.mcap: " in res.stderr
    assert f"report: {out / 'report.md'}" in res.stdout
    assert "analysed 15 trials" in res.stdout and "1 excluded" in res.stdout
    assert len(pd.read_csv(out / "trials.csv")) == 15
    assert (out / "report.md").is_file() and (out / "tests.json").is_file()


def test_missing_study_directory_gives_one_line_error_and_exit_code_2(tmp_path):
    res = _invoke(str(tmp_path / "absent"), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [f"error: study directory '{tmp_path / 'absent'}' does not exist"]


def test_directory_without_logs_gives_one_line_error_and_exit_code_2(tmp_path):
    res = _invoke(str(tmp_path), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2
    assert res.stderr.strip() == f"error: no trial logs (*.mcap) found under '{tmp_path}'"


def test_study_whose_every_log_is_unreadable_lists_them_and_exits_2(tmp_path):
    bad = tmp_path / "participants" / "PX" / "trials" / "ilsa" / "cereal" / "trial1.mcap"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"garbage")
    res = _invoke(str(tmp_path), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert lines[0].startswith("excluded: participants/PX/trials/ilsa/cereal/trial1.mcap: unreadable:")
    assert lines[1] == f"error: none of the 1 trial logs under '{tmp_path}' could be used (every one excluded; reasons listed above)"


def test_console_script_path_gives_exit_code_2_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", "from study.cli import main; main()", "analyze", str(tmp_path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: no trial logs") and "Traceback" not in proc.stderr


def test_an_output_directory_that_refuses_writes_is_one_line_with_exit_code_1(tmp_path, monkeypatch):
    import analysis.codebook

    root = tmp_path / "study"
    write_synthetic_study(root, participants=2, trials=2, steps_per_trial=4)

    def refuse(*a, **kw):  # what a read-only OUT does (as root, permissions never refuse)
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(analysis.codebook, "write_csv_with_sidecar", refuse)
    res = _invoke(str(root), "--out", str(tmp_path / "o"))
    assert res.exit_code == 1
    assert res.stderr.strip().splitlines() == [f"error: cannot write the analysis to '{tmp_path / 'o'}': Permission denied"]

"""A researcher's ablation stopped by SIGTERM (a job scheduler, `timeout`, `kill PID`): one line,
exit code 130, no session process left behind, and `simulate --participants 0` finishes it."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from study.logs.mcap_log import iter_trial_logs, read_trial
from tests.study.test_pipeline import TINY_ABLATION
from tests.study.test_pretraining import all_gone, children_of
from tests.study.test_resume import _wait_for


def _start_ablation(tmp_path: Path, study: Path, jobs: int) -> subprocess.Popen:
    proto = tmp_path / "ablation.toml"
    proto.write_text(TINY_ABLATION.replace("timeout_s = 3.0", "timeout_s = 20.0"))
    proc = subprocess.Popen([sys.executable, "-m", "study.cli", "ablation", str(study), "--protocol", str(proto),
                             "--task", "cereal", "--experiments", "2", "--variants", "ilsa,static",
                             "--jobs", str(jobs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: any(study.glob("participants/*/trials/**/*.mcap")), 120, proc)  # the sessions have begun
    time.sleep(0.5)
    return proc


@pytest.mark.parametrize("jobs", [1, 2])
def test_sigterm_stops_an_ablation_in_one_line_and_simulate_finishes_it(tmp_path, jobs):
    study = tmp_path / "abl"
    proc = _start_ablation(tmp_path, study, jobs)
    kids = children_of(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: ") and "sessions did not finish" in last, err
    assert f"ilsa-study simulate {study} --participants 0" in last
    assert all_gone(kids, within_s=30)  # no session process outlives the ablation's
    r = subprocess.run([sys.executable, "-m", "study.cli", "simulate", str(study), "--participants", "0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    done = [read_trial(p) for p in iter_trial_logs(study)]
    finished = {(m["experiment"], m["variant"], m["trial"]) for m in (log.metadata for log in done if log.summary)}
    assert finished == {(e, v, k) for e in (1, 2) for v in ("ilsa", "static") for k in (1, 2)}

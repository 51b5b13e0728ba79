"""A real `ilsa-study session` subprocess killed with SIGKILL mid-session, then resumed with
--resume: no completed trial is lost or changed, the partial log is kept as aborted, the session
completes and `verify` passes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ilsa.atomic import sha256_file
from study.logs.mcap_log import read_trial
from tests.study.test_commands import init_teleop_study, invoke

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-c", "from study.cli import main; main()"]
PACE = "5"
"""The killed sessions run at 5x real time, so the kill lands inside a trial on any machine (a
30 s teleop trial runs in ~1.5 s unpaced on an idle machine, shorter than the wait for its log)."""


def _wait_for(cond, timeout: float, proc: subprocess.Popen) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"session exited early with {proc.returncode}: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("timed out waiting for the session")
        time.sleep(0.05)


def kill_and_resume(d: Path, pid: str, trial_dir: Path, first_block_trials: int = 1) -> None:
    state_path = d / "participants" / pid / "state.json"

    def completed() -> int:
        try:
            return sum(len(b["completed"]) for b in json.loads(state_path.read_text())["blocks"])
        except (OSError, json.JSONDecodeError):
            return 0

    proc = subprocess.Popen([*CLI, "session", str(d), "--participant", pid, "--operator", "sim",
                             "--pace", PACE], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    t2 = trial_dir / f"trial{first_block_trials + 1}.mcap"
    _wait_for(lambda: completed() >= first_block_trials and t2.exists() and t2.stat().st_size > 20_000, 240, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = {p.name: sha256_file(p) for p in sorted(trial_dir.glob("trial*.mcap")) if p != t2}
    partial = read_trial(t2, recover=True)
    assert partial.recovered and partial.aborted and len(partial.steps) > 0
    r = subprocess.run([*CLI, "session", str(d), "--participant", pid, "--operator", "sim", "--resume"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for name, sha in done.items():
        assert sha256_file(trial_dir / name) == sha  # completed trials untouched
    kept = trial_dir / f"trial{first_block_trials + 1}.aborted1.mcap"
    assert kept.exists() and read_trial(kept).aborted
    assert f"the interrupted attempt is kept as {kept.name} (" in " ".join(r.stderr.split())  # said before it reruns
    assert not read_trial(t2).aborted and read_trial(t2).summary is not None
    state = json.loads(state_path.read_text())
    assert state["status"] == "completed"
    assert all(sorted(b["completed"]) == list(range(1, b["trials"] + 1)) for b in state["blocks"])
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    assert [e["data"]["trial"] for e in events if e["type"] == "trial_aborted"] == [first_block_trials + 1]
    assert invoke("verify", d).exit_code == 0


@pytest.mark.slow
def test_sigkill_mid_teleop_session_then_resume_loses_nothing(tmp_path):
    d = init_teleop_study(tmp_path, timeout=30.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    kill_and_resume(d, pid, d / "participants" / pid / "trials" / "teleop" / "cereal")


@pytest.mark.slow
def test_ctrl_c_closes_the_partial_log_as_aborted_and_resume_completes(tmp_path):
    d = init_teleop_study(tmp_path, timeout=60.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    tdir = d / "participants" / pid / "trials" / "teleop" / "cereal"
    proc = subprocess.Popen([*CLI, "session", str(d), "--participant", pid, "--operator", "sim",
                             "--pace", PACE], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t1 = tdir / "trial1.mcap"
    _wait_for(lambda: t1.exists() and t1.stat().st_size > 20_000, 240, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted: " in err and "--resume" in err and "Traceback" not in err
    state = json.loads((d / "participants" / pid / "state.json").read_text())
    k = min(set(range(1, 3)) - set(state["blocks"][0]["completed"]))  # the trial Ctrl-C interrupted
    cut = tdir / f"trial{k}.mcap"
    log = read_trial(cut)
    assert log.aborted and any("trial aborted: KeyboardInterrupt" in text for _, text in log.events)
    r = subprocess.run([*CLI, "session", str(d), "--participant", pid, "--operator", "sim", "--resume"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (tdir / f"trial{k}.aborted1.mcap").exists() and not read_trial(cut).aborted


def test_an_interrupt_swallowed_by_library_code_still_stops_the_session():
    from study import session as S
    S._interrupted = False
    try:
        S._raise_interrupt(signal.SIGINT, None)  # what the handler does on Ctrl-C ...
    except KeyboardInterrupt:
        pass  # ... and a library's cleanup that catches and drops it
    with pytest.raises(KeyboardInterrupt):
        S._check_interrupt()  # the next control step (or the next trial) raises it again
    S._interrupted = False
    S._check_interrupt()  # cleared: nothing pending

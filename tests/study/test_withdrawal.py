"""A participant who withdraws: no session runs for them any more (a new one, a resumed one, or
the one waiting between trials), `status` says so, `simulate --participants 0` leaves them out, and
a withdrawal recorded by mistake is undone by a correction. Nothing recorded is touched."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ilsa.exceptions import StudyError
from study import session as sess
from study.audit import withdrawal_of

from .test_commands import StillKeyboard
from .test_state_robustness import enrol, init_teleop_study, invoke


def _withdraw(d, pid):
    r = invoke("deviation", d, "--participant", pid, "--kind", "withdrawal", "--note", "no longer wishes to take part")
    assert r.exit_code == 0, r.output
    return json.loads((d / "audit.jsonl").read_text().splitlines()[-1])["seq"]


def test_withdrawal_of_follows_the_corrections_of_its_event():
    ev = [{"seq": 0, "type": "deviation", "time_utc": "t0", "data": {"kind": "withdrawal", "participant": "PA", "note": "n"}},
          {"seq": 1, "type": "deviation", "time_utc": "t1", "data": {"kind": "other", "participant": "PB", "note": "m"}}]
    assert withdrawal_of(ev, "PA") == {"seq": 0, "time_utc": "t0", "note": "n"} and withdrawal_of(ev, "PB") is None
    fix = [{"seq": 2, "type": "correction", "data": {"corrects_seq": 0, "changes": {"participant": "PB"}}}]
    assert withdrawal_of(ev + fix, "PA") is None and withdrawal_of(ev + fix, "PB")["seq"] == 0
    undo = [{"seq": 3, "type": "correction", "data": {"corrects_seq": 0, "changes": {"kind": "participant"}}}]
    assert withdrawal_of(ev + fix + undo, "PB") is None


def test_a_withdrawn_participant_gets_no_session_and_status_says_so(tmp_path):
    d = init_teleop_study(tmp_path, timeout=0.5)
    (a,) = enrol(d, 1)
    r = invoke("session", d, "--participant", a, "--operator", "sim", "--max-trials", "1")
    assert r.exit_code == 0, r.output
    seq = _withdraw(d, a)
    before = {p: p.read_bytes() for p in d.rglob("*.mcap")}
    r = subprocess.run([sys.executable, "-m", "study.cli", "session", str(d), "--participant", a, "--resume"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"{a} withdrew from the study (deviation {seq}," in r.stderr and "no session runs for them" in r.stderr
    assert {p: p.read_bytes() for p in d.rglob("*.mcap")} == before  # the trial already recorded is kept
    r = invoke("status", d)
    row = next(line for line in r.output.splitlines() if a in line)
    assert f"withdrawn (event {seq})" in row and "1/2" in row
    state = d / "participants" / a / "state.json"
    st = json.loads(state.read_text())
    state.write_text(json.dumps({**st, "simulated": True}))  # as if `simulate` had enrolled a
    r = invoke("simulate", d, "--participants", "0")  # finishes the unfinished simulated sessions: not a's
    assert r.exit_code == 0, r.output
    assert f"left out (withdrawn): {a}" in r.output
    assert json.loads(state.read_text())["status"] == "in_progress"
    state.write_text(json.dumps(st))
    r = invoke("correction", d, "--event", seq, "--set", "kind=participant", "--reason", "recorded for the wrong kind")
    assert r.exit_code == 0, r.output
    r = invoke("session", d, "--participant", a, "--resume")  # undone: the session goes on
    assert r.exit_code == 0, r.output
    assert invoke("verify", d).exit_code == 0


def test_a_withdrawal_recorded_between_trials_stops_the_session(tmp_path, monkeypatch):
    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: StillKeyboard())
    d = init_teleop_study(tmp_path, timeout=0.5)
    (pid,) = enrol(d, 1)
    answers = iter(["d", "withdrawal", "asked to stop"])
    with pytest.raises(sess.SessionInterrupted, match=f"{pid} withdrew from the study") as e:
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", prompt=lambda _t: next(answers), quiet=True))
    assert e.value.exit_code == 0
    assert not list(d.rglob("trial*.mcap"))  # stopped before trial 1 began
    with pytest.raises(StudyError, match="withdrew"):
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", resume=True, quiet=True))


def test_ctrl_c_after_a_withdrawal_does_not_advise_a_resume(tmp_path, monkeypatch):
    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: StillKeyboard())
    d = init_teleop_study(tmp_path, timeout=0.5)
    (pid,) = enrol(d, 1)

    def withdraw_then_ctrl_c(_text):
        _withdraw(d, pid)  # from another terminal, while the prompt waits
        raise KeyboardInterrupt

    with pytest.raises(sess.SessionInterrupted) as e:
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", prompt=withdraw_then_ctrl_c, quiet=True))
    assert "has withdrawn, so no session runs for them again" in str(e.value) and "--resume" not in str(e.value)

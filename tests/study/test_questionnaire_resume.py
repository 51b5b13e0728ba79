"""A questionnaire interrupted part-way keeps the answers already given: each is in the file as soon
as it is typed, the resumed session carries them over (with their original times) and asks only the
others, and the interrupted attempt's file is kept in the manifest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from ilsa.questionnaire import LIKERT_ITEMS
from study import session as sess
from study.logs.mcap_log import read_questionnaire_log

from .test_commands import StillKeyboard
from .test_state_robustness import enrol, init_teleop_study, invoke

FIRST = {"feel_in_control": "6", "low_mental_effort": "2", "intuitiveness": "5"}


def _events(d, kind):
    return [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()
            if json.loads(line)["type"] == kind]


@pytest.fixture
def study(tmp_path, monkeypatch):
    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: StillKeyboard())
    d = init_teleop_study(tmp_path, timeout=0.5)
    (pid,) = enrol(d, 1)
    return d, pid


OPTS = dict(operator="keyboard", prompt=lambda _t: "", quiet=True)


def test_answers_given_before_an_interruption_are_kept_and_not_asked_again(study):
    d, pid = study

    def three_then_ctrl_c(item, prompt):
        if item in FIRST:
            return FIRST[item]
        raise KeyboardInterrupt

    with pytest.raises(sess.SessionInterrupted):
        sess.run_session(d, pid, sess.SessionOptions(likert_ask=three_then_ctrl_c, **OPTS))
    qdir = d / "participants" / pid / "questionnaires"
    cut, _ = read_questionnaire_log(qdir / "teleop-cereal.mcap")  # the answers are in the file already
    assert {a["item"]: a["response"] for a in cut} == {k: int(v) for k, v in FIRST.items()}
    row = next(line for line in invoke("status", d).output.splitlines() if pid in line)
    assert f"teleop/cereal questionnaire (3 of {len(LIKERT_ITEMS)} answered)" in row

    asked = []

    def rest(item, prompt):
        asked.append(item)
        return "4"

    sess.run_session(d, pid, sess.SessionOptions(resume=True, likert_ask=rest, **OPTS))
    assert asked == [i for i in LIKERT_ITEMS if i not in FIRST]
    final, incomplete = read_questionnaire_log(qdir / "teleop-cereal.mcap")
    assert not incomplete
    assert [a["item"] for a in final] == list(LIKERT_ITEMS)
    assert {a["item"]: a["response"] for a in final} == {i: int(FIRST.get(i, "4")) for i in LIKERT_ITEMS}
    first_times = {a["item"]: a["answered_utc"] for a in cut}
    assert all(a["answered_utc"] == first_times[a["item"]] for a in final if a["item"] in FIRST)

    aside = qdir / "teleop-cereal.aborted1.mcap.partial"
    assert aside.is_file()
    manifest = [json.loads(line) for line in (d / "manifest.jsonl").read_text().splitlines()]
    assert {e["kind"] for e in manifest if e["path"].endswith(aside.name)} == {"questionnaire_aborted"}
    (q,) = _events(d, "questionnaire")
    assert q["data"]["kept_from"] == {"path": f"participants/{pid}/questionnaires/{aside.name}",
                                      "items": list(FIRST)}
    assert q["data"]["answers"] == {i: int(FIRST.get(i, "4")) for i in LIKERT_ITEMS}
    r = invoke("verify", d)
    assert r.exit_code == 0, r.output
    r = invoke("audit", d, "--type", "questionnaire")
    assert r.exit_code == 0 and f"kept 3 answer(s) from participants/{pid}/questionnaires/{aside.name}" in r.output
    r = invoke("analyze", d, "--out", d / "analysis")
    assert r.exit_code == 0, r.output
    likert = (d / "analysis" / "likert.csv").read_text().splitlines()
    assert len(likert) == 1 + len(LIKERT_ITEMS)  # the file set aside is not analysed twice
    assert any(",feel_in_control,6" in row for row in likert)


def test_a_kill_during_the_questionnaire_keeps_the_answers_given(study, tmp_path):
    """SIGKILL after two answers (no Python clean-up at all): both are in the cut file and the
    resumed session asks the other five."""
    d, pid = study
    script = tmp_path / "kill_in_questionnaire.py"
    script.write_text(textwrap.dedent(f"""
        import os, signal
        from study import session as sess
        from tests.study.test_commands import StillKeyboard

        answered = []
        def ask(item, prompt):
            if len(answered) == 2:
                os.kill(os.getpid(), signal.SIGKILL)
            answered.append(item)
            return "3"

        sess.make_operator = lambda kind, seed: StillKeyboard()
        sess.run_session({str(d)!r}, {pid!r}, sess.SessionOptions(operator="keyboard", prompt=lambda t: "",
                                                                  quiet=True, likert_ask=ask))
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr
    asked = []

    def rest(item, prompt):
        asked.append(item)
        return "5"

    sess.run_session(d, pid, sess.SessionOptions(resume=True, likert_ask=rest, **OPTS))
    assert asked == list(LIKERT_ITEMS[2:])
    final, incomplete = read_questionnaire_log(d / "participants" / pid / "questionnaires" / "teleop-cereal.mcap")
    assert not incomplete
    assert [a["response"] for a in final] == [3, 3] + [5] * (len(LIKERT_ITEMS) - 2)


def test_a_questionnaire_finished_before_its_state_save_was_lost_is_kept_not_asked_again(study):
    """Killed after the questionnaire's file was finished and hashed, before the state said so: the
    resumed session keeps that file (rewriting it would leave the manifest naming a file gone)."""
    d, pid = study
    sess.run_session(d, pid, sess.SessionOptions(likert_ask=lambda item, prompt: "6", **OPTS))
    state_path = d / "participants" / pid / "state.json"
    st = json.loads(state_path.read_text())
    st["status"], st["blocks"][0]["questionnaire_done"] = "in_progress", False  # the lost save
    st.pop("completed_utc", None)
    state_path.write_text(json.dumps(st))
    asked = []
    sess.run_session(d, pid, sess.SessionOptions(resume=True, likert_ask=lambda i, p: asked.append(i) or "1", **OPTS))
    assert asked == []
    assert not list((d / "participants" / pid / "questionnaires").glob("*.partial"))
    assert len(_events(d, "questionnaire")) == 1  # its event was recorded before the kill: not twice
    r = invoke("verify", d)
    assert r.exit_code == 0, r.output

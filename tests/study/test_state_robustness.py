"""Participant state files that are cut, deleted or incomplete: `status` still lists the others and
shows the damaged one, `verify` reports it, `session` refuses it in one line; and `status` names a
pending questionnaire (or model update) as what a resumed session does next."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ilsa.exceptions import DataError, StudyError
from study.cli import app

from .test_commands import TELEOP_ONLY, StillKeyboard, init_teleop_study

runner = CliRunner()
WIDE = {"COLUMNS": "250"}  # rich's table at full width, so cells are not wrapped


def invoke(*args, **kw):
    return runner.invoke(app, [str(a) for a in args], env=WIDE, **kw)


def enrol(d: Path, n: int) -> list[str]:
    return [invoke("enroll", d).output.strip().splitlines()[-1] for _ in range(n)]


def state_file(d: Path, pid: str) -> Path:
    return d / "participants" / pid / "state.json"


@pytest.fixture
def three(tmp_path):
    d = init_teleop_study(tmp_path)
    return d, enrol(d, 3)


def test_a_cut_state_file_is_shown_as_damaged_and_the_others_are_listed(three):
    d, (a, b, c) = three
    f = state_file(d, b)
    f.write_bytes(f.read_bytes()[:100])  # a truncated write
    r = invoke("status", d)
    assert r.exit_code == 0, r.output
    rows = {line.split()[1]: line for line in r.output.splitlines() if line.startswith("│ P")}
    assert set(rows) == {a, b, c}
    assert "enrolled" in rows[a] and "0/2" in rows[a] and "teleop/cereal trial 1" in rows[a]
    assert "enrolled" in rows[c]
    assert "damaged" in rows[b]
    assert f"{b}: {f} is damaged (not JSON" in r.output
    assert "3 enrolled, 3 allocation slots left" in r.output
    r = invoke("verify", d)
    assert r.exit_code == 1
    assert f"FAIL {f} is damaged (not JSON" in r.output and "1 problem(s)" in r.output


def test_an_enrolment_cut_before_its_state_file_is_rebuilt_as_enroll_wrote_it(three):
    d, (a, b, c) = three
    original = json.loads(state_file(d, b).read_text())
    state_file(d, b).unlink()  # as a crash between the enrolment's audit events and its state file
    r = invoke("verify", d)
    assert r.exit_code == 1 and "was cut by a crash before its state file was written" in r.output
    assert not state_file(d, b).exists()  # verify only reports
    r = invoke("status", d)
    assert r.exit_code == 0 and "missing" not in r.output, r.output
    rebuilt = json.loads(state_file(d, b).read_text())
    assert {k: v for k, v in rebuilt.items() if k != "enrolled_utc"} == {k: v for k, v in original.items() if k != "enrolled_utc"}
    assert invoke("verify", d).exit_code == 0
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    assert events[-1]["type"] == "deviation" and "state file rebuilt" in events[-1]["data"]["note"]


def test_a_deleted_state_file_of_an_enrolled_participant_is_missing_not_unknown(three):
    d, (a, b, c) = three
    r = invoke("session", d, "--participant", b, "--operator", "sim", "--max-trials", "1")
    assert r.exit_code == 0, r.output  # a session began: its progress lived in the state file alone
    state_file(d, b).unlink()
    r = invoke("status", d)
    assert r.exit_code == 0, r.output
    assert "unknown participant" not in r.output
    assert f"{b}: {state_file(d, b)} is missing, although the audit trail records the enrolment of {b}" in r.output
    assert "state missing" in r.output and a in r.output and c in r.output
    r = invoke("verify", d)
    assert r.exit_code == 1 and f"FAIL {state_file(d, b)} is missing, although" in r.output
    r = invoke("session", d, "--participant", b)
    assert isinstance(r.exception, DataError) and "is missing, although" in str(r.exception)
    r = invoke("session", d, "--participant", "PZZZZZZ")  # a participant never enrolled stays unknown
    assert isinstance(r.exception, StudyError) and "unknown participant 'PZZZZZZ'" in str(r.exception)


@pytest.mark.parametrize("content, why", [
    ("{}", "has no 'participant' key"),
    ("[1, 2]", "holds a JSON list, not an object"),
    (None, "has no 'status' key"),  # the real state, its status key lost
    ("blocks-not-a-list", "has a 'blocks' of type str"),
    ("update-seed-text", "block 0 has an 'update_seed' of type str"),
    ("update-seed-negative", "block 0 has a negative 'update_seed' (-1); seeds are >= 0"),
])
def test_a_state_file_missing_keys_is_damaged_in_one_line_for_status_and_session(three, content, why):
    d, (a, b, c) = three
    f = state_file(d, b)
    st = json.loads(f.read_text())
    if content is None:
        del st["status"]
        content = json.dumps(st)
    elif content == "blocks-not-a-list":
        st["blocks"] = "x"
        content = json.dumps(st)
    elif content == "update-seed-text":
        st["blocks"][0]["update_seed"] = "12"
        content = json.dumps(st)
    elif content == "update-seed-negative":
        st["blocks"][0]["update_seed"] = -1
        content = json.dumps(st)
    f.write_text(content)
    why = ("its " if why.startswith("block") else "it ") + why  # "its block 0 has ...", "it has no ..."
    r = invoke("status", d)
    assert r.exit_code == 0, r.output
    assert f"{b}: {f} is damaged: {why}" in r.output and a in r.output and c in r.output
    for args in (("--resume",), ()):  # never a KeyError traceback
        r = invoke("session", d, "--participant", b, *args)
        assert isinstance(r.exception, DataError), r.exception
        assert str(r.exception) == f"{f} is damaged: {why}"
    r = invoke("verify", d)
    assert r.exit_code == 1 and f"FAIL {f} is damaged: {why}" in r.output


def test_a_state_file_of_another_participant_is_refused(three):
    """A copied state file would make the session write into the other participant's file."""
    d, (a, b, c) = three
    state_file(d, b).write_text(state_file(d, a).read_text())
    r = invoke("session", d, "--participant", b)
    assert isinstance(r.exception, DataError) and f"belongs to participant {a!r}, not {b!r}" in str(r.exception)


def test_participant_states_leaves_out_a_damaged_participant_so_the_others_run(three, capsys):
    from study.management import open_study, participant_states

    d, (a, b, c) = three
    state_file(d, b).write_text("{")
    problems: list[str] = []
    states = participant_states(open_study(d), problems)
    assert [s["participant"] for s in states] == [a, c]
    assert len(problems) == 1 and "state.json is damaged" in problems[0]
    assert [s["participant"] for s in participant_states(open_study(d))] == [a, c]
    assert f"warning: {b} left out:" in capsys.readouterr().err


TWO_TASKS = TELEOP_ONLY.replace('names = ["cereal"]', 'names = ["cereal", "pill"]')


def test_status_shows_a_pending_questionnaire_as_next(tmp_path, monkeypatch):
    """Ctrl-C during a block's questionnaire: the resumed session asks it first, so status says so
    (not the next block's trial 1)."""
    from study import session as sess

    def ctrl_c(item, prompt):  # the session stopped in the questionnaire (as on EOF at the prompt; a
        # KeyboardInterrupt leaves the same state file, but is not used here so that this test does
        # not depend on run_session's Ctrl-C handler)
        raise sess.SessionInterrupted("stopped in the questionnaire")

    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: StillKeyboard())
    proto = tmp_path / "two.toml"
    proto.write_text(TWO_TASKS.format(timeout=1.0, rerun="false"))
    fake = tmp_path / "fake.pt"
    fake.write_bytes(b"unused under teleop")
    d = tmp_path / "study"
    r = invoke("init", d, "--protocol", proto, "--checkpoint-cereal", fake, "--checkpoint-pill", fake)
    assert r.exit_code == 0, r.output
    (pid,) = enrol(d, 1)
    opts = dict(operator="keyboard", prompt=lambda _t: "", quiet=True)
    with pytest.raises(sess.SessionInterrupted):
        sess.run_session(d, pid, sess.SessionOptions(likert_ask=ctrl_c, **opts))
    st = json.loads(state_file(d, pid).read_text())
    assert st["blocks"][0]["completed"] == [1, 2] and not st["blocks"][0]["questionnaire_done"]
    r = invoke("status", d)
    row = next(line for line in r.output.splitlines() if pid in line)
    assert "in_progress" in row and "2/4" in row and "teleop/cereal questionnaire" in row
    assert "teleop/pill trial 1" not in row
    from study.management import next_step, open_study, read_participant_state

    assert next_step(st, open_study(d).protocol) == "teleop/cereal questionnaire"
    # ... and that is what the resumed session does first
    sess.run_session(d, pid, sess.SessionOptions(resume=True, likert_ask=lambda i, p: "4", **opts))
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    after = events[max(i for i, e in enumerate(events) if e["type"] == "session_resume"):]
    firsts = [e for e in after if e["type"] in ("questionnaire", "trial_start")]
    assert firsts[0]["type"] == "questionnaire" and firsts[0]["data"]["block"] == "teleop/cereal"
    assert "-" == next_step(read_participant_state(open_study(d).paths, pid), open_study(d).protocol)


def test_next_step_names_an_unfinished_model_update():
    """A session killed during the update after trial 1 redoes that update before trial 2."""
    from types import SimpleNamespace

    from study.management import next_step

    proto = SimpleNamespace(study=SimpleNamespace(kind="user_study"), questionnaire=SimpleNamespace(after_trial=2),
                            updates_after_last_trial=lambda: True)
    block = {"key": "ilsa/cereal", "condition": "ilsa", "variant": "ilsa", "trials": 2, "completed": [1],
             "updates_done": 0, "questionnaire_done": False}
    state = {"status": "in_progress", "blocks": [block]}
    assert next_step(state, proto) == "ilsa/cereal model update after trial 1"
    block["updates_done"] = 1
    assert next_step(state, proto) == "ilsa/cereal trial 2"


@pytest.mark.parametrize("content, why", [
    ("{}", "is damaged: it has no 'seed' key"),
    ("null", "is damaged: it holds null, not a JSON object"),
    ('{"seed": "x", "allocation_sha256": "a", "protocol_sha256": "b", "kind": "user_study"}', "has a 'seed' of type str"),
])
def test_a_damaged_study_json_is_one_line_for_every_command(tmp_path, content, why):
    d = init_teleop_study(tmp_path)
    (d / "study.json").write_text(content)
    for cmd in ("status", "verify", "enroll"):
        r = invoke(cmd, d)
        assert r.exit_code != 0 and isinstance(r.exception, DataError) and why in str(r.exception), (cmd, r.output)


def test_verify_compares_study_json_with_the_audit_trail_and_a_lost_one_is_named(tmp_path):
    d = init_teleop_study(tmp_path)
    enrol(d, 1)  # a study with participant data (without, the folder is only the start of a study)
    rec = json.loads((d / "study.json").read_text())
    (d / "study.json").write_text(json.dumps({**rec, "seed": rec["seed"] + 1}))
    r = invoke("verify", d)
    assert r.exit_code == 1 and f"study.json's seed {rec['seed'] + 1} differs from the audit trail's {rec['seed']}" in r.output
    (d / "study.json").unlink()
    r = invoke("status", d)
    assert isinstance(r.exception, StudyError) and "holds a study whose study.json is missing" in str(r.exception)


def test_a_participant_folder_copied_in_from_another_study_is_refused_and_reported(tmp_path, three):
    import shutil

    d, (a, b, c) = three
    (tmp_path / "other").mkdir()
    other = init_teleop_study(tmp_path / "other")
    (stranger,) = enrol(other, 1)
    shutil.copytree(other / "participants" / stranger, d / "participants" / stranger)
    r = invoke("session", d, "--participant", stranger, "--operator", "sim")
    assert isinstance(r.exception, StudyError) and "records no enrolment of it in this study" in str(r.exception)
    r = invoke("verify", d)
    assert r.exit_code == 1 and f"participants/{stranger}: a participant folder without an enrolment" in r.output

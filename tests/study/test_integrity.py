"""A study's records checked against each other: the audit trail against its recorded head
(audit.head), the audit's file completions against the manifest and the disk, a torn manifest
line repaired, the files a session runs on checked before its first trial, the operator a
resumed session keeps, and the one-line refusals of empty or ill-formed values."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from ilsa.exceptions import ConfigError, StudyError
from study.audit import AuditLog, event_hash

from .test_cli_paths import one_line_error, run_cli
from .test_commands import init_teleop_study, invoke


def events(d: Path) -> list[dict]:
    return [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]


def enrol(d: Path) -> str:
    return invoke("enroll", d, "--staff", "AB").output.strip().splitlines()[-1]


@pytest.fixture
def enrolled(tmp_path):
    d = init_teleop_study(tmp_path)
    pid = enrol(d)
    invoke("deviation", d, "--participant", pid, "--note", "break", "--kind", "participant")
    return d, pid


# ------------------------------------------------------------------------------------ audit head
def test_an_emptied_or_tail_cut_trail_is_refused_by_verify_and_every_reader(enrolled, monkeypatch, capsys):
    d, pid = enrolled
    audit = d / "audit.jsonl"
    whole = audit.read_bytes()
    n = len(whole.splitlines())
    assert json.loads((d / "audit.head").read_text()) == {"seq": n - 1, "hash": events(d)[-1]["hash"]}
    for cut, left in ((b"", 0), (b"".join(whole.splitlines(keepends=True)[:-2]), n - 2)):
        audit.write_bytes(cut)
        code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
        assert code == 1 and f"FAIL audit.jsonl holds {left} events but audit.head records {n}: events were cut" in out
        for cmd in (("status", d), ("enroll", d, "--staff", "AB"), ("audit", d),
                    ("deviation", d, "--note", "x")):
            code, _, err = run_cli(monkeypatch, capsys, *cmd)
            assert code == 2 and f"audit.jsonl holds {left} events but audit.head records {n}" in one_line_error(err)
        assert [p.name for p in (d / "participants").iterdir()] == [pid]  # no second enrolment
        assert audit.read_bytes() == cut  # nothing appended
    audit.write_bytes(whole)
    assert invoke("verify", d).exit_code == 0


def test_a_replaced_last_event_is_refused_and_a_head_one_event_behind_is_fine(enrolled, monkeypatch, capsys):
    d, _ = enrolled
    audit, head = d / "audit.jsonl", d / "audit.head"
    evs = events(d)
    forged = {**evs[-1], "data": {**evs[-1]["data"], "note": "nothing happened"}}
    forged["hash"] = event_hash(forged)  # a consistent chain, but not the one the head recorded
    audit.write_text("".join(json.dumps(e) + "\n" for e in [*evs[:-1], forged]))
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    assert code == 1 and f"FAIL audit.jsonl's event {len(evs) - 1} has another hash than audit.head records" in out
    code, _, err = run_cli(monkeypatch, capsys, "status", d)
    assert code == 2 and "has another hash than audit.head records" in one_line_error(err)
    # a crash between an append and its head: the trail is one event longer than its head
    audit.write_text("".join(json.dumps(e) + "\n" for e in evs))
    head.write_text(json.dumps({"seq": evs[-2]["seq"], "hash": evs[-2]["hash"]}))
    assert invoke("verify", d).exit_code == 0
    invoke("deviation", d, "--note", "after the crash")
    assert json.loads(head.read_text())["seq"] == len(evs) and invoke("verify", d).exit_code == 0


def test_a_study_without_a_head_verifies_with_a_note_and_gets_one_on_its_next_event(enrolled, monkeypatch, capsys):
    d, _ = enrolled
    (d / "audit.head").unlink()  # a study made before heads were kept
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    assert code == 0 and out.startswith("ok:")
    assert "note: audit.jsonl has no audit.head" in out and "cannot be detected" in out
    assert invoke("status", d).exit_code == 0
    invoke("deviation", d, "--note", "x")
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    assert code == 0 and "note:" not in out and (d / "audit.head").exists()


def test_enroll_never_hands_out_a_slot_a_state_file_holds(enrolled, monkeypatch, capsys):
    d, pid = enrolled
    audit = d / "audit.jsonl"
    (d / "audit.head").unlink()  # an old study: only the state files tell
    audit.write_text("".join(json.dumps(e) + "\n" for e in events(d) if e["type"] not in (
        "enrolment", "consent", "allocation_draw", "deviation")))
    before = audit.read_bytes()
    code, _, err = run_cli(monkeypatch, capsys, "enroll", d, "--staff", "AB")
    assert code == 2
    assert (f"allocation slot 0 is already held by {pid} (its state file), although the audit trail records only 0 "
            "allocation draws") in one_line_error(err)
    assert audit.read_bytes() == before and [p.name for p in (d / "participants").iterdir()] == [pid]


# ------------------------------------------------------------------------------------- manifest
@pytest.fixture
def ran(tmp_path):
    d = init_teleop_study(tmp_path)
    pid = enrol(d)
    assert invoke("session", d, "--participant", pid).exit_code == 0
    return d, d / "participants" / pid / "trials" / "teleop" / "cereal"


def test_a_trial_deleted_with_its_manifest_line_and_a_cut_file_fail_verify(ran, monkeypatch, capsys):
    d, trials = ran
    manifest = d / "manifest.jsonl"
    lines = manifest.read_text().splitlines(keepends=True)
    manifest.write_text("".join(x for x in lines if "trial2.mcap" not in x))
    (trials / "trial2.mcap").unlink()
    t1 = trials / "trial1.mcap"
    size = t1.stat().st_size
    t1.write_bytes(t1.read_bytes()[:-10])
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    assert code == 1
    assert "trial2.mcap: the audit trail records it completed (event " in out
    assert "but the manifest does not list it, and the file is missing" in out
    assert f"trial1.mcap: {size - 10} bytes, the manifest records {size} (cut, grown or replaced)" in out


def test_a_torn_manifest_line_fails_verify_and_is_moved_aside_by_the_next_file(ran, monkeypatch, capsys):
    from study.manifest import add_file
    from study.paths import study_paths

    d, trials = ran
    manifest = d / "manifest.jsonl"
    intact = manifest.read_bytes()
    torn = b'{"bytes":12,"kind":"trial","path":"participants/'
    manifest.write_bytes(intact + torn)  # a kill mid-append
    (trials / "trial1.mcap").write_bytes(b"changed")
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    n = len(intact.splitlines())
    assert code == 1 and f"FAIL manifest.jsonl line {n + 1}: an incomplete append ({len(torn)} bytes" in out
    assert "trial1.mcap: 7 bytes, the manifest records" in out  # the other checks still ran
    extra = d / "notes.txt"
    extra.write_text("site visit")
    add_file(study_paths(d), extra, "other")
    assert (d / "manifest.jsonl.torn").read_bytes() == torn + b"\n"
    assert manifest.read_bytes().startswith(intact) and len(manifest.read_bytes().splitlines()) == n + 1
    rec = [e for e in events(d) if e["type"] == "manifest_tail_recovered"]
    assert len(rec) == 1 and rec[0]["data"]["bytes"] == len(torn) and rec[0]["data"]["kept_in"] == "manifest.jsonl.torn"
    # a damaged complete line: FAIL, exit 1, and the other lines are still checked
    lines = manifest.read_bytes().splitlines(keepends=True)
    manifest.write_bytes(b"".join(lines[:2]) + b"garbage\n" + b"".join(lines[2:]))
    code, out, _ = run_cli(monkeypatch, capsys, "verify", d)
    assert code == 1 and "FAIL manifest.jsonl line 3: not JSON" in out and "trial1.mcap: 7 bytes" in out


# ---------------------------------------------------------------------------------- session start
def test_a_session_refuses_an_edited_protocol_before_its_first_trial(tmp_path, monkeypatch, capsys):
    d = init_teleop_study(tmp_path)
    pid = enrol(d)
    n = len(events(d))
    with open(d / "protocol.toml", "a") as f:
        f.write("# edited after init\n")
    code, _, err = run_cli(monkeypatch, capsys, "session", d, "--participant", pid)
    assert code == 2 and "protocol.toml differs from the protocol the study was initialised with" in one_line_error(err)
    assert "restore the study's protocol.toml" in err
    assert len(events(d)) == n and not (d / "participants" / pid / "trials").exists()


@pytest.mark.parametrize("damage", ["swapped", "cut", "deleted"])
def test_a_swapped_cut_or_missing_base_model_is_refused_before_the_first_trial(tmp_path, damage):
    from study.management import open_study
    from study.session import check_study_files

    d = init_teleop_study(tmp_path)
    study = open_study(d)
    base = d / "models" / "base" / "cereal.pt"
    state = {"blocks": [{"task": "cereal", "condition": "static"}]}
    check_study_files(study, state)  # intact: no refusal
    check_study_files(study, {"blocks": [{"task": "cereal", "condition": "teleop"}]})
    if damage == "deleted":
        base.unlink()
    else:
        base.write_bytes(b"another model" if damage == "swapped" else base.read_bytes()[:5])
    why = "is missing" if damage == "deleted" else "differs from the one recorded at init"
    with pytest.raises(StudyError, match=f"the base model models/base/cereal.pt {why}.*restore it from a backup"):
        check_study_files(study, state)
    check_study_files(study, {"blocks": [{"task": "cereal", "condition": "teleop"}]})  # teleop never loads it
    del study.record["base_models"]  # a study.json without them: the manifest's hash
    with pytest.raises(StudyError, match=why):
        check_study_files(study, state)


def test_a_resumed_session_keeps_the_operator_it_was_started_with(tmp_path, monkeypatch):
    from study import session as sess

    made: list[str] = []
    simulated = sess.make_operator

    def make(kind, seed):  # the simulated participant plays every operator; the kind asked for is recorded
        made.append(kind)
        return simulated("sim", seed)

    monkeypatch.setattr(sess, "make_operator", make)
    d = init_teleop_study(tmp_path)
    pid, fresh = enrol(d), enrol(d)
    opts = dict(prompt=lambda _t: "", likert_ask=lambda i, p: "4", quiet=True)
    with pytest.raises(sess.SessionInterrupted):
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", max_trials=1, **opts))
    with pytest.raises(StudyError, match=f"the session of {pid} was started with --operator keyboard, not sim; "
                                         "resume it with --operator keyboard"):
        sess.run_session(d, pid, sess.SessionOptions(operator="sim", resume=True, **opts))
    state = sess.run_session(d, pid, sess.SessionOptions(resume=True, **opts))  # no --operator
    assert state["status"] == "completed" and made == ["keyboard", "keyboard"]
    resumes = [e["data"]["operator"] for e in events(d) if e["type"] == "session_resume"]
    assert resumes == ["keyboard"]
    with pytest.raises(sess.SessionInterrupted):
        sess.run_session(d, fresh, sess.SessionOptions(max_trials=1, **opts))  # a new session: sim
    assert made[-1] == "sim"


def test_a_completed_session_run_without_resume_says_there_is_nothing_to_run(ran, monkeypatch, capsys):
    d, trials = ran
    pid = trials.parents[2].name
    code, _, err = run_cli(monkeypatch, capsys, "session", d, "--participant", pid)
    assert code == 2 and one_line_error(err) == f"error: the session of {pid} is complete; nothing to run (every trial is done)"


# ----------------------------------------------------------------------------- one-line refusals
@pytest.mark.parametrize("args, why", [
    (("enroll", "--consent-form", ""), "--consent-form is empty; give the consent form's version"),
    (("enroll", "--identity", ""), "--identity is empty; give the participant's name"),
    (("enroll", "--id", "PIIIIII"), "participant ID 'PIIIIII' is not of the form P + 6 characters, each a digit 0-9 "
                                    "or an upper-case letter A-Z other than I and O"),
    (("deviation", "--note", "x", "--staff", ""), "--staff is empty; give the staff member's initials"),
    (("correction", "--event", "0", "--reason", "r", "--set", "seed=3"),
     "event 0 (study_created) cannot be corrected: `verify` checks it against study.json"),
])
def test_empty_or_ill_formed_values_are_refused_in_one_line_and_record_nothing(tmp_path, monkeypatch, capsys, args, why):
    d = init_teleop_study(tmp_path)
    before = (d / "audit.jsonl").read_bytes()
    code, _, err = run_cli(monkeypatch, capsys, args[0], d, *args[1:])
    assert code == 2 and why in one_line_error(err)
    assert (d / "audit.jsonl").read_bytes() == before and not (d / "participants").exists()


def test_an_allocation_generated_event_cannot_be_corrected_either(tmp_path):
    d = init_teleop_study(tmp_path)
    gen = next(e for e in events(d) if e["type"] == "allocation_generated")
    with pytest.raises(ConfigError, match="every event but study_created and allocation_generated can be corrected"):
        AuditLog(d / "audit.jsonl").correction(gen["seq"], "r", {"seed": 3})


# --------------------------------------------------------------------------------------- Likert
@pytest.mark.parametrize("raw", ["+3", "\uff13", "\u0663", "3.0", "-1", "1_0"])
def test_likert_answers_are_only_the_ascii_digits_of_the_scale(raw):
    from ilsa.questionnaire import parse_likert

    with pytest.raises(ConfigError) as e:
        parse_likert("no_errors", raw)
    assert str(e.value) == f"Likert answer {raw!r} for no_errors is not an integer; allowed: 1..7"
    assert parse_likert("no_errors", " 3\t") == 3


def test_ctrl_d_at_a_prompt_ends_the_prompt_line_before_the_error(monkeypatch, capsys):
    from study import session as sess

    def eof(prompt):
        sys.stdout.write(prompt)
        raise EOFError

    monkeypatch.setattr("builtins.input", eof)
    with pytest.raises(sess.SessionInterrupted):
        sess._input_ask("no_errors", "Q")
    assert capsys.readouterr().out == "Q [1 = strongly disagree .. 7 = strongly agree]: \n"
    with pytest.raises(sess.SessionInterrupted):
        sess._input_prompt("> ")
    assert capsys.readouterr().out == "> \n"

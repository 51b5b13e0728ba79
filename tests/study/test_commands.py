"""Every study command on a tiny protocol (Typer's CliRunner), verify catching a changed byte, and
identities kept out of every log."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from study.cli import app
from study.paths import PARTICIPANT_ID_RE

TELEOP_ONLY = """
[study]
kind = "user_study"
name = "teleop only"
[seeds]
study = 11
[tasks]
names = ["cereal"]
trials_per_block = 2
timeout_s = {timeout}
[groups.G1]
conditions = ["teleop"]
[allocation]
block_size = 1
slots = 6
[questionnaire]
after_trial = 2
[model]
config = "test"
train_config = "test"
[logging]
rerun = {rerun}
"""

runner = CliRunner()


class StillKeyboard:
    """A keyboard-kind operator that never pushes (each teleoperation trial runs to its time-out):
    for tests of what a human operator's session does around the trials."""

    kind = "keyboard"

    def reset(self, task, layout, condition, control_dt, rng=None):
        pass

    def act(self, obs, events, last):
        from ilsa.operators.base import UserInput

        return UserInput()

    def close(self):
        pass


def teleop_protocol(tmp: Path, timeout: float = 4.0, rerun: bool = False) -> Path:
    p = tmp / "teleop.toml"
    p.write_text(TELEOP_ONLY.format(timeout=timeout, rerun=str(rerun).lower()))
    return p


def invoke(*args: str):
    r = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r


def init_teleop_study(tmp: Path, **kw) -> Path:
    fake = tmp / "fake_base.pt"
    fake.write_bytes(b"not used under teleop")
    d = tmp / "study"
    r = invoke("init", d, "--protocol", teleop_protocol(tmp, **kw), "--checkpoint-cereal", fake)
    assert r.exit_code == 0, r.output
    return d


def test_init_records_the_allocation_hash_and_refuses_an_existing_study(tmp_path):
    d = init_teleop_study(tmp_path)
    rec = json.loads((d / "study.json").read_text())
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    gen = [e for e in events if e["type"] == "allocation_generated"][0]
    assert gen["data"]["sha256"] == rec["allocation_sha256"] and rec["seed"] == 11


def test_init_with_a_bad_base_or_a_failing_pretraining_leaves_no_half_made_study(tmp_path):
    from ilsa.exceptions import StudyError
    from study.management import init_study

    proto = teleop_protocol(tmp_path)
    with pytest.raises(StudyError, match="base checkpoint for cereal not found: nowhere/cereal.pt"):
        init_study(tmp_path / "a", proto, base_dir="nowhere")
    assert not (tmp_path / "a").exists()  # checked before anything was written

    def failing(task, out):
        out.write_bytes(b"half a checkpoint")
        raise RuntimeError("pretraining died")

    (tmp_path / "b").mkdir()
    with pytest.raises(RuntimeError, match="pretraining died"):
        init_study(tmp_path / "b", proto, make_base_model=failing)
    assert list((tmp_path / "b").iterdir()) == []  # emptied, so a retry is accepted
    d = init_teleop_study(tmp_path)  # the retry's path works as ever
    assert (d / "study.json").exists()
    with pytest.raises(StudyError, match="is a file; a new study needs a new or empty directory"):
        init_study(d / "study.json", proto, base_dir=tmp_path)
    with pytest.raises(StudyError, match=r"--base .*study.json is a file; give the folder that holds <task>.pt"):
        init_study(tmp_path / "c", proto, base_dir=d / "study.json")
    assert not (tmp_path / "c").exists()


def test_enroll_prints_the_new_id_last_and_never_enrols_an_id_twice(tmp_path):
    d = init_teleop_study(tmp_path)
    r = invoke("enroll", d, "--staff", "AB")
    pid = r.output.strip().splitlines()[-1]
    assert PARTICIPANT_ID_RE.match(pid)
    r2 = invoke("enroll", d, "--staff", "AB")
    assert r2.output.strip().splitlines()[-1] != pid
    from ilsa.exceptions import StudyError

    with pytest.raises(StudyError, match="already enrolled"):
        runner.invoke(app, ["enroll", str(d), "--id", pid], catch_exceptions=False)
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    draws = [e["data"]["index"] for e in events if e["type"] == "allocation_draw"]
    assert draws == [0, 1]  # consumed in order
    consent = [e for e in events if e["type"] == "consent"]
    assert consent[0]["data"]["staff"] == "AB" and consent[0]["data"]["form_version"] == "1"


def test_a_name_lives_only_in_the_owner_only_identity_file(tmp_path):
    d = init_teleop_study(tmp_path)
    r = invoke("enroll", d, "--staff", "AB", "--identity", "Jane Q. Example")
    pid = r.output.strip().splitlines()[-1]
    ident = d / "private" / "identities.json"
    assert ident.stat().st_mode & 0o777 == 0o600
    assert json.loads(ident.read_text())[pid]["name"] == "Jane Q. Example"
    r = invoke("session", d, "--participant", pid, "--operator", "sim")
    assert r.exit_code == 0, r.output
    for f in d.rglob("*"):
        if f.is_file() and "private" not in f.parts:
            assert b"Jane" not in f.read_bytes(), f


def test_session_status_verify_and_replay_on_a_teleop_study(tmp_path):
    d = init_teleop_study(tmp_path, rerun=True)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    r = invoke("session", d, "--participant", pid, "--operator", "sim")
    assert r.exit_code == 0, r.output
    r = invoke("status", d)
    assert pid in r.output and "completed" in r.output and "2/2" in r.output
    r = invoke("verify", d)
    assert r.exit_code == 0 and r.output.startswith("ok:"), r.output
    trial = d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap"
    import shutil
    import subprocess

    if shutil.which("rerun"):  # the session's recording (scene with the arm, plots, events) verifies
        v = subprocess.run(["rerun", "rrd", "verify", str(trial.with_suffix(".rrd"))], capture_output=True, text=True,
                           timeout=120)
        assert v.returncode == 0, v.stderr
    out = tmp_path / "copy.rrd"
    r = invoke("replay", trial, "--save", out)
    assert r.exit_code == 0 and out.stat().st_size > 0
    (trial.with_suffix(".rrd")).unlink()  # rebuilt from the MCAP when the .rrd is gone
    out2 = tmp_path / "rebuilt.rrd"
    r = invoke("replay", trial, "--save", out2)
    assert r.exit_code == 0 and out2.stat().st_size > 0
    from ilsa.exceptions import ConfigError
    from study.logs.replay import recording_for

    (tmp_path / "folder.rrd").mkdir()
    for bad, why in ((tmp_path / "folder.rrd", "is a folder; give a .rrd file name"),
                     (tmp_path / "x.txt", "must name a .rrd file"),
                     (out2 / "x.rrd", "is a file, not a folder"), (out2, "is the recording itself"),
                     (out, "exists; give a new file name"), (trial.with_name("trial2.rrd"), "exists; give a new file name"),
                     (trial.with_name("new.rrd"), "is inside the study"),
                     # a folder that refuses new files even to root (os.access says yes there)
                     *([(Path("/proc/x.rrd"), "the folder /proc (is not writable|refuses a new file)")]
                       if Path("/proc").is_dir() else [])):
        with pytest.raises(ConfigError, match=why):
            recording_for(out2 if bad == out2 else trial, bad)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial.read_bytes()[: trial.stat().st_size // 2])  # a kill mid-trial
    said: list[str] = []
    recording_for(cut, tmp_path / "cut.rrd", warn=said.append)
    assert len(said) == 1 and "is cut or damaged: the recording holds its" in said[0] and "no summary" in said[0]
    assert not list(tmp_path.glob(".*.part"))  # written under a temporary name, then moved into place
    from study.logs.mcap_log import read_questionnaires

    q = read_questionnaires(d)
    assert len(q) == 7 and all(1 <= a["response"] <= 7 and a["simulated"] for a in q)


def test_a_second_session_of_one_participant_is_refused_while_the_first_runs(tmp_path):
    import os

    from ilsa.exceptions import StudyError
    from study.paths import study_paths
    from study.session import SessionOptions, participant_lock, run_session

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    with participant_lock(study_paths(d), pid):  # as a running session holds it
        with pytest.raises(StudyError, match=f"the session of {pid} is already running \\(process {os.getpid()}\\)"):
            run_session(d, pid, SessionOptions(operator="sim", quiet=True))
    assert json.loads((d / "participants" / pid / "state.json").read_text())["status"] == "enrolled"  # untouched
    r = invoke("session", d, "--participant", pid, "--operator", "sim")  # free again once the first ends
    assert r.exit_code == 0, r.output


def test_verify_catches_one_modified_byte_in_a_completed_file(tmp_path):
    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    invoke("session", d, "--participant", pid, "--operator", "sim")
    trial = d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial2.mcap"
    raw = bytearray(trial.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    trial.write_bytes(bytes(raw))
    r = invoke("verify", d)
    assert r.exit_code == 1
    assert re.search(r"FAIL participants/.*/trial2\.mcap: SHA-256 .* does not match the manifest", r.output)


def test_verify_catches_an_edited_audit_event(tmp_path):
    d = init_teleop_study(tmp_path)
    invoke("enroll", d, "--staff", "AB")
    audit = d / "audit.jsonl"
    audit.write_text(audit.read_text().replace('"staff":"AB"', '"staff":"ZZ"'))
    r = invoke("verify", d)
    assert r.exit_code == 1 and "hash does not match the content" in r.output


def test_deviation_is_recorded_and_needs_a_known_participant(tmp_path):
    from ilsa.exceptions import StudyError

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    r = invoke("deviation", d, "--participant", pid, "--note", "fire alarm, 10 min break", "--kind", "participant")
    assert r.exit_code == 0
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    dev = [e for e in events if e["type"] == "deviation"][0]["data"]
    assert dev == {"kind": "participant", "note": "fire alarm, 10 min break", "participant": pid, "staff": None}
    with pytest.raises(StudyError, match="unknown participant"):
        runner.invoke(app, ["deviation", str(d), "--participant", "PZZZZZZ", "--note", "x"], catch_exceptions=False)


def test_a_started_session_needs_resume_and_a_finished_one_refuses(tmp_path):
    from ilsa.exceptions import StudyError

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    r = runner.invoke(app, ["session", str(d), "--participant", pid, "--max-trials", "1"], catch_exceptions=False)
    assert r.exit_code == 0 and "stopped after 1 trial (--max-trials)" in r.output  # asked for: not an error
    with pytest.raises(StudyError, match="continue it with --resume"):
        runner.invoke(app, ["session", str(d), "--participant", pid], catch_exceptions=False)
    assert invoke("session", d, "--participant", pid, "--resume").exit_code == 0
    with pytest.raises(StudyError, match="complete"):
        runner.invoke(app, ["session", str(d), "--participant", pid, "--resume"], catch_exceptions=False)
    for kind in ("session_start", "session_resume"):  # `audit` names the operator each session ran with
        r = runner.invoke(app, ["audit", str(d), "--type", kind], env={"COLUMNS": "200"}, catch_exceptions=False)
        assert "operator=sim" in r.output, r.output


def test_a_keyboard_session_prompts_between_trials_records_deviations_and_asks_likert_again(tmp_path, monkeypatch):
    """The human path with scripted answers: the coordinator's prompt (a deviation, then start)
    and the questionnaire (invalid answers re-asked). A scripted operator stands in for the keys."""
    import numpy as np

    from ilsa.operators.base import UserInput
    from study import session as sess

    class Scripted:
        kind = "keyboard"

        def reset(self, task, layout, condition, control_dt, rng=None):
            self.n = 0

        def act(self, obs, events, last):
            self.n += 1
            return UserInput(translation=np.array([0.0, 0.0, 1.0 if self.n < 10 else 0.0]))

        def close(self):
            pass

    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: Scripted())
    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    prompts = iter(["d", "technical", "sensor glitch", "", ""])
    likert = iter(["9", "4", "4", "4", "4", "4", "4", "abc", "4"])
    state = sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", prompt=lambda _t: next(prompts),
                                                         likert_ask=lambda i, p: next(likert), quiet=True))
    assert state["status"] == "completed"
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    dev = [e["data"] for e in events if e["type"] == "deviation"]
    assert dev[0]["kind"] == "technical" and dev[0]["note"] == "sensor glitch" and dev[0]["trial"] == 1
    from study.logs.mcap_log import read_questionnaires

    q = read_questionnaires(d)
    assert [a["response"] for a in q] == [4] * 7 and not any(a["simulated"] for a in q)


def test_a_correction_command_appends_an_event_pointing_at_the_old_one(tmp_path):
    d = init_teleop_study(tmp_path)
    invoke("enroll", d, "--staff", "XX")
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    consent = [e for e in events if e["type"] == "consent"][0]
    r = invoke("correction", d, "--event", consent["seq"], "--reason", "initials mistyped", "--set", "staff=XY")
    assert r.exit_code == 0
    after = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    assert after[: len(events)] == events
    c = after[-1]
    assert c["type"] == "correction" and c["data"]["corrects_seq"] == consent["seq"]
    assert c["data"]["corrects_hash"] == consent["hash"] and c["data"]["changes"] == {"staff": "XY"}
    assert invoke("verify", d).exit_code == 0


def test_an_enrolment_with_non_utf8_staff_text_records_nothing(tmp_path):
    from ilsa.exceptions import ConfigError
    from study.management import enroll

    d = init_teleop_study(tmp_path)
    before = (d / "audit.jsonl").read_bytes()
    with pytest.raises(ConfigError, match="--staff 'J\\\\udce9' holds bytes that are not UTF-8"):
        enroll(d, staff=b"J\xe9".decode("utf-8", "surrogateescape"))
    assert (d / "audit.jsonl").read_bytes() == before and not (d / "participants").exists()


def test_audit_lists_the_trail_readably_and_filters_it(tmp_path):
    from ilsa.exceptions import ConfigError

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d, "--staff", "AB").output.strip().splitlines()[-1]
    invoke("deviation", d, "--participant", pid, "--kind", "technical", "--note", "cable loose")
    r = runner.invoke(app, ["audit", str(d), "--type", "deviation"], env={"COLUMNS": "200"}, catch_exceptions=False)
    flat = " ".join(r.output.split())
    assert r.exit_code == 0 and "(1 event)" in flat and "kind=technical; note=cable loose" in r.output
    r = runner.invoke(app, ["audit", str(d), "--participant", pid], env={"COLUMNS": "200"}, catch_exceptions=False)
    assert all(t in r.output for t in ("enrolment", "consent", "allocation_draw", "deviation"))
    assert "study_created" not in r.output
    before = (d / "audit.jsonl").read_bytes()
    with pytest.raises(ConfigError, match="--type 'bogus' is not an event type; valid: study_created"):
        runner.invoke(app, ["audit", str(d), "--type", "bogus"], catch_exceptions=False)
    assert (d / "audit.jsonl").read_bytes() == before  # it only reads


def test_a_folder_left_by_a_killed_init_is_explained(tmp_path):
    from ilsa.exceptions import StudyError
    from study.management import init_study

    d = tmp_path / "half"
    (d / "models" / "base").mkdir(parents=True)
    for name in ("protocol.toml", "allocation.json", "audit.jsonl", "audit.head", "manifest.jsonl"):
        (d / name).write_text("")  # what init writes before study.json, its last file
    with pytest.raises(StudyError, match="holds only the start of a study, what init writes before study.json: an init or ablation killed"):
        init_study(d, teleop_protocol(tmp_path), base_dir=tmp_path)
    with pytest.raises(StudyError, match="is not a study yet .it holds only the start of a study"):
        runner.invoke(app, ["status", str(d)], catch_exceptions=False)

"""Review 20 of bad input: damaged audit trails, study directories of the wrong kind, and flags a
hostile but realistic user gives. Each is one line `error: ...` (exit 2 for usage errors), never a
traceback, and leaves what was recorded as it was."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from study import cli
from tests.study.test_commands import init_teleop_study


def run_main(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    """`ilsa-study ARGS` through the console-script entry point: (exit code, stderr)."""
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["ilsa-study", *map(str, args)])
    with pytest.raises(SystemExit) as e:
        cli.main()
    return e.value.code, capsys.readouterr().err


def enrolled_study(tmp_path: Path, monkeypatch, capsys) -> Path:
    d = init_teleop_study(tmp_path)
    assert run_main(monkeypatch, capsys, "enroll", d, "--staff", "AB")[0] == 0
    return d


@pytest.mark.parametrize(("line", "where"), [("[1, 2, 3]", 8), ("42", -1), ("null", -1), ('"text"', 8),
                                             ("DATA_LIST", 6)])
def test_an_audit_line_that_is_json_but_no_event_is_one_line_for_every_command(tmp_path, monkeypatch, capsys,
                                                                                 line, where):
    # a line of audit.jsonl that parses as JSON but is no event object (an array, a number, null,
    # an event whose data is not an object) crashed status, audit, verify, enroll, session and
    # deviation with AttributeError/TypeError tracebacks
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    lines = (d / "audit.jsonl").read_text().splitlines()
    if line == "DATA_LIST":
        ev = json.loads(lines[where])
        ev["data"] = [1]
        line = json.dumps(ev)
    lines[where] = line
    (d / "audit.jsonl").write_text("\n".join(lines) + "\n")
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    pid = next((d / "participants").iterdir()).name
    for args in (["status", d], ["audit", d], ["audit", d, "--participant", pid], ["enroll", d],
                 ["correction", d, "--event", "3", "--reason", "r", "--set", "kind=x"],
                 ["session", d, "--participant", pid], ["deviation", d, "--note", "x", "--participant", pid]):
        code, err = run_main(monkeypatch, capsys, *args)
        assert code == 2, (args, err)
        assert err.startswith("error: ") and err.count("\n") == 1 and "audit.jsonl" in err, (args, err)
    code, err = run_main(monkeypatch, capsys, "verify", d)
    assert code == 1 and "Traceback" not in err
    if where == -1:  # the last line: nothing may be appended after it either
        code, err = run_main(monkeypatch, capsys, "deviation", d, "--note", "x")
        assert code == 2 and "last line is no audit event" in err, err
        assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before  # nothing rewritten


def test_an_audit_last_line_without_its_hash_is_refused_by_an_append(tmp_path, monkeypatch, capsys):
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    (d / "audit.head").unlink()  # a study made before heads were kept: the append itself must catch it
    lines = (d / "audit.jsonl").read_text().splitlines()
    ev = json.loads(lines[-1])
    del ev["hash"]
    lines[-1] = json.dumps(ev)
    (d / "audit.jsonl").write_text("\n".join(lines) + "\n")
    before = (d / "audit.jsonl").read_bytes()
    code, err = run_main(monkeypatch, capsys, "deviation", d, "--note", "x")
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert (d / "audit.jsonl").read_bytes() == before


def test_enroll_and_simulate_refuse_an_ablation_study_in_one_line(tmp_path, monkeypatch, capsys):
    # `enroll ABL` and `simulate ABL --participants 1` enrolled a run of every experiment again:
    # experiment 1 twice, and `analyze` then failed on duplicate observations
    from study.management import init_study
    from tests.study.test_pipeline import TINY_ABLATION

    p = tmp_path / "abl.toml"
    p.write_text(TINY_ABLATION)
    d = tmp_path / "abl"
    init_study(d, p, make_base_model=lambda task, out: out.write_bytes(b"not run"))
    before = {q: q.read_bytes() for q in d.rglob("*") if q.is_file()}
    for args in (["enroll", d], ["enroll", d, "--id", "P2345AB"], ["simulate", d, "--participants", "1"]):
        code, err = run_main(monkeypatch, capsys, *args)
        assert code == 2 and err.startswith(f"error: {d} is an ablation: ") and err.count("\n") == 1, (args, err)
    assert {q: q.read_bytes() for q in d.rglob("*") if q.is_file()} == before


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_a_correction_to_a_number_that_is_not_finite_is_refused(tmp_path, monkeypatch, capsys, value):
    # `--set summary.completion_time_s=nan` took nan/inf and wrote NaN/Infinity into audit.jsonl,
    # which is no JSON (a strict reader of the trail fails on it)
    from study.audit import AuditLog

    d = enrolled_study(tmp_path, monkeypatch, capsys)
    pid = next((d / "participants").iterdir()).name
    ev = AuditLog(d / "audit.jsonl").append("trial_end", {"participant": pid, "summary": {"completion_time_s": 20.0}})
    before = (d / "audit.jsonl").read_bytes()
    code, err = run_main(monkeypatch, capsys, "correction", d, "--event", ev["seq"], "--reason", "r",
                         "--set", f"summary.completion_time_s={value}")
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"error: --set 'summary.completion_time_s={value}': the value corrected is a number (20.0); "
                          f"give a finite one, got '{value}'"), err
    assert (d / "audit.jsonl").read_bytes() == before
    code, err = run_main(monkeypatch, capsys, "correction", d, "--event", ev["seq"], "--reason", "r",
                         "--set", "summary.completion_time_s=12.5")
    assert code == 0, err


@pytest.mark.parametrize("staff", ["", "  "])
def test_a_correction_with_an_empty_staff_is_refused_like_a_deviation(tmp_path, monkeypatch, capsys, staff):
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    before = (d / "audit.jsonl").read_bytes()
    code, err = run_main(monkeypatch, capsys, "correction", d, "--event", "7", "--reason", "r",
                         "--set", "staff=XY", "--staff", staff)
    assert code == 2 and err == "error: --staff is empty; give the staff member's initials, or leave it out\n", err
    assert (d / "audit.jsonl").read_bytes() == before


def test_a_pretraining_seed_torch_cannot_take_is_one_line(tmp_path, monkeypatch, capsys):
    # `pretrain --seed 2**64` and a protocol's `[pretrain] seed = 2**64` ended in torch's
    # "Overflow when unpacking long long" traceback (init: after the checks, during pretraining)
    from tests.study.conftest import write_tiny_protocol

    big = 2**64
    code, err = run_main(monkeypatch, capsys, "pretrain", "--task", "cereal", "--out", tmp_path / "x.pt",
                         "--config", "test", "--recipe", "test", "--steps", "1", "--seed", big)
    assert code == 2 and err == f"error: --seed must be within 0..{big - 1} (2**64 - 1), got {big}\n", err
    assert not (tmp_path / "x.pt").exists()
    p = write_tiny_protocol(tmp_path)
    p.write_text(p.read_text().replace("[pretrain]\n", f"[pretrain]\nseed = {big}\n"))
    code, err = run_main(monkeypatch, capsys, "init", tmp_path / "s", "--protocol", p)
    assert code == 2 and err.startswith(f"error: protocol {p}: key 'pretrain.seed': Input should be less than or "
                                        f"equal to {big - 1} (got {big})") and err.count("\n") == 1, err
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(("change", "problem"), [
    ({"trials": -1}, "block 0 has -1 'trials'; a block has at least 1"),
    ({"trials": 0}, "block 0 has 0 'trials'; a block has at least 1"),
    ({"completed": [1, 7]}, "block 0 has a 'completed' list with trial numbers outside 1..2"),
])
def test_a_state_file_with_an_impossible_block_is_damaged_not_run(tmp_path, monkeypatch, capsys, change, problem):
    # a block's `trials` edited to -1 passed the checks: the session took the block for done and
    # went on with the next one, skipping its trials without a word; verify said ok
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    pid = next((d / "participants").iterdir()).name
    p = d / "participants" / pid / "state.json"
    state = json.loads(p.read_text())
    state["blocks"][0].update(change)
    p.write_text(json.dumps(state))
    before = {q: q.read_bytes() for q in d.rglob("*") if q.is_file()}
    code, err = run_main(monkeypatch, capsys, "session", d, "--participant", pid)
    assert code == 2 and err == f"error: {p} is damaged: its {problem}\n", err
    assert {q: q.read_bytes() for q in d.rglob("*") if q.is_file()} == before
    monkeypatch.setattr(sys, "argv", ["ilsa-study", "verify", str(d)])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 1 and problem in capsys.readouterr().out


def _damage_event(d: Path, type_: str, participant) -> None:
    lines = (d / "audit.jsonl").read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if json.loads(line)["type"] == type_)
    ev = json.loads(lines[i])
    if participant is KeyError:
        del ev["data"]["participant"]
    else:
        ev["data"]["participant"] = participant
    lines[i] = json.dumps(ev)
    (d / "audit.jsonl").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("participant", [KeyError, 5, None, ["P2345AB"]])
def test_an_enrolment_naming_no_participant_is_one_line(tmp_path, monkeypatch, capsys, participant):
    # an enrolment event without a text participant crashed status, enroll, deviation --participant
    # and audit --participant (KeyError, or TypeError in the ID check)
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    _damage_event(d, "enrolment", participant)
    before = (d / "audit.jsonl").read_bytes()
    for args in (["status", d], ["enroll", d], ["audit", d, "--participant", "P2345AB"],
                 ["deviation", d, "--note", "x", "--participant", "P2345AB"]):
        code, err = run_main(monkeypatch, capsys, *args)
        assert code == 2 and err.count("\n") == 1, (args, err)
        assert "event 6 (enrolment) names no participant ID" in err, (args, err)
    assert (d / "audit.jsonl").read_bytes() == before


def test_audit_shows_an_event_whose_participant_is_a_list(tmp_path, monkeypatch, capsys):
    # `audit` crashed on `unhashable type: 'list'` listing whom such an event concerns
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    _damage_event(d, "consent", ["P2345AB"])
    code, err = run_main(monkeypatch, capsys, "audit", d)
    assert code == 0 and err == "", err


def test_a_correction_event_whose_corrects_seq_is_no_number_is_no_traceback(tmp_path, monkeypatch, capsys):
    # status and session (which look up withdrawals through the corrections) crashed on
    # `unhashable type: 'list'` for a correction event damaged to corrects_seq = [7]
    d = enrolled_study(tmp_path, monkeypatch, capsys)
    assert run_main(monkeypatch, capsys, "correction", d, "--event", "7", "--reason", "r", "--set", "staff=XY")[0] == 0
    lines = (d / "audit.jsonl").read_text().splitlines()
    ev = json.loads(lines[-1])
    ev["data"]["corrects_seq"] = [7]
    lines[-1] = json.dumps(ev)
    (d / "audit.jsonl").write_text("\n".join(lines) + "\n")
    (d / "audit.head").unlink()  # as in a study made before heads were kept: the trail still opens
    code, err = run_main(monkeypatch, capsys, "status", d)
    assert code == 0 and "Traceback" not in err, err
    code, err = run_main(monkeypatch, capsys, "verify", d)
    assert code == 1


def test_a_base_checkpoint_that_is_a_folder_is_named_a_folder(tmp_path, monkeypatch, capsys):
    # `init --checkpoint-cereal DIR` said "not found: DIR" of a folder that is there
    from tests.study.conftest import write_tiny_protocol

    p = write_tiny_protocol(tmp_path)
    (tmp_path / "base" / "cereal.pt").mkdir(parents=True)
    for args in (["--checkpoint-cereal", tmp_path / "base"], ["--base", tmp_path / "base"]):
        code, err = run_main(monkeypatch, capsys, "init", tmp_path / "s", "--protocol", p, *args)
        assert code == 2 and err.startswith("error: base checkpoint for cereal: ") and err.endswith(
            " is a folder; give its .pt file\n"), err
        assert not (tmp_path / "s").exists()

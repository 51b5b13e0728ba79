"""Flags checked before the long work starts: `pretrain --seed/--out`, `demo --cache` and its
directory, and `correction --set` keys (one line, exit code 2, no traceback)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from study.cli import main

from .test_commands import init_teleop_study, invoke


def run_cli(monkeypatch, capsys, *args) -> tuple[int, str, str]:
    """The console script as a user runs it (`study.cli.main`: errors become one line, exit 2)."""
    monkeypatch.setattr(sys, "argv", ["ilsa-study", *map(str, args)])
    code = 0
    try:
        main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def no_training(monkeypatch):
    """Any pretraining or kinematic-data generation fails the test at once (the flags must be
    refused before either starts)."""
    import ilsa.kinematic
    import ilsa.training
    import study.commands.pipeline_cmds as pc

    def boom(*a, **k):
        raise AssertionError("long work started before the flags were checked")

    monkeypatch.setattr(ilsa.training, "pretrain", boom)
    monkeypatch.setattr(ilsa.kinematic, "generate_kinematic", boom)
    monkeypatch.setattr(pc, "pretrain_with_bar", lambda jobs=1: boom)


PRETRAIN = ("pretrain", "--task", "cereal", "--config", "test", "--recipe", "test", "--steps", "1")


def test_pretrain_refuses_a_negative_seed_in_one_line(tmp_path, monkeypatch, capsys, no_training):
    code, _, err = run_cli(monkeypatch, capsys, *PRETRAIN, "--out", tmp_path / "m.pt", "--seed", "-1")
    assert code == 2
    assert one_line_error(err) == "error: --seed must be within 0..18446744073709551615 (2**64 - 1), got -1"


@pytest.mark.parametrize("where, why", [
    ("folder", "is a folder; give a file path"),
    ("under_file", "which is a file, not a folder"),
])
def test_pretrain_checks_out_before_training(tmp_path, monkeypatch, capsys, no_training, where, why):
    if where == "folder":
        out = tmp_path / "models"
        out.mkdir()
    else:
        (tmp_path / "notes.txt").write_text("x")
        out = tmp_path / "notes.txt" / "m.pt"
    code, _, err = run_cli(monkeypatch, capsys, *PRETRAIN, "--out", out)
    assert code == 2
    line = one_line_error(err)
    assert line.startswith(f"error: --out {out}") and why in line
    code, _, err = run_cli(monkeypatch, capsys, *PRETRAIN, "--out", tmp_path / "ok.pt", "--save-data", out)
    assert code == 2 and f"--save-data {out}" in one_line_error(err)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc (a folder no user, root included, may add files to)")
def test_pretrain_refuses_a_folder_that_refuses_files_even_to_root(tmp_path, monkeypatch, capsys, no_training):
    out = Path("/proc") / "ilsa-m.pt"  # os.access says yes to root here; only a try tells
    code, _, err = run_cli(monkeypatch, capsys, *PRETRAIN, "--out", out)
    assert code == 2
    line = one_line_error(err)
    assert line.startswith(f"error: --out {out}: the folder /proc ")
    assert "is not writable" in line or "refuses a new file" in line


def test_pretrain_with_good_flags_still_trains_and_writes(tmp_path, monkeypatch, capsys):
    out = tmp_path / "new" / "m.pt"
    code, _, err = run_cli(monkeypatch, capsys, *PRETRAIN, "--out", out, "--seed", "3")
    assert code == 0, err
    assert out.is_file()
    assert [f.name for f in tmp_path.rglob(".ilsa-write-check-*")] == []  # the write check leaves nothing


def test_demo_checks_cache_and_its_directory_before_pretraining(tmp_path, monkeypatch, capsys, no_training):
    cache = tmp_path / "cache.txt"
    cache.write_text("not a folder")
    d = tmp_path / "demo"
    code, _, err = run_cli(monkeypatch, capsys, "demo", d, "--cache", cache)
    assert code == 2
    assert one_line_error(err) == f"error: --cache {cache} is a file; give a folder"
    assert not d.exists()  # no half-made study left behind
    code, _, err = run_cli(monkeypatch, capsys, "demo", d, "--cache", cache / "sub")
    assert code == 2 and "which is a file, not a folder" in one_line_error(err) and not d.exists()
    code, _, err = run_cli(monkeypatch, capsys, "demo", cache / "d", "--cache", tmp_path / "c")
    assert code == 2
    assert one_line_error(err) == f"error: the demo directory {cache / 'd'} lies under {cache}, which is a file, not a folder"
    code, _, err = run_cli(monkeypatch, capsys, "demo", cache, "--cache", tmp_path / "c")
    assert code == 2 and f"the demo directory {cache} is a file" in one_line_error(err)
    assert not (tmp_path / "c").exists()


def test_run_demo_checks_cache_before_the_study_is_made(tmp_path):
    from ilsa.exceptions import ConfigError
    from study.pipeline import run_demo

    from .test_commands import teleop_protocol

    made = []
    cache = tmp_path / "cache.txt"
    cache.write_text("x")
    with pytest.raises(ConfigError, match="--cache .* is a file; give a folder"):
        run_demo(tmp_path / "d", cache, protocol_path=teleop_protocol(tmp_path),
                 make_base_model=lambda task, out: made.append(task))
    assert made == [] and not (tmp_path / "d").exists()


def consent_event(d: Path) -> dict:
    events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
    return [e for e in events if e["type"] == "consent"][0]


@pytest.mark.parametrize("item, why", [
    ("=b", "has an empty KEY; allowed keys of event {seq} (consent): form_version, participant, staff, time_utc"),
    (" =b", "has an empty KEY"),
    ("bogus_key=1", "event {seq} (consent) has no key 'bogus_key'; allowed: form_version, participant, staff, time_utc"),
    ("staff.x=1", "has no key 'staff.x'"),
])
def test_correction_refuses_a_key_the_event_does_not_have(tmp_path, monkeypatch, capsys, item, why):
    d = init_teleop_study(tmp_path)
    invoke("enroll", d, "--staff", "XX")
    c = consent_event(d)
    before = (d / "audit.jsonl").read_text()
    code, _, err = run_cli(monkeypatch, capsys, "correction", d, "--event", c["seq"], "--reason", "typo",
                           "--set", "staff=XY", "--set", item)
    assert code == 2
    line = one_line_error(err)
    assert line.startswith(f"error: --set {item!r}") and why.format(seq=c["seq"]) in line
    assert (d / "audit.jsonl").read_text() == before  # nothing recorded
    code, out, err = run_cli(monkeypatch, capsys, "correction", d, "--event", c["seq"], "--reason", "typo",
                             "--set", "staff=XY")
    assert code == 0 and "correction recorded" in out, err


def test_correction_accepts_a_nested_key_and_refuses_an_unknown_event(tmp_path, monkeypatch, capsys):
    from study.commands.study_cmds import _has_key

    data = {"summary": {"success": True}, "trial": 1}
    assert _has_key(data, "summary.success") and _has_key(data, "trial")
    assert not _has_key(data, "summary.nope") and not _has_key(data, "trial.x") and not _has_key(data, "")
    d = init_teleop_study(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "correction", d, "--event", "999", "--reason", "r", "--set", "a=b")
    assert code == 2 and one_line_error(err).startswith("error: no audit event 999; valid: 0..")


def test_correction_checks_the_value_against_what_it_corrects(tmp_path):
    from typer.testing import CliRunner

    from ilsa.exceptions import ConfigError
    from study.cli import app

    run = CliRunner()
    d = init_teleop_study(tmp_path)
    pid = run.invoke(app, ["enroll", str(d)]).output.strip().splitlines()[-1]
    run.invoke(app, ["deviation", str(d), "--participant", pid, "--kind", "technical", "--note", "n"])
    seq = len((d / "audit.jsonl").read_text().splitlines()) - 1
    for item, why in (("kind=bogus", "unknown deviation kind 'bogus'; valid: protocol"),
                      ("participant=PZZZZZZ", "'PZZZZZZ' is not an enrolled participant")):
        with pytest.raises(ConfigError, match=why):
            run.invoke(app, ["correction", str(d), "--event", str(seq), "--reason", "r", "--set", item], catch_exceptions=False)
    r = run.invoke(app, ["correction", str(d), "--event", str(seq), "--reason", "r", "--set", "kind=protocol"], catch_exceptions=False)
    assert r.exit_code == 0
    draw = next(i for i, line in enumerate((d / "audit.jsonl").read_text().splitlines()) if '"allocation_draw"' in line)
    with pytest.raises(ConfigError, match="the value corrected is an integer"):
        run.invoke(app, ["correction", str(d), "--event", str(draw), "--reason", "r", "--set", "index=x"], catch_exceptions=False)

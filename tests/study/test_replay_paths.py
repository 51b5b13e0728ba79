"""`ilsa-study replay` names a wrong trial path first, before anything the viewer lacks (a display,
the `rerun` executable): the coordinator learns what to fix in one step."""

from __future__ import annotations

import pytest

from tests.study.test_bad_input_review20 import run_main


@pytest.mark.parametrize(("name", "message"), [
    ("missing.mcap", "no such trial file: {p}"),
    ("notes.txt", "{p} is neither a .mcap trial log nor a .rrd recording"),
    ("folder", "{p} is a folder; give a trial's .mcap log or .rrd recording"),
])
def test_a_wrong_trial_path_is_named_before_the_viewer_is_looked_for(tmp_path, monkeypatch, capsys, name, message):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no `rerun` viewer either
    p = tmp_path / name
    if name == "notes.txt":
        p.write_text("not a trial")
    elif name == "folder":
        p.mkdir()
    code, err = run_main(monkeypatch, capsys, "replay", p)
    assert (code, err) == (2, f"error: {message.format(p=p)}\n")


def test_a_real_trial_path_without_a_viewer_says_what_is_missing(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    p = tmp_path / "trial1.mcap"
    p.write_bytes(b"")
    code, err = run_main(monkeypatch, capsys, "replay", p)
    assert code == 2 and err.startswith("error: the rerun viewer is not on PATH; use --save FILE.rrd")

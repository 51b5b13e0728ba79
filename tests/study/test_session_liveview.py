"""A session's live view (`session --view`, `--view-url`): checked before the first trial, opened
for every trial after the robot's reset, fed every step, closed after the trial."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

CLI = [sys.executable, "-c", "from study.cli import main; main()"]


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture
def study_and_pid(tmp_path) -> tuple[Path, str]:
    """A tiny teleoperation-only study (2 trials of 2 s) and one enrolled participant."""
    from study.management import enroll
    from tests.study.test_commands import init_teleop_study

    d = init_teleop_study(tmp_path, timeout=2.0)
    return d, enroll(d, "AB")["participant"]


def _events(d: Path) -> list[str]:
    return [json.loads(x)["type"] for x in (d / "audit.jsonl").read_text().splitlines()]


@pytest.mark.parametrize(("flags", "line"), [
    (["--view", "rerun"], "error: no display for a live view: DISPLAY and WAYLAND_DISPLAY are unset"),
    (["--view", "mujoco"], "error: the MuJoCo viewer needs a display"),
    (["--view", "vr"], "error: unknown live view 'vr' for --view; valid: auto, rerun, mujoco"),
    (["--view", "mujoco", "--view-url", "rerun+http://h:9876/proxy"],
     "error: --view-url 'rerun+http://h:9876/proxy' is a Rerun viewer's address, but --view is mujoco"),
    (["--view-url", "http://h:9876/proxy"], "error: viewer address 'http://h:9876/proxy' is not a Rerun viewer's"),
])
def test_a_live_view_that_cannot_open_is_refused_before_anything_is_recorded(study_and_pid, headless, flags, line):
    d, pid = study_and_pid
    before = _events(d)
    r = subprocess.run(CLI + ["session", str(d), "--participant", pid, *flags], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith(line), r.stderr
    assert _events(d) == before  # no session started, no trial
    assert not (d / "participants" / pid / "trials").exists() or not any((d / "participants" / pid / "trials").rglob("*.mcap"))


class FakeView:
    opened: list["FakeView"] = []

    def __init__(self, robot, task, layout, kind, url):
        assert robot.model is not None, "opened before the robot's reset for the trial"
        self.kind, self.url, self.layout_seed, self.steps, self.closed = kind, url, layout.seed, 0, False
        FakeView.opened.append(self)

    def __call__(self, record, obs, events):
        assert not self.closed
        self.steps += 1

    def close(self):
        self.closed = True


def test_every_trial_gets_its_own_live_view_fed_every_step_then_closed(study_and_pid, headless, monkeypatch):
    import ilsa.liveview
    from study.logs.mcap_log import read_trial
    from study.session import SessionOptions, run_session

    d, pid = study_and_pid
    FakeView.opened = []
    monkeypatch.setattr(ilsa.liveview, "open_live_view", FakeView)
    monkeypatch.setattr(ilsa.liveview, "check_viewer_address", lambda url: None)  # no viewer needed here
    url = "rerun+http://127.0.0.1:9876/proxy"  # a viewer URL makes the view possible headless
    run_session(d, pid, SessionOptions(view_url=url, quiet=True, likert_ask=lambda item, scale: 4))
    assert [(v.kind, v.url) for v in FakeView.opened] == [("rerun", url)] * 2
    trials = d / "participants" / pid / "trials" / "teleop" / "cereal"
    for k, view in enumerate(FakeView.opened, start=1):
        log = read_trial(trials / f"trial{k}.mcap")
        assert view.closed and view.steps == log.summary["steps"] > 0
        assert view.layout_seed == log.metadata["seed"]


def test_a_session_without_view_opens_none(study_and_pid, monkeypatch):
    import ilsa.liveview
    from study.session import SessionOptions, run_session

    d, pid = study_and_pid
    FakeView.opened = []
    monkeypatch.setattr(ilsa.liveview, "open_live_view", FakeView)
    run_session(d, pid, SessionOptions(quiet=True, likert_ask=lambda item, scale: 4))
    assert FakeView.opened == []


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_viewer_address_nothing_answers_at_is_refused_before_anything_is_recorded(study_and_pid):
    d, pid = study_and_pid
    before = _events(d)
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    r = subprocess.run(CLI + ["session", str(d), "--participant", pid, "--view-url", url], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith(f"error: no Rerun viewer answers at {url}"), r.stderr
    assert _events(d) == before


def test_a_session_streams_its_trials_to_a_running_rerun_server(study_and_pid, headless):
    """The real SDK and a real headless Rerun gRPC server (`rerun --serve-grpc`, what a viewer on the
    participant's screen hosts): the session runs through and each trial's end does not wait on it."""
    import shutil
    import socket
    import time

    from study.logs.mcap_log import read_trial
    from study.session import SessionOptions, run_session

    if shutil.which("rerun") is None:
        pytest.skip("the rerun viewer binary (rerun-sdk) is not on PATH")
    d, pid = study_and_pid
    port = _free_port()
    server = subprocess.Popen(["rerun", "--serve-grpc", "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and server.poll() is None, "the Rerun server did not start"
                time.sleep(0.2)
        run_session(d, pid, SessionOptions(view_url=f"rerun+http://127.0.0.1:{port}/proxy", quiet=True,
                                           likert_ask=lambda item, scale: 4))
    finally:
        server.kill()
        server.wait()
    trials = d / "participants" / pid / "trials" / "teleop" / "cereal"
    assert [read_trial(trials / f"trial{k}.mcap").summary["steps"] > 0 for k in (1, 2)] == [True, True]

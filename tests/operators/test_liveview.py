from __future__ import annotations

import numpy as np
import pytest

from ilsa.liveview import LiveViewError, RerunLiveView, open_live_view
from ilsa.operators import ParticipantProfile, SimulatedParticipant
from ilsa.tasks import get_task
from ilsa.trial import run_trial
from tests.operators.fakes import KinematicRobot


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def test_without_a_display_or_viewer_url_the_live_view_explains_what_to_do(headless):
    task = get_task("cereal")
    layout = task.sample_layouts(0, 1)[0]
    with pytest.raises(LiveViewError) as e:
        open_live_view(KinematicRobot(task), task, layout)
    assert str(e.value).startswith("no display for a live view: DISPLAY and WAYLAND_DISPLAY are unset")
    with pytest.raises(LiveViewError, match="the MuJoCo viewer needs a display"):
        open_live_view(KinematicRobot(task), task, layout, kind="mujoco")
    with pytest.raises(LiveViewError, match="unknown live view 'vr'; valid: auto, rerun, mujoco"):
        open_live_view(KinematicRobot(task), task, layout, kind="vr")


def test_the_rerun_live_view_streams_every_step_of_a_trial():
    import rerun as rr

    task = get_task("pill")
    layout = task.sample_layouts(0, 1)[0]
    rec = rr.RecordingStream("ilsa-live-test")
    mem = rec.memory_recording()
    view = RerunLiveView(rec, task, layout)
    op = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(0))
    res = run_trial(KinematicRobot(task), task, layout, "teleop", op, on_step=view, max_time_s=3.0)
    view.close()
    assert len(view._trail) == res.summary.steps == 60
    assert len(mem.drain_as_bytes()) > 10_000  # the obstacles, 60 steps of points and scalars

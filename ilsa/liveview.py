"""A live view of a running trial for a human participant (pass it as `run_trial(on_step=...)`).

Kinds (`open_live_view(kind=...)`):
- `rerun`: streams the scene to a Rerun viewer: to the one at `url` if given (a viewer started
  elsewhere with `rerun`, e.g. on the participant's screen while the trial runs on another
  machine; default port 9876 via gRPC), otherwise a viewer spawned locally (needs a display).
  Logged per step: the tool position and its trail coloured by who was in control, the objects,
  the obstacles (once), the user and executed actions and the cosine as time series, events.
- `mujoco`: MuJoCo's own passive viewer on the simulator's model and data (needs a display and a
  robot with `model` and `data`, i.e. `ilsa.sim.MujocoRobot`).
- `auto`: `rerun` if a URL is given, else `mujoco` if there is a display and the robot has a model,
  else `rerun` spawned locally if there is a display.
Without a display and without a URL there is nothing to show on: `LiveViewError` says so.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ilsa.exceptions import IlsaError
from ilsa.records import Executed, StepRecord
from ilsa.robot import Observation, StepEvents
from ilsa.tasks.base import Layout, TaskSpec

LIVE_VIEW_KINDS = ("auto", "rerun", "mujoco")
RERUN_PORT = 9876  # the Rerun viewer's default gRPC port
CONNECT_TIMEOUT_S = 2.0  # how long a viewer address may take to answer before the session starts
FLUSH_TIMEOUT_S = 2.0  # how long a trial's end waits for the live view's last steps to reach the viewer
EXECUTED_COLORS: dict[str, tuple[int, int, int]] = {
    Executed.ROBOT.value: (40, 110, 230),  # blue: the policy drove
    Executed.USER.value: (220, 50, 40),  # red: the user drove (override or teleoperation)
    Executed.PAUSED.value: (240, 170, 20),  # amber: paused
    Executed.IDLE.value: (150, 150, 150),  # grey: no input
}
TRAIL_POINTS = 2000
"""Most recent tool positions kept in the live trail (100 s at 20 Hz)."""


class LiveViewError(IlsaError):
    """No live view can be opened (no display, no viewer URL, no model)."""


def has_display() -> bool:
    """True if an X11 or Wayland display is available to open windows on."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class RerunLiveView:
    """Streams each step to a Rerun recording (`rec`, an `rerun.RecordingStream` with a sink)."""

    def __init__(self, rec: Any, task: TaskSpec, layout: Layout) -> None:
        import rerun as rr

        self.rr, self.rec = rr, rec
        self._trail: list[np.ndarray] = []
        self._colors: list[tuple[int, int, int]] = []
        boxes = task.obstacles(layout)
        rec.log("world/obstacles", rr.Boxes3D(centers=[b.center for b in boxes], half_sizes=[b.half for b in boxes],
                                              labels=[b.name for b in boxes], colors=[(120, 90, 60)] * len(boxes)),
                static=True)
        rec.log("events", rr.TextLog(f"trial start: task {task.name}, layout seed {layout.seed}"))

    def __call__(self, record: StepRecord, obs: Observation, events: StepEvents) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("sim_time", duration=float(obs.time_s))
        self._trail.append(np.asarray(obs.ee_pos, dtype=float))
        self._colors.append(EXECUTED_COLORS[record.executed.value])
        if len(self._trail) > TRAIL_POINTS:
            del self._trail[0], self._colors[0]
        rec.log("world/tool", rr.Points3D([obs.ee_pos], radii=0.012, colors=[self._colors[-1]]))
        rec.log("world/trail", rr.Points3D(self._trail, radii=0.003, colors=self._colors))
        if obs.objects:
            names = list(obs.objects)
            rec.log("world/objects", rr.Points3D([obs.objects[n] for n in names], radii=0.02, labels=names))
        for i, axis in enumerate("xyz"):
            rec.log(f"actions/user/{axis}", rr.Scalars(record.user_action[i]))
            rec.log(f"actions/executed/{axis}", rr.Scalars(record.executed_action[i]))
        if np.isfinite(record.cosine):
            rec.log("actions/cosine", rr.Scalars(record.cosine))
        for text in _event_texts(events):
            rec.log("events", rr.TextLog(text))

    def close(self) -> None:
        try:  # a viewer closed during the trial must not hold the session at the trial's end
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as e:
            raise LiveViewError(f"the live view's viewer did not take the trial's last steps: {e}") from None


class MujocoLiveView:
    """MuJoCo's passive viewer, synchronised after every step."""

    def __init__(self, robot: Any) -> None:
        import mujoco.viewer

        self.viewer = mujoco.viewer.launch_passive(robot.model, robot.data)

    def __call__(self, record: StepRecord, obs: Observation, events: StepEvents) -> None:
        if self.viewer.is_running():
            self.viewer.sync()

    def close(self) -> None:
        self.viewer.close()


def _event_texts(events: StepEvents) -> list[str]:
    out = [f"contact: {c}" for c in events.new_contacts]
    if events.grasped:
        out.append(f"grasped {events.grasped}")
    if events.released:
        out.append(f"released {events.released}")
    if events.phase_done:
        out.append(f"phase done: {events.phase_done}")
    if events.success:
        out.append("task success")
    return out


def check_live_view(kind: str = "auto", url: str | None = None, without_model: str | None = None) -> str:
    """The live view `kind` resolves to here ("rerun" or "mujoco"), or `LiveViewError` saying why
    none can be opened: a session checks this before its first trial, so that a missing display is
    one line at the start and not an aborted trial. `without_model`: the name of a robot that has no
    MuJoCo model to show (None: the simulator)."""
    if kind not in LIVE_VIEW_KINDS:
        raise LiveViewError(f"unknown live view {kind!r}; valid: {', '.join(LIVE_VIEW_KINDS)}")
    display = has_display()
    if kind == "auto":
        kind = "rerun" if url else ("mujoco" if display and without_model is None else "rerun")
    if kind == "mujoco":
        if not display:
            raise LiveViewError("the MuJoCo viewer needs a display, but neither DISPLAY nor WAYLAND_DISPLAY "
                                "is set; use the Rerun live view with a viewer URL instead")
        if without_model is not None:
            raise LiveViewError(f"the MuJoCo viewer needs the simulator robot; {without_model} has no MuJoCo model")
        return kind
    if not url and not display:
        raise LiveViewError("no display for a live view: DISPLAY and WAYLAND_DISPLAY are unset; start a "
                            "Rerun viewer where the participant can see it (`rerun`) and pass its URL, "
                            "e.g. rerun+http://HOST:9876/proxy, or run the trial without a live view")
    if url:
        check_viewer_address(url)
    return kind


def check_viewer_address(url: str) -> None:
    """`LiveViewError` unless a Rerun viewer's address `url` (rerun+http://HOST:PORT/proxy) parses
    and something accepts a connection there within `CONNECT_TIMEOUT_S` (the Rerun SDK itself would
    wait for a viewer that never comes, and hold the trial's end)."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(url)
        host, port = parts.hostname, parts.port or RERUN_PORT
    except ValueError as e:
        raise LiveViewError(f"viewer address {url!r} does not parse ({e}); give e.g. rerun+http://HOST:9876/proxy") from None
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not host:
        raise LiveViewError(f"viewer address {url!r} is not a Rerun viewer's; give e.g. rerun+http://HOST:9876/proxy")
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise LiveViewError(f"no Rerun viewer answers at {url} ({e.strerror or e}); start one there with "
                            "`rerun`, or check the address") from None


def open_live_view(robot: Any, task: TaskSpec, layout: Layout, kind: str = "auto",
                   url: str | None = None) -> RerunLiveView | MujocoLiveView:
    """A live view callback (call `.close()` after the trial). See the module docstring for kinds.

    `url`: a running Rerun viewer's gRPC address, e.g. "rerun+http://127.0.0.1:9876/proxy". The
    MuJoCo viewer shows the robot's current model, so open it after the robot's reset for the trial.
    """
    has_model = getattr(robot, "model", None) is not None and getattr(robot, "data", None) is not None
    kind = check_live_view(kind, url, None if has_model else type(robot).__name__)
    if kind == "mujoco":
        return MujocoLiveView(robot)
    import rerun as rr

    rec = rr.RecordingStream("ilsa-live")
    if url:
        rec.connect_grpc(url)
    else:
        rec.spawn()
    return RerunLiveView(rec, task, layout)

"""A Rerun recording (.rrd) per trial, with a default blueprint, for replay and inspection.

The recorder is an `on_step` sink like `TrialLogger`, but it only *buffers* per step (a few list
appends) and sends everything column-wise (`send_columns`) when `flush()` is called at the end of
the trial, so it costs the control loop almost nothing. The MCAP file is the crash-safe record;
an interrupted trial's .rrd is written from whatever the recorder holds when `flush()` runs.

Entities (timeline `sim_time`, a duration [s]):

    world/obstacles/<name>   Boxes3D (static)                  obstacles of the layout
    world/objects/<name>     Transform3D per step + Boxes3D    the task's objects
    world/ee                 Transform3D per step + gripper box the end effector (tool frame)
    world/arm                LineStrips3D per step             arm links (when link positions are given)
    world/trail              LineStrips3D (static)             ee path, one strip per run of who was in control
    actions/{x,y,z}/{user,robot}  Scalars                      per-axis user a_u and robot a_f
    cosine/similarity        Scalars                           cos(a_u, a_f); NaN where undefined
    cosine/executed          Scalars                           0 robot, 1 paused, 2 user, 3 idle
    events                   TextLog                           contacts, grasps, phases, pauses, overrides
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from study.logs.mcap_log import EXECUTED_CODES, rpy_to_quaternion, step_event_texts

APP_ID = "ilsa-study"
TIMELINE = "sim_time"
OBJECT_HALF_SIZE = 0.03
"""Half edge [m] of the box drawn for an object (the observation carries positions only)."""
GRIPPER_HALF = (0.03, 0.04, 0.01)
"""Half extents [m] of the box drawn at the tool frame (x = approach axis)."""
CONTROL_COLORS = {  # RGBA per Executed value: who was in control
    "robot": (40, 110, 230, 255),
    "paused": (240, 170, 20, 255),
    "user": (220, 40, 40, 255),
    "idle": (150, 150, 150, 255),
}


def default_blueprint() -> rrb.Blueprint:
    """3-D scene left; per-axis actions, cosine similarity and the event log right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="actions/x", name="x: user vs robot"),
                rrb.TimeSeriesView(origin="actions/y", name="y: user vs robot"),
                rrb.TimeSeriesView(origin="actions/z", name="z: user vs robot"),
                rrb.TimeSeriesView(origin="cosine", name="cosine similarity / executed"),
                rrb.TextLogView(origin="events", name="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


class RerunTrialRecorder:
    """Buffers a trial and writes it to `path` (.rrd) with the default blueprint.

    `obstacles`: `ilsa.geometry.Box` list; `link_positions`: optional callable(pose) -> (n, 3)
    array of arm joint/link positions [m] in the world frame (drawn as a polyline per step), where
    `pose` has `joints` and `ee_pos`: the step's record when it holds joints, else the observation.
    Only the poses are kept per step; the arm is drawn at flush, every step at once when the callable
    has a `batch(joints, ee_pos)` method (`Gen3ArmPoints`).
    """

    def __init__(self, path: str | Path, metadata: dict, obstacles: list[Any] | None = None,
                 link_positions: Callable[[Any], Any] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.metadata = dict(metadata)
        self.obstacles = list(obstacles or [])
        self.link_positions = link_positions
        self._t: list[float] = []
        self._ee: list[list[float]] = []
        self._rpy: list[list[float]] = []
        self._user: list[list[float]] = []
        self._robot: list[list[float]] = []
        self._cos: list[float] = []
        self._exec: list[str] = []
        self._objects: dict[str, list[tuple[float, list[float]]]] = {}
        self._poses: list[tuple[float, tuple, tuple]] = []  # (t, joints, ee_pos) of the steps the arm is drawn at
        self._events: list[tuple[float, str, str]] = []
        self._prev_exec: str | None = None
        self._prev_contacts: set[str] = set()
        self._written = False

    def __call__(self, record: Any, obs: Any = None, events: Any = None) -> None:
        self.on_step(record, obs, events)

    def on_step(self, record: Any, obs: Any = None, events: Any = None) -> None:
        t = float(record.t)
        self._t.append(t)
        self._ee.append(list(record.ee_pos))
        self._rpy.append(list(record.ee_rpy))
        ua = list(record.user_action)[:3]
        self._user.append(ua + [0.0] * (3 - len(ua)))
        af = list(record.a_f)[:3]
        self._robot.append(af + [0.0] * (3 - len(af)))
        self._cos.append(float(record.cosine))
        ex = str(getattr(record.executed, "value", record.executed))
        self._exec.append(ex)
        for name, pos in (record.objects or {}).items():
            self._objects.setdefault(str(name), []).append((t, list(pos)))
        # the step's own pose, as world/ee's: the trial loop passes the observation *after* the step;
        # only its joints and TCP are kept here, the arm is drawn at flush (`_arm_strips`)
        pose = record if len(getattr(record, "joints", None) or ()) else obs
        if self.link_positions is not None and pose is not None and getattr(pose, "joints", None) is not None:
            self._poses.append((t, tuple(pose.joints), tuple(pose.ee_pos)))
        if ex in ("paused", "user") and ex != self._prev_exec:
            self._events.append((t, "WARN" if ex == "paused" else "INFO",
                                 "robot paused" if ex == "paused" else "user override"))
        self._prev_exec = ex
        contacts = set(record.contacts)
        for c in sorted(contacts - self._prev_contacts):
            self._events.append((t, "WARN", f"contact {c}"))
        self._prev_contacts = contacts
        self._events += [(t, "INFO", text) for text in step_event_texts(events)]

    def event(self, text: str, level: str = "INFO") -> None:
        self._events.append((self._t[-1] if self._t else 0.0, level, text))

    def flush(self, summary: Any = None) -> Path:
        """Write the whole recording (blueprint, scene, time series, events) and close the file."""
        if self._written:
            return self.path
        rec = rr.RecordingStream(APP_ID, recording_id=self._recording_id())
        rec.save(self.path, default_blueprint=default_blueprint())
        try:
            self._write(rec, summary)
            rec.flush()
        finally:
            rec.disconnect()
        self._written = True
        return self.path

    def _recording_id(self) -> str:
        m = self.metadata
        parts = [m.get("participant", ""), m.get("condition", ""), m.get("task", ""), f"trial{m.get('trial', '')}"]
        if m.get("experiment") is not None:
            parts.insert(1, f"exp{m['experiment']}")
        return "-".join(str(p) for p in parts)

    def _write(self, rec: rr.RecordingStream, summary: Any) -> None:
        meta_text = ", ".join(f"{k}={v}" for k, v in self.metadata.items() if k != "layout")
        rec.log("trial/metadata", rr.TextDocument(meta_text), static=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for b in self.obstacles:
            rec.log(f"world/obstacles/{b.name}", rr.Boxes3D(centers=[b.center], half_sizes=[b.half],
                                                           colors=[(150, 100, 60, 160)], labels=[b.name]), static=True)
        rec.log("world/ee/gripper", rr.Boxes3D(half_sizes=[GRIPPER_HALF], colors=[(30, 30, 30, 255)]), static=True)
        if self._t:
            times = rr.TimeColumn(TIMELINE, duration=np.asarray(self._t))
            ee = np.asarray(self._ee, dtype=float)
            quats = np.asarray([rpy_to_quaternion(r) for r in self._rpy], dtype=float)
            rec.send_columns("world/ee", indexes=[times], columns=rr.Transform3D.columns(translation=ee, quaternion=quats))
            user, robot = np.asarray(self._user), np.asarray(self._robot)
            for i, axis in enumerate("xyz"):
                rec.log(f"actions/{axis}/user", rr.SeriesLines(colors=[(220, 40, 40)], names=[f"user {axis}"]), static=True)
                rec.log(f"actions/{axis}/robot", rr.SeriesLines(colors=[(40, 110, 230)], names=[f"robot {axis}"]),
                        static=True)
                rec.send_columns(f"actions/{axis}/user", indexes=[times], columns=rr.Scalars.columns(scalars=user[:, i]))
                rec.send_columns(f"actions/{axis}/robot", indexes=[times],
                                 columns=rr.Scalars.columns(scalars=robot[:, i]))
            rec.log("cosine/similarity", rr.SeriesLines(colors=[(20, 160, 80)], names=["cos(a_u, a_f)"]), static=True)
            rec.send_columns("cosine/similarity", indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(self._cos)))
            rec.log("cosine/executed", rr.SeriesLines(colors=[(120, 120, 120)], names=["executed (0 robot 1 paused 2 user 3 idle)"]),
                    static=True)
            codes = np.asarray([EXECUTED_CODES.get(e, -1) for e in self._exec], dtype=float)
            rec.send_columns("cosine/executed", indexes=[times], columns=rr.Scalars.columns(scalars=codes))
            for name, series in self._objects.items():
                ot = rr.TimeColumn(TIMELINE, duration=np.asarray([s[0] for s in series]))
                rec.send_columns(f"world/objects/{name}", indexes=[ot],
                                 columns=rr.Transform3D.columns(translation=np.asarray([s[1] for s in series])))
                rec.log(f"world/objects/{name}/box", rr.Boxes3D(half_sizes=[[OBJECT_HALF_SIZE] * 3], labels=[name],
                                                                 colors=[(60, 180, 90, 255)]), static=True)
            self._write_trail(rec, ee)
            times_arm, arm = self._arm_strips()
            if len(arm):
                lt = rr.TimeColumn(TIMELINE, duration=np.asarray(times_arm))
                strips = rr.LineStrips3D.columns(strips=arm).partition([1] * len(arm))
                rec.log("world/arm", rr.LineStrips3D.from_fields(colors=[(90, 90, 90, 255)], radii=[0.02]), static=True)
                rec.send_columns("world/arm", indexes=[lt], columns=strips)
        if self._events:
            et = rr.TimeColumn(TIMELINE, duration=np.asarray([e[0] for e in self._events]))
            rec.send_columns("events", indexes=[et], columns=rr.TextLog.columns(
                text=[e[2] for e in self._events], level=[e[1] for e in self._events]))
        if summary is not None:
            d = summary.to_dict() if hasattr(summary, "to_dict") else dict(summary)
            rec.log("trial/summary", rr.TextDocument(", ".join(f"{k}={v}" for k, v in d.items())), static=True)

    def _arm_strips(self) -> tuple[list[float], np.ndarray | list[np.ndarray]]:
        """(times, one (n, 3) polyline per step) of the arm: every step at once when `link_positions`
        has a `batch` method (`Gen3ArmPoints`; then one (steps, n, 3) array, which Rerun converts in
        one go instead of strip by strip), else pose by pose; a pose it gives None for is left out."""
        if not self._poses:
            return [], []
        times = [p[0] for p in self._poses]
        batch = getattr(self.link_positions, "batch", None)
        if batch is not None:
            pts = batch(np.asarray([p[1] for p in self._poses], dtype=float), np.asarray([p[2] for p in self._poses], dtype=float))
            return times, pts
        out_t, out = [], []
        for t, joints, ee_pos in self._poses:
            pts = self.link_positions(_Pose(list(joints), list(ee_pos)))
            if pts is not None:
                out_t.append(t)
                out.append(np.asarray(pts, dtype=float))
        return out_t, out

    def _write_trail(self, rec: rr.RecordingStream, ee: np.ndarray) -> None:
        strips, colors, labels = [], [], []
        start = 0
        for i in range(1, len(self._exec) + 1):
            if i == len(self._exec) or self._exec[i] != self._exec[start]:
                seg = ee[start:min(i + 1, len(ee))]  # overlap one point so the strips join
                if len(seg) >= 2:
                    strips.append(seg)
                    colors.append(CONTROL_COLORS.get(self._exec[start], (0, 0, 0, 255)))
                    labels.append(self._exec[start])
                start = i
        if strips:
            rec.log("world/trail", rr.LineStrips3D(strips, colors=colors, radii=[0.003]), static=True)


@functools.cache
def _gen3_chain() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The Gen3 chain's fixed parts, built once: per link (origin offset (3,), origin rotation
    (3, 3)), then the flange (offset, identity)."""
    from ilsa.geometry import rpy_to_matrix
    from ilsa.sim.gen3 import FLANGE_OFFSET, GEN3_LINKS

    links = tuple((np.asarray(link.xyz, dtype=float), rpy_to_matrix(link.rpy)) for link in GEN3_LINKS)
    return links + ((np.asarray(FLANGE_OFFSET, dtype=float), np.eye(3)),)


@dataclass(frozen=True)
class _Pose:
    joints: list[float]
    ee_pos: list[float]


@dataclass(frozen=True)
class Gen3ArmPoints:
    """The arm polyline the recordings draw: pose -> (9, 3) [m], the base, the six joint origins and
    the flange by the Gen3 forward kinematics (`gen3_link_points`) from the pose's `joints`, then the
    TCP (`ee_pos`); the base at `base_pos`. `batch` draws every step of a trial at once, which the
    recorder does at flush, outside the control loop (per step in the loop it took 72 us)."""

    base_pos: tuple[float, float, float]

    def __call__(self, pose: Any) -> np.ndarray | None:
        if pose is None or getattr(pose, "joints", None) is None or len(pose.joints) != 6:
            return None
        return self.batch(np.asarray([pose.joints], dtype=float), np.asarray([pose.ee_pos], dtype=float))[0]

    def batch(self, joints: np.ndarray, ee_pos: np.ndarray) -> np.ndarray:
        """(N, 9, 3) polylines of N poses: `joints` (N, 6) [rad], `ee_pos` (N, 3) [m]."""
        return np.concatenate([gen3_link_points_batch(joints, self.base_pos), np.asarray(ee_pos, dtype=float)[:, None]], axis=1)


def gen3_link_points_batch(joints: Any, base_pos: Any) -> np.ndarray:
    """`gen3_link_points` of N poses at once: `joints` (N, 6) [rad] -> (N, 8, 3) [m]."""
    *links, (flange, _) = _gen3_chain()
    q = np.asarray(joints, dtype=float).reshape(-1, 6)
    n = len(q)
    pts = np.empty((n, len(links) + 2, 3))
    pos = np.broadcast_to(np.asarray(base_pos, dtype=float), (n, 3)).copy()
    pts[:, 0] = pos
    rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    turn = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    for i, ((xyz, fixed), angle) in enumerate(zip(links, q.T, strict=False), start=1):
        pos = pos + rot @ xyz
        c, s = np.cos(angle), np.sin(angle)
        turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = c, -s, s, c
        rot = rot @ fixed @ turn
        pts[:, i] = pos
    pts[:, len(links) + 1] = pos + rot @ flange
    return pts


def gen3_link_points(joints: Any, base_pos: Any) -> np.ndarray:
    """Forward kinematics of the Gen3 chain (`ilsa.sim.gen3.GEN3_LINKS`, joint axes local z, base
    world-aligned at `base_pos` [m]): the world positions (8, 3) [m] of the base, the six joint
    origins and the flange, for drawing the arm as a polyline. `joints`: (6,) [rad]."""
    *links, (flange, _) = _gen3_chain()
    q = np.asarray(joints, dtype=float).reshape(-1)
    rot = np.eye(3)
    pts = np.empty((len(links) + 2, 3))
    pts[0] = pos = np.asarray(base_pos, dtype=float)
    turn = np.eye(3)
    for i, ((xyz, fixed), angle) in enumerate(zip(links, q, strict=False), start=1):
        pos = pos + rot @ xyz
        c, s = math.cos(angle), math.sin(angle)
        turn[0, 0], turn[0, 1], turn[1, 0], turn[1, 1] = c, -s, s, c
        rot = rot @ fixed @ turn
        pts[i] = pos
    pts[len(links) + 1] = pos + rot @ flange
    return pts

"""Trial logs in MCAP, protobuf-encoded so that Rerun and Foxglove both decode them.

One MCAP file per trial. Topics:

| topic             | schema                       | when                                   |
|-------------------|------------------------------|----------------------------------------|
| /trial/metadata   | ilsa_study.TrialMetadata     | once, first                            |
| /scene            | foxglove.SceneUpdate         | once: obstacles as cubes (Foxglove 3-D) |
| /step             | ilsa_study.StepRecord        | every control step                     |
| /tf               | foxglove.FrameTransforms     | every step: world -> ee; world -> object when it moved |
| /ee_start         | foxglove.PoseInFrame         | once: the layout's start pose          |
| /events           | foxglove.Log                 | contacts, grasp/release, phases, pauses and overrides, success |
| /trial/summary    | ilsa_study.TrialSummary      | once, last (absent: the trial was cut) |
| /questionnaire    | ilsa_study.LikertAnswer      | questionnaire files only               |

Message `log_time` is the trial's wall-clock start plus the *simulated* time of the step [ns], so
a timeline in a viewer is simulated time.

Crash safety: the file is written in zstd chunks by a writer thread (the control loop only
appends each step to a deque) which `flush()`es (closes the open chunk, hands it to the OS) every
`flush_interval_s` of wall time (default 0.5 s), after the metadata and at the end. A killed
process loses at most the steps of the last half second (plus any still queued); the footer
and index are then missing, and `read_trial(..., recover=True)` returns every complete chunk by
a front-to-back scan. Chunked rather than unchunked writing, because Rerun's MCAP importer only
decodes chunked messages (checked with rerun 0.41: unchunked messages arrive as channel
descriptions only). `threaded=False` writes in the caller's thread instead.
"""

from __future__ import annotations

import collections
import json
import math
import os
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import DecodeError
from mcap.exceptions import EndOfFile
from mcap.records import Footer, Message, Schema, Channel
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

from ilsa.exceptions import DataError
from study.logs import ilsa_study_pb2 as pb

PROFILE = "ilsa-study"
"""MCAP profile string written into every header."""
FLUSH_INTERVAL_S = 0.5
"""Default wall time between flushes [s]: a kill loses at most this much of a trial."""
WORLD_FRAME = "world"
EE_FRAME = "ee"
OBJECT_MOVE_EPS = 1e-4
"""[m] an object's transform is logged again only when it moved more than this (0.1 mm: resting
objects jitter by micrometres in the physics, which is not worth a transform per step)."""
EXECUTED_CODES = {"robot": 0, "paused": 1, "user": 2, "idle": 3}
"""Plottable code of `Executed` values (StepRecord.executed_code)."""
_STEP, _EVENT = "step", "event"  # kinds of pending items of the writer thread
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
METADATA_KEYS = ("participant", "group", "condition", "task", "trial", "layout", "seed", "model_hash",
                 "software_version", "variant", "study_kind", "experiment", "operator_kind")
"""Keys `TrialLog.metadata` always has (the analysis relies on them)."""
_SUMMARY_FIELDS = ("completion_time_s", "success", "overrides", "pauses", "contacts", "steps", "override_steps",
                   "pause_steps", "robot_steps", "contact_steps", "timed_out", "aborted")


STEP_EVENT_TEXTS = (("grasped", "grasp {}"), ("released", "release {}"), ("phase_done", "phase {} done"))
"""How a step's `ilsa.robot.StepEvents` fields are written as /events text (the Rerun recording's
too; `study.logs.replay.step_events` reads them back), and `SUCCESS_TEXT` for its success."""
SUCCESS_TEXT = "task success"
ABORTED_PREFIX = "trial aborted"
"""The start of the /events text an attempt closed at an interruption ends with ("trial aborted:
REASON", `aborted_text`); the Rerun recording of such an attempt ends with it too."""


def aborted_text(reason: str) -> str:
    """The /events (and Rerun) text of an attempt closed at an interruption: "trial aborted: REASON"."""
    return f"{ABORTED_PREFIX}: {reason}"


def step_event_texts(events: Any) -> list[str]:
    """The /events texts of a step's StepEvents (None: none), in `STEP_EVENT_TEXTS` order."""
    if events is None:
        return []
    out = [fmt.format(v) for attr, fmt in STEP_EVENT_TEXTS if (v := getattr(events, attr, None))]
    if getattr(events, "success", False):
        out.append(SUCCESS_TEXT)
    return out


def rpy_to_quaternion(rpy: Any) -> tuple[float, float, float, float]:
    """Extrinsic X-Y-Z angles [rad] (R = Rz Ry Rx, `ilsa.geometry`) -> unit quaternion (x, y, z, w)."""
    r, p, y = (0.5 * float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    # q = qz(yaw) * qy(pitch) * qx(roll)
    w = cy * cp * cr + sy * sp * sr
    x = cy * cp * sr - sy * sp * cr
    yy = cy * sp * cr + sy * cp * sr
    z = sy * cp * cr - cy * sp * sr
    return x, yy, z, w


def _to_dict(obj: Any) -> dict:
    if obj is None:
        return {}
    if isinstance(obj, dict):
        return dict(obj)
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    raise TypeError(f"cannot turn {type(obj).__name__} into a dict")


def _floats(v: Any) -> Any:
    """A flat float sequence for a repeated-double field (lists pass through untouched: the
    trial loop's records already hold lists of floats, and copying them is the hot path)."""
    if v is None:
        return ()
    if isinstance(v, (list, tuple)):
        return v
    return np.asarray(v, dtype=float).reshape(-1).tolist()


class _ProtoMcap:
    """A chunked protobuf MCAP writer that registers one channel per topic on first use."""

    def __init__(self, path: Path, compression: str, chunk_size: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        if compression not in _COMPRESSION:
            raise DataError(f"unknown MCAP compression {compression!r}; valid: {', '.join(_COMPRESSION)}")
        # the data section's CRC (in DataEnd) covers what no chunk CRC does: the header, the Metadata
        # record and the message indexes; readers check it when it is not 0
        self._w = McapWriter(self._f, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                             enable_data_crcs=True)
        self._w.start(profile=PROFILE, library="ilsa-study")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.closed = False

    def write(self, topic: str, msg: Any, log_time_ns: int) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            name = type(msg).DESCRIPTOR.full_name
            sid = self._schemas.get(name)
            if sid is None:
                sid = register_schema(self._w, type(msg))
                self._schemas[name] = sid
            ch = self._w.register_channel(topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=sid)
            self._channels[topic] = ch
        self._w.add_message(ch, log_time=log_time_ns, data=msg.SerializeToString(), publish_time=log_time_ns)

    def write_bytes(self, topic: str, cls: Any, data: bytes, log_time_ns: int) -> None:
        """Write an already serialised message of protobuf class `cls`."""
        ch = self._channels.get(topic)
        if ch is None:
            self.write(topic, cls.FromString(data), log_time_ns)
            return
        self._w.add_message(ch, log_time=log_time_ns, data=data, publish_time=log_time_ns)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    def flush(self, fsync: bool = False) -> None:
        self._w.flush()
        if fsync:
            os.fsync(self._f.fileno())

    def finish(self) -> None:
        if self.closed:
            return
        self._w.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        self.closed = True

    def close_unfinished(self) -> None:
        """Close the file without a footer (what a crash leaves, minus the open chunk)."""
        if self.closed:
            return
        try:
            self._w.flush()
        finally:
            self._f.close()
            self.closed = True


def metadata_message(meta: dict) -> pb.TrialMetadata:
    """TrialMetadata from the metadata dict (see METADATA_KEYS)."""
    m = pb.TrialMetadata(
        participant=str(meta.get("participant", "")), group=str(meta.get("group", "")),
        condition=str(meta.get("condition", "")), task=str(meta.get("task", "")), trial=int(meta.get("trial", 0)),
        layout_json=json.dumps(meta.get("layout") or {}, sort_keys=True), seed=int(meta.get("seed", 0)),
        model_hash=str(meta.get("model_hash") or ""), software_version=str(meta.get("software_version", "")),
        variant=str(meta.get("variant") or ""), study_kind=str(meta.get("study_kind", "user_study")),
        operator_kind=str(meta.get("operator_kind", "")), simulated=bool(meta.get("simulated", False)),
        started_utc=str(meta.get("started_utc", "")), protocol_sha256=str(meta.get("protocol_sha256", "")),
        variant_definition_json=json.dumps(meta["variant_definition"], sort_keys=True) if meta.get("variant_definition") else "",
        environment_json=json.dumps(meta["environment"], sort_keys=True) if meta.get("environment") else "")
    if meta.get("experiment") is not None:
        m.experiment = int(meta["experiment"])
    return m


def _json_field(text: str, name: str, damaged: list[str]) -> Any:
    """A JSON-valued string field; on text that is not JSON, None with `name` added to `damaged`."""
    if not text:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        damaged.append(name)
        return None


def metadata_from_message(m: pb.TrialMetadata) -> dict:
    """Inverse of `metadata_message`. A JSON field that does not parse is named under
    "unreadable_fields" (the analysis excludes such a trial with the reason)."""
    damaged: list[str] = []
    layout = _json_field(m.layout_json, "layout_json", damaged)
    definition = _json_field(m.variant_definition_json, "variant_definition_json", damaged)
    environment = _json_field(m.environment_json, "environment_json", damaged)
    extra: dict[str, Any] = {"variant_definition": definition} if definition is not None else {}
    if environment is not None:
        extra["environment"] = environment
    if damaged:
        extra["unreadable_fields"] = damaged
    return {**extra, "participant": m.participant, "group": m.group, "condition": m.condition, "task": m.task,
            "trial": m.trial, "layout": layout if layout is not None else {}, "seed": m.seed, "model_hash": m.model_hash or None,
            "software_version": m.software_version, "variant": m.variant or None, "study_kind": m.study_kind,
            "experiment": m.experiment if m.HasField("experiment") else None, "operator_kind": m.operator_kind,
            "simulated": m.simulated, "started_utc": m.started_utc, "protocol_sha256": m.protocol_sha256}


def summary_message(summary: Any) -> pb.TrialSummary:
    """TrialSummary message from an `ilsa.records.TrialSummary` (or its dict)."""
    d = _to_dict(summary)
    known = {k: d[k] for k in _SUMMARY_FIELDS if k in d}
    extra = {k: v for k, v in d.items() if k not in _SUMMARY_FIELDS}
    m = pb.TrialSummary(extra_json=json.dumps(extra, sort_keys=True, default=str) if extra else "")
    for k, v in known.items():
        setattr(m, k, type(getattr(m, k))(v))
    return m


def summary_from_message(m: pb.TrialSummary) -> dict:
    d: dict[str, Any] = {k: getattr(m, k) for k in _SUMMARY_FIELDS}
    damaged: list[str] = []
    extra = _json_field(m.extra_json, "extra_json", damaged)
    if isinstance(extra, dict):
        d.update(extra)
    elif extra is not None:
        damaged.append("extra_json")
    if damaged:
        d["unreadable_fields"] = damaged
    return d


def step_message(rec: Any) -> pb.StepRecord:
    """StepRecord message from an `ilsa.records.StepRecord`."""
    ua = _floats(rec.user_action)
    af = _floats(rec.a_f)
    executed = getattr(rec.executed, "value", rec.executed)
    m = pb.StepRecord(
        t=float(rec.t), state=_floats(rec.state), user_action=ua, a_m=_floats(rec.a_m), a_f=af,
        cosine=float(rec.cosine), executed=str(executed), executed_action=_floats(rec.executed_action),
        gripper=float(rec.gripper), rotation_mode=bool(rec.rotation_mode), phase=int(rec.phase),
        ee_pos=_floats(rec.ee_pos), ee_rpy=_floats(rec.ee_rpy), contacts=[str(c) for c in rec.contacts],
        joints=_floats(rec.joints),
        user_x=ua[0] if len(ua) > 0 else 0.0, user_y=ua[1] if len(ua) > 1 else 0.0,
        user_z=ua[2] if len(ua) > 2 else 0.0, robot_x=af[0] if len(af) > 0 else 0.0,
        robot_y=af[1] if len(af) > 1 else 0.0, robot_z=af[2] if len(af) > 2 else 0.0,
        executed_code=EXECUTED_CODES.get(str(executed), -1), n_contacts=len(rec.contacts))
    for name, pos in (rec.objects or {}).items():
        p = _floats(pos)
        m.objects.add(name=str(name), x=p[0], y=p[1], z=p[2])
    return m


def step_to_dict(m: pb.StepRecord) -> dict:
    """StepRecord message -> the dict of `ilsa.records.StepRecord.to_dict`."""
    return {"t": m.t, "state": list(m.state), "user_action": list(m.user_action), "a_m": list(m.a_m),
            "a_f": list(m.a_f), "cosine": m.cosine, "executed": m.executed,
            "executed_action": list(m.executed_action), "gripper": m.gripper, "rotation_mode": m.rotation_mode,
            "phase": m.phase, "ee_pos": list(m.ee_pos), "ee_rpy": list(m.ee_rpy), "contacts": list(m.contacts),
            "joints": list(m.joints), "objects": {o.name: [o.x, o.y, o.z] for o in m.objects}}


class _StepEncoder:
    """Serialises StepRecords through one reused message (cheaper than building one per step);
    gives the same bytes as `step_message(rec).SerializeToString()`."""

    def __init__(self) -> None:
        self.m = pb.StepRecord()

    def encode(self, rec: Any) -> bytes:
        m = self.m
        m.Clear()
        ua, af = _floats(rec.user_action), _floats(rec.a_f)
        executed = str(getattr(rec.executed, "value", rec.executed))
        m.t = float(rec.t)
        m.state.extend(_floats(rec.state))
        m.user_action.extend(ua)
        m.a_m.extend(_floats(rec.a_m))
        m.a_f.extend(af)
        m.cosine = float(rec.cosine)
        m.executed = executed
        m.executed_action.extend(_floats(rec.executed_action))
        m.gripper = float(rec.gripper)
        m.rotation_mode = bool(rec.rotation_mode)
        m.phase = int(rec.phase)
        m.ee_pos.extend(_floats(rec.ee_pos))
        m.ee_rpy.extend(_floats(rec.ee_rpy))
        m.contacts.extend(str(c) for c in rec.contacts)
        m.joints.extend(_floats(rec.joints))
        for name, pos in (rec.objects or {}).items():
            p = _floats(pos)
            m.objects.add(name=str(name), x=p[0], y=p[1], z=p[2])
        if len(ua) >= 3:
            m.user_x, m.user_y, m.user_z = ua[0], ua[1], ua[2]
        if len(af) >= 3:
            m.robot_x, m.robot_y, m.robot_z = af[0], af[1], af[2]
        m.executed_code = EXECUTED_CODES.get(executed, -1)
        m.n_contacts = len(rec.contacts)
        return m.SerializeToString()


class _EeTransform:
    """One preallocated FrameTransforms (world -> ee) refilled every step."""

    def __init__(self) -> None:
        self.m = FrameTransforms()
        tr = self.m.transforms.add(parent_frame_id=WORLD_FRAME, child_frame_id=EE_FRAME)
        self.ts, self.tt, self.rot = tr.timestamp, tr.translation, tr.rotation

    def encode(self, pos: Any, rpy: Any, t_ns: int) -> bytes:
        self.ts.seconds, self.ts.nanos = divmod(int(t_ns), 1_000_000_000)
        self.tt.x, self.tt.y, self.tt.z = float(pos[0]), float(pos[1]), float(pos[2])
        self.rot.x, self.rot.y, self.rot.z, self.rot.w = rpy_to_quaternion(rpy)
        return self.m.SerializeToString()


def scene_message(boxes: list[Any], frame: str = WORLD_FRAME) -> SceneUpdate:
    """foxglove.SceneUpdate with one cube entity per `ilsa.geometry.Box`."""
    su = SceneUpdate()
    for b in boxes:
        e = su.entities.add(id=str(b.name), frame_id=frame, frame_locked=True)
        c = e.cubes.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = (float(v) for v in b.center)
        c.pose.orientation.w = 1.0
        c.size.x, c.size.y, c.size.z = (2.0 * float(h) for h in b.half)
        c.color.r, c.color.g, c.color.b, c.color.a = 0.6, 0.4, 0.2, 0.6
    return su


class TrialLogger:
    """Writes one trial's MCAP log; use the instance as `run_trial(..., on_step=logger)`.

    `metadata`: dict with METADATA_KEYS (plus simulated, started_utc, protocol_sha256);
    `obstacles`: `ilsa.geometry.Box` list for the scene. Call `finish(summary)` at the end;
    `close_aborted(reason)` on an interruption that Python still sees (Ctrl-C, an exception).
    """

    def __init__(self, path: str | Path, metadata: dict, obstacles: list[Any] | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S, compression: str = "zstd",
                 chunk_size: int = 256 * 1024, start_ns: int | None = None, threaded: bool = True) -> None:
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.flush_interval_s = float(flush_interval_s)
        self.start_ns = int(start_ns if start_ns is not None else time.time_ns())
        self._mc = _ProtoMcap(self.path, compression, chunk_size)
        self._last_flush = time.monotonic()
        self._prev_exec: str | None = None
        self._prev_contacts: set[str] = set()
        self._t_ns = self.start_ns
        self._obj_last: dict[str, list[float]] = {}
        self._enc = _StepEncoder()
        self._ee_tf = _EeTransform()
        self.steps = 0
        self._mc.write("/trial/metadata", metadata_message(self.metadata), self.start_ns)
        self._mc.metadata("trial", {k: (json.dumps(v, sort_keys=True) if isinstance(v, (dict, list)) else str(v))
                                    for k, v in self.metadata.items() if v is not None})  # no 'None' strings
        if obstacles:
            self._mc.write("/scene", scene_message(obstacles), self.start_ns)
        self.event("trial start", level=Log.INFO)
        pose = PoseInFrame(frame_id=WORLD_FRAME)  # the start pose (the per-step pose is on /tf)
        pose.timestamp.FromNanoseconds(self.start_ns)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            float(v) for v in (self.metadata.get("layout") or {}).get("start_pos", (0.0, 0.0, 0.0)))
        pose.pose.orientation.w = 1.0
        self._mc.write("/ee_start", pose, self.start_ns)
        self._mc.flush()
        self._error: BaseException | None = None
        self._pending: collections.deque | None = None
        self._thread: threading.Thread | None = None
        self._io = threading.Lock()  # one writer of the MCAP stream at a time
        self._stop = threading.Event()
        if threaded:
            self._pending = collections.deque()
            self._thread = threading.Thread(target=self._writer, name=f"mcap-{self.path.name}", daemon=True)
            self._thread.start()

    # -- the on_step sink ---------------------------------------------------------------------
    def __call__(self, record: Any, obs: Any = None, events: Any = None) -> None:
        self.on_step(record, obs, events)

    def on_step(self, record: Any, obs: Any = None, events: Any = None) -> None:
        """Log one control step (StepRecord, Observation, StepEvents).

        Threaded (the default): the step is appended to a deque (well under a microsecond) and a
        writer thread, waking every `flush_interval_s` of wall time, encodes, writes and flushes
        everything pending in one burst. The record and events must not be changed afterwards
        (the trial loop makes new ones every step).
        """
        if self._pending is not None:
            if self._error is not None:
                raise DataError(f"writing {self.path} failed: {self._error}") from self._error
            self._pending.append((_STEP, record, obs, events))
            return
        self._write_step(record, obs, events)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self._mc.flush()
            self._last_flush = now

    def _drain(self) -> None:
        """Write every pending item (caller holds `_io`)."""
        dq = self._pending
        if dq is None:
            return
        while dq:
            item = dq.popleft()
            if item[0] is _STEP:
                self._write_step(item[1], item[2], item[3])
            else:
                self._write_event(item[1], item[2], item[3])

    def _writer(self) -> None:
        try:
            while not self._stop.wait(self.flush_interval_s):
                with self._io:
                    if self._pending:
                        self._drain()
                        self._mc.flush()
                        self._last_flush = time.monotonic()
        except BaseException as e:  # noqa: BLE001 - reported to the main thread on its next call
            self._error = e

    def _stop_writer(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
            with self._io:
                self._drain()
            self._pending = None
            if self._error is not None:
                raise DataError(f"writing {self.path} failed: {self._error}") from self._error

    def _write_step(self, record: Any, obs: Any, events: Any) -> None:
        t_ns = self.start_ns + int(round(float(record.t) * 1e9))
        self._t_ns = t_ns
        self._mc.write_bytes("/step", pb.StepRecord, self._enc.encode(record), t_ns)
        objects = record.objects or (getattr(obs, "objects", None) or {})
        moved = []
        for name, pos in objects.items():
            prev = self._obj_last.get(name)
            if prev is None or any(abs(float(a) - b) > OBJECT_MOVE_EPS for a, b in zip(pos, prev, strict=False)):
                moved.append((str(name), pos))
                self._obj_last[name] = [float(a) for a in pos]
        if moved:  # objects only when they move (a fresh message; rare outside transport)
            ft = FrameTransforms()
            self._add_tf(ft, EE_FRAME, record.ee_pos, record.ee_rpy, t_ns)
            for name, pos in moved:
                self._add_tf(ft, name, pos, None, t_ns)
            self._mc.write("/tf", ft, t_ns)
        else:  # the common case: refill one preallocated message (3 us instead of 12)
            self._mc.write_bytes("/tf", FrameTransforms, self._ee_tf.encode(record.ee_pos, record.ee_rpy, t_ns), t_ns)
        self._step_events(record, events, t_ns)
        self.steps += 1

    def _add_tf(self, ft: FrameTransforms, child: str, pos: Any, rpy: Any, t_ns: int) -> None:
        tr = ft.transforms.add(parent_frame_id=WORLD_FRAME, child_frame_id=child)
        tr.timestamp.FromNanoseconds(t_ns)
        tr.translation.x, tr.translation.y, tr.translation.z = (float(v) for v in pos)
        if rpy is None:
            tr.rotation.w = 1.0
        else:
            tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = rpy_to_quaternion(rpy)

    def _step_events(self, record: Any, events: Any, t_ns: int) -> bool:
        msgs: list[tuple[int, str]] = []
        ex = str(getattr(record.executed, "value", record.executed))
        if ex in ("paused", "user") and ex != self._prev_exec:
            msgs.append((Log.WARNING if ex == "paused" else Log.INFO,
                         "robot paused (disagreement)" if ex == "paused" else "user in control"))
        if self._prev_exec in ("paused", "user") and ex == "robot":
            msgs.append((Log.INFO, "robot resumed"))
        self._prev_exec = ex
        contacts = set(record.contacts)
        for c in sorted(contacts - self._prev_contacts):
            msgs.append((Log.WARNING, f"contact {c}"))
        self._prev_contacts = contacts
        msgs += [(Log.INFO, text) for text in step_event_texts(events)]
        for level, text in msgs:
            self._write_event(text, level, t_ns)
        return bool(msgs)

    def event(self, text: str, level: int = Log.INFO, t_ns: int | None = None) -> None:
        """Log a free-text event on /events (foxglove.Log)."""
        if getattr(self, "_pending", None) is not None:
            self._pending.append((_EVENT, text, level, t_ns))
        else:
            self._write_event(text, level, t_ns)

    def _write_event(self, text: str, level: int, t_ns: int | None) -> None:
        t = self._t_ns if t_ns is None else t_ns
        msg = Log(level=level, message=text, name="trial")
        msg.timestamp.FromNanoseconds(t)
        self._mc.write("/events", msg, t)

    def flush(self) -> None:
        """Write everything logged so far: close the open chunk, hand it to the OS and fsync."""
        with self._io:
            self._drain()
            self._mc.flush(fsync=True)
            self._last_flush = time.monotonic()
        if self._error is not None:
            raise DataError(f"writing {self.path} failed: {self._error}") from self._error

    def finish(self, summary: Any) -> Path:
        """Write the summary, the index and the footer; fsync and close. Returns the path."""
        self._stop_writer()
        self.event("trial end", t_ns=self._t_ns)
        self._mc.write("/trial/summary", summary_message(summary), self._t_ns)
        self._mc.finish()
        return self.path

    def close_aborted(self, reason: str) -> Path:
        """Mark the log as aborted (an event, no summary) and close it without a footer."""
        try:
            self._stop_writer()
            self.event(aborted_text(reason), level=Log.ERROR)
        finally:
            self._mc.close_unfinished()
        return self.path

    @property
    def closed(self) -> bool:
        return self._mc.closed


class QuestionnaireLogger:
    """Likert answers of one condition x task, as an MCAP file on /questionnaire."""

    def __init__(self, path: str | Path, compression: str = "zstd") -> None:
        self._mc = _ProtoMcap(Path(path), compression, 64 * 1024)
        self.path = Path(path)

    def answer(self, participant: str, group: str, condition: str, task: str, item: str, response: int,
               simulated: bool, prompt: str = "", answered_utc: str = "") -> None:
        msg = pb.LikertAnswer(participant=participant, group=group, condition=condition, task=task, item=item,
                              response=int(response), simulated=bool(simulated), prompt=prompt,
                              answered_utc=answered_utc)
        self._mc.write("/questionnaire", msg, time.time_ns())
        self._mc.flush(fsync=True)  # an answer given is an answer kept, whatever stops the session next

    def finish(self) -> Path:
        self._mc.finish()
        return self.path

    def close_unfinished(self) -> Path:
        """Close the file without a footer: an interrupted questionnaire, its answers so far kept."""
        self._mc.close_unfinished()
        return self.path


# -- reading ------------------------------------------------------------------------------------
@dataclass
class TrialLog:
    """One trial read back from its MCAP file."""

    path: Path
    metadata: dict  # METADATA_KEYS (+ simulated, started_utc, protocol_sha256)
    summary: dict | None  # TrialSummary.to_dict keys; None when the trial never finished
    steps: list[dict] = field(default_factory=list)  # StepRecord.to_dict, in order
    events: list[tuple[float, str]] = field(default_factory=list)  # (sim time [s], text)
    recovered: bool = False  # the file had no footer (cut by a crash) and was read by a scan
    aborted: bool = False  # no summary, summary.aborted, or an `.aborted` file name


_DECODERS = {"ilsa_study.StepRecord": pb.StepRecord, "ilsa_study.TrialMetadata": pb.TrialMetadata,
             "ilsa_study.TrialSummary": pb.TrialSummary, "ilsa_study.LikertAnswer": pb.LikertAnswer,
             "foxglove.Log": Log}


def _error_name(e: BaseException) -> str:
    """An exception's class for a message: `struct.error`, not the bare `error`."""
    cls = type(e)
    return cls.__name__ if cls.__module__ in ("builtins", "mcap.exceptions") else f"{cls.__module__}.{cls.__name__}"


_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _cut_short(f: Any, e: BaseException) -> int | None:
    """The file's size when the reader's error `e` is the end of a file cut short (a crash while it
    was written): the reader ran out of bytes, the file opens with the MCAP magic (or a part of
    it) and does not end with the closing magic a finished file ends with. None otherwise."""
    if not isinstance(e, (EndOfFile, struct.error)):
        return None
    f.seek(0)
    head = f.read(len(_MCAP_MAGIC))
    size = f.seek(0, os.SEEK_END)
    f.seek(max(0, size - len(_MCAP_MAGIC)))
    if not _MCAP_MAGIC.startswith(head) or (size >= 2 * len(_MCAP_MAGIC) and f.read(len(_MCAP_MAGIC)) == _MCAP_MAGIC):
        return None
    return size


def _ends_with_magic(f: Any) -> bool:
    """Whether the file ends with the closing magic a finished MCAP file ends with (the reader
    stops at the footer record, so a file missing up to 8 of its last bytes looks complete to it)."""
    here = f.tell()
    size = f.seek(0, os.SEEK_END)
    f.seek(max(0, size - len(_MCAP_MAGIC)))
    ok = size >= 2 * len(_MCAP_MAGIC) and f.read(len(_MCAP_MAGIC)) == _MCAP_MAGIC
    f.seek(here)
    return ok


def _scan(path: Path, recover: bool, kind: str = "trial log") -> tuple[list[tuple[str, Any, int]], bool]:
    """(topic, decoded message, log_time) for our topics, and whether the file was incomplete.
    `kind` names the file in error messages ("trial log", "questionnaire")."""
    out: list[tuple[str, Any, int]] = []
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    complete = False
    try:
        f = open(path, "rb")
    except OSError as e:
        raise DataError(f"cannot open {kind} {path}: {e.strerror or e}") from None
    with f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                elif isinstance(rec, Message):
                    topic, sname = channels.get(rec.channel_id, ("", ""))
                    cls = _DECODERS.get(sname)
                    if cls is not None:
                        try:
                            out.append((topic, cls.FromString(rec.data), rec.log_time))
                        except DecodeError:  # its chunk passed its CRC check: written so, or it has none
                            raise DataError(f"{kind} {path} is damaged or not a platform log: a {topic} message "
                                            f"does not decode as {sname}") from None
                elif isinstance(rec, Footer):
                    complete = _ends_with_magic(f)  # a footer whose closing magic was cut off: not as written
        except DataError:
            raise
        except Exception as e:  # noqa: BLE001 - a cut or damaged tail raises many kinds (McapError, EOF, struct)
            size = _cut_short(f, e)
            if not recover:
                if size is not None:
                    raise DataError(f"{kind} {path} is cut short (it ends after {size} bytes, inside a record; "
                                    "no footer); read it with recover=True") from None
                raise DataError(f"{kind} {path} is damaged ({_error_name(e)}: {e}); "
                                "read it with recover=True") from None
            if not out and not channels:
                if size is not None:
                    raise DataError(f"{kind} {path} is cut short: it ends after {size} bytes, before its first "
                                    "complete chunk (a crash as the file was created; nothing to recover)") from None
                raise DataError(f"{kind} {path} is not a readable MCAP file ({_error_name(e)})") from None
    if not complete and not recover:
        raise DataError(f"{kind} {path} has no footer, or lost its closing magic (cut by a crash); "
                        "read it with recover=True")
    return out, not complete


def read_trial(path: str | Path, recover: bool = True) -> TrialLog:
    """Read a trial log. With `recover`, a file cut by a crash yields every complete chunk
    (`recovered=True`); an unreadable file raises DataError."""
    path = Path(path)
    msgs, incomplete = _scan(path, recover)
    meta: dict | None = None
    summary: dict | None = None
    steps: list[dict] = []
    events: list[tuple[float, str]] = []
    start_ns = None
    for topic, m, t_ns in msgs:
        if (topic == "/trial/metadata" and meta is not None) or (topic == "/trial/summary" and summary is not None):
            raise DataError(f"trial log {path} is damaged: it holds its {topic} message twice (a chunk repeated)")
        if topic == "/trial/metadata":
            meta = metadata_from_message(m)
            start_ns = t_ns
        elif topic == "/step":
            steps.append(step_to_dict(m))
        elif topic == "/trial/summary":
            summary = summary_from_message(m)
        elif topic == "/events":
            events.append(((t_ns - (start_ns or t_ns)) / 1e9, m.message))
    if meta is None:
        raise DataError(f"trial log {path} has no /trial/metadata message")
    _check_steps(path, steps, summary)
    aborted = summary is None or bool(summary.get("aborted")) or ".aborted" in path.name
    return TrialLog(path=path, metadata=meta, summary=summary, steps=steps, events=events,
                    recovered=incomplete, aborted=aborted)


STEP_GAP_FACTOR = 10.0
"""A gap between consecutive control steps longer than this many typical steps (their median) is
steps missing from the log, not a slow step. Where the steps are regular (the simulated robot's
fixed step: 90 % of them within 1 % of the median) 1.5 steps already are."""


def _check_steps(path: Path, steps: list[dict], summary: dict | None) -> None:
    """Raise DataError when the control steps read are not the trial's: a chunk lost, repeated or
    put out of place. Every chunk can pass its own CRC check then (a file spliced from whole
    chunks, or one written without CRCs), so the steps themselves are checked: their times must
    rise step by step without a gap, and a finished trial's summary must count as many."""
    t = np.array([s["t"] for s in steps], dtype=float)
    if len(t) > 1:
        dt = np.diff(t)
        back = np.flatnonzero(~(dt > 0))
        if back.size:
            i = int(back[0]) + 1
            raise DataError(f"trial log {path} is damaged: its control steps go back in time at step {i + 1} "
                            f"(t {t[i]:.2f} s after {t[i - 1]:.2f} s; a chunk repeated or out of place)")
        typical = np.median(dt)
        regular = np.mean(np.abs(dt - typical) <= 0.01 * typical) >= 0.9
        gap = np.flatnonzero(dt > (1.5 if regular else STEP_GAP_FACTOR) * typical)
        if gap.size:
            i = int(gap[0])
            raise DataError(f"trial log {path} is damaged: control steps are missing between t {t[i]:.2f} s and "
                            f"{t[i + 1]:.2f} s (a chunk lost)")
    recorded = None if summary is None else summary.get("steps")
    if isinstance(recorded, int) and recorded != len(steps):
        raise DataError(f"trial log {path} is damaged: it holds {len(steps)} control steps where its summary "
                        f"records {recorded} (chunks lost or repeated)")


def iter_trial_logs(study_dir: str | Path, include_aborted: bool = False) -> Iterator[Path]:
    """Trial MCAP files under `study_dir/participants`, sorted. Aborted attempts
    (`trial<k>.aborted<n>.mcap`) only with `include_aborted`; questionnaires never."""
    root = Path(study_dir) / "participants"
    if not root.is_dir():
        return iter(())
    files = sorted(p for p in root.glob("*/trials/**/*.mcap") if include_aborted or ".aborted" not in p.name)
    return iter(files)


def read_questionnaire_log(path: str | Path) -> tuple[list[dict], bool]:
    """The Likert answers in one questionnaire MCAP file, and whether the file had to be recovered
    (no footer: cut by a crash; every complete answer before the cut is returned)."""
    msgs, incomplete = _scan(Path(path), recover=True, kind="questionnaire")
    answers = [{"participant": m.participant, "group": m.group, "condition": m.condition, "task": m.task,
                "item": m.item, "response": m.response, "simulated": m.simulated, "answered_utc": m.answered_utc}
               for topic, m, _ in msgs if topic == "/questionnaire"]
    return answers, incomplete


def read_questionnaire_file(path: str | Path) -> list[dict]:
    """The Likert answers in one questionnaire MCAP file (recovered if it was cut)."""
    return read_questionnaire_log(path)[0]


def read_questionnaires(study_dir: str | Path) -> list[dict]:
    """Every Likert answer of a study: dicts with participant, group, condition, task, item,
    response (1..7), simulated."""
    root = Path(study_dir) / "participants"
    out: list[dict] = []
    for p in sorted(root.glob("*/questionnaires/*.mcap")) if root.is_dir() else []:
        out.extend(read_questionnaire_file(p))
    return out

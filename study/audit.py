"""The append-only audit trail: one JSON object per line, fsynced, SHA-256 hash-chained.

Each event is `{"seq", "time_utc", "type", "data", "prev", "hash"}` where `prev` is the previous
event's `hash` (the genesis `prev` is 64 zeros) and `hash` is the SHA-256 of the canonical JSON of
the event without its `hash`. Nothing is ever rewritten: a correction is a new `correction` event
pointing at the corrected event's `seq` and `hash`. Appends from parallel processes are serialised
by an exclusive `flock` on the file.
"""

from __future__ import annotations

import enum
import fcntl
import hashlib
import json
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ilsa.exceptions import ConfigError, DataError
from ilsa.atomic import canonical_json

GENESIS = "0" * 64
TAIL_READ = 1 << 16
"""Bytes read from the end of the file to find the last event [bytes] (an event is far smaller)."""


class EventType(str, enum.Enum):
    """Every kind of audit event."""

    STUDY_CREATED = "study_created"
    ALLOCATION_GENERATED = "allocation_generated"
    BASE_MODEL = "base_model"
    ENROLMENT = "enrolment"
    CONSENT = "consent"
    ALLOCATION_DRAW = "allocation_draw"
    IDENTITY_STORED = "identity_stored"
    SESSION_START = "session_start"
    SESSION_RESUME = "session_resume"
    TRIAL_START = "trial_start"
    TRIAL_END = "trial_end"
    TRIAL_ABORTED = "trial_aborted"
    MODEL_UPDATE = "model_update"
    QUESTIONNAIRE = "questionnaire"
    FILE_COMPLETED = "file_completed"
    DEVIATION = "deviation"
    CORRECTION = "correction"
    SESSION_END = "session_end"
    AUDIT_TAIL_RECOVERED = "audit_tail_recovered"


class DeviationKind(str, enum.Enum):
    """Typed protocol deviations (what study platforms record as deviations)."""

    PROTOCOL = "protocol"  # the protocol was not followed (wrong order, skipped trial, ...)
    TECHNICAL = "technical"  # hardware/software failure, crash, restart
    PARTICIPANT = "participant"  # participant request, break, discomfort
    WITHDRAWAL = "withdrawal"  # participant withdrew consent
    ADVERSE_EVENT = "adverse_event"  # anything that harmed or could have harmed someone
    OTHER = "other"


def deviation_kind(name: str) -> DeviationKind:
    """Parse a deviation kind; an unknown name raises ConfigError listing the valid ones."""
    try:
        return DeviationKind(name)
    except ValueError:
        raise ConfigError(
            f"unknown deviation kind {name!r}; valid: {', '.join(k.value for k in DeviationKind)}") from None


def utc_now() -> str:
    """ISO 8601 UTC time with microseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def check_text(value: str | None, what: str) -> None:
    """Refuse, in one line (ConfigError), text that cannot be stored as UTF-8: a terminal in another
    encoding hands over undecodable bytes as lone surrogates ('J\\udce9' for latin-1 'Jé')."""
    if value is None:
        return
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        shown = value.encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")
        raise ConfigError(f"{what} '{shown}' holds bytes that are not UTF-8 text (is the terminal set to "
                          "another encoding?); type it again as UTF-8") from None


def _check_texts(obj: Any, what: str) -> None:
    if isinstance(obj, str):
        check_text(obj, what)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _check_texts(k, what)
            _check_texts(v, what)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _check_texts(v, what)


def event_hash(event: dict) -> str:
    """SHA-256 of the canonical JSON of `event` without its `hash` key."""
    body = {k: v for k, v in event.items() if k != "hash"}
    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()


def _last_line(f) -> bytes | None:
    f.seek(0, os.SEEK_END)
    size = f.tell()
    if size == 0:
        return None
    read = min(size, TAIL_READ)
    while True:
        f.seek(size - read)
        block = f.read(read)
        lines = block.rstrip(b"\n").split(b"\n")
        if len(lines) > 1 or read == size:
            return lines[-1]
        read = min(size, read * 2)


TORN_SUFFIX = ".torn"
"""Beside the trail (audit.jsonl.torn): the bytes of appends cut by a crash, moved aside."""


def _torn_tail(f) -> int:
    """Length of an incomplete last line: an append cut by a crash leaves bytes after the last
    newline that are no JSON event (0 when the file ends with a newline or a complete event)."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    if size == 0:
        return 0
    f.seek(size - 1)
    if f.read(1) == b"\n":
        return 0
    last = _last_line(f) or b""
    try:
        json.loads(last)
        return 0  # a complete event whose newline did not make it: kept (`append` ends its line)
    except ValueError:  # JSONDecodeError, or UnicodeDecodeError for a cut inside a multi-byte character
        return len(last)


@dataclass
class AuditLog:
    """The audit trail of one study (`path` = DIR/audit.jsonl)."""

    path: Path

    def append(self, type: EventType | str, data: dict[str, Any] | None = None) -> dict:
        """Append one event (locked, fsynced) and return it (with seq, prev and hash)."""
        etype = EventType(type).value
        _check_texts(data or {}, f"the {etype} event's text")  # before anything is written
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                recovered = self._move_torn_tail(f)
                self._end_last_line(f)
                last = _last_line(f)
                if last:
                    try:
                        prev_ev = json.loads(last)
                    except ValueError:
                        raise DataError(f"{self.path}: last line is not JSON (a damaged event, not a cut append); "
                                        "run `ilsa-study verify`") from None
                    seq, prev = int(prev_ev["seq"]) + 1, str(prev_ev["hash"])
                else:
                    seq, prev = 0, GENESIS
                if recovered is not None:  # the repair is itself on the record, before the new event
                    rec = self._write(f, seq, prev, EventType.AUDIT_TAIL_RECOVERED.value, recovered)
                    seq, prev = rec["seq"] + 1, rec["hash"]
                event = self._write(f, seq, prev, etype, data or {})
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)
        return event

    def _write(self, f, seq: int, prev: str, etype: str, data: dict) -> dict:
        event = {"seq": seq, "time_utc": utc_now(), "type": etype, "data": data, "prev": prev}
        event["hash"] = event_hash(event)
        f.seek(0, os.SEEK_END)
        f.write((canonical_json(event) + "\n").encode("utf-8"))
        f.flush()
        os.fsync(f.fileno())
        return event

    @staticmethod
    def _end_last_line(f) -> None:
        """A complete last event whose newline was lost gets it back, so the next event starts
        a line of its own (written straight after it, both would form one line that is no JSON)."""
        f.seek(0, os.SEEK_END)
        if f.tell():
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.seek(0, os.SEEK_END)
                f.write(b"\n")
                f.flush()
                os.fsync(f.fileno())

    def _move_torn_tail(self, f) -> dict | None:
        """Under the lock: an append cut by a crash (bytes after the last newline, no JSON event)
        is moved to audit.jsonl.torn and cut from the trail, so the chain goes on; returns the
        data of the `audit_tail_recovered` event that records it (None when the tail is intact).
        A damaged complete line is not touched (`verify` reports it)."""
        n = _torn_tail(f)
        if not n:
            return None
        f.seek(0, os.SEEK_END)
        size = f.tell()
        f.seek(size - n)
        torn = f.read(n)
        side = self.path.with_name(self.path.name + TORN_SUFFIX)
        with open(side, "ab") as g:
            g.write(torn + b"\n")
            g.flush()
            os.fsync(g.fileno())
        f.truncate(size - n)
        f.flush()
        os.fsync(f.fileno())
        return {"bytes": n, "sha256": hashlib.sha256(torn).hexdigest(), "kept_in": side.name,
                "note": "an append cut by a crash (no complete event) was moved aside"}

    def deviation(self, kind: DeviationKind | str, note: str, participant: str | None = None,
                  staff: str | None = None, **context: Any) -> dict:
        """Record a typed deviation event with a free-text note."""
        k = deviation_kind(kind.value if isinstance(kind, DeviationKind) else kind)
        if not note.strip():
            raise ConfigError("a deviation needs a non-empty --note")
        return self.append(EventType.DEVIATION, {"kind": k.value, "note": note, "participant": participant,
                                                 "staff": staff, **context})

    def correction(self, seq: int, reason: str, changes: dict[str, Any], staff: str | None = None) -> dict:
        """Record a correction of event `seq` (never rewrites it): the new event points at its hash."""
        events = self.events()
        if not 0 <= seq < len(events):
            raise ConfigError(f"no audit event {seq}; valid: 0..{len(events) - 1}")
        return self.append(EventType.CORRECTION, {"corrects_seq": seq, "corrects_hash": events[seq]["hash"],
                                                  "reason": reason, "changes": changes, "staff": staff})

    def events(self, type: EventType | str | None = None) -> list[dict]:
        """All events (optionally of one type), in order. A damaged line raises DataError."""
        if not self.path.exists():
            return []
        out = []
        want = EventType(type).value if type is not None else None
        with open(self.path, "rb") as f:
            for n, line in enumerate(f):
                try:
                    ev = json.loads(line)
                except ValueError:  # not JSON (or not UTF-8: a cut inside a multi-byte character)
                    if not line.endswith(b"\n"):  # an append cut by a crash: no event; the next append moves it aside
                        break
                    raise DataError(f"{self.path}: line {n + 1} is not JSON") from None
                if want is None or ev.get("type") == want:
                    out.append(ev)
        return out

    def verify(self) -> list[str]:
        """Check the chain; returns a list of problems (empty when intact)."""
        problems: list[str] = []
        if not self.path.exists():
            return [f"{self.path.name}: missing"]
        prev = GENESIS
        with open(self.path, "rb") as f:
            for n, line in enumerate(f):
                try:
                    ev = json.loads(line)
                except ValueError:  # not JSON, or not UTF-8
                    if not line.endswith(b"\n"):
                        problems.append(f"{self.path.name} line {n + 1}: an incomplete append ({len(line)} bytes, cut by a "
                                        f"crash); the next recorded event, e.g. `ilsa-study deviation DIR --kind technical --note ...`, "
                                        f"moves it to {self.path.name}{TORN_SUFFIX}")
                    else:
                        problems.append(f"{self.path.name} line {n + 1}: not JSON")
                    return problems
                if ev.get("seq") != n:
                    problems.append(f"{self.path.name} line {n + 1}: seq {ev.get('seq')} != {n}")
                if ev.get("prev") != prev:
                    problems.append(f"{self.path.name} line {n + 1}: prev does not match the hash of line {n}")
                if event_hash(ev) != ev.get("hash"):
                    problems.append(f"{self.path.name} line {n + 1}: hash does not match the content")
                prev = ev.get("hash")
        return problems

"""The append-only audit trail: one JSON object per line, fsynced, SHA-256 hash-chained.

Each event is `{"seq", "time_utc", "type", "data", "prev", "hash"}` where `prev` is the previous
event's `hash` (the genesis `prev` is 64 zeros) and `hash` is the SHA-256 of the canonical JSON of
the event without its `hash`. Nothing is ever rewritten: a correction is a new `correction` event
pointing at the corrected event's `seq` and `hash`. Appends from parallel processes are serialised
by an exclusive `flock` on the file. After every append the chain's head (seq and hash of the last
event) is written atomically to `audit.head`, so a trail cut at its end (or emptied) is refused by
every reader; a crash between the two leaves the trail one event longer than its head, which is fine.
"""

from __future__ import annotations

import enum
import fcntl
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ilsa.exceptions import ConfigError, DataError
from ilsa.atomic import canonical_json, write_json_atomic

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
    TRIAL_RECOVERED = "trial_recovered"
    MODEL_UPDATE = "model_update"
    QUESTIONNAIRE = "questionnaire"
    FILE_COMPLETED = "file_completed"
    DEVIATION = "deviation"
    CORRECTION = "correction"
    SESSION_END = "session_end"
    AUDIT_TAIL_RECOVERED = "audit_tail_recovered"
    MANIFEST_TAIL_RECOVERED = "manifest_tail_recovered"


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


UNCORRECTABLE = (EventType.STUDY_CREATED.value, EventType.ALLOCATION_GENERATED.value)
"""Events `verify` checks against study.json: a correction of them could change nothing, so it is refused."""


def withdrawal_of(events: list[dict], participant: str) -> dict | None:
    """The participant's first `withdrawal` deviation, as its corrections leave it (the last
    correction of a top-level `kind` or `participant` wins; a withdrawal recorded by mistake and
    corrected to another kind no longer counts), or None. Pure: reads the given events only."""
    fixed: dict[int, dict] = {}
    for e in events:
        d = e.get("data") if isinstance(e.get("data"), dict) else {}
        if (e.get("type") == EventType.CORRECTION.value and isinstance(d.get("changes"), dict)
                and isinstance(d.get("corrects_seq"), int)):  # a damaged one ([14]) corrects no event
            fixed.setdefault(d.get("corrects_seq"), {}).update(
                {k: v for k, v in d["changes"].items() if k in ("kind", "participant")})
    for e in events:
        if e.get("type") != EventType.DEVIATION.value or not isinstance(e.get("data"), dict):
            continue
        d = {**e["data"], **fixed.get(e.get("seq"), {})}
        if d.get("kind") == DeviationKind.WITHDRAWAL.value and d.get("participant") == participant:
            return {"seq": e.get("seq"), "time_utc": e.get("time_utc"), "note": d.get("note")}
    return None


def check_correctable(event: dict) -> None:
    """Refuse, in one line (ConfigError), a correction of an event in `UNCORRECTABLE`."""
    if event.get("type") in UNCORRECTABLE:
        raise ConfigError(f"event {event.get('seq')} ({event.get('type')}) cannot be corrected: `verify` checks it "
                          "against study.json, which a correction does not change; every event but "
                          f"{' and '.join(UNCORRECTABLE)} can be corrected")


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


def _last_line(f, end: int | None = None) -> bytes | None:
    """The last line of the file's first `end` bytes (the whole file when None)."""
    if end is None:
        f.seek(0, os.SEEK_END)
        end = f.tell()
    if end == 0:
        return None
    read = min(end, TAIL_READ)
    while True:
        f.seek(end - read)
        block = f.read(read)
        lines = block.rstrip(b"\n").split(b"\n")
        if len(lines) > 1 or read == end:
            return lines[-1]
        read = min(end, read * 2)


TORN_SUFFIX = ".torn"
"""Beside an append-only file (audit.jsonl.torn, manifest.jsonl.torn): the bytes of appends cut by a
crash, moved aside."""
HEAD_SUFFIX = ".head"
"""audit.jsonl -> audit.head: the seq and hash of the trail's last event, rewritten after each append."""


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


def _hash_of_line(f, n: int) -> str | None:
    """The `hash` of the event on line `n` (0-based) of the open file (None: no such line or event)."""
    f.seek(0)
    for i, line in enumerate(f):
        if i == n:
            try:
                return json.loads(line).get("hash")
            except (ValueError, AttributeError):
                return None
    return None


def end_last_line(f) -> None:
    """A complete last line whose newline was lost gets it back, so the next append starts a line
    of its own (written straight after it, both would form one line that is no JSON)."""
    f.seek(0, os.SEEK_END)
    if f.tell():
        f.seek(-1, os.SEEK_END)
        if f.read(1) != b"\n":
            f.seek(0, os.SEEK_END)
            f.write(b"\n")
            f.flush()
            os.fsync(f.fileno())


def move_torn_tail(f, path: Path) -> dict | None:
    """Under the file's lock: an append to the JSON-lines file `path` cut by a crash (bytes after
    the last newline, no JSON) is moved to `path`.torn and cut from the file, so appends go on;
    returns the data of the event that records it (None when the tail is intact). A damaged
    complete line is not touched (`verify` reports it)."""
    n = _torn_tail(f)
    if not n:
        return None
    f.seek(0, os.SEEK_END)
    size = f.tell()
    f.seek(size - n)
    torn = f.read(n)
    side = path.with_name(path.name + TORN_SUFFIX)
    with open(side, "ab") as g:
        g.write(torn + b"\n")
        g.flush()
        os.fsync(g.fileno())
    f.truncate(size - n)
    f.flush()
    os.fsync(f.fileno())
    return {"bytes": n, "sha256": hashlib.sha256(torn).hexdigest(), "kept_in": side.name,
            "note": f"an append to {path.name} cut by a crash (no complete line) was moved aside"}


def _event_shape_problem(ev: Any) -> str | None:
    """Why a parsed line of the trail is no event readers can use (None when it is one): an object
    with a `seq`, a text `type` and an object `data` (what `_write` writes)."""
    if not isinstance(ev, dict):
        shown = {list: "array", str: "string", bool: "boolean", int: "number", float: "number"}.get(type(ev), "null")
        return f"a JSON {shown}, not an object"
    if "seq" not in ev or not isinstance(ev.get("type"), str) or not isinstance(ev.get("data"), dict):
        return "no seq, type and data object"
    return None


@dataclass
class AuditLog:
    """The audit trail of one study (`path` = DIR/audit.jsonl)."""

    path: Path

    @property
    def head_path(self) -> Path:
        """audit.head beside the trail: the seq and hash of its last event (`HEAD_SUFFIX`)."""
        return self.path.with_suffix(HEAD_SUFFIX)

    def head(self) -> dict | None:
        """The recorded head {"seq", "hash"}, or None for a study made before heads were kept."""
        try:
            head = json.loads(self.head_path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            raise DataError(f"{self.head_path} cannot be read ({getattr(e, 'strerror', None) or e}); it records the "
                            f"last event of {self.path.name}: restore it from a backup") from None
        if (not isinstance(head, dict) or not isinstance(head.get("seq"), int) or isinstance(head.get("seq"), bool)
                or not isinstance(head.get("hash"), str)):
            raise DataError(f"{self.head_path} is damaged (no seq and hash); it records the last event of "
                            f"{self.path.name}: restore it from a backup")
        return head

    def _head_problem(self, head: dict | None, count: int, hash_at: Callable[[int], str | None]) -> str | None:
        """Why a trail of `count` events does not reach its recorded `head` (None when it does):
        shorter than the head, or another event at the head's seq (`hash_at(seq)`, called only
        when the trail is long enough)."""
        if head is None:
            return None
        if count <= head["seq"]:
            return (f"{self.path.name} holds {count} events but {self.head_path.name} records {head['seq'] + 1}: "
                    f"events were cut from the end of the trail (or it was emptied); restore {self.path.name} "
                    "from a backup")
        if hash_at(head["seq"]) != head["hash"]:
            return (f"{self.path.name}'s event {head['seq']} has another hash than {self.head_path.name} records: "
                    f"the trail's end was replaced; restore {self.path.name} from a backup")
        return None

    def append(self, type: EventType | str, data: dict[str, Any] | None = None) -> dict:
        """Append one event (locked, fsynced), record the new head, and return the event (with seq,
        prev and hash). A trail that does not reach its head is refused before anything is written."""
        etype = EventType(type).value
        _check_texts(data or {}, f"the {etype} event's text")  # before anything is written
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                f.seek(0, os.SEEK_END)
                last = _last_line(f, f.tell() - _torn_tail(f))  # the last complete event
                prev_ev = None
                if last:
                    try:
                        prev_ev = json.loads(last)
                        seq, prev = int(prev_ev["seq"]) + 1, prev_ev["hash"]
                        if not isinstance(prev, str):
                            raise TypeError
                    except ValueError:
                        raise DataError(f"{self.path}: last line is not JSON (a damaged event, not a cut append); "
                                        "run `ilsa-study verify`") from None
                    except (KeyError, TypeError):  # JSON, but no event: a list, a number, no seq or hash
                        raise DataError(f"{self.path}: last line is no audit event (no seq and hash; a damaged "
                                        "event); run `ilsa-study verify`") from None
                else:
                    seq, prev = 0, GENESIS
                problem = self._head_problem(self.head(), seq, lambda n: prev_ev["hash"] if n == seq - 1
                                             else _hash_of_line(f, n))
                if problem is not None:
                    raise DataError(problem)
                recovered = move_torn_tail(f, self.path)
                end_last_line(f)
                if recovered is not None:  # the repair is itself on the record, before the new event
                    rec = self._write(f, seq, prev, EventType.AUDIT_TAIL_RECOVERED.value, recovered)
                    seq, prev = rec["seq"] + 1, rec["hash"]
                event = self._write(f, seq, prev, etype, data or {})
                write_json_atomic(self.head_path, {"seq": event["seq"], "hash": event["hash"]})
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
        check_correctable(events[seq])
        return self.append(EventType.CORRECTION, {"corrects_seq": seq, "corrects_hash": events[seq]["hash"],
                                                  "reason": reason, "changes": changes, "staff": staff})

    def events(self, type: EventType | str | None = None) -> list[dict]:
        """All events (optionally of one type), in order. A damaged line, or a trail that does not
        reach its recorded head (cut at its end, emptied, deleted), raises DataError."""
        head = self.head()  # read before the trail: an append running meanwhile only lengthens the trail past it
        out = []
        count, at_head = 0, None
        want = EventType(type).value if type is not None else None
        if self.path.exists():
            with open(self.path, "rb") as f:
                for n, line in enumerate(f):
                    try:
                        ev = json.loads(line)
                    except ValueError:  # not JSON (or not UTF-8: a cut inside a multi-byte character)
                        if not line.endswith(b"\n"):  # an append cut by a crash: no event; the next append moves it aside
                            break
                        raise DataError(f"{self.path}: line {n + 1} is not JSON") from None
                    problem = _event_shape_problem(ev)
                    if problem is not None:  # every reader indexes an event's type, seq and data
                        raise DataError(f"{self.path}: line {n + 1} is no audit event ({problem}); "
                                        "run `ilsa-study verify`")
                    count = n + 1
                    if head is not None and n == head["seq"]:
                        at_head = ev.get("hash")
                    if want is None or ev.get("type") == want:
                        out.append(ev)
        problem = self._head_problem(head, count, lambda _seq: at_head)
        if problem is not None:
            raise DataError(problem)
        return out

    def verify(self) -> list[str]:
        """Check the chain and that it reaches its recorded head; returns a list of problems (empty
        when intact). A trail without a head (made before heads were kept) cannot be checked for
        events cut from its end: `head()` is None."""
        problems: list[str] = []
        try:
            head = self.head()
        except DataError as e:  # a damaged head is a finding; the chain is still checked
            problems.append(str(e))
            head = None
        if not self.path.exists():
            return problems + [f"{self.path.name}: missing"]
        prev = GENESIS
        count, at_head = 0, None
        with open(self.path, "rb") as f:
            for n, line in enumerate(f):
                try:
                    ev = json.loads(line)
                except ValueError:  # not JSON, or not UTF-8
                    if line.endswith(b"\n"):
                        problems.append(f"{self.path.name} line {n + 1}: not JSON")
                        return problems
                    problems.append(f"{self.path.name} line {n + 1}: an incomplete append ({len(line)} bytes, cut by a "
                                    f"crash); the next recorded event, e.g. `ilsa-study deviation DIR --kind technical --note ...`, "
                                    f"moves it to {self.path.name}{TORN_SUFFIX}")
                    break
                if not isinstance(ev, dict):
                    problems.append(f"{self.path.name} line {n + 1}: {_event_shape_problem(ev)}")
                    return problems
                if ev.get("seq") != n:
                    problems.append(f"{self.path.name} line {n + 1}: seq {ev.get('seq')} != {n}")
                if ev.get("prev") != prev:
                    problems.append(f"{self.path.name} line {n + 1}: prev does not match the hash of line {n}")
                if event_hash(ev) != ev.get("hash"):
                    problems.append(f"{self.path.name} line {n + 1}: hash does not match the content")
                prev = ev.get("hash")
                count = n + 1
                if head is not None and n == head["seq"]:
                    at_head = ev.get("hash")
        problem = self._head_problem(head, count, lambda _seq: at_head)
        if problem is not None:
            problems.append(problem)
        return problems

"""The SHA-256 manifest of completed files (DIR/manifest.jsonl, append-only, one JSON per line).

A file enters the manifest once it is complete (the protocol copy, the allocation table, a base
model, a finished trial log and its Rerun recording, an aborted attempt kept for the record, a
checkpoint, a questionnaire or a stopped one's kept part); every entry is also an audit event, so
a manifest line cannot be altered without breaking the audit chain. `verify_manifest` re-hashes every listed file.
An append cut by a crash is moved to manifest.jsonl.torn by the next one (as the audit trail's).
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

from ilsa.exceptions import DataError
from ilsa.atomic import canonical_json, sha256_file
from study.audit import TORN_SUFFIX, AuditLog, EventType, end_last_line, move_torn_tail, utc_now
from study.paths import StudyPaths


def add_file(paths: StudyPaths, path: Path, kind: str, audit: AuditLog | None = None) -> dict:
    """Hash `path`, append it to the manifest (locked, fsynced) and to the audit trail."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"cannot add {path} to the manifest: no such file")
    entry = {"path": paths.rel(path), "sha256": sha256_file(path), "bytes": path.stat().st_size,
             "kind": kind, "time_utc": utc_now()}
    audit = audit or AuditLog(paths.audit)
    with open(paths.manifest, "a+b") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            recovered = move_torn_tail(f, paths.manifest)  # a line cut by a crash: moved aside, not glued onto
            end_last_line(f)
            f.seek(0, os.SEEK_END)
            f.write((canonical_json(entry) + "\n").encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    if recovered is not None:
        audit.append(EventType.MANIFEST_TAIL_RECOVERED, recovered)
    audit.append(EventType.FILE_COMPLETED, entry)
    return entry


def _manifest_lines(paths: StudyPaths) -> tuple[list[dict], list[str], str | None]:
    """(every entry, its damaged lines, its incomplete last line): a line that is no JSON entry is
    a problem and the others are still read; an append cut by a crash is no entry."""
    entries: list[dict] = []
    damaged: list[str] = []
    if not paths.manifest.exists():
        return entries, damaged, None
    name = paths.manifest.name
    with open(paths.manifest, "rb") as f:
        for n, line in enumerate(f):
            try:
                e = json.loads(line)
            except ValueError:  # not JSON, or not UTF-8
                if not line.endswith(b"\n"):
                    return entries, damaged, (f"{name} line {n + 1}: an incomplete append ({len(line)} bytes, cut by "
                                              f"a crash); the next completed file moves it to {name}{TORN_SUFFIX}")
                damaged.append(f"{name} line {n + 1}: not JSON")
                continue
            if not isinstance(e, dict) or not isinstance(e.get("path"), str) or not isinstance(e.get("sha256"), str):
                damaged.append(f"{name} line {n + 1}: not a manifest entry (no path and sha256)")
                continue
            entries.append(e)
    return entries, damaged, None


def read_manifest(paths: StudyPaths) -> list[dict]:
    """All manifest entries in order ([] when there is none yet); a damaged line raises DataError
    (an append cut by a crash is left out: the next append moves it aside)."""
    entries, damaged, _torn = _manifest_lines(paths)
    if damaged:
        raise DataError(f"{paths.manifest.parent}/{damaged[0]}")
    return entries


def verify_manifest(paths: StudyPaths, audit_events: list[dict] | None = None) -> tuple[int, list[str]]:
    """Re-hash every manifest entry and compare its size; returns (files checked, problems). A
    damaged manifest line is a problem and the other lines are still checked.

    With `audit_events`, also checks that every manifest entry has its `file_completed` audit event
    and that every file the audit trail records as completed is in the manifest (a file deleted
    together with its manifest line).
    """
    entries, problems, torn = _manifest_lines(paths)
    problems += [torn] if torn else []
    audited = None
    if audit_events is not None:
        completed = [e for e in audit_events if e.get("type") == EventType.FILE_COMPLETED.value
                     and isinstance(e.get("data"), dict)]
        audited = {(e["data"].get("path"), e["data"].get("sha256")) for e in completed}
        listed = {(e["path"], e["sha256"]) for e in entries}
        for ev in completed:
            path = ev["data"].get("path")
            if (path, ev["data"].get("sha256")) not in listed:
                gone = "" if isinstance(path, str) and (paths.root / path).is_file() else ", and the file is missing"
                problems.append(f"{path}: the audit trail records it completed (event {ev.get('seq')}) but the "
                                f"manifest does not list it{gone}")
    for e in entries:
        p = paths.root / e["path"]
        try:
            if not p.is_file():
                problems.append(f"{e['path']}: listed in the manifest but missing")
                continue
            size = p.stat().st_size
            if isinstance(e.get("bytes"), int) and size != e["bytes"]:
                problems.append(f"{e['path']}: {size} bytes, the manifest records {e['bytes']} (cut, grown or replaced)")
                continue
            actual = sha256_file(p)
        except OSError as err:  # an unreadable file or folder is a finding, not a crash
            problems.append(f"{e['path']}: cannot be read ({err.strerror or type(err).__name__})")
            continue
        if actual != e["sha256"]:
            problems.append(f"{e['path']}: SHA-256 {actual[:12]}... does not match the manifest {e['sha256'][:12]}...")
        if audited is not None and (e["path"], e["sha256"]) not in audited:
            problems.append(f"{e['path']}: manifest entry has no matching audit event")
    return len(entries), problems

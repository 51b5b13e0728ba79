"""The SHA-256 manifest of completed files (DIR/manifest.jsonl, append-only, one JSON per line).

A file enters the manifest once it is complete (a finished trial log, an aborted attempt kept for
the record, a checkpoint, a questionnaire); every entry is also an audit event, so a manifest line
cannot be altered without breaking the audit chain. `verify_manifest` re-hashes every listed file.
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

from ilsa.exceptions import DataError
from ilsa.atomic import canonical_json, sha256_file
from study.audit import AuditLog, EventType, utc_now
from study.paths import StudyPaths


def add_file(paths: StudyPaths, path: Path, kind: str, audit: AuditLog | None = None) -> dict:
    """Hash `path`, append it to the manifest (locked, fsynced) and to the audit trail."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"cannot add {path} to the manifest: no such file")
    entry = {"path": paths.rel(path), "sha256": sha256_file(path), "bytes": path.stat().st_size,
             "kind": kind, "time_utc": utc_now()}
    with open(paths.manifest, "ab") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            f.write((canonical_json(entry) + "\n").encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    (audit or AuditLog(paths.audit)).append(EventType.FILE_COMPLETED, entry)
    return entry


def read_manifest(paths: StudyPaths) -> list[dict]:
    """All manifest entries in order ([] when there is none yet)."""
    if not paths.manifest.exists():
        return []
    out = []
    with open(paths.manifest, "rb") as f:
        for n, line in enumerate(f):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                raise DataError(f"{paths.manifest}: line {n + 1} is not JSON") from None
    return out


def verify_manifest(paths: StudyPaths, audit_events: list[dict] | None = None) -> tuple[int, list[str]]:
    """Re-hash every manifest entry; returns (files checked, problems).

    With `audit_events`, also checks that every manifest entry has its `file_completed` audit event.
    """
    problems: list[str] = []
    entries = read_manifest(paths)
    audited = None
    if audit_events is not None:
        audited = {(e["data"].get("path"), e["data"].get("sha256"))
                   for e in audit_events if e.get("type") == EventType.FILE_COMPLETED.value}
    for e in entries:
        p = paths.root / e["path"]
        try:
            if not p.is_file():
                problems.append(f"{e['path']}: listed in the manifest but missing")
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

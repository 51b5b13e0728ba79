"""Optional identity file: pseudonymous ID <-> name, for coordinators who must keep it.

It lives apart from the study data (DIR/private/identities.json, directory 0700, file 0600), is
never hashed into the manifest or written to any log; the audit trail records only that an
identity was stored for an ID.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

from ilsa.exceptions import DataError, StudyError
from ilsa.atomic import write_json_atomic
from study.audit import utc_now
from study.paths import StudyPaths

OWNER_ONLY_FILE = 0o600
OWNER_ONLY_DIR = 0o700


def store_identity(paths: StudyPaths, pid: str, name: str) -> Path:
    """Record `name` for `pid` in the owner-only identity file; returns its path."""
    if not name.strip():
        raise StudyError("an identity needs a non-empty name")
    paths.private.mkdir(parents=True, exist_ok=True)
    os.chmod(paths.private, OWNER_ONLY_DIR)
    data = read_identities(paths)
    if pid in data:
        raise StudyError(f"an identity is already stored for {pid}")
    data[pid] = {"name": name, "stored_utc": utc_now()}
    write_json_atomic(paths.identities, data, mode=OWNER_ONLY_FILE)
    return paths.identities


def read_identities(paths: StudyPaths) -> dict:
    """The identity mapping ({} when none is stored); refuses a file others can read."""
    p = paths.identities
    if not p.exists():
        return {}
    mode = stat.S_IMODE(p.stat().st_mode)
    if mode & 0o077:
        raise DataError(f"{p} is readable by others (mode {mode:o}); run `chmod 600 {p}`")
    return json.loads(p.read_text(encoding="utf-8"))

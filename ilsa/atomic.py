"""Atomic, durable file writes: write a temporary file beside the target, fsync it, rename it over
the target, fsync the directory. A reader (or a process restarted after a kill) sees either the
old file or the new one, never a half-written one."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

HASH_BLOCK = 1 << 20
"""Read size [bytes] when hashing files (1 MiB)."""


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


DEFAULT_MODE = 0o666 & ~_umask()
"""Mode of new files when none is asked for: what `open()` would create (mkstemp makes 0600)."""


def fsync_dir(path: str | os.PathLike) -> None:
    """fsync a directory so that a rename inside it survives a power loss (no-op where unsupported)."""
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _refuse_special(path: Path) -> None:
    """Refuse to replace anything but a regular file (or nothing): the rename would put a regular
    file in place of a device such as /dev/null, a pipe or a socket, which for root is allowed."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return
    if not stat.S_ISREG(st.st_mode) and not stat.S_ISDIR(st.st_mode):  # a folder fails at the rename itself
        raise OSError(errno.EINVAL, "not a regular file (a device, pipe or socket); give a file path", str(path))


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: int | None = None) -> Iterator[IO[bytes]]:
    """Open a binary file that replaces `path` atomically when the `with` block ends without error
    (tmp file beside it, flush, fsync, rename, fsync dir); on an error the old file stays.

    `mode`: optional permission bits for the new file (e.g. 0o600), set before the rename.
    """
    path = Path(path)
    _refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, DEFAULT_MODE if mode is None else mode)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    fsync_dir(path.parent)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, mode: int | None = None) -> Path:
    """Write `data` to `path` atomically (see `atomic_open`); returns the path."""
    with atomic_open(path, mode) as f:
        f.write(data)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str, mode: int | None = None) -> Path:
    """`write_bytes_atomic` for UTF-8 text."""
    return write_bytes_atomic(path, text.encode("utf-8"), mode=mode)


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces) used for hashing."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=True)


def write_json_atomic(path: str | os.PathLike, obj: Any, mode: int | None = None) -> Path:
    """Write `obj` as indented JSON atomically."""
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n", mode=mode)


def replace_atomic(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """fsync `src`, rename it to `dst` (same file system), fsync the directory."""
    src, dst = Path(src), Path(dst)
    _refuse_special(dst)
    with open(src, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(src, dst)
    fsync_dir(dst.parent)
    return dst


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of `data`."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's content, read in `HASH_BLOCK` pieces."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(HASH_BLOCK), b""):
            h.update(block)
    return h.hexdigest()

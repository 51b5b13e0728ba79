"""Atomic writes never put a regular file in place of a device, pipe or socket: as root the rename
would replace /dev/null itself (found when a fuzzed `pretrain --save-data /dev/null` did)."""

from __future__ import annotations

import os
import stat

import pytest

from ilsa.atomic import replace_atomic, write_bytes_atomic
from ilsa.exceptions import ConfigError
from study.paths import check_output_file


@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "pipe"
    os.mkfifo(p)
    return p


def test_an_atomic_write_refuses_to_replace_a_pipe_and_leaves_it_as_it_was(fifo, tmp_path):
    with pytest.raises(OSError, match="not a regular file"):
        write_bytes_atomic(fifo, b"data")
    src = tmp_path / "src"
    src.write_bytes(b"data")
    with pytest.raises(OSError, match="not a regular file"):
        replace_atomic(src, fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and src.read_bytes() == b"data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "src"]  # no temporary file left behind


def test_an_atomic_write_still_replaces_a_regular_file_and_creates_a_new_one(tmp_path):
    p = tmp_path / "a" / "f.bin"
    write_bytes_atomic(p, b"one")
    write_bytes_atomic(p, b"two")
    assert p.read_bytes() == b"two"


def test_an_output_flag_naming_a_device_or_pipe_is_a_usage_error(fifo):
    for target in (fifo, "/dev/null"):
        with pytest.raises(ConfigError, match=r"--out .* is not a regular file \(a device, pipe or socket\)"):
            check_output_file(target, "--out", "cereal.pt")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)

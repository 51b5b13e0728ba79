"""constraints.txt, the versions results.md was produced with, stays a complete, exact pin of
pyproject.toml's dependencies, each inside the range pyproject.toml allows."""

from __future__ import annotations

import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def test_constraints_pin_every_dependency_inside_its_range():
    deps = {canonicalize_name(r.name): r for r in map(Requirement, tomllib.loads(
        (ROOT / "pyproject.toml").read_text())["project"]["dependencies"])}
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier  # one exact pin each
            assert spec.operator == "==", line
            pins[canonicalize_name(req.name)] = spec.version
    assert set(pins) == set(deps)
    for name, version in pins.items():
        assert deps[name].specifier.contains(version), (name, version, str(deps[name].specifier))

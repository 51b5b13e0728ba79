"""A regular (non-editable) install has what the commands look for beside the packages."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(300)
def test_the_wheel_ships_the_protocols_beside_study_and_the_log_schema(tmp_path):
    """`ilsa-study demo` and `ablation` read `protocols/*.toml` beside `study/` (study.pipeline.PROTOCOLS_DIR):
    before, `pip install .` left them out and both commands stopped with 'shipped protocol ... not found'."""
    src = tmp_path / "src"  # a copy, so that the build leaves nothing in the checkout
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in ("ilsa", "study", "analysis", "protocols"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=280)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("ilsa_study-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    from study.pipeline import PROTOCOLS_DIR

    assert PROTOCOLS_DIR == ROOT / "protocols"
    for toml in sorted(PROTOCOLS_DIR.glob("*.toml")):
        assert f"protocols/{toml.name}" in names, sorted(n for n in names if n.startswith("protocols"))
    assert "study/logs/ilsa_study.proto" in names and "study/logs/ilsa_study_pb2.py" in names
    assert {n.split("/")[0] for n in names if not n.startswith("ilsa_study-")} == {"ilsa", "study", "analysis", "protocols"}

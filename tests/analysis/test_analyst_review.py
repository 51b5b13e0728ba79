"""What an analyst meets replaying and reading trial logs: cut recordings and cut logs are
reported for what they are."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from analysis.synthetic import write_synthetic_study


@pytest.fixture(scope="module")
def base_study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    write_synthetic_study(root, participants=1, tasks=("cereal",), trials=1, steps_per_trial=40, seed=3,
                          questionnaires=False)
    return root


@pytest.fixture
def trial(base_study, tmp_path) -> Path:
    shutil.copytree(base_study, tmp_path / "study")
    [p] = sorted((tmp_path / "study").rglob("trial1.mcap"))[:1]
    return p


def test_replay_rebuilds_a_recording_cut_while_written_instead_of_copying_it(trial, tmp_path):
    from rerun_bindings import check_for_rrd_footer

    from study.logs.replay import rebuild_rrd, recording_for

    def recording_complete(path: Path) -> bool:
        return check_for_rrd_footer(str(path))

    rrd = rebuild_rrd(trial, trial.with_suffix(".rrd"))
    assert recording_complete(rrd)
    whole = rrd.read_bytes()
    rrd.write_bytes(whole[: len(whole) // 2])  # a kill while the session wrote the recording
    assert not recording_complete(rrd)
    said: list[str] = []
    out = recording_for(trial, tmp_path / "out.rrd", warn=said.append)
    assert recording_complete(out) and out.stat().st_size > len(whole) // 2
    assert len(said) == 1 and "is incomplete (no RRD footer" in said[0] and "rebuilt from" in said[0]
    said.clear()
    recording_for(rrd, tmp_path / "copy.rrd", warn=said.append)  # the cut file given itself: copied, but said
    assert len(said) == 1 and "is incomplete" in said[0]

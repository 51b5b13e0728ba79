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


@pytest.mark.parametrize("keep", [0, 4, 30, 1000])
def test_a_log_cut_before_its_first_chunk_is_named_cut_short_not_a_non_mcap_file(trial, keep):
    """A crash as a trial log was created leaves the magic and the header, or a part of them: the
    reason says the file was cut short (and where), not that it is no MCAP file at all."""
    from analysis.load import load_study
    from ilsa.exceptions import DataError
    from study.logs.mcap_log import read_trial

    trial.write_bytes(trial.read_bytes()[:keep])
    with pytest.raises(DataError, match=f"is cut short: it ends after {keep} bytes, before its first complete chunk"):
        read_trial(trial)
    [exc] = [e for e in load_study(trial.parents[5]).exclusions if e.path.endswith("trial1.mcap")]
    assert exc.reason.startswith("unreadable: the file is cut short") and "not a readable MCAP file" not in exc.reason


def test_a_cut_log_read_without_recovery_is_named_cut_short_not_damaged(trial):
    from ilsa.exceptions import DataError
    from study.logs.mcap_log import read_trial

    data = trial.read_bytes()
    trial.write_bytes(data[: len(data) - 20])  # the footer lost
    with pytest.raises(DataError, match=rf"is cut short \(it ends after {len(data) - 20} bytes, inside a record; "
                                        r"no footer\); read it with recover=True"):
        read_trial(trial, recover=False)
    assert read_trial(trial).recovered


def test_garbage_is_still_not_a_readable_mcap_file(trial):
    from ilsa.exceptions import DataError
    from study.logs.mcap_log import read_trial

    trial.write_bytes(b"not an MCAP file at all, just text")
    with pytest.raises(DataError, match=r"is not a readable MCAP file \(InvalidMagic\)"):
        read_trial(trial)


@pytest.mark.parametrize("hidden", ["trials/teleop", "trials/teleop/cereal"])
def test_cells_under_an_unlistable_condition_folder_are_not_also_reported_missing(tmp_path, monkeypatch, hidden):
    """A folder that cannot be listed is named once; the cells whose logs it hides are unseen, not
    missing (as for the cell's own folder)."""
    import os

    from analysis.load import load_study

    root = write_synthetic_study(tmp_path / "study", participants=3, tasks=("cereal", "pill"), trials=2,
                                 steps_per_trial=5, seed=4, questionnaires=False)
    folder = (root / "participants" / "P000000" / hidden).resolve()
    real = os.scandir

    def scandir(path="."):
        if Path(path).resolve() == folder:
            raise PermissionError(13, "Permission denied", str(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", scandir)
    loaded = load_study(root)
    assert [e.path for e in loaded.exclusions] == [f"participants/P000000/{hidden}"]
    assert loaded.exclusions[0].reason.startswith("unreadable folder (Permission denied)")

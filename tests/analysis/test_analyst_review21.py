"""Round 21's analyst review: files whose end, bytes or place disagree with what they claim are
reported, and a recording rebuilt from a log shows what the log holds."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from analysis.synthetic import write_synthetic_study


@pytest.fixture(scope="module")
def base_study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    write_synthetic_study(root, participants=2, tasks=("cereal",), trials=2, steps_per_trial=30, seed=4)
    return root


@pytest.fixture
def study(base_study, tmp_path) -> Path:
    shutil.copytree(base_study, tmp_path / "study")
    return tmp_path / "study"


def _trial(root: Path, pid="P000000", cond="ilsa", task="cereal", k=1) -> Path:
    return root / "participants" / pid / "trials" / cond / task / f"trial{k}.mcap"


@pytest.mark.parametrize("cut", [1, 4, 5, 7])
def test_a_log_that_lost_part_of_its_closing_magic_is_listed_as_recovered(study, cut):
    """The footer record is whole but the file's last bytes are gone (a crash in the final write):
    the file is not as written, so it is read as recovered and said so, never passed as intact."""
    from analysis.load import load_study
    from study.logs.mcap_log import read_trial

    p = _trial(study, k=2)
    p.write_bytes(p.read_bytes()[:-cut])
    assert read_trial(p, recover=True).recovered
    loaded = load_study(study)
    rel = "participants/P000000/trials/ilsa/cereal/trial2.mcap"
    assert loaded.recovered == [rel] and loaded.exclusions == []
    assert bool(loaded.trials.set_index("file").loc[rel, "recovered"])


def test_a_questionnaire_that_lost_part_of_its_closing_magic_is_listed_as_recovered(study):
    from analysis.load import load_study

    q = study / "participants" / "P000000" / "questionnaires" / "ilsa-cereal.mcap"
    q.write_bytes(q.read_bytes()[:-5])
    loaded = load_study(study)
    assert loaded.recovered == ["participants/P000000/questionnaires/ilsa-cereal.mcap"]
    assert len(loaded.likert) == 4 * 7

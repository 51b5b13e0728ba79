"""Protocol validation: the shipped protocols load; bad ones give one line naming file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilsa.exceptions import ConfigError
from study.protocol import load_protocol
from tests.study.conftest import write_tiny_protocol

ROOT = Path(__file__).resolve().parents[2]


def test_user_study_protocol_matches_the_paper_design():
    p = load_protocol(ROOT / "protocols" / "user_study.toml")
    assert p.study.kind == "user_study"
    assert p.tasks.names == ["cereal", "pill"] and p.tasks.trials_per_block == 4
    assert p.groups["G1"].conditions == ["ilsa", "teleop"]
    assert p.groups["G2"].conditions == ["teleop", "static"]
    assert len(p.questionnaire.items) == 7 and p.questionnaire.after_trial == 4
    assert p.tasks.timeout_s == 300.0
    assert len(p.allocation_cells()) == 4


def test_ablation_protocol_has_five_experiments_of_every_variant():
    p = load_protocol(ROOT / "protocols" / "ablation.toml")
    assert p.study.kind == "ablation" and p.tasks.names == ["cereal"]
    assert p.ablation.experiments == 5 and p.tasks.trials_per_block == 4
    assert {"ilsa", "A", "B1", "B2", "B3", "B4", "C1", "C2"} <= set(p.ablation.variants)


def _mutate(tmp_path: Path, old: str, new: str) -> Path:
    p = write_tiny_protocol(tmp_path)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("trials_per_block = 2", "trials_per_block = 2\nfoo = 1",
     "unknown key 'tasks.foo'; allowed: names, trials_per_block, timeout_s, order"),
    ("trials_per_block = 2", 'trials_per_block = "2"', "key 'tasks.trials_per_block': Input should be a valid integer"),
    ("trials_per_block = 2", "trials_per_block = 0", "key 'tasks.trials_per_block': Input should be greater than or equal to 1"),
    ('conditions = ["ilsa", "teleop"]', 'conditions = ["ilsa", "magic"]', "unknown condition 'magic'; allowed: teleop, ilsa, static"),
    ('names = ["cereal"]', 'names = ["soup"]', "unknown task 'soup'; allowed: cereal, pill"),
    ('[seeds]', '[seedz]', "unknown key 'seedz'"),
    ("block_size = 4", "block_size = 3", "must be a multiple of the 4 group x order cells"),
    ('config = "test"', 'config = "huge"', "unknown model config 'huge'"),
])
def test_a_malformed_protocol_gives_one_line_naming_file_and_key(tmp_path, old, new, expected):
    p = _mutate(tmp_path, old, new)
    with pytest.raises(ConfigError) as e:
        load_protocol(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"protocol {p}")
    assert expected in msg


def test_invalid_toml_is_one_line(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[study\nkind=1")
    with pytest.raises(ConfigError, match=r"invalid TOML") as e:
        load_protocol(p)
    assert "\n" not in str(e.value)


def test_cli_prints_one_line_and_exits_2_without_traceback(tmp_path):
    import subprocess
    import sys

    p = _mutate(tmp_path, "trials_per_block = 2", "trials_per_block = -1")
    r = subprocess.run([sys.executable, "-c", "from study.cli import main; main()", "init", str(tmp_path / "s"), "--protocol", str(p)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert r.stderr.startswith("error: protocol ") and "tasks.trials_per_block" in r.stderr
    assert "Traceback" not in r.stderr

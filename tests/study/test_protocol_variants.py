"""A protocol's own learning variants ([variants.NAME]): validated in one line, derived from a
built-in updating variant, used by the updates with their own epochs, recorded in every trial's
log and described in the analysis' codebook."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ilsa.exceptions import ConfigError
from ilsa.variants import derive_variant, get_variant
from study.cli import app
from study.logs.mcap_log import read_trial
from study.protocol import load_protocol, parse_protocol, protocol_toml
from study.session import block_variant
from tests.study.test_pipeline import TINY_ABLATION

runner = CliRunner()

OWN = """
[variants.ilsa_whole]
base = "ilsa"
description = "ILSA's data and supervision, the whole model trained"
trainable = "all"
epochs = 2
"""


def ablation_with(tmp: Path, variants: str, own: str = OWN, name: str = "own.toml") -> Path:
    p = tmp / name
    p.write_text(TINY_ABLATION.replace('variants = ["ilsa", "C2", "static"]', f"variants = {variants}") + own)
    return p


def test_a_protocol_variant_is_derived_from_its_base_with_its_own_epochs(tmp_path):
    proto = load_protocol(ablation_with(tmp_path, '["ilsa", "ilsa_whole"]'))
    v, epochs = block_variant(proto, "ilsa_whole")
    assert (v.name, v.trainable, v.uses_corrected, v.kinematic, epochs) == ("ilsa_whole", "all", True, "all", 2)
    assert v.description == "ILSA's data and supervision, the whole model trained"
    assert block_variant(proto, "ilsa") == (get_variant("ilsa"), 1)  # built in: [finetune] epochs
    assert parse_protocol(tomllib.loads(protocol_toml(proto))) == proto  # the study's copy reads back equal


@pytest.mark.parametrize("own, variants, message", [
    ('[variants.mine]\nbase = "static"\n', '["mine"]',
     "key 'variants.mine.base': base 'static' is not a built-in variant that updates; allowed: ilsa, A, B1"),
    ('[variants.C2]\nbase = "ilsa"\n', '["C2"]', "[variants.C2]: 'C2' is a built-in variant's name (ilsa.variants)"),
    ('[variants.c2]\nbase = "ilsa"\n', '["c2"]', "[variants.c2]: 'C2' is a built-in variant's name"),
    ('[variants.Teleop]\nbase = "ilsa"\n', '["Teleop"]',
     "[variants.Teleop]: 'teleop' is a study condition's name; give the protocol's own variant another name"),
    ('[variants.mine]\nbase = "ilsa"\n[variants.Mine]\nbase = "ilsa"\n', '["mine"]',
     "[variants.Mine] and [variants.mine] differ only in case"),
    ('[variants.NUL]\nbase = "ilsa"\n', '["NUL"]', "[variants.NUL]: a variant's name starts with a letter"),
    ('[variants]\nmine = "x"\n', '["ilsa"]', "key 'variants.mine': a variant is a table ([variants.NAME] with base"),
    ('[variants.mine]\nbase = "ilsa"\nlayers = 2\n', '["mine"]',
     "unknown key 'variants.mine.layers'; allowed: base, description, uses_corrected, kinematic"),
    ('[variants.mine]\nbase = "ilsa"\ntrainable = "heads"\n', '["mine"]', "key 'variants.mine.trainable'"),
    ('[variants.mine]\nbase = "ilsa"\nepochs = 0\n', '["mine"]', "key 'variants.mine.epochs'"),
    ('[variants."my variant"]\nbase = "ilsa"\n', '["ilsa"]',
     "[variants.my variant]: a variant's name starts with a letter and has at most 32 letters, digits, _ or -"),
    ('[variants.mine]\nbase = "ilsa"\n', '["ilsa", "yours"]',
     "key 'ablation.variants': unknown variant 'yours'; allowed: ilsa, static, A, B1, B2, B3, B4, C1, C2, mine"),
])
def test_a_bad_protocol_variant_is_one_line_naming_its_key(tmp_path, own, variants, message):
    path = ablation_with(tmp_path, variants, own)
    with pytest.raises(ConfigError) as e:
        load_protocol(path)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_the_cli_refuses_a_bad_protocol_variant_with_exit_2_before_writing(tmp_path):
    path = ablation_with(tmp_path, '["mine"]', '[variants.mine]\nbase = "static"\n')
    r = subprocess.run([sys.executable, "-c", "from study.cli import main; main()", "ablation", str(tmp_path / "abl"),
                        "--protocol", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "variants.mine.base" in r.stderr, r.stderr
    assert not (tmp_path / "abl").exists()


def test_a_user_study_may_run_a_protocol_variant_under_its_ilsa_condition(tmp_path):
    from tests.study.conftest import write_tiny_protocol

    text = write_tiny_protocol(tmp_path).read_text().replace('train_config = "test"',
                                                             'train_config = "test"\nupdate_variant = "ilsa_whole"')
    p = tmp_path / "study.toml"
    p.write_text(text + OWN)
    assert load_protocol(p).model.update_variant == "ilsa_whole"
    p.write_text(text)
    with pytest.raises(ConfigError, match="key 'model.update_variant': unknown variant 'ilsa_whole'"):
        load_protocol(p)


def test_derive_variant_refuses_a_static_base_and_unknown_choices():
    assert derive_variant("x", "C2", kinematic="none").trainable == "rest"
    with pytest.raises(ConfigError, match="base 'static' never updates"):
        derive_variant("x", "static")
    with pytest.raises(ConfigError, match="unknown design choice.s. layers; allowed: kinematic, kinematic_supervises_f"):
        derive_variant("x", "ilsa", layers=2)


def test_an_ablation_with_a_protocol_variant_updates_it_as_defined_and_analyses_it(tmp_path):
    proto = ablation_with(tmp_path, '["ilsa", "ilsa_whole"]')
    study = tmp_path / "abl"
    r = runner.invoke(app, ["ablation", str(study), "--protocol", str(proto), "--task", "cereal", "--experiments", "1"],
                      catch_exceptions=False)
    assert r.exit_code == 0, r.output
    events = [json.loads(line) for line in (study / "audit.jsonl").read_text().splitlines()]
    updates = {e["data"]["variant"]: e["data"]["stats"] for e in events if e["type"] == "model_update"}
    assert updates["ilsa_whole"]["epochs"] == 2 and updates["ilsa"]["epochs"] == 1  # its own, and [finetune]'s
    assert updates["ilsa_whole"]["trainable_params"] > updates["ilsa"]["trainable_params"]  # the whole model
    logs = {p.parent.parent.name: read_trial(p) for p in study.rglob("trial1.mcap")}
    assert logs["ilsa_whole"].metadata["variant_definition"] == {
        "base": "ilsa", "description": "ILSA's data and supervision, the whole model trained",
        "changes": {"trainable": "all"}, "epochs": 2}
    assert "variant_definition" not in logs["ilsa"].metadata  # a built-in variant's log is as before
    r = runner.invoke(app, ["analyze", str(study), "--out", str(study / "analysis")], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    book = json.loads((study / "analysis" / "trials.json").read_text())
    assert book["variant"]["Levels"]["ilsa_whole"] == (
        "the protocol's own variant: ILSA's data and supervision, the whole model trained")
    assert "ilsa_whole" in (study / "analysis" / "summary_ablation.csv").read_text()
    summary_book = json.loads((study / "analysis" / "summary_ablation.json").read_text())
    assert summary_book["variant"]["Levels"]["ilsa_whole"] == book["variant"]["Levels"]["ilsa_whole"]


def test_a_study_whose_own_variant_later_became_a_built_in_name_still_opens(tmp_path):
    text = TINY_ABLATION + '[variants.C2]\nbase = "ilsa"\n'
    with pytest.raises(ConfigError, match="built-in variant's name"):
        parse_protocol(tomllib.loads(text))
    proto = parse_protocol(tomllib.loads(text), new_study=False)  # the copy inside an existing study
    assert block_variant(proto, "C2")[0].trainable == "transformer"  # its own definition wins


def test_any_description_survives_the_protocol_copy_and_a_derived_ablation(tmp_path):
    own = '[variants.mine]\nbase = "ilsa"\ndescription = """two\nlines, "quoted", a tab\\there \\\\ and \u00fc"""\n'
    path = ablation_with(tmp_path, '["ilsa", "mine"]', own)
    proto = load_protocol(path)
    assert parse_protocol(tomllib.loads(protocol_toml(proto))) == proto
    from study.pipeline import derive_protocol

    assert derive_protocol(proto, tasks={"names": ["cereal"]}).variants == proto.variants


def test_an_undescribed_variant_is_described_by_what_it_changes_epochs_included(tmp_path):
    own = '[variants.mine]\nbase = "ilsa"\nepochs = 20\n[variants.whole]\nbase = "B2"\ntrainable = "all"\n'
    proto = load_protocol(ablation_with(tmp_path, '["mine", "whole"]', own))
    assert block_variant(proto, "mine")[0].description == "ilsa with 20 epochs per update"
    assert block_variant(proto, "whole")[0].description == "B2 with trainable=all"


def test_a_protocols_own_variant_updates_the_model_like_a_built_in_updating_one():
    from study.session import updates_model

    block = {"condition": "ilsa", "variant": "mine"}
    assert updates_model(block) and updates_model({**block, "variant": "C2"})
    assert not updates_model({**block, "variant": "static"}) and not updates_model({"condition": "teleop", "variant": None})

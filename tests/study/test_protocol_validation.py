"""Protocol validation gaps: each bad protocol, derived from a shipped one, is refused when it is
loaded, in one line naming the file, the key, the bad value and what is allowed."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilsa.exceptions import ConfigError
from study.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = sorted((ROOT / "protocols").glob("*.toml"))


def _derive(tmp_path: Path, shipped: str, *edits: tuple[str, str]) -> Path:
    """protocols/`shipped` with each (old, new) replaced once, written to tmp_path."""
    text = (ROOT / "protocols" / shipped).read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / shipped
    p.write_text(text)
    return p


def _refused(p: Path, match: str) -> str:
    with pytest.raises(ConfigError, match=match) as e:
        load_protocol(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"protocol {p}: ")
    return msg


@pytest.mark.parametrize("path", PROTOCOLS, ids=lambda p: p.name)
def test_every_shipped_protocol_loads(path):
    load_protocol(path)


# 1. [sim] timing the simulator would reject at the first session
@pytest.mark.parametrize(("physics", "control"), [("0.002", "0.005"), ("0.05", "0.07")])
def test_control_dt_not_a_whole_multiple_of_physics_dt_is_refused(tmp_path, physics, control):
    p = _derive(tmp_path, "user_study.toml", ("physics_dt = 0.002", f"physics_dt = {physics}"),
                ("control_dt = 0.05", f"control_dt = {control}"))
    _refused(p, rf"key 'sim': control_dt \({control} s\) must be a whole multiple of physics_dt \({physics} s\)")


def test_sim_timing_the_simulator_accepts_loads(tmp_path):
    p = _derive(tmp_path, "ablation.toml", ("physics_dt = 0.002", "physics_dt = 0.001"),
                ("control_dt = 0.05", "control_dt = 0.1"))
    assert load_protocol(p).sim.control_dt == 0.1


# 2. repeated questionnaire items
def test_repeated_questionnaire_items_are_refused(tmp_path):
    p = _derive(tmp_path, "user_study.toml", ('"intuitiveness"', '"feel_in_control"'))
    _refused(p, r"key 'questionnaire.items': Likert items repeat: 'feel_in_control'")


# 3. an allocation table that covers only some of the counterbalancing cells
@pytest.mark.parametrize("slots", [2, 42])
def test_slots_not_a_whole_number_of_blocks_is_refused(tmp_path, slots):
    p = _derive(tmp_path, "user_study.toml", ("slots = 40", f"slots = {slots}"))
    _refused(p, rf"allocation.slots {slots} must be a multiple of allocation.block_size 4 "
                r"\(whole permuted blocks")


def test_slots_of_whole_blocks_load(tmp_path):
    p = _derive(tmp_path, "user_study.toml", ("block_size = 4", "block_size = 8"), ("slots = 40", "slots = 16"))
    assert load_protocol(p).allocation.slots == 16


# 4. sections that do not apply to the study kind
def test_an_ablation_table_in_a_user_study_is_refused(tmp_path):
    p = _derive(tmp_path, "user_study.toml",
                ("[allocation]", '[ablation]\nvariants = ["ilsa", "static"]\n\n[allocation]'))
    _refused(p, r"key 'ablation': the \[ablation\] table applies only to ablation protocols "
                r"\(study.kind = \"ablation\"\); this is a user_study")


def test_groups_in_an_ablation_are_refused(tmp_path):
    p = _derive(tmp_path, "ablation.toml", ("[ablation]", '[groups.G1]\nconditions = ["ilsa"]\n\n[ablation]'))
    _refused(p, r"key 'groups': \[groups.NAME\] tables apply only to user_study protocols "
                r"\(study.kind = \"user_study\"\); this is an ablation \(got groups G1\)")


# 5. two groups doing the same conditions
@pytest.mark.parametrize("g2", ['["ilsa", "teleop"]', '["teleop", "ilsa"]'])
def test_two_groups_with_the_same_conditions_are_refused(tmp_path, g2):
    p = _derive(tmp_path, "user_study.toml", ('conditions = ["teleop", "static"]', f"conditions = {g2}"))
    _refused(p, r"key 'groups': groups 'G1' and 'G2' have the same conditions \['ilsa', 'teleop'\]; "
                r"each group must compare a different set")


# 6. an ILSA update variant that never updates
def test_an_update_variant_that_never_updates_is_refused(tmp_path):
    p = _derive(tmp_path, "user_study.toml", ('update_variant = "ilsa"', 'update_variant = "static"'))
    msg = _refused(p, r"key 'model.update_variant': variant 'static' never updates the model; allowed: ilsa, A, ")
    assert msg.endswith("(got 'static')") and "static," not in msg


# 7. non-finite numbers say they must be finite, for every float key
@pytest.mark.parametrize(("old", "key"), [
    ("timeout_s = 300.0", "tasks.timeout_s"),
    ("physics_dt = 0.002", "sim.physics_dt"),
    ("control_dt = 0.05", "sim.control_dt"),
    ("flush_interval_s = 0.5", "logging.flush_interval_s"),
])
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_floats_are_refused_as_not_finite(tmp_path, old, key, bad):
    p = _derive(tmp_path, "user_study.toml", (old, f"{old.split(' = ')[0]} = {bad}"))
    msg = _refused(p, rf"key '{key}': Input should be a finite number \(got {bad}\)")
    assert "3600" not in msg and "less than" not in msg


def test_an_existing_studys_protocol_that_predates_the_new_rules_still_opens(tmp_path):
    """A study made before a rule was added stays usable: `open_study` reads its copy with
    `new_study=False`, while `init` (and `load_protocol` by default) refuses it."""
    from study.management import init_study, open_study

    good = _derive(tmp_path, "user_study.toml")
    d = tmp_path / "s"
    init_study(d, good, make_base_model=lambda task, out: out.write_bytes(b"unused"))
    old = (d / "protocol.toml").read_text()
    lax = old.replace("slots = 40", "slots = 42", 1).replace('update_variant = "ilsa"', 'update_variant = "static"', 1)
    assert lax != old and "slots = 42" in lax
    (d / "protocol.toml").write_text(lax)  # as an older version of the project accepted it
    _refused(d / "protocol.toml", "must be a multiple of allocation.block_size|never updates the model")
    study = open_study(d)
    assert study.protocol.allocation.slots == 42


def test_a_questionnaire_after_the_last_trial_names_both_keys_and_the_allowed_range(tmp_path):
    # it read "key '(top level)': questionnaire.after_trial 4 exceeds tasks.trials_per_block 1"
    p = _derive(tmp_path, "user_study.toml", ("trials_per_block = 4 ", "trials_per_block = 1 "))
    msg = _refused(p, "questionnaire.after_trial 4")
    assert msg == (f"protocol {p}: questionnaire.after_trial 4 is after the last trial of a block "
                   "(tasks.trials_per_block 1); allowed: 1..1 (set after_trial with trials_per_block)")
    load_protocol(_derive(tmp_path, "user_study.toml", ("trials_per_block = 4 ", "trials_per_block = 2 "),
                          ("after_trial = 4 ", "after_trial = 2 ")))


@pytest.mark.parametrize(("shipped", "old", "new", "line"), [
    ("user_study.toml", 'names = ["cereal", "pill"]', 'names = ["cereal", "pill", "cereal"]',
     "key 'tasks.names': tasks repeat: 'cereal'; each task may be run once (got ['cereal', 'pill', 'cereal'])"),
    ("user_study.toml", 'conditions = ["ilsa", "teleop"]', 'conditions = ["ilsa", "teleop", "ilsa"]',
     "key 'groups.G1.conditions': conditions repeat: 'ilsa'; each condition may be listed once"),
])
def test_a_repeated_name_is_named_once_with_the_rule(tmp_path, shipped, old, new, line):
    # it read "variants repeat: ['ilsa', 'ilsa', 'C2'] (got ['ilsa', 'ilsa', 'C2'])": the list twice
    assert line in _refused(_derive(tmp_path, shipped, (old, new)), "repeat")


def test_a_repeated_ablation_variant_is_named_once_with_the_rule(tmp_path):
    text = (ROOT / "protocols" / "ablation.toml").read_text()
    start = text.index("variants = [")
    end = text.index("]", start) + 1
    p = tmp_path / "ablation.toml"
    p.write_text(text[:start] + 'variants = ["ilsa", "C2", "ilsa"]' + text[end:])
    assert "variants repeat: 'ilsa'; each variant may be listed once" in _refused(p, "repeat")


def test_a_rule_whose_message_names_the_value_does_not_name_it_twice(tmp_path):
    # it read "scale must be [1, 7] (ilsa.questionnaire), got [1, 5] (got [1, 5])"
    msg = _refused(_derive(tmp_path, "user_study.toml", ("scale = [1, 7]", "scale = [1, 5]")), "scale must be")
    assert msg.endswith("key 'questionnaire.scale': scale must be [1, 7] (ilsa.questionnaire), got [1, 5]"), msg

"""Protocol review (round 22): group names checked before the type check, so the error shows the
TOML header; blank texts refused; an unquoted TOML date named as such; a key that should be a
table says so in TOML's words, not pydantic's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from ilsa.exceptions import ConfigError
from study.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[2]
USER_STUDY = (ROOT / "protocols" / "user_study.toml").read_text()
ABLATION = (ROOT / "protocols" / "ablation.toml").read_text()
GROUPS = USER_STUDY[USER_STUDY.index("[groups.G1]"):USER_STUDY.index("[allocation]")]


def _refused(tmp_path: Path, text: str) -> str:
    p = tmp_path / "p.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_protocol(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"protocol {p}: "), msg
    return msg[len(f"protocol {p}: "):]


@pytest.mark.parametrize(("header", "shown"), [('[groups."1 bad"]', '[groups."1 bad"]'),
                                               ("[groups.G_name_far_too_long]", "[groups.G_name_far_too_long]"),
                                               ('[groups."Ü"]', '[groups."Ü"]')])
def test_a_bad_group_name_is_refused_with_its_toml_header(tmp_path, header, shown):
    msg = _refused(tmp_path, USER_STUDY.replace("[groups.G1]", header, 1))
    assert msg.startswith(f"key 'groups': {shown}: a group's name starts with a letter and has at most 16 ")
    assert "string_pattern_mismatch" not in msg and "pattern" not in msg


def test_good_group_names_still_load(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(USER_STUDY.replace("[groups.G1]", "[groups.Early-1]", 1).replace("[groups.G2]", "[groups.late_2]", 1))
    assert set(load_protocol(p).groups) == {"Early-1", "late_2"}


@pytest.mark.parametrize(("key", "hint"), [("name", "give the study's title"),
                                           ("version", "give the protocol's version"),
                                           ("consent_form_version", "give the consent form's version")])
@pytest.mark.parametrize("blank", [" ", "  \t "])
def test_a_blank_study_text_is_refused(tmp_path, key, hint, blank):
    text, n = re.subn(rf'^{key} = ".*"', f'{key} = "{blank}"', USER_STUDY, count=1, flags=re.M)
    assert n == 1
    msg = _refused(tmp_path, text)
    assert msg.startswith(f"key 'study.{key}': {key} is blank (white space only); {hint}")
    assert msg.endswith(f"(got {blank!r})")


def test_a_blank_variant_description_is_refused(tmp_path):
    text, n = re.subn(r'^variants = \[', 'variants = ["mine", ', ABLATION, count=1, flags=re.M)
    assert n == 1
    text += '\n[variants.mine]\nbase = "ilsa"\ndescription = "   "\n'
    msg = _refused(tmp_path, text)
    assert "description is blank (white space only); say what the variant changes, or leave it out" in msg


def test_an_unquoted_toml_date_is_named_as_one(tmp_path):
    text = USER_STUDY.replace('consent_form_version = "1"', "consent_form_version = 2025-04-01", 1)
    assert text != USER_STUDY
    msg = _refused(tmp_path, text)
    assert msg == "key 'study.consent_form_version': Input should be a valid string (got the date 2025-04-01, unquoted)"


def test_an_unquoted_toml_date_time_is_named_as_one(tmp_path):
    text = USER_STUDY.replace('consent_form_version = "1"', "consent_form_version = 2025-04-01T10:00:00", 1)
    assert "(got the date-time 2025-04-01T10:00:00, unquoted)" in _refused(tmp_path, text)


def test_groups_that_are_no_table_say_so_in_toml_words(tmp_path):
    msg = _refused(tmp_path, "groups = 3\n" + USER_STUDY.replace(GROUPS, ""))
    assert msg == "key 'groups': Input should be a table of [groups.NAME] tables (got 3)"


def test_a_group_that_is_no_table_names_its_header(tmp_path):
    msg = _refused(tmp_path, USER_STUDY.replace(GROUPS, "[groups]\nG1 = 3\n"))
    assert msg == "key 'groups.G1': Input should be a table ([groups.G1]) (got 3)"


def test_a_section_that_is_no_table_names_its_header(tmp_path):
    text = re.sub(r"^\[sim\]\n(?:[^\[].*\n|\n)*", "", USER_STUDY, count=1, flags=re.M)
    assert "[sim]" not in text
    msg = _refused(tmp_path, "sim = 3\n" + text)
    assert msg == "key 'sim': Input should be a table ([sim]) (got 3)"
    assert "dictionary" not in msg and "instance of" not in msg

import pytest

from ilsa.exceptions import ConfigError
from ilsa.questionnaire import LIKERT_ITEMS, parse_likert


def test_the_seven_items_of_the_paper_in_order():
    assert len(LIKERT_ITEMS) == 7
    assert LIKERT_ITEMS[0] == "feel_in_control" and LIKERT_ITEMS[-1] == "no_errors"


@pytest.mark.parametrize("raw,value", [("5", 5), (" 7 ", 7), (1, 1)])
def test_valid_answers_parse(raw, value):
    assert parse_likert("intuitiveness", raw) == value


@pytest.mark.parametrize(
    "raw,message",
    [
        ("8", "Likert answer 8 for intuitiveness is out of range; allowed: 1..7"),
        ("0", "Likert answer 0 for intuitiveness is out of range; allowed: 1..7"),
        ("five", "Likert answer 'five' for intuitiveness is not an integer; allowed: 1..7"),
        ("", "Likert answer '' for intuitiveness is not an integer; allowed: 1..7"),
        (4.5, "Likert answer '4.5' for intuitiveness is not an integer; allowed: 1..7"),
    ],
)
def test_invalid_answers_name_the_value_and_the_range(raw, message):
    with pytest.raises(ConfigError) as e:
        parse_likert("intuitiveness", raw)
    assert str(e.value) == message


def test_unknown_item_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="unknown Likert item 'fun'; valid: feel_in_control, "):
        parse_likert("fun", 3)

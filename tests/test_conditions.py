import pytest

from ilsa.conditions import CONDITIONS, get_condition
from ilsa.exceptions import UnknownNameError


def test_the_three_conditions_are_registered_in_order():
    assert CONDITIONS.names() == ["teleop", "ilsa", "static"]


def test_only_shared_autonomy_conditions_use_a_policy_and_only_ilsa_is_updated():
    flags = {n: (get_condition(n).uses_policy, get_condition(n).updated_after_trial) for n in CONDITIONS}
    assert flags == {"teleop": (False, False), "ilsa": (True, True), "static": (True, False)}


def test_an_unknown_condition_names_the_valid_ones():
    with pytest.raises(UnknownNameError) as e:
        get_condition("shared")
    assert str(e.value) == "unknown condition 'shared'; valid: teleop, ilsa, static"

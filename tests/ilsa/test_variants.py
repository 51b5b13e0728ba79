import pytest

from ilsa.exceptions import UnknownNameError
from ilsa.variants import VARIANTS, get_variant


def test_all_paper_variants_are_registered_in_order():
    assert VARIANTS.names() == ["ilsa", "static", "A", "B1", "B2", "B3", "B4", "C1", "C2"]


def test_unknown_variant_error_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as e:
        get_variant("ILSA")
    assert str(e.value) == "unknown variant 'ILSA'; valid: ilsa, static, A, B1, B2, B3, B4, C1, C2"


def test_each_variant_changes_one_design_of_ilsa():
    ilsa = get_variant("ilsa")
    assert (ilsa.uses_corrected, ilsa.kinematic, ilsa.kinematic_supervises_f, ilsa.trainable) == (True, "all", False, "transformer")
    assert not get_variant("A").uses_corrected
    assert get_variant("B1").kinematic == "none"
    assert get_variant("B2").kinematic_supervises_f and not get_variant("B2").reweight
    assert get_variant("B3").kinematic == "subset"
    assert get_variant("B4").reweight
    assert get_variant("C1").trainable == "all" and get_variant("C2").trainable == "rest"
    assert not get_variant("static").updates


def test_prepare_builds_the_trajectory_kind_the_variant_learns_from():
    from tests.ilsa.test_correction import LAYOUT, TASK, records, x
    from ilsa.records import Executed

    recs = records([(x(0.0), Executed.ROBOT, 0), (x(0.005), Executed.USER, 0), (x(0.005, 0.005), Executed.ROBOT, 0)])
    assert get_variant("ilsa").prepare(recs, TASK, LAYOUT).source == "corrected"
    assert get_variant("A").prepare(recs, TASK, LAYOUT).source == "raw"

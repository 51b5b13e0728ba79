import pytest
import torch

from ilsa.losses import LossWeights, direction_loss, ilsa_loss, order_loss


def t(*rows):
    return torch.tensor(rows, dtype=torch.float32)


def test_direction_loss_sums_magnitudes_of_opposed_axes_only():
    # sample 1: x opposed (|-0.5|), y agrees, z opposed (|0.2|) -> 0.7; sample 2: nothing opposed -> 0
    a_f = t([-0.5, 0.3, 0.2, 9.0, 9.0, 9.0], [0.1, 0.2, 0.3, 0, 0, 0])
    a_u = t([0.4, 0.1, -1.0], [0.5, 0.5, 0.5])
    assert direction_loss(a_f, a_u).item() == pytest.approx((0.7 + 0.0) / 2)


def test_direction_loss_is_zero_when_either_side_is_zero():
    a_f = t([0.0, 0.5, -0.3])
    a_u = t([-1.0, 0.0, 0.0])
    assert direction_loss(a_f, a_u).item() == 0.0


def test_order_loss_is_zero_when_magnitude_order_matches():
    a_f = t([0.9, -0.5, 0.1])
    a_u = t([-0.8, 0.4, 0.05])
    assert order_loss(a_f, a_u).item() == 0.0


def test_order_loss_counts_each_inverted_pair_by_its_gap():
    # |f| = (0.2, 0.6, 0.3); |u| = (0.9, 0.1, 0.5)
    # (x,y): df=-0.4, du=0.8 -> inverted, 0.4; (x,z): df=-0.1, du=0.4 -> 0.1; (y,z): df=0.3, du=-0.4 -> 0.3
    a_f = t([0.2, -0.6, 0.3])
    a_u = t([0.9, 0.1, -0.5])
    assert order_loss(a_f, a_u).item() == pytest.approx(0.8)


def test_order_loss_ignores_ties():
    a_f = t([0.5, 0.5, 0.2])  # tie in (x, y)
    a_u = t([0.1, 0.9, 0.9])  # tie in (y, z); (x, z): df=0.3, du=-0.8 -> 0.3
    assert order_loss(a_f, a_u).item() == pytest.approx(0.3)


def test_losses_accept_six_dim_a_f_and_use_only_xyz():
    a_f = t([0.2, -0.6, 0.3, -1.0, 1.0, 0.0])
    a_u = t([0.9, 0.1, -0.5])
    assert order_loss(a_f, a_u).item() == pytest.approx(0.8)
    assert direction_loss(a_f, a_u).item() == pytest.approx(0.6 + 0.3)


def test_total_loss_weights_and_masks_match_hand_sum():
    a_r = torch.zeros(2, 6)
    a_m = t([1, 0, 0, 0, 0, 0], [0, 2, 0, 0, 0, 0])  # demo_m per sample 1, 4
    a_f = t([-0.5, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 3])  # demo_f 0.25, 9; direction 0.5, 0
    a_u = t([1.0, 0, 0], [1.0, 0, 0])
    w_m = torch.tensor([1.0, 1.0])
    w_f = torch.tensor([1.0, 0.0])  # only sample 0 supervises a_f
    loss, parts = ilsa_loss(a_m, a_f, a_r, a_u, w_m, w_f, LossWeights(alpha=1, beta=2, gamma=10, delta=100,
                                                                                user_unit=1.0, user_axis_min=0.0))
    assert parts["demo_m"].item() == pytest.approx(2.5)
    assert parts["demo_f"].item() == pytest.approx(0.25)
    assert parts["direc"].item() == pytest.approx(0.5)
    # order for sample 0: |f|=(0.5,0,0), |u|=(1,0,0): df>0, du>0 agree -> 0
    assert parts["order"].item() == 0.0
    assert loss.item() == pytest.approx(2.5 + 2 * 0.25 + 10 * 0.5)


def test_default_loss_weights_are_the_papers():
    w = LossWeights()
    assert (w.alpha, w.beta, w.gamma, w.delta) == (1.0, 1.0, 100.0, 100.0)


def test_default_user_terms_are_in_metres_per_step_and_ignore_axes_inside_the_dead_zone():
    w = LossWeights()
    assert w.user_unit == 0.005  # POS_STEP: the released code un-normalises a_f before these terms
    assert w.user_axis_min == 0.25  # the released code's xbox_threshold


def test_user_terms_scale_with_the_unit_and_the_demo_terms_do_not():
    a_r = torch.zeros(1, 6)
    a_f = t([-0.5, 0.2, 0.0, 0, 0, 0])
    a_u = t([1.0, 0.5, 0.0])
    one = torch.ones(1)
    # direction: x opposed, |f_x| = 0.5; order: |f|=(0.5,0.2,0), |u|=(1,0.5,0) agree -> 0
    _, p1 = ilsa_loss(a_r, a_f, a_r, a_u, one, one, LossWeights(user_unit=1.0, user_axis_min=0.0))
    loss, p2 = ilsa_loss(a_r, a_f, a_r, a_u, one, one, LossWeights(user_unit=0.005, user_axis_min=0.0))
    assert p1["direc"].item() == pytest.approx(0.5)
    assert p2["direc"].item() == pytest.approx(0.5 * 0.005)
    assert p2["demo_f"].item() == pytest.approx(0.25 + 0.04)
    assert loss.item() == pytest.approx(0.29 + 100 * 0.0025)


def test_direction_loss_ignores_user_axes_below_the_threshold():
    a_f = t([-0.5, 0.3, 0.2])
    a_u = t([0.2, 0.3, -0.25])  # x below 0.25: ignored; y agrees; z at 0.25 counts, opposed (0.2)
    assert direction_loss(a_f, a_u, axis_min=0.25).item() == pytest.approx(0.2)
    assert direction_loss(a_f, a_u).item() == pytest.approx(0.5 + 0.2)


def test_order_loss_counts_a_pair_only_when_its_larger_user_axis_reaches_the_threshold():
    # |f| = (0.2, 0.6, 0.3); |u| = (0.9, 0.1, 0.2)
    # (x,y): inverted by 0.4, max|u| 0.9 counts; (x,z): inverted by 0.1, counts;
    # (y,z): df=0.3, du=-0.1 inverted by 0.3 but max|u| = 0.2 < 0.25: ignored
    a_f = t([0.2, -0.6, 0.3])
    a_u = t([0.9, 0.1, -0.2])
    assert order_loss(a_f, a_u, axis_min=0.25).item() == pytest.approx(0.5)
    assert order_loss(a_f, a_u).item() == pytest.approx(0.8)

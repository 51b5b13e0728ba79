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
    loss, parts = ilsa_loss(a_m, a_f, a_r, a_u, w_m, w_f, LossWeights(alpha=1, beta=2, gamma=10, delta=100))
    assert parts["demo_m"].item() == pytest.approx(2.5)
    assert parts["demo_f"].item() == pytest.approx(0.25)
    assert parts["direc"].item() == pytest.approx(0.5)
    # order for sample 0: |f|=(0.5,0,0), |u|=(1,0,0): df>0, du>0 agree -> 0
    assert parts["order"].item() == 0.0
    assert loss.item() == pytest.approx(2.5 + 2 * 0.25 + 10 * 0.5)


def test_default_loss_weights_are_the_papers():
    w = LossWeights()
    assert (w.alpha, w.beta, w.gamma, w.delta) == (1.0, 1.0, 100.0, 100.0)

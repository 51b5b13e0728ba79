import numpy as np
import pytest

from ilsa.arbitration import Arbiter, ArbitrationConfig
from ilsa.exceptions import ConfigError
from ilsa.records import Executed
from ilsa.state import USER_SPEED

AF_X = np.array([1.0, 0, 0, 0.1, 0, 0])  # the policy goes +x


def test_agreement_executes_policy_action():
    arb = Arbiter(ArbitrationConfig(), control_dt=0.05)
    d = arb.step(np.array([0.5, 0.5, 0.0]), AF_X)  # cos = 0.707
    assert d.executed == Executed.ROBOT and d.cosine == pytest.approx(np.sqrt(0.5))
    np.testing.assert_allclose(d.action, AF_X)


def test_threshold_is_inclusive():
    arb = Arbiter(ArbitrationConfig(threshold=0.5), control_dt=0.05)
    u = np.array([0.5, np.sqrt(0.75), 0.0])  # cos = 0.5 exactly
    assert arb.step(u, AF_X).executed == Executed.ROBOT


def test_zero_input_moves_nothing():
    arb = Arbiter(control_dt=0.05)
    d = arb.step(np.zeros(3), AF_X)
    assert d.executed == Executed.IDLE and np.all(d.action == 0) and np.isnan(d.cosine)


def test_persisting_user_overrides_after_the_pause_then_robot_resumes():
    arb = Arbiter(ArbitrationConfig(pause_s=0.2), control_dt=0.05)  # 4 paused steps
    down = np.array([0.0, 0.0, -0.8])
    seq = [arb.step(down, AF_X).executed for _ in range(7)]
    assert seq == [Executed.PAUSED] * 4 + [Executed.USER] * 3
    d = arb.step(down, AF_X)
    np.testing.assert_allclose(d.action, [0, 0, -0.8 * USER_SPEED, 0, 0, 0], rtol=1e-6)  # user translation at the user's speed, no rotation
    assert np.all(d.action[3:] == 0)
    back = arb.step(np.array([1.0, 0, 0]), AF_X)
    assert back.executed == Executed.ROBOT
    # a new disagreement pauses again
    assert arb.step(down, AF_X).executed == Executed.PAUSED


def test_changing_direction_during_the_pause_restarts_it():
    arb = Arbiter(ArbitrationConfig(pause_s=0.1), control_dt=0.05)  # 2 paused steps
    down, left = np.array([0, 0, -1.0]), np.array([0, 1.0, 0])
    seq = [arb.step(u, AF_X).executed for u in (down, down, left, left, left)]
    assert seq == [Executed.PAUSED, Executed.PAUSED, Executed.PAUSED, Executed.PAUSED, Executed.USER]


def test_releasing_the_stick_ends_an_override():
    arb = Arbiter(ArbitrationConfig(pause_s=0.05), control_dt=0.05)
    down = np.array([0, 0, -1.0])
    assert [arb.step(down, AF_X).executed for _ in range(2)] == [Executed.PAUSED, Executed.USER]
    assert arb.step(np.zeros(3), AF_X).executed == Executed.IDLE
    assert arb.step(down, AF_X).executed == Executed.PAUSED


def test_a_policy_rotating_in_place_is_followed():
    arb = Arbiter(control_dt=0.05)
    d = arb.step(np.array([0, 0, -1.0]), np.array([0, 0, 0, -1.0, 0, 0]))  # e.g. the pour
    assert d.executed == Executed.ROBOT and d.cosine == 1.0


def test_a_policy_without_motion_counts_as_disagreement_so_a_pushing_user_takes_over():
    arb = Arbiter(ArbitrationConfig(pause_s=0.1), control_dt=0.05)  # 2 paused steps
    rot_only = np.array([0, 0, 0, -0.1, 0, 0])  # neither translation nor rotation >= 0.25
    down = np.array([0, 0, -1.0])
    d = arb.step(down, rot_only)
    assert d.executed == Executed.PAUSED and d.cosine == 0.0
    seq = [arb.step(down, rot_only).executed for _ in range(2)]
    assert seq == [Executed.PAUSED, Executed.USER]


def test_noisy_agreement_crossings_do_not_restart_the_pause():
    # per-step cosines 0.36, 0.54, 0.36, 0.54, ...: judged per step the pause would end every other
    # step; over the window the mean user input and mean a_f disagree (cos 0.45), so it persists
    arb = Arbiter(ArbitrationConfig(pause_s=0.2), control_dt=0.05)  # 4 paused steps
    u = np.array([-0.6, 0.8, 0.0])
    f_lo = np.array([0.5, 0.8, 0.0, 0, 0, 0])
    f_hi = np.array([0.3, 0.8, 0.0, 0, 0, 0])
    from ilsa.arbitration import cosine
    assert cosine(u, f_lo[:3]) < 0.5 <= cosine(u, f_hi[:3])
    fs = [f_lo, f_hi] * 4
    seq = [arb.step(u, f).executed for f in fs]
    assert seq == [Executed.PAUSED] * 4 + [Executed.USER] * 4


def test_a_noisy_but_persisting_push_counts_as_the_same_input():
    # successive inputs 0.7 apart in cosine (noise), each within 0.8 of the running mean
    arb = Arbiter(ArbitrationConfig(pause_s=0.15), control_dt=0.05)  # 3 paused steps
    us = [np.array([0, 0.3, -1.0]), np.array([0, -0.3, -1.0])] * 3
    from ilsa.arbitration import cosine
    assert cosine(us[0], us[1]) < 0.85
    seq = [arb.step(u, AF_X).executed for u in us]
    assert seq == [Executed.PAUSED] * 3 + [Executed.USER] * 3


def test_during_an_override_the_robot_resumes_once_the_window_agrees():
    arb = Arbiter(ArbitrationConfig(pause_s=0.1), control_dt=0.05)  # 2 paused steps, window 2
    u = np.array([0.0, 1.0, 0.0])
    away = np.array([1.0, 0.0, 0, 0, 0, 0])  # cos 0
    along = np.array([0.0, 1.0, 0, 0, 0, 0])  # cos 1
    seq = [arb.step(u, f).executed for f in (away, away, away, along, along)]
    # window mean of a_f after the 4th step: (0.5, 0.5, 0) -> cos 0.707 >= 0.5: resumes
    assert seq == [Executed.PAUSED, Executed.PAUSED, Executed.USER, Executed.ROBOT, Executed.ROBOT]


def test_a_crawling_proposal_in_the_users_direction_counts_as_no_translation():
    arb = Arbiter(ArbitrationConfig(pause_s=0.05), control_dt=0.05)  # 1 paused step
    u = np.array([-0.5, 0.0, 0.0])
    crawl = np.array([-0.03, -0.01, 0.0, 0, 0, 0])  # same direction, 3% of full speed (< 0.25)
    d = arb.step(u, crawl)
    assert d.executed == Executed.PAUSED and d.cosine == 0.0
    d = arb.step(u, crawl)
    assert d.executed == Executed.USER
    np.testing.assert_allclose(d.action[:3], USER_SPEED * u, rtol=1e-6)
    # a proposal at the threshold moves
    arb.reset()
    assert arb.step(u, np.array([-0.25, 0, 0, 0, 0, 0])).executed == Executed.ROBOT


def test_a_persisting_override_alternates_obeyed_and_stopped_stretches():
    # released code: 0.3 s of the user's input, then 0.4 s stopped, while the user keeps disagreeing
    arb = Arbiter(ArbitrationConfig(pause_s=0.1, obey_s=0.15, repause_s=0.1), control_dt=0.05)
    down = np.array([0.0, 0.0, -1.0])
    seq = [arb.step(down, AF_X).executed for _ in range(12)]
    P, U = Executed.PAUSED, Executed.USER
    assert seq == [P, P, U, U, U, P, P, U, U, U, P, P]


def test_obey_s_zero_gives_one_continuous_override():
    arb = Arbiter(ArbitrationConfig(pause_s=0.1, obey_s=0.0), control_dt=0.05)
    down = np.array([0.0, 0.0, -1.0])
    seq = [arb.step(down, AF_X).executed for _ in range(30)]
    assert seq == [Executed.PAUSED] * 2 + [Executed.USER] * 28


def test_bad_arbitration_values_raise():
    with pytest.raises(ConfigError, match="threshold must be in"):
        ArbitrationConfig(threshold=2.0)
    with pytest.raises(ConfigError, match="still must be in"):
        ArbitrationConfig(still=0.0)
    with pytest.raises(ConfigError, match="obey_s and repause_s"):
        ArbitrationConfig(obey_s=-1.0)
    with pytest.raises(ConfigError, match="control_dt"):
        Arbiter(control_dt=0.0)

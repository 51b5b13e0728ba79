import numpy as np
import pytest

from ilsa.arbitration import Arbiter, ArbitrationConfig
from ilsa.exceptions import ConfigError
from ilsa.records import Executed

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
    np.testing.assert_allclose(d.action, [0, 0, -0.8, 0, 0, 0])  # user translation, no rotation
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


def test_policy_without_translation_is_followed():
    arb = Arbiter(control_dt=0.05)
    d = arb.step(np.array([0, 0, -1.0]), np.array([0, 0, 0, -1.0, 0, 0]))
    assert d.executed == Executed.ROBOT and d.cosine == 1.0


def test_bad_arbitration_values_raise():
    with pytest.raises(ConfigError, match="threshold must be in"):
        ArbitrationConfig(threshold=2.0)
    with pytest.raises(ConfigError, match="control_dt"):
        Arbiter(control_dt=0.0)

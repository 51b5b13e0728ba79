"""A coordinator's review of the withdrawal, the questionnaire resume and the keyboard terminal:
what a session must do when a withdrawal is recorded from another terminal while it runs, and how
a keyboard session gives a terminal that a killed session left blind back before its first prompt."""

from __future__ import annotations

import pytest

from study import session as sess
from study.management import record_deviation

from .test_commands import StillKeyboard
from .test_state_robustness import enrol, init_teleop_study


def test_a_withdrawal_recorded_while_the_prompt_waits_starts_no_trial(tmp_path, monkeypatch):
    """The withdrawal comes from a second terminal while the between-trials prompt waits; the
    coordinator then presses Enter: no trial may start for the participant who withdrew."""
    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: StillKeyboard())
    d = init_teleop_study(tmp_path, timeout=0.5)
    (pid,) = enrol(d, 1)

    def prompt(_text):  # the other terminal records the withdrawal, then Enter is pressed here
        record_deviation(d, pid, "no longer wishes to take part", kind="withdrawal")
        return ""

    with pytest.raises(sess.SessionInterrupted, match=f"{pid} withdrew from the study") as e:
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", prompt=prompt, quiet=True))
    assert e.value.exit_code == 0
    assert not list(d.rglob("trial*.mcap"))  # no trial ran after the withdrawal


def test_a_withdrawal_recorded_during_the_last_trial_asks_no_questionnaire(tmp_path, monkeypatch):
    d = init_teleop_study(tmp_path, timeout=0.5)
    (pid,) = enrol(d, 1)

    class WithdrawsInTrial2(StillKeyboard):
        trials = 0

        def reset(self, task, layout, condition, control_dt, rng=None):
            type(self).trials += 1
            if self.trials == 2:  # recorded from another terminal while trial 2 runs
                record_deviation(d, pid, "asked to stop", kind="withdrawal")

    monkeypatch.setattr(sess, "make_operator", lambda kind, seed: WithdrawsInTrial2())

    def likert(item, prompt):
        raise AssertionError(f"a withdrawn participant was asked {item}")

    with pytest.raises(sess.SessionInterrupted, match=f"{pid} withdrew from the study") as e:
        sess.run_session(d, pid, sess.SessionOptions(operator="keyboard", prompt=lambda _t: "", likert_ask=likert,
                                                     quiet=True))
    assert e.value.exit_code == 0
    assert len(list(d.rglob("trial*.mcap"))) == 2  # both trials kept as recorded
    assert not list(d.rglob("questionnaires/*"))


def test_a_terminal_left_in_cbreak_by_a_killed_session_is_in_line_mode_for_the_first_prompt():
    """kill -9 mid-trial leaves the terminal in cbreak mode. The resumed session's first prompt
    (Enter / d / q, a deviation's note, or the questionnaire) must not be typed blind with no line
    editing (a backspace went into the answer as '\\x7f'): the session calls the operator's close()
    before every prompt, and that gives the terminal back in line mode with echo."""
    import os
    import termios
    import tty

    from ilsa.operators.keyboard import KeyboardOperator

    master, slave = os.openpty()
    try:
        tty.setcbreak(slave)  # what the killed session left
        op = KeyboardOperator(fd=slave, realtime=False, status=False)
        op.close()  # as `_between_trials` does before its prompt, no trial run yet
        lflag = termios.tcgetattr(slave)[3]
        assert lflag & termios.ICANON and lflag & termios.ECHO
        before = termios.tcgetattr(slave)
        op.close()  # a terminal in line mode is left as it is
        assert termios.tcgetattr(slave) == before
    finally:
        os.close(slave)
        os.close(master)

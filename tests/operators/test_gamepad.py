"""The gamepad operator: the paper's stick mapping, and clear errors without pygame or a gamepad.
pygame is an optional extra, so a small stand-in module replaces it where a device is needed."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from ilsa.exceptions import OperatorError
from ilsa.operators import GamepadOperator
from ilsa.operators.gamepad import GamepadConfig, sticks_to_axes
from ilsa.robot import Observation, StepEvents


def _fake_pygame(n_joysticks: int, axes=(0.0, 0.0, 0.0, 0.0, 0.0), buttons=None):
    pg = types.ModuleType("pygame")
    state = {"axes": list(axes), "buttons": dict(buttons or {}), "events": []}

    class error(RuntimeError):  # pygame.error
        pass

    class Joystick:  # as pygame 2's: after quit() the device is let go and reads raise pygame.error
        def __init__(self, i):
            self.i, self.open = i, False

        def init(self):
            self.open = True

        def quit(self):
            self.open = False

        def get_init(self):
            return self.open

        def get_axis(self, k):
            if not self.open:
                raise error("Joystick not initialized")
            return state["axes"][k]

        def get_button(self, k):
            if not self.open:
                raise error("Joystick not initialized")
            return state["buttons"].get(k, 0)

        def get_instance_id(self):
            return 100 * state.get("plugged", 1) + self.i

        def get_name(self):
            return "Fake Pad"

    def get_events():
        events, state["events"] = state["events"], []
        return events

    pg.init = lambda: None
    pg.error = error
    pg.joystick = types.SimpleNamespace(init=lambda: None, get_count=lambda: n_joysticks, Joystick=Joystick)
    pg.event = types.SimpleNamespace(pump=lambda: None, get=get_events)
    pg.JOYDEVICEREMOVED = 0x606  # SDL_JOYDEVICEREMOVED
    return pg, state


def test_without_pygame_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` raise ImportError
    with pytest.raises(OperatorError) as e:
        GamepadOperator()
    assert str(e.value) == ("the gamepad operator needs pygame, which is not installed; "
                            "install it with: pip install 'ilsa-study[gamepad]'")


def test_without_a_gamepad_the_error_says_none_was_found(monkeypatch):
    pg, _ = _fake_pygame(0)
    monkeypatch.setitem(sys.modules, "pygame", pg)
    with pytest.raises(OperatorError) as e:
        GamepadOperator()
    assert str(e.value) == ("no gamepad found: connect one (SDL saw 0 joysticks) or use "
                            "--operator keyboard / --operator sim")


def test_a_gamepad_index_beyond_those_present_is_named(monkeypatch):
    pg, _ = _fake_pygame(1)
    monkeypatch.setitem(sys.modules, "pygame", pg)
    with pytest.raises(OperatorError, match="gamepad index 2 is out of range; SDL sees 1 gamepad\\(s\\): valid indices 0..0"):
        GamepadOperator(GamepadConfig(index=2))


def test_left_stick_drives_x_y_and_right_stick_z_with_the_dead_zone():
    # SDL: up and left are negative. Push left stick up-left, right stick down, one axis in the dead zone.
    trans, rot = sticks_to_axes(lx=-0.6, ly=-0.8, rx=0.2, ry=0.5, rotation_mode=False)
    np.testing.assert_allclose(trans, [0.8, 0.6, -0.5])
    np.testing.assert_array_equal(rot, 0.0)
    trans, rot = sticks_to_axes(lx=-0.6, ly=0.1, rx=0.9, ry=0.0, rotation_mode=True)
    np.testing.assert_array_equal(trans, 0.0)
    np.testing.assert_allclose(rot, [0.6, 0.0, -0.9])


def test_buttons_toggle_on_the_press_not_while_held(monkeypatch):
    pg, state = _fake_pygame(1, axes=(0.0, -1.0, 0.0, 0.0, 0.0))
    monkeypatch.setitem(sys.modules, "pygame", pg)
    op = GamepadOperator(realtime=False)
    op.reset(None, None, "teleop", 0.05)
    obs = Observation(0.0, np.zeros(3), np.zeros(3), 0.0, {}, 0)
    state["buttons"] = {0: 1}
    a = op.act(obs, StepEvents(), None)
    b = op.act(obs, StepEvents(), None)  # still held: no second toggle
    state["buttons"] = {1: 1}
    c = op.act(obs, StepEvents(), None)
    assert (a.gripper_toggle, b.gripper_toggle, c.gripper_toggle) == (True, False, False)
    np.testing.assert_allclose(a.translation, [1.0, 0.0, 0.0])
    assert c.rotation_mode and not a.rotation_mode
    np.testing.assert_allclose(c.rotation, [0.0, 1.0, 0.0])  # left stick up -> pitch in rotation mode


OBS = Observation(0.0, np.zeros(3), np.zeros(3), 0.0, {}, 0)


def _pad(monkeypatch, n: int = 1, index: int = 0):
    """A GamepadOperator on a stand-in pygame with `n` pads, the left stick pushed fully up."""
    pg, state = _fake_pygame(n, axes=(0.0, -1.0, 0.0, 0.0, 0.0))
    monkeypatch.setitem(sys.modules, "pygame", pg)
    return GamepadOperator(GamepadConfig(index=index), realtime=False), pg, state


def _removed(pg, instance: int):
    return types.SimpleNamespace(type=pg.JOYDEVICEREMOVED, instance_id=instance)


def test_a_gamepad_unplugged_mid_trial_stops_it_with_its_name_not_a_silent_stick(monkeypatch):
    # SDL reads a removed gamepad's sticks as 0: the trial ran on without input until its time-out
    op, pg, state = _pad(monkeypatch, n=2, index=1)
    op.reset(None, None, "teleop", 0.05)
    motion = types.SimpleNamespace(type=0x600)  # an axis event: only taken off the queue
    state["events"] = [motion, _removed(pg, 100)]  # the other pad
    np.testing.assert_allclose(op.act(OBS, StepEvents(), None).translation, [1.0, 0.0, 0.0])
    assert state["events"] == []  # the queue is drained every step, so it never fills and drops a removal
    state["events"] = [_removed(pg, 101)]
    with pytest.raises(OperatorError) as e:
        op.act(OBS, StepEvents(), None)
    assert str(e.value) == "the gamepad (Fake Pad, index 1) was disconnected; reconnect it"


def test_a_gamepad_closed_between_trials_is_opened_again_for_the_next(monkeypatch):
    # the session closes the operator before every trial (to give the terminal back); pygame 2's
    # Joystick.quit() lets the device go, so trial 2 raised pygame.error "Joystick not initialized"
    op, pg, state = _pad(monkeypatch)
    for _ in range(2):
        op.close()
        op.reset(None, None, "teleop", 0.05)
        np.testing.assert_allclose(op.act(OBS, StepEvents(), None).translation, [1.0, 0.0, 0.0])
    op._js.quit()  # SDL lets the device go mid-trial
    with pytest.raises(OperatorError) as e:
        op.act(OBS, StepEvents(), None)
    assert str(e.value) == "the gamepad (Fake Pad, index 0) failed: Joystick not initialized; reconnect it"


def test_a_gamepad_plugged_in_again_between_trials_is_followed_under_its_new_instance(monkeypatch):
    # unplugged and plugged in again while closed between trials: SDL gives it a new instance id and
    # queues the old one's removal, which must neither fail the next trial nor hide a later unplug
    op, pg, state = _pad(monkeypatch)
    op.close()
    state["events"] = [_removed(pg, 100)]  # the old one
    state["plugged"] = 2  # plugged in again: instance 200
    op.reset(None, None, "teleop", 0.05)
    np.testing.assert_allclose(op.act(OBS, StepEvents(), None).translation, [1.0, 0.0, 0.0])
    state["events"] = [_removed(pg, 200)]
    with pytest.raises(OperatorError, match="was disconnected"):
        op.act(OBS, StepEvents(), None)

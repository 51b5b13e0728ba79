"""Gamepad operator (SDL through pygame; `pip install 'ilsa-study[gamepad]'`), with the paper's
mapping (§III-B): one stick commands x/y, the other z; buttons toggle the gripper and rotation mode.

Default mapping (an Xbox-style pad as SDL reports it):
- left stick up/down -> +x/-x (forward/back), left stick left/right -> +y/-y;
- right stick up/down -> +z/-z;
- in rotation mode: left stick left/right -> roll, left stick up/down -> pitch, right stick -> yaw;
- button A (0): gripper toggle; button B (1): rotation mode toggle; Back (6): quit.
Stick axes with |value| < 0.25 read as 0 (`ilsa.operators.base.DEAD_ZONE`, the released code).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ilsa.exceptions import ConfigError, OperatorError
from ilsa.operators.base import DEAD_ZONE, UserInput, apply_dead_zone

if TYPE_CHECKING:
    from ilsa.records import StepRecord
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import Layout, TaskSpec


@dataclass(frozen=True)
class GamepadConfig:
    """Axis and button numbers as SDL reports them, and the dead zone."""

    index: int = 0  # which gamepad, 0 = the first one SDL finds
    left_x: int = 0  # left stick horizontal axis (right = +1)
    left_y: int = 1  # left stick vertical axis (down = +1)
    right_y: int = 4  # right stick vertical axis (down = +1); 3 on some pads
    right_x: int = 3  # right stick horizontal axis
    button_gripper: int = 0  # A
    button_rotation: int = 1  # B
    button_quit: int = 6  # Back / View
    dead_zone: float = DEAD_ZONE  # released code

    def __post_init__(self) -> None:
        if not 0.0 <= self.dead_zone < 1.0:
            raise ConfigError(f"gamepad dead_zone must be in [0, 1), got {self.dead_zone}")


def _import_pygame() -> Any:
    # without this, importing pygame prints its banner ("pygame 2.6.1 ... Hello from the pygame
    # community") on standard output, before anything the session says
    try:
        with _environ_defaults({"PYGAME_HIDE_SUPPORT_PROMPT": "1"}):
            import pygame  # type: ignore[import-not-found]
    except ImportError:
        raise OperatorError("the gamepad operator needs pygame, which is not installed; "
                            "install it with: pip install 'ilsa-study[gamepad]'") from None
    return pygame


@contextlib.contextmanager
def _quiet_sdl() -> Iterator[None]:
    """SDL's dummy drivers for `pygame.init()`, which print nothing on a machine without a
    display or a sound card: the gamepad opens no window and plays no sound (SDL reads the pad
    without either), and probing them printed "error: XDG_RUNTIME_DIR is invalid ..." (Wayland),
    which read as the session's error, and "ALSA lib ... Unknown PCM default". A driver set in the
    environment is kept; the environment is as it was afterwards."""
    with _environ_defaults({"SDL_AUDIODRIVER": "dummy", "SDL_VIDEODRIVER": "dummy"}):
        yield


@contextlib.contextmanager
def _environ_defaults(wanted: dict[str, str]) -> Iterator[None]:
    """The variables of `wanted` the environment does not set, set for the block only (what the
    session's later child processes inherit stays as it was)."""
    set_here = [k for k in wanted if k not in os.environ]
    for k in set_here:
        os.environ[k] = wanted[k]
    try:
        yield
    finally:
        for k in set_here:
            os.environ.pop(k, None)


def sticks_to_axes(lx: float, ly: float, rx: float, ry: float, rotation_mode: bool,
                   dead_zone: float = DEAD_ZONE) -> tuple[np.ndarray, np.ndarray]:
    """Raw stick values (SDL: right and down positive) -> (translation (3,), rotation (3,)).

    Translation: x = -ly (push forward), y = -lx (push left), z = -ry (push up); rotation mode:
    roll = -lx, pitch = -ly, yaw = -rx. The dead zone is applied per axis.
    """
    raw = apply_dead_zone(np.array([lx, ly, rx, ry], dtype=float), dead_zone)
    lx, ly, rx, ry = raw
    if rotation_mode:
        return np.zeros(3), np.array([-lx, -ly, -rx]) + 0.0
    return np.array([-ly, -lx, -ry]) + 0.0, np.zeros(3)


class GamepadOperator:
    """Polls a gamepad once per control step and paces `act` to real time."""

    kind = "gamepad"

    def __init__(self, config: GamepadConfig | None = None, realtime: bool = True) -> None:
        self.config = config or GamepadConfig()
        self.realtime = realtime
        pg = _import_pygame()
        self._pg = pg
        with _quiet_sdl():
            pg.init()
            pg.joystick.init()
        n = pg.joystick.get_count()
        if n == 0:
            raise OperatorError("no gamepad found: connect one (SDL saw 0 joysticks) or use "
                                "--operator keyboard / --operator sim")
        if not 0 <= self.config.index < n:
            raise OperatorError(f"gamepad index {self.config.index} is out of range; SDL sees {n} "
                                f"gamepad(s): valid indices 0..{n - 1}")
        self._js = pg.joystick.Joystick(self.config.index)
        self._js.init()
        self._name, self._instance = self._identity()
        self._buttons: dict[int, bool] = {}
        self._mode = False
        self._dt = 0.05
        self._deadline = 0.0

    def reset(self, task: TaskSpec, layout: Layout, condition: str, control_dt: float,
              rng: np.random.Generator | None = None) -> None:
        self._dt = float(control_dt)
        self._mode = False
        self._buttons = {}
        try:
            if not self._js.get_init():  # `close` between trials let the device go (the session
                # gives the terminal back before every trial). Events queued meanwhile are about
                # the pad as it was (unplugged and plugged in again: a new instance), so they go
                self._pg.event.get()
                self._js.init()
                self._name, self._instance = self._identity()
        except self._pg.error as e:
            raise OperatorError(f"the gamepad ({self._name}, index {self.config.index}) cannot be opened "
                                f"again: {e}; reconnect it") from None
        self._check_attached()
        self._deadline = time.monotonic() + self._dt

    def _identity(self) -> tuple[str, int | None]:
        """The open pad's name and SDL instance id (a pad plugged in again gets a new one)."""
        js = self._js
        return (str(js.get_name()) if hasattr(js, "get_name") else "gamepad",
                js.get_instance_id() if hasattr(js, "get_instance_id") else None)

    def _check_attached(self) -> None:
        """Take SDL's pending events (the sticks and buttons are read as states, so none is needed;
        a queue left to fill would drop new events, a removal among them) and raise OperatorError if
        this gamepad was disconnected: SDL reads a removed gamepad's sticks as 0, so the trial would
        otherwise run on, without input, to its time-out."""
        pg = self._pg
        removed = getattr(pg, "JOYDEVICEREMOVED", None)
        for ev in pg.event.get():
            if removed is not None and ev.type == removed and getattr(ev, "instance_id", None) == self._instance:
                raise OperatorError(f"the gamepad ({self._name}, index {self.config.index}) was disconnected; "
                                    "reconnect it")

    def _pressed(self, button: int) -> bool:
        """True on the step a button goes down (edge, not level)."""
        down = bool(self._js.get_button(button))
        was = self._buttons.get(button, False)
        self._buttons[button] = down
        return down and not was

    def act(self, obs: Observation, events: StepEvents, last: StepRecord | None) -> UserInput:
        c = self.config
        self._check_attached()
        try:
            if self._pressed(c.button_rotation):
                self._mode = not self._mode
            toggle = self._pressed(c.button_gripper)
            quit_ = self._pressed(c.button_quit)
            a = self._js.get_axis
            trans, rot = sticks_to_axes(a(c.left_x), a(c.left_y), a(c.right_x), a(c.right_y),
                                        self._mode, c.dead_zone)
        except self._pg.error as e:  # SDL let the device go ("Joystick not initialized")
            raise OperatorError(f"the gamepad ({self._name}, index {self.config.index}) failed: {e}; "
                                "reconnect it") from None
        if self.realtime:
            wait = self._deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
                self._deadline += self._dt
            else:
                self._deadline = time.monotonic() + self._dt
        return UserInput(translation=trans, rotation=rot, rotation_mode=self._mode,
                         gripper_toggle=toggle, quit=quit_)

    def close(self) -> None:
        try:
            self._js.quit()
        except Exception:
            pass

"""Operators, looked up by name: `make_operator("sim", profile=..., rng=...)`.

| name       | class                  | for                                                        |
|------------|------------------------|------------------------------------------------------------|
| `sim`      | `SimulatedParticipant` | simulated studies (seeded stand-in for a person)           |
| `keyboard` | `KeyboardOperator`     | a person at a plain terminal (also under tmux)             |
| `gamepad`  | `GamepadOperator`      | a person with a gamepad (pygame, `pip install .[gamepad]`) |
"""

from __future__ import annotations

from typing import Any

from ilsa.operators.base import DEAD_ZONE, Operator, UserInput, apply_dead_zone
from ilsa.operators.gamepad import GamepadConfig, GamepadOperator
from ilsa.operators.keyboard import KeyboardOperator
from ilsa.operators.simulated import Experience, ParticipantProfile, SimulatedParticipant
from ilsa.registry import Registry

OPERATORS: Registry[type] = Registry("operator")
OPERATORS.register("sim", SimulatedParticipant)
OPERATORS.register("keyboard", KeyboardOperator)
OPERATORS.register("gamepad", GamepadOperator)


def make_operator(name: str, **kwargs: Any) -> Operator:
    """A new operator by registry name; an unknown name raises `UnknownNameError` listing the
    valid ones. `kwargs` go to the class (e.g. `profile=`, `rng=` for `sim`)."""
    return OPERATORS.get(name)(**kwargs)


__all__ = [
    "DEAD_ZONE", "OPERATORS", "Experience", "GamepadConfig", "GamepadOperator", "KeyboardOperator",
    "Operator", "ParticipantProfile", "SimulatedParticipant", "UserInput", "apply_dead_zone",
    "make_operator",
]

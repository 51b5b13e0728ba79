"""The study conditions, looked up by name: `get_condition("ilsa")`.

| name     | policy | updated after each trial | what the user commands                                   |
|----------|--------|--------------------------|----------------------------------------------------------|
| `teleop` | no     | no                       | translation (sticks), rotation in rotation mode, gripper |
| `ilsa`   | yes    | yes (paper §III-D, §IV-C) | 3-D translation; a_f drives translation and orientation  |
| `static` | yes    | no (the pretrained policy, paper §IV-C group 2) | as `ilsa`                         |

In both shared-autonomy conditions rotation commanded directly by the user (rotation mode) bypasses
the policy, and the gripper is toggled by a button (paper §III-B).
"""

from __future__ import annotations

from dataclasses import dataclass

from ilsa.registry import Registry


@dataclass(frozen=True)
class Condition:
    """One study condition."""

    name: str
    uses_policy: bool  # a_f from the policy, under the arbitration rule, drives the robot
    updated_after_trial: bool  # the policy is fine-tuned after every trial
    description: str


CONDITIONS: Registry[Condition] = Registry("condition")
CONDITIONS.register("teleop", Condition(
    "teleop", uses_policy=False, updated_after_trial=False,
    description="pure teleoperation: the sticks command translation, or rotation in rotation mode"))
CONDITIONS.register("ilsa", Condition(
    "ilsa", uses_policy=True, updated_after_trial=True,
    description="ILSA: shared autonomy whose policy is fine-tuned after every trial"))
CONDITIONS.register("static", Condition(
    "static", uses_policy=True, updated_after_trial=False,
    description="static shared autonomy: the pretrained policy, never updated"))


def get_condition(name: str) -> Condition:
    """The condition called `name`; an unknown name raises `UnknownNameError` listing the valid ones."""
    return CONDITIONS.get(name)

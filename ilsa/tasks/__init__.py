"""Task specifications, looked up by name: `get_task("cereal")`, `get_task("pill")`."""

from ilsa.registry import Registry
from ilsa.tasks.base import Layout, Phase, Progress, TaskSpec, WorldState
from ilsa.tasks.cereal import CerealTask
from ilsa.tasks.pill import PillTask

TASKS: Registry[type[TaskSpec]] = Registry("task")
TASKS.register("cereal", CerealTask)
TASKS.register("pill", PillTask)


def get_task(name: str) -> TaskSpec:
    """A fresh task spec by name; an unknown name raises `UnknownNameError` listing the valid ones."""
    return TASKS.get(name)()


__all__ = ["TASKS", "Layout", "Phase", "Progress", "TaskSpec", "WorldState", "get_task"]

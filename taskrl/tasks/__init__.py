"""Task families: envs whose reward is parameterised by a task vector z."""

from __future__ import annotations

from collections.abc import Callable

from taskrl.errors import TaskRLError
from taskrl.tasks.base import TaskFamily
from taskrl.tasks.point import PointReacher, PointTrajectory

TASK_FAMILIES: dict[str, Callable[[], TaskFamily]] = {
    "PointTrajectory": PointTrajectory,
    "PointReacher": PointReacher,
}


def make_family(name: str) -> TaskFamily:
    """Build a task family by name; unknown names list the valid ones."""
    if name not in TASK_FAMILIES:
        raise TaskRLError(f"unknown env {name!r}; valid: {', '.join(sorted(TASK_FAMILIES))}")
    return TASK_FAMILIES[name]()


__all__ = ["TASK_FAMILIES", "PointReacher", "PointTrajectory", "TaskFamily", "make_family"]

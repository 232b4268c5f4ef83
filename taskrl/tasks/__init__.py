"""Task families and envs, registered by name in :data:`taskrl.registry.TASK_FAMILIES`.

Env names are ``Name[:key=value,...]`` for every trainer (:mod:`taskrl.tasks.registry`).
The MuJoCo and Meta-World modules import only when one of their envs is made.
"""

from __future__ import annotations

import importlib
from typing import Any

from taskrl.registry import TASK_FAMILIES
from taskrl.tasks.base import TaskFamily, TaskStructure, task_structure
from taskrl.tasks.point import PointReacher, PointTrajectory
from taskrl.tasks.registry import make_env, make_family


class LazyFactory:
    """``module.attr(**options)``, importing ``module`` on first use (keeps ``import taskrl``
    light); :meth:`target` is the class, whose type hints type the env-name options."""

    def __init__(self, module: str, attr: str, **fixed: Any) -> None:
        self.module, self.attr, self.fixed = module, attr, fixed
        self.__doc__ = f"{module}.{attr}"

    def target(self) -> Any:
        return getattr(importlib.import_module(self.module), self.attr)

    def __call__(self, **options: Any) -> Any:
        return self.target()(**self.fixed, **options)


TASK_FAMILIES.register("PointTrajectory", PointTrajectory, relabelable=True,
                       description="point mass: follow a weighted trajectory (thesis 001 §3.6)")
TASK_FAMILIES.register("PointReacher", PointReacher, relabelable=True,
                       description="point mass: reach a goal, avoid an obstacle (thesis 001 §3.6)")
TASK_FAMILIES.register("CueRecall", LazyFactory("taskrl.tasks.memory", "CueRecall"),
                       description="memory sanity task: recall the step-0 cue at the last step")
TASK_FAMILIES.register("PointMass", LazyFactory("taskrl.tasks.point_mass", "PointMass"),
                       description="kinematic 2-D point: toy task of DIAYN, Option-Critic, HIRO")
for _name in ("SnakeGather", "AntGather"):
    TASK_FAMILIES.register(_name, LazyFactory("taskrl.tasks.gather", _name),
                           description=f"{_name[:-6]} Gather: apples and bombs, lidar "
                                       "(thesis 001 §2.6)")
for _name in ("HopperBlock", "HalfCheetahBlock"):
    TASK_FAMILIES.register(_name, LazyFactory("taskrl.tasks.block", _name),
                           description=f"{_name[:-5]} with walls to jump (thesis 001 §2.6)")
TASK_FAMILIES.register(
    "HalfCheetahMultiObjective",
    LazyFactory("taskrl.tasks.halfcheetah_mo", "HalfCheetahMultiObjective"), relabelable=True,
    description="HalfCheetah: weights on velocity, control, height, spin (thesis 001 §3.6)")
TASK_FAMILIES.register(
    "AntDirection", LazyFactory("taskrl.tasks.ant_direction", "AntDirection"), relabelable=True,
    description="Ant: run in direction theta (thesis 001 §3.6)")
TASK_FAMILIES.register(
    "Fetch", LazyFactory("taskrl.tasks.fetch", "FetchEnergySafety"), relabelable=True,
    description="Fetch reach with energy and safety terms (thesis 001 §3.6)")
TASK_FAMILIES.register(
    "FetchReachGoal", LazyFactory("taskrl.tasks.fetch", "FetchReachGoal"), relabelable=True,
    description="FetchReach-v4 as a family: z = goal, sparse reward (HER vs SB3)")
for _name in ("ML10", "ML45"):
    TASK_FAMILIES.register(
        _name, LazyFactory("taskrl.tasks.metaworld.instruction", "InstructionEpisodeEnv",
                           benchmark=_name),
        description=f"Meta-World {_name} instruction episodes (thesis 003 §4.2)")
TASK_FAMILIES.register(
    "ML1", LazyFactory("taskrl.tasks.metaworld.instruction", "InstructionEpisodeEnv",
                       benchmark="ML1"), example="ML1:task=reach-v3",
    description="Meta-World ML1 instruction episodes: one class (task=reach-v3), hidden goals")




__all__ = ["TASK_FAMILIES", "LazyFactory", "PointReacher", "PointTrajectory", "TaskFamily",
           "TaskStructure", "make_env", "make_family", "task_structure"]

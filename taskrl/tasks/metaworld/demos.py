"""Scripted demonstrations for instruction phases (thesis 003, §4.4 and appendix C).

A Meta-World scripted policy (``metaworld.policies``) controls the robot on the
goal-observable copy of the episode's task (same class, same ``rand_vec``; see
:mod:`taskrl.tasks.metaworld.benchmark`): the policies read the goal from ``obs[36:39]`` and
fail when it is hidden (docs/originals.md, "Meta-World today"). The policy acts at every env step
(no action repeat); of the observations ``o_0 … o_T`` every ``every``-th is kept
(``o_0, o_k, o_2k, …``, k = 5 as in appendix C) and the last one ``o_T`` is appended when
``T`` is not a multiple of k, so the demonstration always ends on its final state.

**What is shown.** §4.4: "The observations during this phase contain the same type of
information as during the trial phase". Trial observations have the goal hidden (zeros in
``obs[36:39]``), so the shown frames have their goal entries zeroed too (``show_goal=False``,
the default); the goal is then only conveyed by what the demonstration does. ``show_goal=True``
keeps the goal entries (an easier variant, not the thesis's).

**Length.** By default the demonstration stops at the first success (``stop_on_success``) or at
the env's ``max_path_length`` (500 in v3). Appendix C's demonstrations had a fixed 40 frames
(200 steps, k = 5); ``max_steps=200, stop_on_success=False`` reproduces that.

**Failures.** :func:`check_scripted_policies` runs the policies on many goals and reports the
tasks whose policy fails; the instruction env retries a failed demonstration with another goal
instead of training on it (see :mod:`taskrl.tasks.metaworld.instruction`).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taskrl.tasks.metaworld.benchmark import (
    GOAL_SLICE,
    MetaWorldBenchmark,
    goal_observable_task,
)

__all__ = [
    "Demo",
    "ScriptedPolicyReport",
    "TaskDemoStats",
    "check_scripted_policies",
    "policy_class_name",
    "run_demo",
    "scripted_policy",
]

_POLICY_NAME_EXCEPTIONS = {"peg-insert-side-v3": "SawyerPegInsertionSideV3Policy"}


def policy_class_name(task_name: str) -> str:
    """``"button-press-topdown-v3"`` → ``"SawyerButtonPressTopdownV3Policy"``."""
    if task_name in _POLICY_NAME_EXCEPTIONS:
        return _POLICY_NAME_EXCEPTIONS[task_name]
    return "Sawyer" + "".join(part.capitalize() for part in task_name.split("-")) + "Policy"


def scripted_policy(task_name: str) -> Any:
    """A fresh scripted policy object for a Meta-World v3 task (``get_action(obs)``)."""
    from metaworld import policies

    return getattr(policies, policy_class_name(task_name))()


@dataclass(frozen=True)
class Demo:
    """One demonstration: ``frames: (n, 39)`` float32 shown one per instruction step."""

    frames: np.ndarray
    success: bool
    steps: int
    """Env steps the scripted policy took (``T``)."""
    steps_to_success: int | None
    """Env steps until the first ``info["success"]`` (None when it never succeeded)."""


def run_demo(
    env: Any,
    task: Any,
    policy: Any,
    *,
    every: int = 5,
    max_steps: int | None = None,
    stop_on_success: bool = True,
    show_goal: bool = False,
    already_observable: bool = False,
) -> Demo:
    """Roll ``policy`` on ``env`` (the goal-observable copy) for ``task`` (thesis 003, §4.4).

    ``task`` is the trial's (goal-hidden) task; it is made goal-observable here unless
    ``already_observable``. Keeps ``o_0, o_k, …`` (+ the final observation), see module doc.
    """
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    env.set_task(task if already_observable else goal_observable_task(task))
    obs, _ = env.reset()
    limit = int(env.max_path_length if max_steps is None else min(max_steps, env.max_path_length))
    observations = [obs]
    first_success: int | None = None
    with warnings.catch_warnings():
        # the policies' ``move`` warns when a gain saturates; Meta-World clips anyway
        warnings.simplefilter("ignore")
        for t in range(1, limit + 1):
            obs, _, _, truncated, info = env.step(policy.get_action(observations[-1]))
            observations.append(obs)
            if first_success is None and info["success"]:
                first_success = t
                if stop_on_success:
                    break
            if truncated:
                break
    steps = len(observations) - 1
    keep = list(range(0, steps + 1, every))
    if keep[-1] != steps:
        keep.append(steps)
    frames = np.asarray([observations[i] for i in keep], dtype=np.float32)
    if not show_goal:
        frames[:, GOAL_SLICE] = 0.0
    return Demo(frames, first_success is not None, steps, first_success)


@dataclass
class TaskDemoStats:
    """Scripted-policy outcomes of one task class over several goals."""

    episodes: int = 0
    successes: int = 0
    steps_to_success: list[int] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else float("nan")

    @property
    def median_steps(self) -> float:
        return float(np.median(self.steps_to_success)) if self.steps_to_success else float("nan")


@dataclass
class ScriptedPolicyReport:
    """:func:`check_scripted_policies`' result: per task class, split and outcomes."""

    benchmark: str
    per_task: dict[str, TaskDemoStats]
    split_of: dict[str, str]

    @property
    def failing_tasks(self) -> list[str]:
        """Tasks whose scripted policy failed at least once."""
        return [n for n, s in self.per_task.items() if s.successes < s.episodes]

    def always_failing(self) -> list[str]:
        """Tasks whose scripted policy never succeeded (unusable, appendix C's situation)."""
        return [n for n, s in self.per_task.items() if s.episodes and s.successes == 0]

    def summary(self) -> str:
        lines = [f"{self.benchmark}: scripted policies on the goal-observable copy"]
        for n, s in self.per_task.items():
            lines.append(
                f"  {self.split_of[n]:5s} {n:30s} {s.successes}/{s.episodes} succeeded,"
                f" median {s.median_steps:.0f} steps"
            )
        failing = self.failing_tasks
        lines.append(f"  failing: {', '.join(failing) if failing else 'none'}")
        return "\n".join(lines)


def check_scripted_policies(
    benchmark: MetaWorldBenchmark,
    n_episodes: int = 10,
    seed: int = 0,
    *,
    splits: Iterable[str] = ("train", "test"),
    max_steps: int | None = None,
) -> ScriptedPolicyReport:
    """Run every class's scripted policy on ``n_episodes`` goals of the benchmark (§4.4).

    Goals are drawn without replacement from each class's 50 tasks with ``seed``. Appendix C
    had to drop three v1 tasks whose scripted policy did not work; this check finds such tasks
    in the installed version instead of silently training on failed demonstrations.
    """
    rng = np.random.default_rng(seed)
    per_task: dict[str, TaskDemoStats] = {}
    split_of: dict[str, str] = {}
    for split in splits:
        for name in benchmark.split_classes(split):
            tasks = benchmark.tasks[split][name]  # type: ignore[index]
            picks = rng.choice(len(tasks), size=min(n_episodes, len(tasks)), replace=False)
            env, policy = benchmark.demo_env(name), scripted_policy(name)
            stats = TaskDemoStats()
            for i in picks:
                demo = run_demo(env, tasks[int(i)], policy, every=1, max_steps=max_steps)
                stats.episodes += 1
                if demo.success:
                    stats.successes += 1
                    assert demo.steps_to_success is not None
                    stats.steps_to_success.append(demo.steps_to_success)
            per_task[name] = stats
            split_of[name] = split
    return ScriptedPolicyReport(benchmark.name, per_task, split_of)

"""Episode collection for task-conditioned agents (thesis 001, Algorithm 3 lines 3-4)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from taskrl.data.trajectory import Trajectory
from taskrl.tasks.base import TaskFamily


class TaskConditionedPolicy(Protocol):
    def act(
        self, obs: np.ndarray, task: np.ndarray, rng: np.random.Generator | None = None,
        deterministic: bool = False,
    ) -> np.ndarray: ...


def collect_episode(
    env: TaskFamily, policy: TaskConditionedPolicy, z: np.ndarray, rng: np.random.Generator,
    deterministic: bool = False,
) -> tuple[Trajectory, float]:
    """Roll out ``policy`` on task ``z`` until the episode ends; returns (trajectory, return)."""
    env.set_task(z)
    obs, _ = env.reset()
    rows: dict[str, list] = {"obs": [], "actions": [], "next_obs": [], "terminated": []}
    total = 0.0
    while True:
        action = policy.act(obs[None], z[None], rng, deterministic)[0]
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows["obs"].append(obs)
        rows["actions"].append(np.clip(action, -1, 1))
        rows["next_obs"].append(next_obs)
        rows["terminated"].append(terminated)
        total += reward
        obs = next_obs
        if terminated or truncated:
            break
    traj = Trajectory(
        obs=np.asarray(rows["obs"], np.float32), actions=np.asarray(rows["actions"], np.float32),
        next_obs=np.asarray(rows["next_obs"], np.float32),
        terminated=np.asarray(rows["terminated"], bool), z=np.asarray(z, np.float32),
    )
    return traj, total


def evaluate_on_tasks(
    make_env: Callable[[], TaskFamily], policy: TaskConditionedPolicy, tasks: np.ndarray,
    envs: list[TaskFamily] | None = None,
) -> np.ndarray:
    """Undiscounted return of the deterministic policy (tanh of the mean) on each task.

    All tasks run in lockstep with one batched policy call per step. Returns ``(n_tasks,)``.
    """
    envs = envs if envs is not None else [make_env() for _ in tasks]
    obs = []
    for env, z in zip(envs, tasks, strict=True):
        env.set_task(z)
        obs.append(env.reset()[0])
    obs_arr = np.asarray(obs, np.float32)
    returns = np.zeros(len(tasks))
    alive = np.ones(len(tasks), bool)
    while alive.any():
        actions = policy.act(obs_arr, tasks, None, True)
        for i, env in enumerate(envs):
            if not alive[i]:
                continue
            o, r, term, trunc, _ = env.step(actions[i])
            returns[i] += r
            obs_arr[i] = o
            alive[i] = not (term or trunc)
    return returns

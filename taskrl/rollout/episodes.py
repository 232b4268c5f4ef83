"""The one episode / evaluation loop: lockstep episodes through a sampler or an env list.

:func:`run_episodes` plays whole episodes in lockstep (one batched policy call per step) on a
:class:`~taskrl.rollout.sampler.SharedMemorySampler` (e.g. with worker processes) or on a list
of envs stepped in this process, with per-episode reset seeds and reset options (``{"task": z}``
for task families, ``{"task_name": ..., "task_index": ...}`` for Meta-World evaluation), and
returns the undiscounted returns, lengths and end-of-episode records (Meta-World
``EpisodeRecord``), optionally the transitions. Every trainer's evaluation and the task-family
episode collection (thesis 001, Algorithm 3 lines 3-4) use it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from taskrl.data.trajectory import Trajectory
from taskrl.errors import NonFiniteEnvError, TaskRLError
from taskrl.rollout.sampler import ResetOptions, SharedMemorySampler
from taskrl.tasks.base import TaskFamily

EVAL_SEED = 10_000_000
"""First reset seed of every trainer's evaluation episodes (training envs use
``seed * 10_000 + i``), so evaluation never shares an episode with training."""

EpisodePolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``policy(obs (N, *obs_shape) float32, first (N,) bool) -> actions (N, act_dim)``; ``first``
marks the envs whose episode starts at this step (clear their memory / schedule)."""


@dataclass
class Episodes:
    """Outcome of :func:`run_episodes`, one entry per episode (in episode order)."""

    returns: np.ndarray
    """``(n,)`` float64 undiscounted returns."""
    lengths: np.ndarray
    """``(n,)`` int64 steps per episode."""
    records: list[Any]
    """End-of-episode record per episode (Meta-World ``EpisodeRecord``), None where the env
    reports none."""
    transitions: list[dict[str, np.ndarray]] | None = None
    """With ``keep_transitions``: per episode ``obs``, ``actions`` (clipped, as executed),
    ``rewards``, ``next_obs`` and ``terminated`` (``(T, ...)`` arrays)."""


def run_episodes(
    envs: SharedMemorySampler | Sequence[gym.Env], policy: EpisodePolicy,
    n_episodes: int | None = None, seeds: Sequence[int | None] | None = None,
    options: Sequence[ResetOptions] | None = None, keep_transitions: bool = False,
    pass_alive: bool = False,
) -> Episodes:
    """Play ``n_episodes`` episodes (default: one per env) in lockstep waves.

    Episode ``k`` runs on env ``k mod N`` in wave ``k div N``, reset with ``seeds[k]``
    (default None: the env's own RNG continues) and ``options[k]``; envs without an episode in
    the last wave are not stepped. A sampler should be built with ``autoreset=False``; an env
    list is stepped in this process. Actions are clipped to the action space's bounds.
    ``pass_alive``: the policy is called as ``policy(obs, first, alive)`` with ``alive (N,)``
    marking the envs stepped this time (the other rows of its actions are ignored).
    """
    sampler = envs if isinstance(envs, SharedMemorySampler) else SharedMemorySampler.from_envs(
        list(envs), autoreset=False)
    n_envs = sampler.n_envs
    n = n_envs if n_episodes is None else int(n_episodes)
    seeds = list(seeds) if seeds is not None else [None] * n
    options = list(options) if options is not None else [None] * n
    if len(seeds) != n or len(options) != n:
        raise TaskRLError(f"run_episodes: {n} episodes need {n} seeds and options, got "
                          f"{len(seeds)} and {len(options)}")
    space = sampler.action_space
    low, high = space.low, space.high
    returns, lengths = np.zeros(n), np.zeros(n, np.int64)
    records: list[Any] = [None] * n
    transitions: list[dict[str, np.ndarray]] | None = [] if keep_transitions else None
    for start in range(0, n, n_envs):
        ks = list(range(start, min(start + n_envs, n)))
        pad = n_envs - len(ks)
        obs = sampler.reset([seeds[k] for k in ks] + [None] * pad,
                            [options[k] for k in ks] + [None] * pad)
        alive = np.arange(n_envs) < len(ks)
        first = alive.copy()
        rows: list[dict[str, list]] = [{"obs": [], "actions": [], "rewards": [], "next_obs": [],
                                        "terminated": []} for _ in ks]
        while alive.any():
            out = policy(obs, first, alive.copy()) if pass_alive else policy(obs, first)
            actions = np.asarray(out, space.dtype)
            res = sampler.step(actions, low, high, active=alive)
            for i in np.flatnonzero(alive):
                k = ks[i]
                returns[k] += float(res.rewards[i])
                lengths[k] += 1
                if keep_transitions:
                    row = rows[i]
                    row["obs"].append(obs[i])
                    row["actions"].append(np.clip(actions[i], low, high))
                    row["rewards"].append(res.rewards[i])
                    row["next_obs"].append(res.final_obs[i])
                    row["terminated"].append(bool(res.terminated[i]))
                if res.terminated[i] or res.truncated[i]:
                    alive[i] = False
                    records[k] = res.records.get(i)
            obs = res.obs
            first = np.zeros(n_envs, bool)
        if transitions is not None:
            transitions.extend({key: np.asarray(v) for key, v in row.items()} for row in rows)
    return Episodes(returns, lengths, records, transitions)


# ---- task families (thesis 001, Algorithm 3) -------------------------------------------------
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
    z = np.asarray(z, np.float32)
    try:
        ep = run_episodes([env], lambda obs, first: policy.act(obs, z[None], rng, deterministic),
                          options=[{"task": z}], keep_transitions=True)
    except NonFiniteEnvError as exc:  # name the task vector, which a task id does not
        raise NonFiniteEnvError(f"{exc} on task z={np.round(z, 4).tolist()}") from None
    assert ep.transitions is not None
    return _trajectory(ep.transitions[0], z), float(ep.returns[0])


def _trajectory(t: dict[str, np.ndarray], z: np.ndarray) -> Trajectory:
    return Trajectory(
        obs=t["obs"].astype(np.float32), actions=t["actions"].astype(np.float32),
        next_obs=t["next_obs"].astype(np.float32), terminated=t["terminated"].astype(bool), z=z,
        rewards=t["rewards"].astype(np.float32),
    )


BatchPolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``policy(obs (N, obs_dim) float32, alive (N,) bool) -> actions (N, act_dim)``: one call for
N envs; only the rows of ``alive`` envs are used (a policy drawing exploration noise should
draw it for those rows only)."""


def collect_episodes(envs: Sequence[TaskFamily], policy: BatchPolicy,
                     zs: Sequence[np.ndarray]) -> list[tuple[Trajectory, float]]:
    """One episode on each env in lockstep, env ``i`` on task ``zs[i]`` (thesis 001
    Algorithm 3 lines 3-4 for several runs at once: the vectorised hindsight trainer steps one
    env per seed). Each episode is what :func:`collect_episode` gives for the same env state
    and actions. Returns ``(trajectory, return)`` per env."""
    zs = [np.asarray(z, np.float32) for z in zs]
    try:
        ep = run_episodes(list(envs), lambda obs, first, alive: policy(obs, alive),
                          options=[{"task": z} for z in zs], keep_transitions=True,
                          pass_alive=True)
    except NonFiniteEnvError as exc:
        tasks = [np.round(z, 4).tolist() for z in zs]
        raise NonFiniteEnvError(f"{exc} (tasks z of the envs: {tasks})") from None
    assert ep.transitions is not None
    return [(_trajectory(t, z), float(r))
            for t, z, r in zip(ep.transitions, zs, ep.returns, strict=True)]


def evaluate_on_tasks(
    make_env: Callable[[], TaskFamily], policy: TaskConditionedPolicy, tasks: np.ndarray,
    envs: list[TaskFamily] | None = None,
) -> np.ndarray:
    """Undiscounted return of the deterministic policy (tanh of the mean) on each task.

    All tasks run in lockstep with one batched policy call per step; a family with
    ``batch_dynamics`` (the point families) also steps them as one array
    (:meth:`~taskrl.tasks.base.TaskFamily.batch_returns`: the same dynamics and reward, no
    Python loop over envs). Returns ``(n_tasks,)``.
    """
    return evaluate_with_metrics(make_env, policy, tasks, envs)[0]


def evaluate_with_metrics(
    make_env: Callable[[], TaskFamily], policy: TaskConditionedPolicy, tasks: np.ndarray,
    envs: list[TaskFamily] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """:func:`evaluate_on_tasks` and, for a family with
    :meth:`~taskrl.tasks.base.TaskFamily.step_metrics`, each metric's mean over every episode's
    steps, ``{name: (n_tasks,)}`` (empty for the other families)."""
    tasks = np.asarray(tasks, np.float32)
    family = envs[0] if envs else make_env()
    if getattr(family, "batch_dynamics", False):
        return family.batch_returns(tasks, lambda obs: policy.act(obs, tasks, None, True)), {}
    envs = envs if envs is not None else [family, *(make_env() for _ in tasks[1:])]
    ep = run_episodes(envs, lambda obs, first: policy.act(obs, tasks, None, True),
                      options=[{"task": z} for z in tasks],
                      keep_transitions=has_step_metrics(family))
    return ep.returns, episode_metrics(family, ep.transitions, tasks)


def has_step_metrics(env: gym.Env) -> bool:
    """Whether ``env``'s family defines :meth:`~taskrl.tasks.base.TaskFamily.step_metrics`."""
    cls = type(env.unwrapped)
    return issubclass(cls, TaskFamily) and cls.step_metrics is not TaskFamily.step_metrics


def episode_metrics(env: gym.Env, transitions: list[dict[str, np.ndarray]] | None,
                    tasks: np.ndarray) -> dict[str, np.ndarray]:
    """Each of the family's step metrics averaged over the steps of episode ``k`` (played for
    ``tasks[k]``, kept by ``run_episodes(keep_transitions=True)``): ``{name: (n,)}``."""
    if not transitions or not has_step_metrics(env):
        return {}
    family = type(env.unwrapped)
    out: dict[str, np.ndarray] = {}
    for k, tr in enumerate(transitions):
        z = np.broadcast_to(tasks[k], (len(tr["obs"]), tasks.shape[-1]))
        for name, values in family.step_metrics(tr["obs"], tr["actions"], tr["next_obs"],
                                                z).items():
            out.setdefault(name, np.zeros(len(transitions)))[k] = float(np.mean(values))
    return out

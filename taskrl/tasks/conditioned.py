"""Adapters between task families and plain gymnasium envs.

* :class:`TaskConditionedEnv` — a task family as an ordinary env for the on-policy and
  sequence trainers (PPO, HiPPO, V-MPO): each episode draws z ~ T (from the env's seeded
  ``np_random``; ``reset(options={"task": z})`` forces one) and the observation is
  ``[family obs, z]``, so a policy can condition on the task it must solve.
* :class:`OneTaskFamily` — a gymnasium env as a task family with one task (``task_dim = 0``)
  for the hindsight trainer: its rewards are the env's own (stored with each trajectory), so
  only the relabeler ``none`` applies (``has_reward = False``).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.errors import TaskRLError
from taskrl.tasks.base import Array, TaskFamily


class TaskConditionedEnv(gym.Wrapper):
    """``family`` with z ~ T drawn at every reset and appended to the observation."""

    def __init__(self, family: TaskFamily) -> None:
        super().__init__(family)
        self.family = family
        low = np.concatenate([family.observation_space.low,
                              np.full(family.task_dim, -np.inf, np.float32)])
        high = np.concatenate([family.observation_space.high,
                               np.full(family.task_dim, np.inf, np.float32)])
        self.observation_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32))

    def _with_task(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self.family.task]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        self.family.reset(seed=seed)  # seeds np_random before the task is drawn
        if "task" not in options:
            options["task"] = self.family.sample_tasks(self.family.np_random, 1)[0]
        obs, info = self.family.reset(options=options)
        return self._with_task(obs), info

    def step(self, action: Any):
        obs, r, term, trunc, info = self.family.step(action)
        return self._with_task(obs), r, term, trunc, info


class OneTaskFamily(TaskFamily):
    """A gymnasium env as a one-task family (``task_dim = 0``; relabeler ``none`` only).

    ``horizon`` is the env's time limit; the rewards are the env's own: :meth:`reward` cannot
    recompute them, so the replay stores each trajectory's stepped rewards
    (:attr:`Trajectory.rewards`). Evaluation uses 5 episodes (``n_eval_tasks``)."""

    task_dim = 0
    has_reward = False
    n_eval_tasks = 5

    def __init__(self, env: gym.Env, name: str = "") -> None:
        self.env, self.name = env, name or str(env.spec.id if env.spec else env)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise TaskRLError(f"{self.name} has the action space {env.action_space}: SAC and TD3 "
                              "act in continuous (Box) spaces; train it with PPO or V-MPO "
                              "(e.g. `taskrl train ppo-hopper env=...`)")
        self.observation_space = env.observation_space
        # Agents act in [-1, 1] (tanh policies): rescaled to the env's bounds in step().
        self._low, self._high = env.action_space.low, env.action_space.high
        self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)
        limit = env.spec.max_episode_steps if env.spec is not None else None
        if not limit:
            raise TaskRLError(f"{self.name} has no time limit; make it with max_episode_steps=N")
        self.horizon = int(limit)
        super().__init__()

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.zeros((n, 0), np.float32)

    @staticmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        raise TaskRLError("a one-task gymnasium family cannot recompute rewards; use "
                          "relabeler=none")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed)
        self._t, self._obs = 0, np.asarray(obs, np.float32)
        return self._obs.copy(), info

    def step(self, action: Array):
        a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        scaled = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
        obs, r, term, trunc, info = self.env.step(scaled)
        self._t += 1
        self._obs = np.asarray(obs, np.float32)
        return self._obs.copy(), float(r), bool(term), bool(trunc), info

    def get_extra_state(self) -> dict[str, Any]:
        """The wrapped env's RNG (episodes are whole between checkpoints of the hindsight
        trainer, so the initial-state RNG is all a resumed run needs)."""
        return {"env_rng": self.env.unwrapped.np_random.bit_generator.state}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.env.unwrapped.np_random.bit_generator.state = state["env_rng"]

    def _reset_state(self) -> np.ndarray:  # reset() is overridden
        raise NotImplementedError

    def _step_state(self, action: np.ndarray) -> np.ndarray:  # step() is overridden
        raise NotImplementedError

    def close(self) -> None:
        self.env.close()

"""The task-family protocol (DESIGN.md, "Task family").

A task family is a gymnasium env whose reward is parameterised by a task vector ``z``.
The env's own ``step`` reward is computed by :meth:`TaskFamily.reward`, the same pure,
batched function that relabelers use to recompute rewards under other tasks (thesis 001,
Algorithm 3, lines 6-8): one source of truth.
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from taskrl.errors import TaskRLError

Array = Any  # numpy or jax.numpy array


@dataclass(frozen=True)
class TaskStructure:
    """The multi-task information an env declares, for the trainers that use it.

    An env declares it by a ``task_structure()`` method; :func:`task_structure` reads it
    (a plain env is one task, one trial). Trainers never reach for other attributes.
    """

    num_tasks: int = 1
    """Discrete task ids ``0 .. num_tasks - 1``; an env with ``num_tasks > 1`` reports the id
    of the current task as ``info["task_id"]`` from ``reset`` and ``step`` (per-task PopArt,
    thesis 003 §2.4)."""
    task_names: tuple[str, ...] = ()
    """Name of each task id (empty: unnamed)."""
    trial_length: int | None = None
    """Agent steps per trial of a meta-RL episode (thesis 003 Figure 4.1); None: no trials."""
    n_trials: int = 1
    """Trials per episode."""
    splits: tuple[str, ...] = ()
    """Named task splits the env can be built on (e.g. ``("train", "test")`` for ML10), each
    evaluated separately; empty: one split."""
    eval_episodes_per_split: int = 0
    """Size of the env's own fixed evaluation set per split (0: the env has none; then the
    trainer's evaluation seeds define it)."""

    def __post_init__(self) -> None:
        if self.num_tasks < 1 or self.n_trials < 1:
            raise TaskRLError(f"TaskStructure needs num_tasks >= 1 and n_trials >= 1, got "
                              f"{self.num_tasks}, {self.n_trials}")
        if self.task_names and len(self.task_names) != self.num_tasks:
            raise TaskRLError(f"TaskStructure: {len(self.task_names)} task names for "
                              f"{self.num_tasks} tasks")


def task_structure(env: gym.Env) -> TaskStructure:
    """The :class:`TaskStructure` ``env`` (or the env it wraps) declares; one task otherwise."""
    declare = getattr(env.unwrapped, "task_structure", None)
    return declare() if callable(declare) else TaskStructure()


class TaskFamily(gym.Env):
    """A gymnasium env plus a distribution of reward functions ``r(s, a, s' | z)``.

    Subclasses set ``task_dim``, ``horizon``, ``observation_space`` and ``action_space`` and
    implement :meth:`sample_tasks`, :meth:`reward`, :meth:`_reset_state`, :meth:`_step_state`.
    Families with a goal part (for HER) set ``goal_slice`` and implement :meth:`achieved_goal`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    task_dim: int
    horizon: int
    goal_slice: slice | None = None
    n_eval_tasks: int = 25
    eval_task_seed: int = 20_190_905
    has_reward: ClassVar[bool] = True
    """Whether :meth:`reward` recomputes rewards under any z (relabeling needs it)."""
    state_attrs: ClassVar[tuple[str, ...]] = ()
    """Array attributes holding the dynamics state (besides t, obs and z), for mid-episode
    snapshots (:meth:`get_extra_state`)."""
    batch_dynamics: ClassVar[bool] = False
    """Whether :meth:`_reset_state` / :meth:`_step_state` also work on state attributes with a
    leading batch axis (``_batch_shape``) and the episode ends at the horizon only; then
    :meth:`batch_returns` plays many tasks at once as arrays (the point families)."""
    _batch_shape: tuple[int, ...] = ()

    def __init__(self) -> None:
        super().__init__()
        self._task: np.ndarray = self.sample_tasks(np.random.default_rng(0), 1)[0]
        self._obs: np.ndarray | None = None
        self._t = 0

    # ---- task distribution -------------------------------------------------------------
    @abstractmethod
    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` tasks z ~ T. Returns ``(n, task_dim)`` float32."""

    def eval_tasks(self) -> np.ndarray:
        """A fixed set of evaluation tasks ``(n_eval_tasks, task_dim)`` (same on every call)."""
        return self.sample_tasks(np.random.default_rng(self.eval_task_seed), self.n_eval_tasks)

    def check_task(self, z: Array) -> np.ndarray:
        """Validate a task vector; raises :class:`TaskRLError` on a wrong size or NaN."""
        z = np.asarray(z, dtype=np.float32)
        if z.shape != (self.task_dim,):
            raise TaskRLError(
                f"{type(self).__name__} expects a task vector of shape ({self.task_dim},), "
                f"got shape {z.shape}; sample one with sample_tasks(rng, 1)[0]"
            )
        if not np.all(np.isfinite(z)):
            raise TaskRLError(f"task vector {z} has non-finite entries")
        return z

    def set_task(self, z: Array) -> None:
        """Set the task used by the following steps (takes effect immediately)."""
        self._task = self.check_task(z)

    @property
    def task(self) -> np.ndarray:
        return self._task.copy()

    # ---- reward: pure and batched ------------------------------------------------------
    def reward_identity(self) -> Any:
        """What :meth:`reward` depends on besides its arguments, as a hashable key: the
        relabelers' compiled-function and per-trajectory caches are keyed by it. The class, by
        default; a family whose options change the reward (``PointReacher:sparse=1``) adds
        them."""
        return type(self)

    @staticmethod
    @abstractmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        """r(s, a, s' | z) over any broadcastable leading batch shape.

        ``obs, next_obs: (..., obs_dim)``, ``action: (..., act_dim)``, ``z: (..., task_dim)``;
        returns ``(...)``. ``xp`` is ``numpy`` or ``jax.numpy``.
        """

    @staticmethod
    def step_metrics(obs: Array, action: Array, next_obs: Array, z: Array,
                     xp: ModuleType = np) -> dict[str, Array]:
        """Per-step quantities besides the reward that say whether the task is done, each
        ``(...)`` over the batch shape of :meth:`reward` (AntDirection: the velocity along the
        commanded direction). The evaluation averages each over an episode's steps and
        reports ``<name>`` (``eval/<name>`` in metrics.jsonl); none by default."""
        return {}

    def achieved_goal(self, obs: Array, xp: ModuleType = np) -> Array:
        """Map observations ``(..., obs_dim)`` to the goal part of z they achieve (for HER)."""
        raise TaskRLError(
            f"{type(self).__name__} has no goal part; the 'her' relabeler needs a goal-based family"
        )

    # ---- snapshots (taskrl.rollout.env_state) ------------------------------------------
    def get_extra_state(self) -> dict[str, Any]:
        """JSON-able dynamics state: step, last observation, task and ``state_attrs``."""
        out: dict[str, Any] = {"t": self._t, "task": self._task.tolist(),
                               "obs": None if self._obs is None else self._obs.tolist()}
        out.update({k: np.asarray(getattr(self, k)).tolist() for k in self.state_attrs})
        return out

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self._t = int(state["t"])
        self._task = np.asarray(state["task"], np.float32)
        self._obs = None if state["obs"] is None else np.asarray(state["obs"], np.float32)
        for k in self.state_attrs:
            setattr(self, k, np.asarray(state[k], np.asarray(getattr(self, k)).dtype))

    # ---- many tasks at once ------------------------------------------------------------
    def batch_returns(self, tasks: Array,
                      act: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Undiscounted return of one episode per task, every task stepped at once as arrays:
        the dynamics of :meth:`step` (actions clipped to [-1, 1], ``t`` advanced, then
        :meth:`_step_state`, reward on ``(obs, action, next_obs, z)``) with a leading batch
        axis, to the horizon. ``act(obs (n, obs_dim)) -> (n, act_dim)``. Only for families
        with :attr:`batch_dynamics`; this env's own state is not touched. Returns ``(n,)``."""
        if not self.batch_dynamics:
            raise TaskRLError(f"{type(self).__name__} does not step tasks as a batch")
        z = np.stack([self.check_task(t) for t in np.asarray(tasks, np.float32)])
        env = copy.copy(self)
        env._batch_shape = (len(z),)
        env._t = 0
        obs = env._reset_state()
        returns = np.zeros(len(z))
        while env._t < env.horizon:
            action = np.clip(np.asarray(act(obs), np.float32), -1.0, 1.0)
            env._t += 1
            next_obs = env._step_state(action)
            returns += np.asarray(env.reward(obs, action, next_obs, z))
            obs = next_obs
        return returns

    # ---- gymnasium API -----------------------------------------------------------------
    @abstractmethod
    def _reset_state(self) -> np.ndarray:
        """Reset internal dynamics state; return the first observation."""

    @abstractmethod
    def _step_state(self, action: np.ndarray) -> np.ndarray:
        """Advance dynamics one step (``self._t`` already incremented); return next obs."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "task" in options:
            self.set_task(options["task"])
        self._t = 0
        self._obs = self._reset_state()
        return self._obs.copy(), {"task": self.task}

    def step(self, action: Array) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise TaskRLError("call reset() before step()")
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        obs = self._obs
        self._t += 1
        next_obs = self._step_state(action)
        r = float(self.reward(obs, action, next_obs, self._task))
        self._obs = next_obs
        terminated, truncated = self._episode_end(next_obs)
        return next_obs.copy(), r, terminated, truncated, {"task": self.task}

    def _episode_end(self, next_obs: np.ndarray) -> tuple[bool, bool]:
        """``(terminated, truncated)`` after a step. Default: time t/H is part of the
        observation, so the horizon is a true terminal state of the finite-horizon MDP (no
        bootstrapping past it)."""
        return self._t >= self.horizon, False

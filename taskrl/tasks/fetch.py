"""Fetch reach task families (thesis 001 §3.6, Fig 3.4 c) on gymnasium-robotics' FetchReach-v4.

The robot is gymnasium-robotics' ``MujocoFetchReachEnv`` (mocap position control, gripper
blocked, ``n_substeps`` simulator steps per action, default 20); the observation is its 10-d
``observation`` vector ``[grip_pos (3), gripper_state (2), grip_velp (3), gripper_vel (2)]``
(the goal is not in it: it is part of z, which the agent gets as its task input). Horizon 50,
reported as ``truncated``. Reset is FetchReach's (a fixed initial pose), driven by the family's
own ``np_random``.

:class:`FetchEnergySafety` (registered as ``Fetch``; docs/originals.md "Task families"): 8-d
z = [u, v, goal xyz, obstacle xyz] with (u, v) ~ U([0, 0.5], [0.25, 1]) as in PointReacher, and
goal and obstacle each drawn like FetchReach's goal (initial gripper position + U[−0.15, 0.15]³).
With the weights w = (cos 2πu · sin φ, sin 2πu · sin φ, cos φ), φ = arccos(2v − 1) (positive
octant of the unit sphere, :meth:`PointReacher.weights`) and p = grip_pos of ``next_obs``::

    r(s, a, s' | z) = w0 · exp(−‖p − g‖² / 0.08²) + w1 · (−‖a[:3]‖) + w2 · log10(‖p − o‖ + 0.01) / 5

docs/originals.md writes the goal term as ``s · exp(−d²/0.08²)`` without saying what ``s`` is; we take
s = 1. Its "more substeps" and the thesis's "noisy position control" are not quantified anywhere
we could read: this family keeps FetchReach's 20 substeps (option ``n_substeps``) and no action
noise. The HER goal part is z[2:5] (``goal_slice``), achieved by grip_pos.

:class:`FetchReachGoal` (registered as ``FetchReachGoal``): plain FetchReach as a task family,
z = goal xyz, r = −1[‖p − g‖ > 0.05] (FetchReach-v4's sparse reward, so the same MDP that
Stable-Baselines3 trains on with ``HerReplayBuffer``; benchmarks/her_vs_sb3.py). Goal part z[0:3].

Neither reward is linear in z, so neither has a ``reward_features`` fast path; both have the
compact-input path of every issue-12 family: ``reward_inputs(obs, action, next_obs, xp) ->
(..., F)`` (z-independent per-step inputs: grip_pos and ‖a[:3]‖ for Fetch, F = 4; grip_pos for
FetchReachGoal, F = 3) and ``reward_from_inputs(inputs, z, xp)``, whose composition is ``reward``.
"""

from __future__ import annotations

import contextlib
import copy
import io
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.errors import TaskRLError
from taskrl.tasks.base import Array, TaskFamily
from taskrl.tasks.halfcheetah_mo import MujocoTaskFamily
from taskrl.tasks.point import PointReacher

TARGET_RANGE = 0.15
"""Half-width of FetchReach's goal box around the initial gripper position."""
DISTANCE_THRESHOLD = 0.05
"""FetchReach's success distance."""
_MODELS: dict[str, Any] = {}
"""Compiled FetchReach MjModel per XML path (copied into each env)."""


def _fetch_reach(n_substeps: int) -> Any:
    try:
        # its import prints a notice about the Adroit envs' reward versions to stderr
        with contextlib.redirect_stderr(io.StringIO()):
            from gymnasium_robotics.envs.fetch.reach import MujocoFetchReachEnv
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise TaskRLError("the Fetch families need gymnasium-robotics: "
                          "pip install 'gymnasium-robotics==1.4.2'") from exc
    if n_substeps < 1:
        raise TaskRLError(f"Fetch: n_substeps must be >= 1, got {n_substeps}")

    class CachedModelFetchReach(MujocoFetchReachEnv):
        """FetchReach whose MjModel is a copy of one compiled per process (compiling the
        XML takes ~0.2 s; an evaluation builds 25 envs)."""

        def _initialize_simulation(self) -> None:
            import mujoco

            if self.fullpath not in _MODELS:
                _MODELS[self.fullpath] = mujoco.MjModel.from_xml_path(self.fullpath)
            self.model = copy.copy(_MODELS[self.fullpath])
            self.data = mujoco.MjData(self.model)
            self._model_names = self._utils.MujocoModelNames(self.model)
            self.model.vis.global_.offwidth = self.width
            self.model.vis.global_.offheight = self.height
            self._env_setup(initial_qpos=self.initial_qpos)
            self.initial_time = self.data.time
            self.initial_qpos = np.copy(self.data.qpos)
            self.initial_qvel = np.copy(self.data.qvel)

    env = CachedModelFetchReach(reward_type="sparse")
    if n_substeps != env.n_substeps:
        env.n_substeps = n_substeps
    return env


class _FetchFamily(MujocoTaskFamily):
    """The Fetch robot as a :class:`MujocoTaskFamily` (robot-env API instead of MujocoEnv's)."""

    horizon = 50

    def __init__(self, horizon: int = 50, n_substeps: int = 20) -> None:
        if horizon < 1:
            raise TaskRLError(f"{type(self).__name__}: horizon must be >= 1, got {horizon}")
        self._inner = _fetch_reach(n_substeps)
        self.horizon = int(horizon)
        self.initial_gripper_xpos = np.asarray(self._inner.initial_gripper_xpos[:3], np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        TaskFamily.__init__(self)

    def _sample_points(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.initial_gripper_xpos + rng.uniform(-TARGET_RANGE, TARGET_RANGE, (n, 3))

    def _reset_state(self) -> np.ndarray:
        self._inner._np_random = self.np_random
        obs, _ = self._inner.reset()
        return np.asarray(obs["observation"], np.float32)

    def _step_state(self, action: np.ndarray) -> np.ndarray:
        obs, *_ = self._inner.step(action)
        return np.asarray(obs["observation"], np.float32)

    def achieved_goal(self, obs: Array, xp: ModuleType = np) -> Array:
        """The gripper position grip_pos = obs[..., 0:3]."""
        return obs[..., 0:3]


class FetchEnergySafety(_FetchFamily):
    """Fetch reach with energy and safety terms, 8-d z (see the module docstring).

    Options (``Fetch:n_substeps=40``): ``horizon`` (default 50), ``n_substeps`` (default 20).
    """

    task_dim = 8
    goal_slice = slice(2, 5)
    GOAL_SCALE = 0.08

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        uv = rng.uniform([0.0, 0.5], [0.25, 1.0], size=(n, 2))
        return np.concatenate([uv, self._sample_points(rng, n), self._sample_points(rng, n)],
                              axis=1).astype(np.float32)

    @staticmethod
    def reward_inputs(obs: Array, action: Array, next_obs: Array, xp: ModuleType = np) -> Array:
        """``[grip_pos of next_obs (3), ‖a[:3]‖]``, ``(..., 4)`` (z-independent)."""
        p = next_obs[..., 0:3]
        energy = xp.linalg.norm(action[..., 0:3], axis=-1)
        shape = xp.broadcast_shapes(p.shape[:-1], energy.shape)
        return xp.concatenate([xp.broadcast_to(p, (*shape, 3)),
                               xp.broadcast_to(energy, shape)[..., None]], axis=-1)

    @staticmethod
    def reward_from_inputs(inputs: Array, z: Array, xp: ModuleType = np) -> Array:
        w0, w1, w2 = PointReacher.weights(z, xp)
        p = inputs[..., 0:3]
        d_goal = xp.sum((p - z[..., 2:5]) ** 2, axis=-1)
        goal_term = xp.exp(-d_goal / FetchEnergySafety.GOAL_SCALE**2)
        energy_term = -inputs[..., 3]
        safety_term = xp.log10(xp.linalg.norm(p - z[..., 5:8], axis=-1) + 0.01) / 5
        return w0 * goal_term + w1 * energy_term + w2 * safety_term

    @staticmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        return FetchEnergySafety.reward_from_inputs(
            FetchEnergySafety.reward_inputs(obs, action, next_obs, xp), z, xp)


class FetchReachGoal(_FetchFamily):
    """Plain FetchReach as a task family: z = goal xyz, sparse reward −1[‖p − g‖ > 0.05].

    Options: ``horizon`` (default 50), ``n_substeps`` (default 20).
    """

    task_dim = 3
    goal_slice = slice(0, 3)

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self._sample_points(rng, n).astype(np.float32)

    @staticmethod
    def reward_inputs(obs: Array, action: Array, next_obs: Array, xp: ModuleType = np) -> Array:
        """grip_pos of ``next_obs``, ``(..., 3)``."""
        return next_obs[..., 0:3]

    @staticmethod
    def reward_from_inputs(inputs: Array, z: Array, xp: ModuleType = np) -> Array:
        d = xp.linalg.norm(inputs - z, axis=-1)
        return -(d > DISTANCE_THRESHOLD).astype(xp.float32)

    @staticmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        return FetchReachGoal.reward_from_inputs(
            FetchReachGoal.reward_inputs(obs, action, next_obs, xp), z, xp)

    @staticmethod
    def success(next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        """FetchReach's ``is_success``: ‖grip_pos − goal‖ < 0.05."""
        return xp.linalg.norm(next_obs[..., 0:3] - z[..., 0:3], axis=-1) < DISTANCE_THRESHOLD

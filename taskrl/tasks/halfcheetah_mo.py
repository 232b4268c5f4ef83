"""HalfCheetahMultiObjective (thesis 001 §3.6, Fig 3.4 d) and the MuJoCo task-family base.

:class:`MujocoTaskFamily` turns one of gymnasium's v5 MuJoCo robots into a relabelable
:class:`~taskrl.tasks.base.TaskFamily`: the robot's own observation (float32), dynamics
``do_simulation(a, frame_skip)``, and a reward ``r(s, a, s' | z)`` computed only from
``(obs, action, next_obs, z)`` by a pure batched static method (the one ``step`` uses, so
relabelers recompute exactly what the agent was paid; thesis 001 Algorithm 3, lines 6-8).
Reset noise is gymnasium's, drawn from the family's own ``np_random`` (one RNG to seed and to
checkpoint); the MuJoCo state is exposed as ``model`` / ``data`` so
:mod:`taskrl.rollout.env_state` snapshots it mid-episode. The horizon (1000, docs/originals.md) is a
time limit reported as ``truncated`` (the observation has no time feature, so the agent
bootstraps past it); ``terminated`` comes from :meth:`MujocoTaskFamily.terminal` (never, unless a
family says so, e.g. AntDirection's height range).

HalfCheetahMultiObjective (docs/originals.md, "Task families"): the reward is linear in z,

    r(s, a, s' | z) = z · φ(s, a, s'),   φ = [v_x, −0.1 ‖a‖², h, ω]

with ``v_x = qvel[0]`` (forward velocity), ``−0.1‖a‖²`` (control cost), ``h = qpos[1]`` (torso
height) and ``ω = qvel[2]`` (pitch angular velocity), all read from ``next_obs`` (gymnasium's
17-d observation ``[qpos[1:], qvel]``: h = obs[0], v_x = obs[8], ω = obs[10]).
z = g / ‖g‖ with g ~ N(0, I₄) and the control and height components made non-negative (|·|),
so z lies on the unit sphere S³ (thesis 001 §3.6: "z ∈ S³"). The component order is the
original code's (velocity, control, height, angular velocity); the thesis lists the same four
weights as (velocity, rotation, height, energy). Differences from the original (HalfCheetah-v2,
MuJoCo 1.5): gymnasium's v5 model and MuJoCo 3; v_x is the end-of-step ``qvel[0]`` rather than the
finite difference of x over the step (x is not in the observation, and the reward must be a
function of the observation).

Fast path for relabelers (interface agreed in notes/plan4.md): families whose reward is linear
in z expose ``reward_features(obs, action, next_obs, xp) -> (..., F)`` and
``reward_weights(z, xp) -> (..., F)`` with ``reward == (features * weights).sum(-1)``; here
F = 4 and the weights are z itself. The features do not depend on z, so a relabeler can compute
them once per trajectory and score K candidates with one matrix product.

Compact-input path (every family of issue 12, linear or not): ``reward_inputs(obs, action,
next_obs, xp) -> (..., F)`` (z-independent, per step) and ``reward_from_inputs(inputs, z, xp)``
with ``reward == reward_from_inputs(reward_inputs(...), z)``; here the inputs are φ.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.errors import TaskRLError
from taskrl.tasks.base import Array, TaskFamily


class MujocoTaskFamily(TaskFamily):
    """A :class:`TaskFamily` stepping a gymnasium v5 MuJoCo env (see the module docstring).

    Subclasses build the env in ``__init__`` (then call this ``__init__``), implement
    ``sample_tasks`` and ``reward``, and may override :meth:`terminal`.
    """

    horizon = 1000

    def __init__(self, inner: Any, horizon: int = 1000) -> None:
        if horizon < 1:
            raise TaskRLError(f"{type(self).__name__}: horizon must be >= 1, got {horizon}")
        self._inner = inner
        self.horizon = int(horizon)
        obs_dim = int(inner.observation_space.shape[0])
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        low = np.asarray(inner.action_space.low, np.float32)
        high = np.asarray(inner.action_space.high, np.float32)
        if not (np.all(low == -1.0) and np.all(high == 1.0)):
            raise TaskRLError(f"{type(self).__name__}: the robot's actions must lie in [-1, 1]")
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        super().__init__()

    # MuJoCo state, for taskrl.rollout.env_state snapshots
    @property
    def model(self) -> Any:
        return self._inner.model

    @property
    def data(self) -> Any:
        return self._inner.data

    @staticmethod
    def terminal(next_obs: Array, xp: ModuleType = np) -> Array:
        """Whether ``next_obs (..., obs_dim)`` ends the episode (here: never). ``(...)`` bool."""
        return xp.zeros(next_obs.shape[:-1], bool)

    def _reset_state(self) -> np.ndarray:
        self._inner._np_random = self.np_random  # gymnasium's reset noise from our RNG
        obs, _ = self._inner.reset()
        return np.asarray(obs, np.float32)

    def _step_state(self, action: np.ndarray) -> np.ndarray:
        self._inner.do_simulation(action.astype(np.float64), self._inner.frame_skip)
        return np.asarray(self._inner._get_obs(), np.float32)

    def _episode_end(self, next_obs: np.ndarray) -> tuple[bool, bool]:
        """The robot's own termination (:meth:`terminal`); the horizon is a time limit
        (``truncated``: the time is not in the observation)."""
        terminated = bool(self.terminal(next_obs))
        return terminated, (not terminated) and self._t >= self.horizon

    def close(self) -> None:
        self._inner.close()


def _unit_sphere(g: np.ndarray) -> np.ndarray:
    return (g / np.linalg.norm(g, axis=-1, keepdims=True)).astype(np.float32)


class HalfCheetahMultiObjective(MujocoTaskFamily):
    """HalfCheetah-v5 with r = z · [v_x, −0.1‖a‖², height, angular velocity], z ∈ S³
    (thesis 001 §3.6; docs/originals.md). See the module docstring for the exact features and the
    ``reward_features`` fast path.

    Options (env name ``HalfCheetahMultiObjective:horizon=200``): ``horizon`` (time limit,
    default 1000 as in the original).
    """

    task_dim = 4
    FEATURES = ("forward_velocity", "ctrl", "height", "angular_velocity")
    """Names of the reward features / task components, in order."""
    CTRL_COST = 0.1

    def __init__(self, horizon: int = 1000) -> None:
        from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv

        super().__init__(HalfCheetahEnv(), horizon)

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        g = rng.standard_normal((n, 4))
        g[:, 1:3] = np.abs(g[:, 1:3])  # control and height weights >= 0 (docs/originals.md)
        return _unit_sphere(g)

    @staticmethod
    def reward_features(obs: Array, action: Array, next_obs: Array,
                        xp: ModuleType = np) -> Array:
        """φ(s, a, s') = [v_x, −0.1‖a‖², h, ω] of ``next_obs``, ``(..., 4)`` (the reward is
        ``(φ * reward_weights(z)).sum(-1)``)."""
        ctrl = -HalfCheetahMultiObjective.CTRL_COST * xp.sum(action * action, axis=-1)
        vel, height, ang = next_obs[..., 8], next_obs[..., 0], next_obs[..., 10]
        return xp.stack(xp.broadcast_arrays(vel, ctrl, height, ang), axis=-1)

    @staticmethod
    def reward_weights(z: Array, xp: ModuleType = np) -> Array:
        """The weights on :meth:`reward_features`: z itself, ``(..., 4)``."""
        return z

    @staticmethod
    def reward_inputs(obs: Array, action: Array, next_obs: Array, xp: ModuleType = np) -> Array:
        """Compact z-independent per-step inputs of the reward (every issue-12 family has
        them): here the features φ, ``(..., 4)``."""
        return HalfCheetahMultiObjective.reward_features(obs, action, next_obs, xp)

    @staticmethod
    def reward_from_inputs(inputs: Array, z: Array, xp: ModuleType = np) -> Array:
        """r = z · φ from :meth:`reward_inputs`."""
        return xp.sum(inputs * z, axis=-1)

    @staticmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        phi = HalfCheetahMultiObjective.reward_features(obs, action, next_obs, xp)
        return xp.sum(phi * z, axis=-1)

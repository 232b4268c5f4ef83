"""PointTrajectory and PointReacher (thesis 001 §3.5; constants from docs/originals.md)."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.errors import TaskRLError
from taskrl.tasks.base import Array, TaskFamily

SPARSE_GOAL_WIDTH = 0.08
"""Width of the sparse goal bump s·exp(−d² / 0.08²) (the original code's ``--sparse s``:
``ReacherRelabelerWithGoalAndObs.calculate_path_reward`` in rlkit/torch/multitask/
gym_relabelers.py of alexlioralexli/generalized-hindsight)."""


def _normal_pdf(x: Array, sigma: float, xp: ModuleType) -> Array:
    return xp.exp(-0.5 * (x / sigma) ** 2) / (sigma * math.sqrt(2.0 * math.pi))


class PointTrajectory(TaskFamily):
    """2-D point mass that should follow a target curve parameterised by z = (θ, d, a).

    obs = (x, y, t/H); position control p ← clip(p + a/10, -1, 1); horizon 15.
    The reward is computed on the pre-step position (docs/originals.md): rotate p by θ, α = x/d,
    r = 0 if α < 0 else α · N(y − a·sin(π x / d); 0, σ = 0.05).
    """

    task_dim = 3
    horizon = 15
    state_attrs = ("_pos",)
    batch_dynamics = True
    sigma = 0.05

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(
            low=np.array([-1, -1, 0], np.float32), high=np.array([1, 1, 1], np.float32)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._pos = np.zeros(2, np.float32)
        super().__init__()

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        low = np.array([-math.pi, 0.75, -0.25])
        high = np.array([math.pi, 1.0, 0.25])
        return rng.uniform(low, high, size=(n, 3)).astype(np.float32)

    @staticmethod
    def reward(obs: Array, action: Array, next_obs: Array, z: Array, xp: ModuleType = np) -> Array:
        theta, d, amp = z[..., 0], z[..., 1], z[..., 2]
        px, py = obs[..., 0], obs[..., 1]
        c, s = xp.cos(theta), xp.sin(theta)
        x = c * px - s * py
        y = s * px + c * py
        alpha = x / d
        target_y = amp * xp.sin(math.pi * x / d)
        r = alpha * _normal_pdf(y - target_y, PointTrajectory.sigma, xp)
        return xp.where(alpha < 0, 0.0, r)

    def _reset_state(self) -> np.ndarray:
        self._pos = np.zeros((*self._batch_shape, 2), np.float32)
        return self._observe()

    def _step_state(self, action: np.ndarray) -> np.ndarray:
        self._pos = np.clip(self._pos + action / 10.0, -1.0, 1.0).astype(np.float32)
        return self._observe()

    def _observe(self) -> np.ndarray:
        t = np.full((*self._batch_shape, 1), self._t / self.horizon, np.float32)
        return np.concatenate([self._pos, t], axis=-1)


class PointReacher(TaskFamily):
    """2-D point mass reaching a goal, avoiding an obstacle, with an energy penalty.

    obs = (x, y, vx, vy, t/H); v ← clip(v + a/20, ±0.25); p ← clip(p + v, ±1); horizon 20.
    z = [u, v, θ_g, r_g, θ_o, r_o]; goal g = r_g(cos θ_g, sin θ_g), obstacle o likewise;
    w = (cos 2πu · sin φ, sin 2πu · sin φ, cos φ), φ = arccos(2v − 1);
    r = w0 (0.2 − ‖p − g‖) + w1 (−‖a‖) + w2 log10(‖p − o‖ + 0.01) / 5, with p the position
    after the step (the originals do not say; the post-step position is what the action earns).

    ``sparse=s`` (``PointReacher:sparse=1``): the goal term is the original code's sparse
    variant s·exp(−‖p − g‖² / 0.08²) instead of 0.2 − ‖p − g‖ (its ``--sparse s`` switch; the
    env's own ``reward_dist`` info is that bump with s = 1). Thesis 001 §3.5 does not say which
    goal term Fig 3.4b used; see BENCHMARKS.md (Generalized Hindsight) for what each shows.
    """

    task_dim = 6
    horizon = 20
    state_attrs = ("_pos", "_vel")
    batch_dynamics = True
    goal_slice = slice(2, 4)
    reward_term_names = ("goal", "energy", "safety")
    """Names of the reward terms weighted by w0, w1, w2 (read by ``taskrl fidelity``)."""
    task_low = np.array([0.0, 0.5, -math.pi, 0.15, -math.pi, 0.15])
    task_high = np.array([0.25, 1.0, math.pi, 0.3, math.pi, 0.3])

    def __init__(self, sparse: float | None = None) -> None:
        if sparse is not None and (isinstance(sparse, bool) or not isinstance(sparse, int | float)
                                   or not math.isfinite(sparse) or sparse <= 0):
            raise TaskRLError(f"PointReacher option sparse={sparse!r} must be a number > 0 (the "
                              "height s of the sparse goal term s·exp(−d²/0.08²)), or left out "
                              "for the dense 0.2 − d; PointReacher options: sparse")
        self.sparse = None if sparse is None else float(sparse)
        self.observation_space = gym.spaces.Box(
            low=np.array([-1, -1, -0.25, -0.25, 0], np.float32),
            high=np.array([1, 1, 0.25, 0.25, 1], np.float32),
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._pos = np.zeros(2, np.float32)
        self._vel = np.zeros(2, np.float32)
        super().__init__()

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.task_low, self.task_high, size=(n, 6)).astype(np.float32)

    @staticmethod
    def weights(z: Array, xp: ModuleType = np) -> tuple[Array, Array, Array]:
        """Reward weights (w0, w1, w2) on the positive octant of the unit sphere."""
        u, v = z[..., 0], z[..., 1]
        phi = xp.arccos(xp.clip(2.0 * v - 1.0, -1.0, 1.0))
        return (
            xp.cos(2 * math.pi * u) * xp.sin(phi),
            xp.sin(2 * math.pi * u) * xp.sin(phi),
            xp.cos(phi),
        )

    @staticmethod
    def goal(z: Array, xp: ModuleType = np) -> Array:
        return xp.stack([z[..., 3] * xp.cos(z[..., 2]), z[..., 3] * xp.sin(z[..., 2])], axis=-1)

    @staticmethod
    def obstacle(z: Array, xp: ModuleType = np) -> Array:
        return xp.stack([z[..., 5] * xp.cos(z[..., 4]), z[..., 5] * xp.sin(z[..., 4])], axis=-1)

    def reward_identity(self) -> tuple[Any, ...]:
        """The reward depends on the class and ``sparse`` (keys of the relabelers' caches)."""
        return (type(self), self.sparse)

    def reward(self, obs: Array, action: Array, next_obs: Array, z: Array,
               xp: ModuleType = np) -> Array:
        w0, w1, w2 = PointReacher.weights(z, xp)
        p = next_obs[..., :2]
        dist = xp.linalg.norm(p - PointReacher.goal(z, xp), axis=-1)
        if self.sparse is None:
            goal_term = 0.2 - dist
        else:
            goal_term = self.sparse * xp.exp(-(dist ** 2) / SPARSE_GOAL_WIDTH ** 2)
        energy_term = -xp.linalg.norm(action, axis=-1)
        safety_term = xp.log10(xp.linalg.norm(p - PointReacher.obstacle(z, xp), axis=-1) + 0.01) / 5
        return w0 * goal_term + w1 * energy_term + w2 * safety_term

    def achieved_goal(self, obs: Array, xp: ModuleType = np) -> Array:
        """Goal part (θ_g, r_g) of z that the position in ``obs`` achieves."""
        x, y = obs[..., 0], obs[..., 1]
        return xp.stack([xp.arctan2(y, x), xp.sqrt(x**2 + y**2)], axis=-1)

    def _reset_state(self) -> np.ndarray:
        self._pos = np.zeros((*self._batch_shape, 2), np.float32)
        self._vel = np.zeros((*self._batch_shape, 2), np.float32)
        return self._observe()

    def _step_state(self, action: np.ndarray) -> np.ndarray:
        self._vel = np.clip(self._vel + action / 20.0, -0.25, 0.25).astype(np.float32)
        self._pos = np.clip(self._pos + self._vel, -1.0, 1.0).astype(np.float32)
        return self._observe()

    def _observe(self) -> np.ndarray:
        t = np.full((*self._batch_shape, 1), self._t / self.horizon, np.float32)
        return np.concatenate([self._pos, self._vel, t], axis=-1)

"""The Tradeoff family of the relabeling analyses' tests: a one-dimensional task whose optimal
policy and value are known in closed form (tests/analysis/test_fidelity.py,
test_value_error.py)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import gymnasium as gym
import numpy as np

from taskrl.tasks.base import TaskFamily

H, GAMMA = 5, 0.9
LO, HI = 0.5, 1.45


class Tradeoff(TaskFamily):
    """z = θ ∈ [0.5, 1.45]; r = cos θ · a − sin θ · a² (progress vs energy, weights on the
    unit circle as PointReacher's are on the sphere). Linear: features (a, −a²), weights
    (cos θ, sin θ). The optimal action is a* = cot θ / 2 ∈ (0, 1) at every step, so a
    trajectory of the scripted policy identifies its θ exactly."""

    task_dim = 1
    horizon = H
    FEATURES = ("progress", "energy")

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        super().__init__()

    def sample_tasks(self, rng, n):
        return rng.uniform(LO, HI, (n, 1)).astype(np.float32)

    @staticmethod
    def reward_features(obs, action, next_obs, xp=np):
        a = action[..., 0]
        return xp.stack([a, -a * a], axis=-1)

    @staticmethod
    def reward_weights(z, xp=np):
        return xp.stack([xp.cos(z[..., 0]), xp.sin(z[..., 0])], axis=-1)

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return xp.sum(Tradeoff.reward_features(obs, action, next_obs, xp)
                      * Tradeoff.reward_weights(z, xp), axis=-1)

    def _reset_state(self):
        return np.zeros(1, np.float32)

    def _step_state(self, action):
        return np.array([self._t / H], np.float32)


def scripted_policy(obs, z):
    return (0.5 / np.tan(z[:, :1].astype(np.float64))).astype(np.float32)  # a* = cot θ / 2


def exact_value(s, z):
    """V*(s, v) = Σ_{k < H − t} γ^k · cos²θ / (4 sin θ), t = H · s[0] (the optimal return)."""
    remaining = np.rint(H * (1.0 - s[:, 0])).astype(int)
    disc = np.array([sum(GAMMA**k for k in range(n)) for n in remaining])
    th = z[:, 0].astype(np.float64)
    return disc * np.cos(th) ** 2 / (4 * np.sin(th))


def tree(path: Path) -> dict[str, str]:
    """SHA-256 of every file under ``path`` (to check that a command left it unchanged)."""
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}

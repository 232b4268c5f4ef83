"""Stepping a list of envs in one process with one batched action (PPO and V-MPO samplers)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def step_envs(
    envs: list[gym.Env], actions: np.ndarray, low: np.ndarray, high: np.ndarray,
    ep_returns: np.ndarray, finished: list[float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step env ``i`` with ``clip(actions[i], low, high)``; reset an env whose episode ended.

    Returns ``(next_obs (N, d) float32, rewards (N,), dones (N,))``; ``dones[i] = 1`` when
    the episode of env ``i`` ended at this step (termination or time limit) and ``next_obs[i]``
    is then the first observation of its next episode. ``ep_returns`` accumulates per-env
    returns in place; each finished episode's return is appended to ``finished``.
    """
    n = len(envs)
    rewards, dones = np.zeros(n, np.float32), np.zeros(n, np.float32)
    next_obs = []
    for i, env in enumerate(envs):
        o, r, term, trunc, _ = env.step(np.clip(actions[i], low, high))
        rewards[i] = r
        ep_returns[i] += r
        if term or trunc:
            dones[i] = 1.0
            finished.append(float(ep_returns[i]))
            ep_returns[i] = 0.0
            o, _ = env.reset()
        next_obs.append(o)
    return np.asarray(next_obs, np.float32), rewards, dones

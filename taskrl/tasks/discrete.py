"""Discrete action spaces through the continuous-action machinery (samplers, episode loops).

:class:`DiscreteActions` presents a ``Discrete(n)`` env with a one-dimensional
:class:`DiscreteBox` action space, ``[start, start + n − 1]``: an action is the index as a
float, rounded and passed on as an int. The samplers and :func:`~taskrl.rollout.episodes.
run_episodes` clip actions to the box and store them as float32 (integers below 2²⁴ are exact),
so nothing else changes; the policies (PPO's and V-MPO's categorical heads) see ``space.n``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class DiscreteBox(gym.spaces.Box):
    """``Box([start], [start + n − 1])`` that remembers it stands for ``Discrete(n, start)``."""

    def __init__(self, n: int, start: int = 0, seed: Any = None) -> None:
        super().__init__(low=float(start), high=float(start + n - 1), shape=(1,),
                         dtype=np.float32, seed=seed)
        self.n, self.start = int(n), int(start)

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        return np.array([self.start + self.np_random.integers(self.n)], np.float32)

    def __repr__(self) -> str:
        return f"DiscreteBox({self.n}, start={self.start})"


class DiscreteActions(gym.ActionWrapper):
    """A ``Discrete`` env acting on :class:`DiscreteBox` actions (module docstring)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.action_space
        assert isinstance(space, gym.spaces.Discrete)
        self.action_space = DiscreteBox(int(space.n), int(space.start))

    def action(self, action: Any) -> int:
        value = float(np.asarray(action, np.float64).reshape(-1)[0])
        lo, hi = self.action_space.start, self.action_space.start + self.action_space.n - 1
        return int(min(max(round(value), lo), hi))


def discrete_actions(space: gym.Space) -> int | None:
    """The number of actions of a :class:`DiscreteBox` space, None for a continuous one."""
    return space.n if isinstance(space, DiscreteBox) else None

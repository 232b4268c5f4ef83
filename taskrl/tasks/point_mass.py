"""PointMass: a kinematic 2-D point, the toy task of the hierarchical baselines' tests.

The point starts near the origin (uniform in ±``start_noise``), moves ``p ← clip(p +
step_size · clip(a, −1, 1), ±arena)`` and observes its position ``(x, y)`` — the whole
observation is the "robot" part (``robot_obs_dim = 2``), so HiPPO, DIAYN, Option-Critic and HIRO
all run on it unchanged; with ``com_obs`` the position is appended once more (the ground-truth
position the Gather / Block envs append, the goal space of HIRO). Rewards:

* ``reward="none"``: 0 (skill discovery: DIAYN);
* ``reward="dense"``: ``−‖p − g‖`` with the goal ``g = (goal_x, goal_y)``;
* ``reward="sparse"``: 1 while ``‖p − g‖ < goal_radius``, else 0.

Episodes are truncated after ``horizon`` steps; nothing terminates. The position and step
counter are the env's extra state (exact mid-episode checkpoints).
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["PointMass"]


class PointMass(gym.Env):
    """Kinematic point mass in ``[−arena, arena]²`` (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, horizon: int = 50, step_size: float = 0.1, arena: float = 2.0,
                 reward: Literal["none", "dense", "sparse"] = "none", goal_x: float = 1.0,
                 goal_y: float = 1.0, goal_radius: float = 0.2, start_noise: float = 0.05,
                 com_obs: bool = False) -> None:
        if horizon < 1 or step_size <= 0 or arena <= 0:
            raise ValueError("need horizon >= 1, step_size > 0, arena > 0")
        if reward not in ("none", "dense", "sparse"):
            raise ValueError(f"reward={reward!r}; valid: none, dense, sparse")
        self.horizon, self.step_size, self.arena = int(horizon), float(step_size), float(arena)
        self.reward_kind = reward
        self.goal = np.array([goal_x, goal_y], np.float64)
        self.goal_radius, self.start_noise = float(goal_radius), float(start_noise)
        self.com_obs = bool(com_obs)
        self.robot_obs_dim = 2
        dim = 4 if self.com_obs else 2
        self.observation_space = spaces.Box(-arena, arena, (dim,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.p = np.zeros(2)
        self._t = 0

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.p, self.p]) if self.com_obs else self.p.copy()

    def _reward(self) -> float:
        d = float(np.linalg.norm(self.p - self.goal))
        if self.reward_kind == "dense":
            return -d
        if self.reward_kind == "sparse":
            return float(d < self.goal_radius)
        return 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.p = self.np_random.uniform(-self.start_noise, self.start_noise, 2)
        self._t = 0
        return self._obs(), {}

    def step(self, action: Any):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        self.p = np.clip(self.p + self.step_size * a, -self.arena, self.arena)
        self._t += 1
        return self._obs(), self._reward(), False, self._t >= self.horizon, {}

    def get_extra_state(self) -> dict[str, Any]:
        return {"p": self.p.tolist(), "t": self._t}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.p = np.asarray(state["p"], np.float64)
        self._t = int(state["t"])

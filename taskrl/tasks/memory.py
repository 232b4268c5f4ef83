"""CueRecall: a memory sanity task (issue "V-MPO with a Gated Transformer-XL").

A cue c ∈ {−1, +1} is shown only in the first observation; every later observation shows 0.
At the last of ``length`` steps the reward is ``c · clip(a₀, −1, 1)``; every other step gives
0. A memoryless policy cannot beat an expected return of 0; one that remembers the cue gets 1.
obs = (cue or 0, t / length).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class CueRecall(gym.Env):
    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, length: int = 10) -> None:
        self.length = length
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._cue = 1.0
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._cue = float(self.np_random.choice([-1.0, 1.0]))
        self._t = 0
        return np.array([self._cue, 0.0], np.float32), {}

    def get_extra_state(self) -> dict[str, Any]:
        return {"cue": self._cue, "t": self._t}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self._cue, self._t = float(state["cue"]), int(state["t"])

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        last = self._t >= self.length
        reward = self._cue * float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1)) if last else 0.0
        obs = np.array([0.0, self._t / self.length], np.float32)
        return obs, reward, last, False, {}

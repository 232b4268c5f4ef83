"""HIRO's goal machinery (Nachum et al. 2018, §3.2–3.3), in numpy.

* Goal transition (Eq. 2 there): h(s_t, g_t, s_{t+1}) = s_t + g_t − s_{t+1} (on the goal
  dimensions), so the target point s_t + g_t stays put while the lower level moves; its reward
  is r_lo = −‖s_t + g_t − s_{t+1}‖₂.
* Off-policy correction (§3.3, Eq. 5–6): a stored high-level transition (s_t, g̃_t, Σ R,
  s_{t+c}) is relabelled with the goal among K candidates — the original goal, s_{t+c} − s_t,
  and K − 2 draws from N(s_{t+c} − s_t, (σ · scale)²), clipped to the goal range — that
  maximises log μ_lo(a_{t:t+c−1} | s_{t:t+c−1}, g̃_{t:t+c−1}) ∝ −½ Σ_i ‖a_i − μ_lo(s_i, g̃_i)‖²
  with g̃_i carried along by h (a Gaussian lower level of fixed variance).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def goal_transition(s: np.ndarray, g: np.ndarray, s_next: np.ndarray) -> np.ndarray:
    """h(s, g, s') = s + g − s' on goal-space coordinates (any matching shapes)."""
    return s + g - s_next


def goal_candidates(goal: np.ndarray, s0: np.ndarray, s_end: np.ndarray, scale: float,
                    n_candidates: int, rng: np.random.Generator, sigma: float = 0.5
                    ) -> np.ndarray:
    """``(M, K, G)``: per transition the original ``goal (M, G)``, ``s_end − s0`` and
    ``K − 2`` Gaussian draws around it (std ``sigma · scale``), all clipped to ±``scale``."""
    diff = s_end - s0
    m, g = goal.shape
    noise = rng.standard_normal((m, max(n_candidates - 2, 0), g)) * sigma * scale
    cands = np.concatenate([goal[:, None], diff[:, None], diff[:, None] + noise], axis=1)
    return np.clip(cands[:, :n_candidates], -scale, scale)


def segment_log_likelihood(candidates: np.ndarray, seg_states: np.ndarray,
                           seg_obs: np.ndarray, seg_actions: np.ndarray, seg_len: np.ndarray,
                           low_mean: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``(M, K)``: −½ Σ_{i < len} ‖a_i − μ_lo([o_i, g̃_i])‖² for each candidate g̃ with
    g̃_i = g̃ + s_0 − s_i (h applied i times). ``seg_states (M, c, G)`` are the goal-space
    coordinates of the segment's states, ``seg_obs (M, c, d)`` their observations,
    ``seg_actions (M, c, a)`` the lower level's actions, ``seg_len (M,)`` the segment lengths
    (≤ c); ``low_mean`` maps ``(n, d + G)`` lower-level inputs to ``(n, a)`` mean actions."""
    m, k, _ = candidates.shape
    c = seg_states.shape[1]
    goals = candidates[:, :, None, :] + (seg_states[:, :1] - seg_states)[:, None]  # (M,K,c,G)
    obs = np.broadcast_to(seg_obs[:, None], (m, k, c, seg_obs.shape[-1]))
    inputs = np.concatenate([obs, goals], axis=-1).reshape(m * k * c, -1).astype(np.float32)
    mu = np.asarray(low_mean(inputs)).reshape(m, k, c, -1)
    mask = (np.arange(c)[None] < seg_len[:, None]).astype(np.float64)  # (M, c)
    sq = ((seg_actions[:, None] - mu) ** 2).sum(-1)  # (M, K, c)
    return -0.5 * (sq * mask[:, None]).sum(-1)


class RingBuffer:
    """Fixed-capacity FIFO of named arrays (``fields``: name → per-item shape), sampled
    uniformly with the caller's Generator; its whole content is checkpointable arrays."""

    def __init__(self, capacity: int, fields: dict[str, tuple[int, ...]]) -> None:
        self.capacity = int(capacity)
        self.data = {k: np.zeros((self.capacity, *shape), np.float32)
                     for k, shape in fields.items()}
        self.ptr = 0
        self.size = 0

    def add(self, items: dict[str, np.ndarray]) -> None:
        n = len(next(iter(items.values())))
        idx = (self.ptr + np.arange(n)) % self.capacity
        for k, v in items.items():
            self.data[k][idx] = v
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
        idx = rng.integers(self.size, size=shape)
        return {k: v[idx] for k, v in self.data.items()}

    def state_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        out = {f"{prefix}/{k}": v for k, v in self.data.items()}  # fixed shapes
        out[f"{prefix}/_ptr_size"] = np.array([self.ptr, self.size], np.int64)
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray], prefix: str) -> None:
        self.ptr, self.size = (int(x) for x in arrays[f"{prefix}/_ptr_size"])
        for k, v in self.data.items():
            v[...] = arrays[f"{prefix}/{k}"]

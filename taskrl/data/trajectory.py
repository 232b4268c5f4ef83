"""A trajectory record and the cache of the N most recent ones (thesis 001, Algorithm 4, D)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """One episode collected under task ``z``.

    ``obs, next_obs: (T, obs_dim)``, ``actions: (T, act_dim)``, ``terminated: (T,)``,
    ``z: (task_dim,)`` the task the policy was pursuing, ``rewards: (T,)`` the stepped
    rewards under ``z`` (what the replay stores for families that cannot recompute rewards,
    e.g. a gymnasium env as a one-task family).
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    z: np.ndarray
    rewards: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def discounted_returns(
    family: Any, traj_obs: Any, traj_act: Any, traj_next: Any, mask: Any, tasks: Any,
    gamma: float, xp: ModuleType = np,
) -> Any:
    """R(τ | v) = Σ_t γ^t r(s_t, a_t, v) (thesis 001, Algorithm 4 line 4) for many τ and v.

    ``traj_*: (N, T, dim)``, ``mask: (N, T)`` (1 for real steps), ``tasks: (K, task_dim)``.
    Returns ``(K, N)``.
    """
    T = traj_obs.shape[1]
    r = family.reward(
        traj_obs[None], traj_act[None], traj_next[None], tasks[:, None, None, :], xp=xp
    )  # (K, N, T)
    disc = gamma ** xp.arange(T, dtype=xp.float32)
    return xp.sum(r * mask[None] * disc, axis=-1)


class TrajectoryCache:
    """Ring buffer of the ``capacity`` most recent trajectories, padded to the horizon.

    :meth:`derived` keeps per-trajectory summaries (e.g. AIR's discounted reward features),
    each computed once, when first asked for after the trajectory entered the cache. They are
    not checkpointed: after :meth:`load_state_dict` they are recomputed from the same data,
    with the same bits.
    """

    def __init__(self, capacity: int, horizon: int, obs_dim: int, act_dim: int) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, horizon, obs_dim), np.float32)
        self.actions = np.zeros((capacity, horizon, act_dim), np.float32)
        self.next_obs = np.zeros((capacity, horizon, obs_dim), np.float32)
        self.mask = np.zeros((capacity, horizon), np.float32)
        self.size = 0
        self.pos = 0
        self._stamp = np.zeros(capacity, np.int64)  # per slot: which write it holds (0: none)
        self._writes = 0
        self._derived: dict[Any, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def horizon(self) -> int:
        return int(self.obs.shape[1])

    def add(self, traj: Trajectory) -> None:
        T = len(traj)
        i = self.pos
        self.obs[i] = 0.0
        self.actions[i] = 0.0
        self.next_obs[i] = 0.0
        self.mask[i] = 0.0
        self.obs[i, :T] = traj.obs
        self.actions[i, :T] = traj.actions
        self.next_obs[i, :T] = traj.next_obs
        self.mask[i, :T] = 1.0
        self._writes += 1
        self._stamp[i] = self._writes
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The filled part: ``(obs, actions, next_obs, mask)`` each ``(size, T, ...)``."""
        n = self.size
        return self.obs[:n], self.actions[:n], self.next_obs[:n], self.mask[:n]

    def padded(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``traj`` laid out as one cache slot: ``(obs, actions, next_obs, mask)`` padded with
        zeros to the horizon (mask 1 on real steps)."""
        T, H = len(traj), self.horizon
        pad = [(0, H - T), (0, 0)]
        mask = np.zeros(H, np.float32)
        mask[:T] = 1.0
        return (np.pad(traj.obs.astype(np.float32), pad),
                np.pad(traj.actions.astype(np.float32), pad),
                np.pad(traj.next_obs.astype(np.float32), pad), mask)

    def derived(self, key: Any,
                fn: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                ) -> np.ndarray:
        """``(capacity, ...)`` array whose row i is ``fn(obs[i], actions[i], next_obs[i],
        mask[i])`` for every filled slot (other rows are zeros). ``fn`` runs once per
        trajectory and ``key``: only for slots written since the last call with this key.
        ``key`` must name everything ``fn`` depends on besides the slot (e.g. family, γ)."""
        entry = self._derived.get(key)
        todo = np.flatnonzero((self._stamp != (entry[1] if entry else 0)) & (self._stamp > 0))
        if entry is None:
            if self.size == 0:
                return np.zeros((self.capacity, 0), np.float64)
            first = np.asarray(fn(self.obs[todo[0]], self.actions[todo[0]],
                                  self.next_obs[todo[0]], self.mask[todo[0]]))
            entry = (np.zeros((self.capacity, *first.shape), first.dtype),
                     np.zeros(self.capacity, np.int64))
            self._derived[key] = entry
            entry[0][todo[0]] = first
            entry[1][todo[0]] = self._stamp[todo[0]]
            todo = todo[1:]
        values, stamps = entry
        for i in todo:
            values[i] = fn(self.obs[i], self.actions[i], self.next_obs[i], self.mask[i])
            stamps[i] = self._stamp[i]
        return values

    def state_dict(self) -> dict[str, Any]:
        return {
            "obs": self.obs, "actions": self.actions, "next_obs": self.next_obs,
            "mask": self.mask, "size": np.int64(self.size), "pos": np.int64(self.pos),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k in ("obs", "actions", "next_obs", "mask"):
            getattr(self, k)[...] = state[k]
        self.size = int(state["size"])
        self.pos = int(state["pos"])
        # Filled slots: the ring's write order ends at pos − 1. New stamps, derived recomputed.
        self._derived.clear()
        self._stamp[:] = 0
        order = (self.pos - self.size + np.arange(self.size)) % self.capacity
        self._stamp[order] = self._writes + 1 + np.arange(self.size)
        self._writes += self.size

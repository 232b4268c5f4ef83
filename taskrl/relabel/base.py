"""The relabeler contract (DESIGN.md, "Relabeler")."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from taskrl.data.trajectory import Trajectory, TrajectoryCache, discounted_returns
from taskrl.tasks.base import TaskFamily

ValueFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""V(s, z) for ``s: (K, obs_dim)``, ``z: (K, task_dim)`` → ``(K,)`` (thesis 001, Eq. 3.8)."""


@dataclass
class RelabelContext:
    """What a relabeler may look at: the family, past trajectories, the agent's value, an RNG."""

    family: TaskFamily
    gamma: float
    rng: np.random.Generator
    cache: TrajectoryCache | None = None
    value_fn: ValueFn | None = None


class Relabeler(Protocol):
    """``select`` returns, per trajectory, the relabeled task sets to store besides the original.

    Each task set is ``(task_dim,)`` (one task for the whole trajectory) or ``(T, task_dim)``.
    """

    name: str

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        ...


def candidate_tasks(traj: Trajectory, ctx: RelabelContext, k: int) -> np.ndarray:
    """K candidate tasks: K−1 random v ~ T plus the trajectory's own z (ORIGINALS.md). ``(K, d)``."""
    random = ctx.family.sample_tasks(ctx.rng, k - 1)
    return np.concatenate([traj.z[None].astype(np.float32), random], axis=0)


def trajectory_returns(traj: Trajectory, tasks: np.ndarray, ctx: RelabelContext) -> np.ndarray:
    """R(τ|v) = Σ_t γ^t r(s_t, a_t, v) for each ``v`` in ``tasks (K, d)`` → ``(K,)``."""
    mask = np.ones((1, len(traj)), np.float32)
    returns = discounted_returns(ctx.family, traj.obs[None], traj.actions[None],
                                 traj.next_obs[None], mask, tasks, ctx.gamma)
    return np.asarray(returns, np.float32)[:, 0]


def advantages(
    traj: Trajectory, tasks: np.ndarray, returns: np.ndarray, ctx: RelabelContext
) -> np.ndarray:
    """Â(τ, v) = R(τ|v) − V(s_0, v) (thesis 001, Eq. 3.5 / Algorithm 5 line 4)."""
    if ctx.value_fn is None:
        raise ValueError("advantage estimates need ctx.value_fn (the agent's V(s, z))")
    s0 = np.broadcast_to(traj.obs[0], (tasks.shape[0], traj.obs.shape[-1]))
    return returns - np.asarray(ctx.value_fn(np.ascontiguousarray(s0), tasks), np.float32)


def top_m(scores: tuple[np.ndarray, ...], m: int) -> np.ndarray:
    """Indices of the m best entries, ranked by ``scores[0]`` then ``scores[1]``, ... (desc)."""
    order = np.lexsort(tuple(-s for s in reversed(scores)))
    return order[:m]

"""Relabeling strategies for Generalized Hindsight (thesis 001, §3.4-3.5)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from taskrl.data.trajectory import Trajectory, TrajectoryCache, discounted_returns
from taskrl.registry import RELABELERS
from taskrl.relabel.base import (
    CompactReward,
    LinearReward,
    RelabelContext,
    RelabelerBase,
    advantages,
    candidate_tasks,
    check_compact_reward,
    check_linear_reward,
    compact_reward,
    linear_reward,
    returns_from_features,
    top_m,
    trajectory_returns,
)

_RETURNS_FNS: dict[tuple[Any, float], Callable[..., jax.Array]] = {}
"""Jitted R(τ|v) over the AIR cache, per (family's ``reward_identity()``, γ)."""
_INPUT_RETURNS_FNS: dict[tuple[Any, float], Callable[..., jax.Array]] = {}
"""The same over cached compact reward inputs (``reward_from_inputs``)."""


@dataclass
class NoRelabel(RelabelerBase):
    """Baseline "None": store only the original transitions (no diagnostics: ``{}``)."""

    name: str = "none"

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        return [[] for _ in trajectories]


@dataclass
class RandomRelabel(RelabelerBase):
    """Baseline "IU" (intentional-unintentional): m random z' ~ T per trajectory."""

    m: int = 1
    name: str = "random"

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        out = [list(ctx.family.sample_tasks(ctx.rng, self.m)) for _ in trajectories]
        self._record(trajectories, out)
        return out


@dataclass
class HERRelabel(RelabelerBase):
    """HER "future" strategy on the goal part of z (thesis 001 §3.5, Andrychowicz et al.).

    For each step t a goal achieved at a uniformly drawn step k ≥ t replaces the goal part of
    the original z; the other parts (weights, obstacle) stay. Returns ``m`` per-step task sets.
    """

    m: int = 1
    name: str = "her"

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        fam = ctx.family
        if fam.goal_slice is None:
            fam.achieved_goal(trajectories[0].obs[:1])  # raises the family's clear error
        out = []
        for traj in trajectories:
            T = len(traj)
            achieved = np.asarray(fam.achieved_goal(traj.next_obs), np.float32)  # (T, g)
            sets = []
            for _ in range(self.m):
                future = ctx.rng.integers(np.arange(T), T)  # k ~ U{t..T-1}
                z = np.repeat(traj.z[None].astype(np.float32), T, axis=0)
                z[:, fam.goal_slice] = achieved[future]
                sets.append(z)
            out.append(sets)
        self._record(trajectories, out)
        return out


class _Scores:
    """Per-call accumulator of the score of each chosen candidate and of the own z (candidate
    0 when ``ctx.own_candidate``), for :meth:`RelabelerBase.diagnostics`."""

    def __init__(self) -> None:
        self.chosen: dict[str, list[float]] = {}
        self.own: dict[str, list[float]] = {}

    def add(self, name: str, values: np.ndarray, idx: np.ndarray, ctx: RelabelContext) -> None:
        self.chosen.setdefault(name, []).extend(np.asarray(values, np.float64)[idx].tolist())
        if ctx.own_candidate:
            self.own.setdefault(name, []).append(float(values[0]))

    def stats(self) -> dict[str, float]:
        out = {f"chosen_{k}_mean": float(np.mean(v)) for k, v in self.chosen.items() if v}
        out.update({f"own_{k}_mean": float(np.mean(v)) for k, v in self.own.items() if v})
        return out


@dataclass
class MaxRewardRelabel(RelabelerBase):
    """Maximum-reward relabeling: z' = argmax_k R(τ|v_k) (thesis 001, Eq. 3.6).

    Diagnostics add ``chosen_return_mean`` / ``own_return_mean`` (discounted R(τ|·))."""

    k: int = 100
    m: int = 1
    name: str = "max_reward"

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        out, scores = [], _Scores()
        for traj in trajectories:
            tasks = candidate_tasks(traj, ctx, self.k)
            returns = trajectory_returns(traj, tasks, ctx)
            idx = top_m((returns,), self.m)
            scores.add("return", returns, idx, ctx)
            out.append(list(tasks[idx]))
        self._record(trajectories, out, **scores.stats())
        return out


@dataclass
class AdvantageRelabel(RelabelerBase):
    """Advantage relabeling (thesis 001, Algorithm 5; Eq. 3.7-3.8).

    z' = argmax_k R(τ|v_k) − V(s_0, v_k), V = min(Q1, Q2)(s_0, π(s_0, v), v).
    Diagnostics add ``chosen_return_mean``, ``chosen_advantage_mean``, ``chosen_value_mean``
    and the same for the own z (``own_*``).
    """

    k: int = 100
    m: int = 1
    name: str = "advantage"

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        out, scores = [], _Scores()
        for traj in trajectories:
            tasks = candidate_tasks(traj, ctx, self.k)
            returns = trajectory_returns(traj, tasks, ctx)
            adv = advantages(traj, tasks, returns, ctx)
            idx = top_m((adv,), self.m)
            scores.add("return", returns, idx, ctx)
            scores.add("advantage", adv, idx, ctx)
            scores.add("value", returns - adv, idx, ctx)
            out.append(list(tasks[idx]))
        self._record(trajectories, out, **scores.stats())
        return out


@dataclass
class AIRRelabel(RelabelerBase):
    """Approximate IRL relabeling (thesis 001, Algorithm 4; Eq. 3.4-3.5).

    For each candidate v_k: the percentile P̂(τ, v_k) = (1/N) Σ_i 1{R(τ|v_k) ≥ R(τ_i|v_k)} of
    the new trajectory among the N cached ones; return the m candidates with the highest
    percentile, ties broken by the advantage estimate Â(τ, v_k) (by the raw return when no
    value function is given). With an empty cache every percentile is 1, so the tie-break decides.

    Returns over the cache, two ways with the same result:

    - generic: one jitted XLA call of fixed shape (K, 1 + N) over the padded trajectories,
      K × N × T reward evaluations (O(NT) per candidate, thesis §3.4);
    - linear fast path (``linear=True`` and a family with ``reward_features``,
      :mod:`taskrl.relabel.base`): R = w(v) · Φ(τ) with each trajectory's discounted feature
      sum Φ computed once in the cache, K × N × F multiply-adds in float64;
    - compact-input path (``compact=True``, a family with ``reward_inputs`` /
      ``reward_from_inputs`` and no linear path): the generic XLA call on each trajectory's
      ``(T, G)`` inputs, cached once, instead of on the observations.

    The paths agree up to float32 rounding (a comparison whose two returns differ by less
    than about 1e-6 relative may come out differently); exact ties (a cached copy of τ) stay
    exact on every path.

    Diagnostics add ``air_chosen_percentile`` (mean P̂ of the chosen tasks),
    ``air_own_percentile`` (P̂ of the own z), ``air_top_ties`` (mean number of candidates
    sharing the top percentile, what the tie-break decides among), ``air_cache_size`` and the
    chosen / own return and advantage means.
    """

    k: int = 100
    m: int = 1
    name: str = "air"
    linear: bool = True
    """Use the linear-reward fast path where the family declares one."""
    compact: bool = True
    """Use the compact-input path where the family declares one (and no linear path runs)."""

    def percentiles(self, traj: Trajectory, tasks: np.ndarray, ctx: RelabelContext) -> np.ndarray:
        """P̂(τ, v) for each candidate (thesis 001 Algorithm 4, line 5). ``(K,)``."""
        return self._returns_and_percentiles(traj, tasks, ctx)[1]

    def _returns_and_percentiles(
        self, traj: Trajectory, tasks: np.ndarray, ctx: RelabelContext
    ) -> tuple[np.ndarray, np.ndarray]:
        """R(τ|v) and P̂(τ, v), ``(K,)`` each.

        τ's returns are computed exactly like the cached ones (generic: as row 0 of the same
        ``(1 + N, T)`` XLA batch; linear: Φ of the same padded layout), so a trajectory equal
        to a cached one ties exactly, as the ≥ of thesis 001 Eq. 3.4 requires.
        """
        cache = ctx.cache
        if cache is None:
            cache = TrajectoryCache(1, len(traj), traj.obs.shape[-1], traj.actions.shape[-1])
        lin = linear_reward(ctx.family) if self.linear else None
        comp = compact_reward(ctx.family) if self.compact and lin is None else None
        if lin is not None:
            returns, cached = self._linear_returns(lin, traj, tasks, ctx, cache)
        elif comp is not None:
            returns, cached = self._compact_returns(comp, traj, tasks, ctx, cache)
        else:
            returns, cached = self._generic_returns(traj, tasks, ctx, cache)
        if cache.size == 0:
            return returns, np.ones(len(tasks), np.float32)
        valid = np.arange(cache.capacity) < cache.size
        beats = (returns[:, None] >= cached) & valid[None]
        return returns, beats.sum(axis=1).astype(np.float32) / cache.size

    def _generic_returns(self, traj: Trajectory, tasks: np.ndarray, ctx: RelabelContext,
                         cache: TrajectoryCache) -> tuple[np.ndarray, np.ndarray]:
        obs, act, nxt, mask = cache.padded(traj)
        all_returns = np.asarray(self._compiled(ctx)(
            np.concatenate([obs[None], cache.obs]), np.concatenate([act[None], cache.actions]),
            np.concatenate([nxt[None], cache.next_obs]),
            np.concatenate([mask[None], cache.mask]), tasks,
        ))  # (K, 1 + capacity)
        return all_returns[:, 0], all_returns[:, 1:]

    @staticmethod
    def _linear_returns(lin: LinearReward, traj: Trajectory, tasks: np.ndarray,
                        ctx: RelabelContext, cache: TrajectoryCache
                        ) -> tuple[np.ndarray, np.ndarray]:
        check_linear_reward(ctx.family, lin, traj, tasks)
        gamma = ctx.gamma

        def phi(o: np.ndarray, a: np.ndarray, n: np.ndarray, m: np.ndarray) -> np.ndarray:
            return lin.discounted_features(o, a, n, m, gamma)

        new = phi(*cache.padded(traj))[None]  # (1, F)
        w = lin.task_weights(tasks)  # (K, F)
        returns = returns_from_features(w, new)[:, 0]
        if cache.size == 0:
            return returns, np.zeros((len(tasks), cache.capacity))
        feats = cache.derived(("discounted_features", ctx.family.reward_identity(), gamma), phi)
        return returns, returns_from_features(w, feats)

    @staticmethod
    def _compact_returns(comp: CompactReward, traj: Trajectory, tasks: np.ndarray,
                         ctx: RelabelContext, cache: TrajectoryCache
                         ) -> tuple[np.ndarray, np.ndarray]:
        check_compact_reward(ctx.family, comp, traj, tasks)

        def inputs(o: np.ndarray, a: np.ndarray, n: np.ndarray, m: np.ndarray) -> np.ndarray:
            return comp.trajectory_inputs(o, a, n)

        obs, act, nxt, mask = cache.padded(traj)
        new = inputs(obs, act, nxt, mask)  # (H, G)
        if cache.size:
            cached = cache.derived(("reward_inputs", ctx.family.reward_identity()), inputs)
        else:
            cached = np.zeros((cache.capacity, *new.shape), np.float32)
        key = (ctx.family.reward_identity(), ctx.gamma)
        if key not in _INPUT_RETURNS_FNS:
            gamma = ctx.gamma

            def fn(x: jax.Array, m: jax.Array, v: jax.Array) -> jax.Array:
                r = comp.from_inputs(x[None], v[:, None, None, :], xp=jnp)  # (K, 1 + N, H)
                disc = gamma ** jnp.arange(x.shape[1], dtype=jnp.float32)
                return jnp.sum(jnp.where(m[None] > 0, r, 0.0) * disc, axis=-1)

            _INPUT_RETURNS_FNS[key] = jax.jit(fn)
        all_returns = np.asarray(_INPUT_RETURNS_FNS[key](
            np.concatenate([new[None], cached]), np.concatenate([mask[None], cache.mask]),
            np.asarray(tasks, np.float32)))
        return all_returns[:, 0], all_returns[:, 1:]

    def _compiled(self, ctx: RelabelContext) -> Callable[..., jax.Array]:
        key = (ctx.family.reward_identity(), ctx.gamma)
        if key not in _RETURNS_FNS:  # shared by every AIR instance (compiled once per shape)
            family, gamma = ctx.family, ctx.gamma

            def fn(obs, act, nxt, mask, tasks):
                return discounted_returns(family, obs, act, nxt, mask, tasks, gamma, xp=jnp)

            _RETURNS_FNS[key] = jax.jit(fn)
        return _RETURNS_FNS[key]

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        out, scores, ties = [], _Scores(), []
        for traj in trajectories:
            tasks = candidate_tasks(traj, ctx, self.k)
            returns, pct = self._returns_and_percentiles(traj, tasks, ctx)
            adv = advantages(traj, tasks, returns, ctx) if ctx.value_fn is not None else None
            idx = top_m((pct, returns if adv is None else adv), self.m)
            scores.add("percentile", pct, idx, ctx)
            scores.add("return", returns, idx, ctx)
            if adv is not None:
                scores.add("advantage", adv, idx, ctx)
            ties.append(float(np.sum(pct == pct.max())))
            out.append(list(tasks[idx]))
        stats = scores.stats()
        for side in ("chosen", "own"):  # the percentiles under the names of plan interface 1
            if f"{side}_percentile_mean" in stats:
                stats[f"air_{side}_percentile"] = stats.pop(f"{side}_percentile_mean")
        if ties:
            stats["air_top_ties"] = float(np.mean(ties))
        stats["air_cache_size"] = float(ctx.cache.size if ctx.cache is not None else 0)
        self._record(trajectories, out, **stats)
        return out


# ---- registration: one entry per strategy, with what it needs declared --------------------
RELABELERS.register("none", lambda k, m: NoRelabel(),
                    "baseline None: only the original transitions")
RELABELERS.register("random", lambda k, m: RandomRelabel(m=m),
                    "baseline IU: m random tasks z' ~ T per trajectory")
RELABELERS.register("her", lambda k, m: HERRelabel(m=m),
                    "HER future strategy on the goal part of z", needs_goal=True)
RELABELERS.register("max_reward", lambda k, m: MaxRewardRelabel(k=k, m=m),
                    "argmax_k R(tau|v_k) (thesis 001 Eq. 3.6)")
RELABELERS.register("advantage", lambda k, m: AdvantageRelabel(k=k, m=m),
                    "advantage relabeling (thesis 001 Algorithm 5)", needs_value=True)
RELABELERS.register("air", lambda k, m: AIRRelabel(k=k, m=m),
                    "approximate IRL relabeling (thesis 001 Algorithm 4)", needs_value=True,
                    needs_cache=True)

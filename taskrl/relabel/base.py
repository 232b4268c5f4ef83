"""The relabeler contract (DESIGN.md, "Relabeler"), the steps shared by the strategies, and
the optional linear-reward fast path.

**Linear rewards.** A family whose reward is linear in fixed per-step features may declare it
(agreed with the task families, plan interface 3)::

    @staticmethod
    def reward_features(obs, action, next_obs, xp=np) -> Array   # (..., F)
    @staticmethod
    def reward_weights(z, xp=np) -> Array                       # (..., F); optional

with ``reward(obs, action, next_obs, z) == sum(reward_features(...) * reward_weights(z), -1)``.
Without ``reward_weights`` the weights are ``z`` itself (HalfCheetahMultiObjective:
``r = z · [velocity, ctrl, height, angular velocity]``, docs/originals.md). Then
R(τ|v) = Σ_t γ^t f_t · w(v) = Φ(τ) · w(v) with Φ(τ) = Σ_t γ^t f_t (thesis 001 Algorithm 4,
line 4), so AIR's K × N returns are one (K, F) × (F, N) product over discounted feature sums
that the cache computes once per trajectory (:meth:`TrajectoryCache.derived`).

**Compact inputs.** A family may also split its reward into z-independent per-step inputs
and a function of them and z (every issue-12 family does; AntDirection's are
``[v_x, v_y, rest]``)::

    @staticmethod
    def reward_inputs(obs, action, next_obs, xp=np) -> Array           # (..., G)
    @staticmethod
    def reward_from_inputs(inputs, z, xp=np) -> Array                  # (...)

with ``reward == reward_from_inputs(reward_inputs(...), z)``. AIR then caches each
trajectory's ``(T, G)`` inputs once and evaluates its K × N × T rewards on them instead of on
the full observations (what the reward does not depend on is never re-read K times).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from taskrl.data.trajectory import Trajectory, TrajectoryCache, discounted_returns
from taskrl.errors import TaskRLError
from taskrl.tasks.base import TaskFamily

ValueFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""V(s, z) for ``s: (K, obs_dim)``, ``z: (K, task_dim)`` → ``(K,)`` (thesis 001, Eq. 3.8)."""


@dataclass
class RelabelContext:
    """What a relabeler may look at: the family, past trajectories, the agent's value, an RNG.

    ``own_candidate``: whether the trajectory's own z is one of the K candidates (first), as
    the original code has it (docs/originals.md); off, all K are drawn from T as in thesis 001
    Algorithm 4 line 2. The field's default keeps the original's layout (the hand-computed
    relabeler tests use it); the hindsight trainer passes ``GHConfig.own_candidate``, whose
    default (off) follows the thesis, and the fidelity analysis (Fig 3.7) always draws all K.
    """

    family: TaskFamily
    gamma: float
    rng: np.random.Generator
    cache: TrajectoryCache | None = None
    value_fn: ValueFn | None = None
    own_candidate: bool = True


class Relabeler(Protocol):
    """``select`` returns, per trajectory, the relabeled task sets to store besides the original.

    Each task set is ``(task_dim,)`` (one task for the whole trajectory) or ``(T, task_dim)``.
    ``diagnostics`` describes the last ``select`` call as flat ``{name: float}`` (plan
    interface 1; the hindsight trainer logs them as ``relabel/<name>``); ``{}`` before the
    first call. Subclass :class:`RelabelerBase` to get it.
    """

    name: str

    def select(self, trajectories: list[Trajectory], ctx: RelabelContext) -> list[list[np.ndarray]]:
        ...

    def diagnostics(self) -> dict[str, float]:
        ...


class RelabelerBase:
    """Default :meth:`diagnostics` (``{}``) and :meth:`_record`, which the strategies call at
    the end of ``select`` with what they chose."""

    _last_diagnostics: dict[str, float]

    def diagnostics(self) -> dict[str, float]:
        """Statistics of the last ``select`` call (``{}`` before the first one):

        - ``n_relabeled``: task sets returned; ``own_task_share``: the share of them equal to
          their trajectory's own z (at every step, for per-step sets);
        - ``chosen_z_mean_<i>`` / ``chosen_z_std_<i>``: mean / std of coordinate i of the
          chosen tasks (per-step sets count each step);
        - strategy-specific entries (e.g. AIR's ``air_chosen_percentile``).
        """
        return dict(getattr(self, "_last_diagnostics", {}))

    def _record(self, trajectories: Sequence[Trajectory], chosen: Sequence[Sequence[np.ndarray]],
                **extra: float) -> None:
        self._last_diagnostics = {**chosen_task_stats(trajectories, chosen),
                                  **{k: float(v) for k, v in extra.items()}}


def chosen_task_stats(trajectories: Sequence[Trajectory],
                      chosen: Sequence[Sequence[np.ndarray]]) -> dict[str, float]:
    """``n_relabeled``, ``own_task_share`` and ``chosen_z_mean_<i>`` / ``chosen_z_std_<i>``
    (see :meth:`RelabelerBase.diagnostics`); ``{}`` when nothing was chosen."""
    rows, own = [], []
    for traj, sets in zip(trajectories, chosen, strict=True):
        for z in sets:
            z = np.asarray(z, np.float32)
            own.append(bool(np.all(z == traj.z.astype(np.float32))))
            rows.append(z.reshape(-1, z.shape[-1]))
    if not rows:
        return {}
    allz = np.concatenate(rows).astype(np.float64)
    out = {"n_relabeled": float(len(own)), "own_task_share": float(np.mean(own))}
    for i, (m, s) in enumerate(zip(allz.mean(axis=0), allz.std(axis=0), strict=True)):
        out[f"chosen_z_mean_{i}"] = float(m)
        out[f"chosen_z_std_{i}"] = float(s)
    return out


def candidate_tasks(traj: Trajectory, ctx: RelabelContext, k: int) -> np.ndarray:
    """K candidate tasks: K−1 random v ~ T plus the trajectory's own z first (docs/originals.md),
    or K random ones when ``ctx.own_candidate`` is off. ``(K, d)``."""
    if not ctx.own_candidate:
        return np.asarray(ctx.family.sample_tasks(ctx.rng, k), np.float32)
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


# ---- linear rewards: R(τ|v) = Φ(τ) · w(v) -------------------------------------------------
@dataclass(frozen=True)
class LinearReward:
    """A family's declared ``reward_features`` and weights (module docstring)."""

    features: Callable[..., Any]
    weights: Callable[..., Any]

    def discounted_features(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray,
                            mask: np.ndarray, gamma: float) -> np.ndarray:
        """Φ(τ) = Σ_t γ^t mask_t f(s_t, a_t, s_{t+1}) for one padded trajectory ``(T, ...)``
        → ``(F,)`` float64. One trajectory per call, so the same data gives the same bits
        wherever it sits (new trajectory or cache slot): exact ties stay exact (Eq. 3.4's ≥)."""
        f = np.asarray(self.features(obs, actions, next_obs, xp=np), np.float64)  # (T, F)
        real = np.asarray(mask)[:, None] > 0
        disc = gamma ** np.arange(obs.shape[0], dtype=np.float64)
        return (np.where(real, f, 0.0) * disc[:, None]).sum(axis=0)  # padding never counts

    def task_weights(self, tasks: np.ndarray) -> np.ndarray:
        """w(v) for ``tasks (K, d)`` → ``(K, F)`` float64."""
        return np.asarray(self.weights(np.asarray(tasks, np.float64), xp=np), np.float64)


def returns_from_features(weights: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """R[k, i] = Σ_f w[k, f] Φ[i, f] for ``weights (K, F)``, ``phi (N, F)`` → ``(K, N)``.

    Written as F elementwise multiply-adds (not a BLAS product), so every entry is computed
    in the same order: two equal Φ rows give bit-equal returns."""
    out = np.zeros((weights.shape[0], phi.shape[0]), np.float64)
    for f in range(weights.shape[1]):
        out += weights[:, f, None] * phi[None, :, f]
    return out


def _identity_weights(z: Any, xp: Any = np) -> Any:
    return z


def linear_reward(family: TaskFamily) -> LinearReward | None:
    """The family's :class:`LinearReward` if it declares ``reward_features``, else None."""
    features = getattr(family, "reward_features", None)
    if not callable(features):
        return None
    weights = getattr(family, "reward_weights", None)
    return LinearReward(features, weights if callable(weights) else _identity_weights)


_CHECKED: set[Any] = set()
"""Family classes whose declared linear reward was checked against their ``reward``."""


def check_linear_reward(family: TaskFamily, lin: LinearReward, traj: Trajectory,
                        tasks: np.ndarray) -> None:
    """Once per family class: Σ_f f·w(z) must equal ``reward`` on ``traj`` for ``tasks``
    (relative 1e-4 of the reward scale), else a :class:`TaskRLError` — a wrong declaration
    would silently change every relabel."""
    if family.reward_identity() in _CHECKED:
        return
    z = np.asarray(tasks[: min(len(tasks), 8)], np.float32)
    want = np.asarray(family.reward(traj.obs[None], traj.actions[None], traj.next_obs[None],
                                    z[:, None, :], xp=np), np.float64)  # (k, T)
    f = np.asarray(lin.features(traj.obs, traj.actions, traj.next_obs, xp=np), np.float64)
    w = lin.task_weights(z)
    if f.ndim != 2 or f.shape[0] != len(traj) or w.shape != (len(z), f.shape[1]):
        raise TaskRLError(
            f"{type(family).__name__}.reward_features gives shape {f.shape} and its weights "
            f"{w.shape}; they must be (T, F) and (K, F): fix the family's reward_features")
    got = w @ f.T
    scale = max(1.0, float(np.abs(want).max()))
    if not np.allclose(got, want, rtol=1e-4, atol=1e-4 * scale):
        raise TaskRLError(
            f"{type(family).__name__}.reward_features · weights differs from its reward by up "
            f"to {float(np.abs(got - want).max()):.3g}: fix reward_features/reward_weights or "
            "remove them (relabelers then use reward alone)")
    _CHECKED.add(family.reward_identity())


# ---- compact inputs: r = g(inputs(s, a, s'), z) ---------------------------------------------
@dataclass(frozen=True)
class CompactReward:
    """A family's declared ``reward_inputs`` / ``reward_from_inputs`` (module docstring)."""

    inputs: Callable[..., Any]
    from_inputs: Callable[..., Any]

    def trajectory_inputs(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray
                          ) -> np.ndarray:
        """``(T, G)`` float32 inputs of one padded trajectory (one per call: equal data gives
        equal bits, whether new trajectory or cache slot)."""
        return np.asarray(self.inputs(obs, actions, next_obs, xp=np), np.float32)


def compact_reward(family: TaskFamily) -> CompactReward | None:
    """The family's :class:`CompactReward` if it declares both methods, else None."""
    inputs = getattr(family, "reward_inputs", None)
    from_inputs = getattr(family, "reward_from_inputs", None)
    if callable(inputs) and callable(from_inputs):
        return CompactReward(inputs, from_inputs)
    return None


_CHECKED_COMPACT: set[Any] = set()


def check_compact_reward(family: TaskFamily, comp: CompactReward, traj: Trajectory,
                         tasks: np.ndarray) -> None:
    """Once per family class: ``reward_from_inputs(reward_inputs(...), z)`` must equal
    ``reward`` on ``traj`` (relative 1e-4 of the reward scale), else a :class:`TaskRLError`."""
    if family.reward_identity() in _CHECKED_COMPACT:
        return
    z = np.asarray(tasks[: min(len(tasks), 8)], np.float32)
    want = np.asarray(family.reward(traj.obs[None], traj.actions[None], traj.next_obs[None],
                                    z[:, None, :], xp=np), np.float64)  # (k, T)
    x = comp.trajectory_inputs(traj.obs, traj.actions, traj.next_obs)
    got = np.asarray(comp.from_inputs(x[None], z[:, None, :], xp=np), np.float64)
    scale = max(1.0, float(np.abs(want).max()))
    if got.shape != want.shape or not np.allclose(got, want, rtol=1e-4, atol=1e-4 * scale):
        raise TaskRLError(
            f"{type(family).__name__}.reward_from_inputs(reward_inputs(...)) differs from its "
            "reward: fix reward_inputs/reward_from_inputs or remove them (relabelers then use "
            "reward alone)")
    _CHECKED_COMPACT.add(family.reward_identity())

"""Relabelers of thesis 001 ch. 3: AIR (Alg. 4, Eq. 3.4-3.5), Advantage (Alg. 5, Eq. 3.7),
Maximum-Reward (Eq. 3.6), random (IU), HER "future", none — each on a case with a known answer.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from taskrl.data import Trajectory, TrajectoryCache
from taskrl.errors import TaskRLError
from taskrl.relabel import RELABELERS, RelabelContext, make_relabeler, strategies
from taskrl.relabel.base import candidate_tasks, trajectory_returns
from taskrl.relabel.strategies import (
    AdvantageRelabel,
    AIRRelabel,
    HERRelabel,
    MaxRewardRelabel,
    NoRelabel,
    RandomRelabel,
)
from taskrl.tasks import PointReacher, PointTrajectory
from taskrl.tasks.base import TaskFamily

GAMMA = 0.9
H = 4
S = sum(GAMMA**t for t in range(H))  # Σ_t γ^t over a 4-step trajectory = 3.439


class LinearToy(TaskFamily):
    """r(s, a, s' | z) = z · s[:2]; ``sample_tasks`` cycles through a fixed list.

    A trajectory that sits at feature f for all H steps has R(τ|v) = (v · f) · S, so every
    return below is hand-computable. The third observation entry is a flag the reward ignores
    (1 at s0, 0 afterwards), so a value function can tell s0 from other states.
    """

    task_dim = 2
    horizon = H

    def __init__(self, fixed):
        self.fixed = np.asarray(fixed, np.float32)
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (3,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        super().__init__()

    def sample_tasks(self, rng, n):
        return self.fixed[np.arange(n) % len(self.fixed)].copy()

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return xp.sum(obs[..., :2] * z, axis=-1)

    def _reset_state(self):
        return np.zeros(3, np.float32)

    def _step_state(self, action):
        return np.zeros(3, np.float32)


def const_traj(f, z=(0.0, -1.0), T=H):
    obs = np.zeros((T, 3), np.float32)
    obs[:, :2] = f
    obs[0, 2] = 1.0
    return Trajectory(
        obs=obs, actions=np.zeros((T, 1), np.float32), next_obs=obs.copy(),
        terminated=np.arange(T) == T - 1, z=np.asarray(z, np.float32),
    )


# Candidates (after the trajectory's own z = (0, −1)):
E1, E2, DIAG, BIG = (1.0, 0.0), (0.0, 1.0), (math.sqrt(0.5), math.sqrt(0.5)), (3.0, 0.0)
FIXED = [E1, E2, DIAG, BIG]
K = 1 + len(FIXED)


def toy_setup(cached_features=((1.0, 0.0), (0.0, 1.0)), value_fn=None, fixed=FIXED):
    fam = LinearToy(fixed)
    cache = TrajectoryCache(8, H, obs_dim=3, act_dim=1)
    for f in cached_features:
        cache.add(const_traj(f))
    ctx = RelabelContext(family=fam, gamma=GAMMA, rng=np.random.default_rng(0), cache=cache,
                         value_fn=value_fn)
    return ctx


def pick(relabeler, traj, ctx):
    out = relabeler.select([traj], ctx)
    assert len(out) == 1
    return np.asarray(out[0])


# ---------------------------------------------------------------------------------------
# candidate_tasks, trajectory_returns
# ---------------------------------------------------------------------------------------
def test_candidate_tasks_own_z_first_then_random():
    fam = PointReacher()
    traj = const_traj((0, 0), z=np.arange(6) / 10)  # z need not come from T
    ctx = RelabelContext(family=fam, gamma=GAMMA, rng=np.random.default_rng(3))
    tasks = candidate_tasks(traj, ctx, 7)
    assert tasks.shape == (7, 6) and tasks.dtype == np.float32
    np.testing.assert_array_equal(tasks[0], traj.z)
    np.testing.assert_array_equal(tasks[1:], fam.sample_tasks(np.random.default_rng(3), 6))
    assert candidate_tasks(traj, ctx, 1).shape == (1, 6)


def test_trajectory_returns_hand_computed():
    ctx = toy_setup()
    traj = const_traj((0.6, 0.6))
    tasks = np.array([E1, DIAG, BIG, (0.0, -1.0)], np.float32)
    expected = np.array([0.6 * S, 1.2 * math.sqrt(0.5) * S, 1.8 * S, -0.6 * S])
    np.testing.assert_allclose(trajectory_returns(traj, tasks, ctx), expected, rtol=1e-5)


def test_trajectory_returns_discounting_order():
    # Reward 1 only at t = 2 → R = γ².
    ctx = toy_setup()
    obs = np.zeros((H, 3), np.float32)
    obs[2, 0] = 1.0
    traj = Trajectory(obs, np.zeros((H, 1), np.float32), obs, np.zeros(H, bool),
                      np.zeros(2, np.float32))
    r = trajectory_returns(traj, np.array([E1], np.float32), ctx)
    assert r[0] == pytest.approx(GAMMA**2, rel=1e-6)


# ---------------------------------------------------------------------------------------
# AIR (Algorithm 4; Eq. 3.4, 3.5)
# ---------------------------------------------------------------------------------------
def test_air_picks_the_task_where_trajectory_beats_the_cache():
    # New τ at f = (0.6, 0.6); cache {(1, 0), (0, 1)}. Returns / S:
    #   own (0,−1): −0.6 vs {0, −1}  → P = 1/2      E1: 0.6 vs {1, 0} → 1/2
    #   E2: 0.6 vs {0, 1}            → 1/2          DIAG: 0.849 vs {0.707, 0.707} → 1
    #   BIG (3,0): 1.8 vs {3, 0}     → 1/2  (largest raw return, but not a demonstration)
    ctx = toy_setup()
    traj = const_traj((0.6, 0.6))
    air = AIRRelabel(k=K, m=1)
    tasks = candidate_tasks(traj, ctx, K)
    np.testing.assert_allclose(air.percentiles(traj, tasks, ctx), [0.5, 0.5, 0.5, 1.0, 0.5])
    np.testing.assert_allclose(pick(air, traj, ctx), [DIAG], rtol=1e-6)
    # Maximum-reward relabeling is fooled by the scale of BIG (thesis §3.4, Eq. 3.6 discussion).
    np.testing.assert_allclose(pick(MaxRewardRelabel(k=K, m=1), traj, ctx), [BIG])


def test_air_top_m_ties_broken_by_raw_return_without_value_fn():
    # m = 2: DIAG (P = 1), then among the P = 1/2 ties the highest return: BIG (1.8 S).
    ctx = toy_setup()
    out = pick(AIRRelabel(k=K, m=2), const_traj((0.6, 0.6)), ctx)
    np.testing.assert_allclose(out, [DIAG, BIG], rtol=1e-6)


def test_air_ties_broken_by_advantage_with_value_fn():
    # V(s, z) = 10 · z0 · s[2] (s[2] = 1 only at s0). Among the P = 1/2 ties, Â = R − V is
    #   own: −0.6 S = −2.06, E1: 0.6 S − 10 = −7.94, E2: 0.6 S = 2.06, BIG: 1.8 S − 30 = −23.8
    # → E2 wins although BIG and E1 have higher or equal raw returns.
    def value_fn(s, z):
        return 10.0 * z[:, 0] * s[:, 2]

    ctx = toy_setup(value_fn=value_fn)
    out = pick(AIRRelabel(k=K, m=2), const_traj((0.6, 0.6)), ctx)
    np.testing.assert_allclose(out, [DIAG, E2], rtol=1e-6)


def test_air_equal_percentile_higher_advantage_wins_over_higher_return():
    # Two candidates, both with P = 1 (cache trajectory at the origin scores 0 on both):
    # A = (2, 0): R = 1.2 S, B = (0, 1): R = 0.6 S. V(s0, A) = 5, V(s0, B) = 0
    # → Â(A) = 4.13 − 5 < Â(B) = 2.06: B with value_fn, A (higher R) without.
    A, B = (2.0, 0.0), (0.0, 1.0)
    traj = const_traj((0.6, 0.6), z=(0.0, -1.0))  # own z: R = −0.6 S < 0 → P = 0

    def value_fn(s, z):
        return np.where(z[:, 0] > 1.5, 5.0, 0.0) * s[:, 2]

    ctx = toy_setup(cached_features=[(0.0, 0.0)], value_fn=value_fn, fixed=[A, B])
    air = AIRRelabel(k=3, m=1)
    np.testing.assert_allclose(air.percentiles(traj, candidate_tasks(traj, ctx, 3), ctx),
                               [0.0, 1.0, 1.0])
    np.testing.assert_allclose(pick(air, traj, ctx), [B])
    ctx = toy_setup(cached_features=[(0.0, 0.0)], value_fn=None, fixed=[A, B])
    np.testing.assert_allclose(pick(air, traj, ctx), [A])


@pytest.mark.parametrize("empty", ["none", "size0"])
def test_air_empty_cache_tie_break_decides(empty):
    ctx = toy_setup(cached_features=[])
    if empty == "none":
        ctx.cache = None
    traj = const_traj((0.6, 0.6))
    air = AIRRelabel(k=K, m=1)
    np.testing.assert_array_equal(air.percentiles(traj, candidate_tasks(traj, ctx, K), ctx),
                                  np.ones(K))
    # No value_fn → raw return decides → BIG.
    np.testing.assert_allclose(pick(air, traj, ctx), [BIG])
    # With V(s0, z) = 10 z0: Â own −2.06, E1 −7.94, E2 2.06, DIAG 2.92 − 7.07, BIG −23.8 → E2.
    ctx.value_fn = lambda s, z: 10.0 * z[:, 0] * s[:, 2]
    np.testing.assert_allclose(pick(air, traj, ctx), [E2])


def test_air_percentile_excludes_stale_slots_and_counts_only_size():
    # Percentile is over the N = size filled slots only; empty slots (zeros) must not count.
    ctx = toy_setup(cached_features=[(1.0, 0.0)])  # one cached trajectory, capacity 8
    traj = const_traj((0.6, 0.6))
    p = AIRRelabel(k=K).percentiles(traj, candidate_tasks(traj, ctx, K), ctx)
    # own: −0.6 vs 0 → 0; E1: 0.6 vs 1 → 0; E2: 0.6 vs 0 → 1; DIAG: 0.85 vs 0.71 → 1; BIG → 0.
    np.testing.assert_allclose(p, [0.0, 0.0, 1.0, 1.0, 0.0])


def test_air_ties_with_cached_trajectories_count():
    # Eq. 3.4 counts ties (≥). γ = 1 and features 0.5 keep every return exact in float32,
    # so a cached copy of τ is an exact tie on every candidate.
    half = (0.5, 0.5)
    ctx = toy_setup(cached_features=[(0.5, 0.5), (1.0, 1.0)], fixed=[E1, E2, half, BIG])
    ctx.gamma = 1.0
    traj = const_traj((0.5, 0.5))
    p = AIRRelabel(k=K).percentiles(traj, candidate_tasks(traj, ctx, K), ctx)
    # R/H: own (0,−1): −0.5 vs {−0.5, −1} → 1; E1: 0.5 vs {0.5, 1} → 1/2; E2 → 1/2;
    # (½, ½): 0.5 vs {0.5, 1} → 1/2; BIG: 1.5 vs {1.5, 3} → 1/2.
    np.testing.assert_array_equal(p, [1.0, 0.5, 0.5, 0.5, 0.5])


def _rollouts(env, rng, n, min_len=None):
    trajs = []
    for z in env.sample_tasks(rng, n):
        env.set_task(z)
        obs, _ = env.reset()
        rows, done = [], False
        while not done:
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            nxt, _, term, trunc, _ = env.step(a)
            rows.append((obs, a, nxt, term))
            obs, done = nxt, term or trunc
        T = len(rows) if min_len is None else int(rng.integers(min_len, len(rows) + 1))
        rows = rows[:T]
        trajs.append(Trajectory(
            obs=np.array([r[0] for r in rows]), actions=np.array([r[1] for r in rows]),
            next_obs=np.array([r[2] for r in rows]), terminated=np.array([r[3] for r in rows]),
            z=np.asarray(z, np.float32),
        ))
    return trajs


def _brute_force_percentile(fam, traj, cached, tasks, gamma):
    """Eq. 3.4 with explicit loops in float64: (1/N) Σ_j 1{R(τ|v) ≥ R(τ_j|v)}."""

    def ret(tr, v):
        return sum(gamma**t * float(fam.reward(tr.obs[t], tr.actions[t], tr.next_obs[t], v))
                   for t in range(len(tr)))

    out = np.zeros(len(tasks))
    for k, v in enumerate(tasks):
        r_new = ret(traj, v)
        out[k] = np.mean([r_new >= ret(tr, v) for tr in cached])
    return out


def _sparse_reacher() -> PointReacher:
    return PointReacher(sparse=1.0)


@pytest.mark.parametrize("cls", [PointReacher, PointTrajectory, _sparse_reacher],
                         ids=["PointReacher", "PointTrajectory", "PointReacher-sparse"])
def test_air_percentiles_match_brute_force(cls):
    """After the dense PointReacher (same γ) compiled AIR's returns function, the sparse
    variant still gets its own reward: the compiled functions are keyed by the family's
    ``reward_identity()``, not its class."""
    env = cls()
    rng = np.random.default_rng(11)
    cap = 6
    history = _rollouts(env, rng, 9, min_len=env.horizon // 2)  # variable lengths: padding
    cache = TrajectoryCache(cap, env.horizon, env.observation_space.shape[0], 2)
    for tr in history:
        cache.add(tr)  # wraps: only the last 6 remain
    new = _rollouts(env, rng, 3)
    ctx = RelabelContext(family=env, gamma=0.9, rng=np.random.default_rng(12), cache=cache)
    air = AIRRelabel(k=40)
    for traj in new:
        tasks = candidate_tasks(traj, ctx, 40)
        got = air.percentiles(traj, tasks, ctx)
        expected = _brute_force_percentile(env, traj, history[-cap:], tasks, 0.9)
        np.testing.assert_array_equal(got, expected.astype(np.float32))
        assert len(np.unique(got)) > 1  # a non-trivial case


def test_air_select_is_argmax_percentile_on_point_reacher():
    env = PointReacher()
    rng = np.random.default_rng(13)
    cache = TrajectoryCache(10, env.horizon, 5, 2)
    for tr in _rollouts(env, rng, 10):
        cache.add(tr)
    new = _rollouts(env, rng, 4)
    air = AIRRelabel(k=30, m=1)
    out = air.select(new, RelabelContext(env, 0.97, np.random.default_rng(14), cache=cache))
    assert len(out) == 4 and all(len(o) == 1 and o[0].shape == (6,) for o in out)
    # Replaying the same RNG stream: each pick has the highest percentile among its candidates.
    ctx = RelabelContext(env, 0.97, np.random.default_rng(14), cache=cache)
    for traj, chosen in zip(new, out, strict=True):
        tasks = candidate_tasks(traj, ctx, 30)
        p = air.percentiles(traj, tasks, ctx)
        idx = np.flatnonzero(np.all(tasks == chosen[0], axis=1))
        assert len(idx) == 1 and p[idx[0]] == p.max()


def test_air_identical_cached_trajectory_counts_as_beaten():
    # Cache full of copies of τ: every comparison is a tie, and Eq. 3.4 counts ties (≥),
    # so every candidate's percentile must be exactly 1.
    env = PointReacher()
    rng = np.random.default_rng(15)
    trajs = _rollouts(env, rng, 5)
    air = AIRRelabel(k=100)
    pct = []
    for traj in trajs:
        cache = TrajectoryCache(3, env.horizon, 5, 2)
        for _ in range(3):
            cache.add(traj)
        ctx = RelabelContext(env, 0.97, np.random.default_rng(16), cache=cache)
        pct.append(air.percentiles(traj, candidate_tasks(traj, ctx, 100), ctx))
    np.testing.assert_array_equal(np.stack(pct), 1.0)


def test_air_uses_candidate_tasks_hook(monkeypatch):
    # Candidates come from strategies.candidate_tasks: patching it fixes them exactly.
    ctx = toy_setup()
    fixed = np.array([(0.0, -1.0), DIAG, E1], np.float32)
    monkeypatch.setattr(strategies, "candidate_tasks", lambda traj, ctx, k: fixed)
    np.testing.assert_allclose(pick(AIRRelabel(k=3), const_traj((0.6, 0.6)), ctx), [DIAG])


# ---------------------------------------------------------------------------------------
# Advantage (Algorithm 5, Eq. 3.7) and Maximum-Reward (Eq. 3.6)
# ---------------------------------------------------------------------------------------
def test_advantage_picks_argmax_return_minus_value():
    # V(s, z) = 10 · z0 · s[2]; Â: own −2.06, E1 −7.94, E2 2.06, DIAG 2.92 − 7.07 = −4.15,
    # BIG 6.19 − 30 = −23.8. Top-3 by Â: E2, own, DIAG.
    calls = []

    def value_fn(s, z):
        calls.append((np.array(s), np.array(z)))
        return 10.0 * z[:, 0] * s[:, 2]

    ctx = toy_setup(value_fn=value_fn)
    traj = const_traj((0.6, 0.6))
    np.testing.assert_allclose(pick(AdvantageRelabel(k=K, m=1), traj, ctx), [E2])
    np.testing.assert_allclose(pick(AdvantageRelabel(k=K, m=3), traj, ctx),
                               [E2, (0.0, -1.0), DIAG], rtol=1e-6)
    # V is evaluated at s0 (broadcast to the K candidates) and the K candidate tasks.
    s, z = calls[0]
    assert s.shape == (K, 3) and z.shape == (K, 2)
    np.testing.assert_array_equal(s, np.tile(traj.obs[0], (K, 1)))
    np.testing.assert_allclose(z, [(0.0, -1.0), *FIXED], rtol=1e-6)


def test_advantage_with_zero_value_is_max_reward():
    ctx = toy_setup(value_fn=lambda s, z: np.zeros(len(z)))
    traj = const_traj((0.6, 0.6))
    np.testing.assert_allclose(pick(AdvantageRelabel(k=K, m=2), traj, ctx), [BIG, DIAG],
                               rtol=1e-6)


def test_advantage_without_value_fn_raises():
    ctx = toy_setup()
    with pytest.raises(ValueError, match="value_fn"):
        AdvantageRelabel(k=K).select([const_traj((0.6, 0.6))], ctx)


def test_max_reward_picks_argmax_return():
    ctx = toy_setup()
    # f = (0.6, 0.6): returns/S own −0.6, E1 0.6, E2 0.6, DIAG 0.85, BIG 1.8 → BIG, DIAG.
    np.testing.assert_allclose(pick(MaxRewardRelabel(k=K, m=2), const_traj((0.6, 0.6)), ctx),
                               [BIG, DIAG], rtol=1e-6)
    # f = (0, 0.9): own −0.9, E1 0, E2 0.9, DIAG 0.64, BIG 0 → E2.
    np.testing.assert_allclose(pick(MaxRewardRelabel(k=K, m=1), const_traj((0.0, 0.9)), ctx),
                               [E2])


def test_max_reward_on_point_reacher_against_brute_force():
    env = PointReacher()
    traj = _rollouts(env, np.random.default_rng(17), 1)[0]
    ctx = RelabelContext(env, 0.97, np.random.default_rng(18))
    (chosen,) = MaxRewardRelabel(k=50, m=1).select([traj], ctx)[0]
    tasks = candidate_tasks(traj, RelabelContext(env, 0.97, np.random.default_rng(18)), 50)
    rets = [sum(0.97**t * float(env.reward(traj.obs[t], traj.actions[t], traj.next_obs[t], v))
                for t in range(len(traj))) for v in tasks]
    np.testing.assert_array_equal(chosen, tasks[int(np.argmax(rets))])


# ---------------------------------------------------------------------------------------
# random (IU), none
# ---------------------------------------------------------------------------------------
def test_random_relabel_m_tasks_inside_distribution():
    env = PointReacher()
    trajs = _rollouts(env, np.random.default_rng(19), 3)
    out = RandomRelabel(m=4).select(trajs, RelabelContext(env, 0.97, np.random.default_rng(20)))
    assert len(out) == 3 and all(len(o) == 4 for o in out)
    allz = np.stack([z for o in out for z in o])
    assert allz.shape == (12, 6)
    assert np.all(allz >= env.task_low.astype(np.float32))
    assert np.all(allz <= env.task_high.astype(np.float32))
    assert len(np.unique(allz, axis=0)) == 12  # fresh draws, not repeats
    # Not the trajectories' own tasks.
    for tr, o in zip(trajs, out, strict=True):
        assert not any(np.array_equal(tr.z, z) for z in o)
    # Pure given the RNG.
    again = RandomRelabel(m=4).select(trajs, RelabelContext(env, 0.97, np.random.default_rng(20)))
    np.testing.assert_array_equal(allz, np.stack([z for o in again for z in o]))


def test_none_relabel_returns_nothing():
    env = PointReacher()
    trajs = _rollouts(env, np.random.default_rng(21), 2)
    ctx = RelabelContext(env, 0.97, np.random.default_rng(0))
    assert NoRelabel().select(trajs, ctx) == [[], []]


# ---------------------------------------------------------------------------------------
# HER "future"
# ---------------------------------------------------------------------------------------
def test_her_future_goals_and_unchanged_non_goal_parts():
    env = PointReacher()
    trajs = _rollouts(env, np.random.default_rng(22), 3)
    her = HERRelabel(m=2)
    out = her.select(trajs, RelabelContext(env, 0.97, np.random.default_rng(23)))
    assert len(out) == 3
    gs = env.goal_slice
    non_goal = np.ones(6, bool)
    non_goal[gs] = False
    own_step, later_step, distinct = 0, 0, []
    for traj, sets in zip(trajs, out, strict=True):
        T = len(traj)
        assert len(sets) == 2
        achieved = env.achieved_goal(traj.next_obs)  # goal achieved at steps 0..T-1
        for z in sets:
            assert z.shape == (T, 6)
            # Non-goal parts (weights u, v; obstacle θ_o, r_o) are the original z at every step.
            np.testing.assert_array_equal(z[:, non_goal], np.tile(traj.z[non_goal], (T, 1)))
            for t in range(T):
                # Goal at step t is one achieved at some k ≥ t (and not one from the past).
                match = np.flatnonzero(np.all(np.isclose(achieved, z[t, gs], atol=1e-6), axis=1))
                assert np.any(match >= t), (t, match)
                if t < T - 1:
                    own_step += int(t in match)
                    later_step += int(np.any(match > t))
            # The last step can only use its own achieved goal.
            np.testing.assert_allclose(z[-1, gs], achieved[-1], atol=1e-6)
            distinct.append(len(np.unique(z[:, gs], axis=0)))
    # "future" (k ~ U{t..T−1}), neither "final" (k = T−1) nor "next" (k = t): before the last
    # step, both k = t and k > t occur, and each set uses many different achieved goals.
    assert own_step > 0 and later_step > own_step
    assert min(distinct) > 3


def test_her_relabeled_goal_reward_matches_family_reward():
    # With k = t at the last step, the goal term is maximal: goal at the achieved position.
    env = PointReacher()
    traj = _rollouts(env, np.random.default_rng(24), 1)[0]
    (z,) = HERRelabel(m=1).select([traj], RelabelContext(env, 0.97, np.random.default_rng(25)))[0]
    p_last = traj.next_obs[-1, :2]
    np.testing.assert_allclose(PointReacher.goal(z[-1]), p_last, atol=1e-6)


def test_her_on_point_trajectory_raises():
    env = PointTrajectory()
    trajs = _rollouts(env, np.random.default_rng(26), 1)
    with pytest.raises(TaskRLError, match="goal"):
        HERRelabel().select(trajs, RelabelContext(env, 0.9, np.random.default_rng(0)))


# ---------------------------------------------------------------------------------------
# make_relabeler
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", RELABELERS)
def test_make_relabeler_known_names(name):
    r = make_relabeler(name, k=7, m=2)
    assert r.name == name
    if hasattr(r, "k"):
        assert r.k == 7
    if name != "none":
        assert r.m == 2


def test_make_relabeler_unknown_name_lists_valid():
    with pytest.raises(TaskRLError) as info:
        make_relabeler("airr")
    msg = str(info.value)
    assert "airr" in msg
    for name in ("none", "random", "her", "max_reward", "advantage", "air"):
        assert name in msg

"""AIR's linear-reward fast path (thesis 001 Algorithm 4 with R(τ|v) = Φ(τ) · w(v)) against
the generic path, and the cache's per-trajectory derived features."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from taskrl.data import Trajectory, TrajectoryCache
from taskrl.errors import TaskRLError
from taskrl.relabel import RelabelContext, strategies
from taskrl.relabel.base import (
    _CHECKED,
    candidate_tasks,
    linear_reward,
    returns_from_features,
)
from taskrl.relabel.strategies import AIRRelabel
from taskrl.tasks.base import TaskFamily

OBS, ACT = 5, 2


class LinearCheetah(TaskFamily):
    """A HalfCheetahMultiObjective-shaped family: z on S³ with components 1 and 2 ≥ 0,
    r = z · [obs0, −0.1‖a‖², next_obs1, next_obs2]; random-walk dynamics, horizon 12."""

    task_dim = 4
    horizon = 12

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (OBS,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT,), np.float32)
        self._s = np.zeros(OBS, np.float32)
        self._noise = np.random.default_rng(0)
        super().__init__()

    def sample_tasks(self, rng, n):
        g = rng.normal(size=(n, 4))
        g[:, 1:3] = np.abs(g[:, 1:3])
        return (g / np.linalg.norm(g, axis=1, keepdims=True)).astype(np.float32)

    @staticmethod
    def reward_features(obs, action, next_obs, xp=np):
        return xp.stack([obs[..., 0], -0.1 * xp.sum(action**2, axis=-1), next_obs[..., 1],
                         next_obs[..., 2]], axis=-1)

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return xp.sum(LinearCheetah.reward_features(obs, action, next_obs, xp) * z, axis=-1)

    def _reset_state(self):
        self._s = np.zeros(OBS, np.float32)
        return self._s.copy()

    def _step_state(self, action):
        self._s = (self._s + self._noise.normal(0, 0.3, OBS)).astype(np.float32)
        self._s[:ACT] += action
        return self._s.copy()


class AngleWeights(LinearCheetah):
    """Non-identity weights: z = (θ, s), w(z) = s · (cos θ, sin θ, 0, 0) over the same
    features (``reward_weights``)."""

    task_dim = 2

    def sample_tasks(self, rng, n):
        return np.stack([rng.uniform(-math.pi, math.pi, n), rng.uniform(0.5, 2.0, n)],
                        axis=1).astype(np.float32)

    @staticmethod
    def reward_weights(z, xp=np):
        zero = 0.0 * z[..., 0]
        return xp.stack([z[..., 1] * xp.cos(z[..., 0]), z[..., 1] * xp.sin(z[..., 0]), zero, zero],
                        axis=-1)

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        f = LinearCheetah.reward_features(obs, action, next_obs, xp)
        return xp.sum(f * AngleWeights.reward_weights(z, xp), axis=-1)


def rollouts(env, rng, n, min_len=None):
    out = []
    for z in env.sample_tasks(rng, n):
        env.set_task(z)
        obs, _ = env.reset()
        T = env.horizon if min_len is None else int(rng.integers(min_len, env.horizon + 1))
        rows = []
        for _ in range(T):
            a = rng.uniform(-1, 1, ACT).astype(np.float32)
            nxt, *_ = env.step(a)
            rows.append((obs, a, nxt))
            obs = nxt
        out.append(Trajectory(
            obs=np.array([r[0] for r in rows], np.float32),
            actions=np.array([r[1] for r in rows], np.float32),
            next_obs=np.array([r[2] for r in rows], np.float32),
            terminated=np.zeros(T, bool), z=np.asarray(z, np.float32)))
    return out


def filled(env, rng, cap, n, min_len=None):
    history = rollouts(env, rng, n, min_len)
    cache = TrajectoryCache(cap, env.horizon, OBS, ACT)
    for tr in history:
        cache.add(tr)
    return cache, history


def brute_force_percentile(fam, traj, cached, tasks, gamma):
    """Eq. 3.4 with explicit loops in float64."""

    def ret(tr, v):
        return sum(gamma**t * float(fam.reward(tr.obs[t], tr.actions[t], tr.next_obs[t], v))
                   for t in range(len(tr)))

    return np.array([np.mean([ret(traj, v) >= ret(tr, v) for tr in cached]) for v in tasks])


@pytest.mark.parametrize("cls", [LinearCheetah, AngleWeights], ids=lambda c: c.__name__)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linear_path_equals_generic_path(cls, seed):
    env = cls()
    rng = np.random.default_rng(seed)
    cache, _ = filled(env, rng, cap=6, n=9, min_len=env.horizon // 2)  # wraps; padded slots
    new = rollouts(env, rng, 3, min_len=env.horizon // 2)
    fast, slow = AIRRelabel(k=40, m=2), AIRRelabel(k=40, m=2, linear=False)
    seen = []
    for traj in new:
        tasks = candidate_tasks(traj, RelabelContext(env, 0.9, np.random.default_rng(7)), 40)
        ctx = RelabelContext(env, 0.9, np.random.default_rng(7), cache=cache)
        r_fast, p_fast = fast._returns_and_percentiles(traj, tasks, ctx)
        r_slow, p_slow = slow._returns_and_percentiles(traj, tasks, ctx)
        np.testing.assert_allclose(r_fast, r_slow, rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(p_fast, p_slow)
        seen.append(p_fast)
    assert len(np.unique(np.concatenate(seen))) > 2  # a non-trivial case
    # Whole select calls (candidates drawn from the same stream): the same tasks chosen,
    # with the raw-return and with the advantage tie-break.
    for value_fn in (None, lambda s, z: np.sin(3 * z[:, 0]) + s[:, 0]):
        outs = []
        for air in (fast, slow):
            ctx = RelabelContext(env, 0.9, np.random.default_rng(8), cache=cache,
                                 value_fn=value_fn)
            outs.append(np.stack([np.stack(o) for o in air.select(new, ctx)]))
        np.testing.assert_array_equal(outs[0], outs[1])


def test_linear_path_matches_brute_force_and_is_used(monkeypatch):
    env = LinearCheetah()
    rng = np.random.default_rng(3)
    cache, history = filled(env, rng, cap=5, n=8, min_len=6)
    traj = rollouts(env, rng, 1)[0]
    ctx = RelabelContext(env, 0.95, np.random.default_rng(4), cache=cache)
    tasks = candidate_tasks(traj, ctx, 30)

    def no_xla(*_a, **_k):
        raise AssertionError("the generic XLA path ran for a linear family")

    monkeypatch.setattr(AIRRelabel, "_compiled", no_xla)
    got = AIRRelabel(k=30).percentiles(traj, tasks, ctx)
    np.testing.assert_array_equal(got, brute_force_percentile(env, traj, history[-5:], tasks,
                                                              0.95).astype(np.float32))
    with pytest.raises(AssertionError, match="generic XLA path"):
        AIRRelabel(k=30, linear=False).percentiles(traj, tasks, ctx)


def test_linear_path_exact_ties_with_cached_copies():
    # A cache full of copies of τ (shorter than the horizon: padding) → every P̂ is exactly 1.
    env = LinearCheetah()
    traj = rollouts(env, np.random.default_rng(5), 1, min_len=7)[0]
    cache = TrajectoryCache(4, env.horizon, OBS, ACT)
    for _ in range(4):
        cache.add(traj)
    ctx = RelabelContext(env, 0.99, np.random.default_rng(6), cache=cache)
    p = AIRRelabel(k=100).percentiles(traj, candidate_tasks(traj, ctx, 100), ctx)
    np.testing.assert_array_equal(p, 1.0)


def test_linear_path_empty_cache():
    env = LinearCheetah()
    traj = rollouts(env, np.random.default_rng(9), 1)[0]
    for cache in (None, TrajectoryCache(3, env.horizon, OBS, ACT)):
        ctx = RelabelContext(env, 0.9, np.random.default_rng(1), cache=cache)
        tasks = candidate_tasks(traj, ctx, 10)
        np.testing.assert_array_equal(AIRRelabel(k=10).percentiles(traj, tasks, ctx), 1.0)
        ((chosen,),) = AIRRelabel(k=10).select([traj], RelabelContext(
            env, 0.9, np.random.default_rng(1), cache=cache))
        returns = [sum(0.9**t * float(env.reward(traj.obs[t], traj.actions[t],
                                                  traj.next_obs[t], v)) for t in range(len(traj)))
                   for v in tasks]
        np.testing.assert_array_equal(chosen, tasks[int(np.argmax(returns))])


class WrongFeatures(LinearCheetah):
    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return LinearCheetah.reward(obs, action, next_obs, z, xp) + 0.5 * obs[..., 3]


def test_wrong_linear_declaration_is_refused():
    env = WrongFeatures()
    cache, _ = filled(env, np.random.default_rng(0), 3, 3)
    traj = rollouts(env, np.random.default_rng(1), 1)[0]
    _CHECKED.discard(WrongFeatures)
    ctx = RelabelContext(env, 0.9, np.random.default_rng(2), cache=cache)
    with pytest.raises(TaskRLError, match="reward_features"):
        AIRRelabel(k=10).select([traj], ctx)
    AIRRelabel(k=10, linear=False).select([traj], ctx)  # the generic path needs no declaration


def test_returns_from_features_is_row_order_independent():
    rng = np.random.default_rng(0)
    w, phi = rng.normal(size=(7, 4)), rng.normal(size=(9, 4))
    phi[5] = phi[2]
    r = returns_from_features(w, phi)
    np.testing.assert_allclose(r, w @ phi.T, rtol=1e-12)
    np.testing.assert_array_equal(r[:, 5], r[:, 2])
    np.testing.assert_array_equal(returns_from_features(w, phi[2:3])[:, 0], r[:, 2])


# ---------------------------------------------------------------------------------------
# TrajectoryCache.derived
# ---------------------------------------------------------------------------------------
def test_cache_derived_computed_once_per_trajectory_and_after_overwrite():
    env = LinearCheetah()
    trajs = rollouts(env, np.random.default_rng(0), 7)
    cache = TrajectoryCache(4, env.horizon, OBS, ACT)
    calls = []

    def fn(o, a, n, m):
        calls.append(1)
        return np.array([o[0, 0], m.sum()])

    assert cache.derived("k", fn).shape[0] == 4  # empty cache: nothing computed
    assert calls == []
    for tr in trajs[:3]:
        cache.add(tr)
    d = cache.derived("k", fn)
    assert len(calls) == 3
    np.testing.assert_array_equal(d[:3, 0], [tr.obs[0, 0] for tr in trajs[:3]])
    cache.derived("k", fn)
    assert len(calls) == 3  # nothing new
    for tr in trajs[3:6]:  # fills slot 3, overwrites slots 0, 1
        cache.add(tr)
    d = cache.derived("k", fn)
    assert len(calls) == 6
    np.testing.assert_array_equal(d[:, 0], [trajs[i].obs[0, 0] for i in (4, 5, 2, 3)])
    cache.derived("other", fn)  # another key computes its own
    assert len(calls) == 10


def test_cache_derived_recomputed_after_load_state_dict():
    env = LinearCheetah()
    trajs = rollouts(env, np.random.default_rng(1), 6)
    lin = linear_reward(env)
    a = TrajectoryCache(4, env.horizon, OBS, ACT)
    for tr in trajs:
        a.add(tr)

    def fn(o, act, n, m):
        return lin.discounted_features(o, act, n, m, 0.9)

    want = a.derived("phi", fn).copy()
    b = TrajectoryCache(4, env.horizon, OBS, ACT)
    b.add(trajs[0])
    b.derived("phi", fn)  # stale values for b's own history
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(b.derived("phi", fn), want)  # bit-equal after "resume"
    b.add(trajs[0])  # the ring continues: slot b.pos is overwritten and recomputed
    np.testing.assert_array_equal(b.derived("phi", fn)[a.pos], fn(*b.padded(trajs[0])))


def test_generic_path_unchanged_for_nonlinear_family(monkeypatch):
    # PointReacher declares no reward_features: AIR goes through the jitted generic path.
    from taskrl.tasks import PointReacher

    assert linear_reward(PointReacher()) is None
    called = []
    real = strategies.AIRRelabel._compiled

    def spy(self, ctx):
        called.append(1)
        return real(self, ctx)

    monkeypatch.setattr(strategies.AIRRelabel, "_compiled", spy)
    env = PointReacher()
    traj = Trajectory(np.zeros((20, 5), np.float32), np.zeros((20, 2), np.float32),
                      np.zeros((20, 5), np.float32), np.zeros(20, bool),
                      env.sample_tasks(np.random.default_rng(0), 1)[0])
    cache = TrajectoryCache(2, 20, 5, 2)
    cache.add(traj)
    AIRRelabel(k=5).select([traj], RelabelContext(env, 0.97, np.random.default_rng(0),
                                                  cache=cache))
    assert called


def test_halfcheetah_multiobjective_fast_path_equals_generic():
    # The real family (issue 12 item 6's target), short horizon; random-action rollouts.
    from taskrl.tasks import make_family

    env = make_family("HalfCheetahMultiObjective:horizon=30")
    assert linear_reward(env) is not None
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def episode(z):
        env.set_task(z)
        obs, _ = env.reset()
        rows, done = [], False
        while not done:
            a = rng.uniform(-1, 1, act_dim).astype(np.float32)
            nxt, _, term, trunc, _ = env.step(a)
            rows.append((obs, a, nxt))
            obs, done = nxt, term or trunc
        return Trajectory(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                          np.array([r[2] for r in rows]), np.zeros(len(rows), bool),
                          np.asarray(z, np.float32))

    trajs = [episode(z) for z in env.sample_tasks(rng, 12)]
    cache = TrajectoryCache(10, env.horizon, obs_dim, act_dim)
    for tr in trajs[:10]:
        cache.add(tr)
    outs, pcts = [], []
    for air in (AIRRelabel(k=50), AIRRelabel(k=50, linear=False)):
        ctx = RelabelContext(env, 0.99, np.random.default_rng(1), cache=cache)
        outs.append(np.stack([o[0] for o in air.select(trajs[10:], ctx)]))
        ctx = RelabelContext(env, 0.99, np.random.default_rng(1), cache=cache)
        pcts.append(np.stack([air.percentiles(t, candidate_tasks(t, ctx, 50), ctx)
                              for t in trajs[10:]]))
    np.testing.assert_array_equal(pcts[0], pcts[1])
    np.testing.assert_array_equal(outs[0], outs[1])
    assert len(np.unique(pcts[0])) > 3
    env.close()


# ---------------------------------------------------------------------------------------
# compact-input path (reward_inputs / reward_from_inputs)
# ---------------------------------------------------------------------------------------
class ConeFamily(LinearCheetah):
    """AntDirection-shaped, not linear in z: r = ‖v‖ · 1[v within 15° of θ] + rest, with
    v = next_obs[:2] and rest = −0.1‖a‖² − 0.01 Σ obs[2:]²; inputs [v_x, v_y, rest]."""

    task_dim = 1
    reward_features = None  # not linear: no fast path

    def sample_tasks(self, rng, n):
        return rng.uniform(-math.pi, math.pi, (n, 1)).astype(np.float32)

    @staticmethod
    def reward_inputs(obs, action, next_obs, xp=np):
        rest = -0.1 * xp.sum(action**2, axis=-1) - 0.01 * xp.sum(obs[..., 2:] ** 2, axis=-1)
        vx, vy, rest = xp.broadcast_arrays(next_obs[..., 0], next_obs[..., 1], rest)
        return xp.stack([vx, vy, rest], axis=-1)

    @staticmethod
    def reward_from_inputs(inputs, z, xp=np):
        vx, vy, rest = inputs[..., 0], inputs[..., 1], inputs[..., 2]
        speed = xp.sqrt(vx * vx + vy * vy)
        along = vx * xp.cos(z[..., 0]) + vy * xp.sin(z[..., 0])
        return xp.where(along > math.cos(math.radians(15)) * speed, speed, 0.0) + rest

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return ConeFamily.reward_from_inputs(ConeFamily.reward_inputs(obs, action, next_obs, xp),
                                             z, xp)


@pytest.mark.parametrize("seed", [0, 1])
def test_compact_path_equals_generic_path_and_brute_force(seed, monkeypatch):
    env = ConeFamily()
    assert linear_reward(env) is None
    rng = np.random.default_rng(seed)
    cache, history = filled(env, rng, cap=6, n=9, min_len=env.horizon // 2)
    new = rollouts(env, rng, 3, min_len=env.horizon // 2)
    compact, generic = AIRRelabel(k=40, m=2), AIRRelabel(k=40, m=2, compact=False)
    seen = []
    for traj in new:
        ctx = RelabelContext(env, 0.9, np.random.default_rng(7), cache=cache)
        tasks = candidate_tasks(traj, ctx, 40)
        r_c, p_c = compact._returns_and_percentiles(traj, tasks, ctx)
        r_g, p_g = generic._returns_and_percentiles(traj, tasks, ctx)
        np.testing.assert_allclose(r_c, r_g, rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(p_c, p_g)
        np.testing.assert_array_equal(
            p_c, brute_force_percentile(env, traj, history[-6:], tasks, 0.9).astype(np.float32))
        seen.append(p_c)
    assert len(np.unique(np.concatenate(seen))) > 2
    outs = []
    for air in (compact, generic):
        ctx = RelabelContext(env, 0.9, np.random.default_rng(8), cache=cache,
                             value_fn=lambda s, z: np.cos(z[:, 0]) + s[:, 0])
        outs.append(np.stack([np.stack(o) for o in air.select(new, ctx)]))
    np.testing.assert_array_equal(outs[0], outs[1])
    # The compact path never runs the observation-level XLA call.
    monkeypatch.setattr(AIRRelabel, "_compiled", lambda *a: (_ for _ in ()).throw(
        AssertionError("generic path ran")))
    compact.select(new, RelabelContext(env, 0.9, np.random.default_rng(8), cache=cache))


def test_compact_path_exact_ties_and_empty_cache():
    env = ConeFamily()
    traj = rollouts(env, np.random.default_rng(5), 1, min_len=7)[0]
    cache = TrajectoryCache(4, env.horizon, OBS, ACT)
    ctx = RelabelContext(env, 0.99, np.random.default_rng(6), cache=cache)
    tasks = candidate_tasks(traj, ctx, 50)
    np.testing.assert_array_equal(AIRRelabel(k=50).percentiles(traj, tasks, ctx), 1.0)
    for _ in range(4):
        cache.add(traj)
    np.testing.assert_array_equal(AIRRelabel(k=50).percentiles(traj, tasks, ctx), 1.0)


class WrongInputs(ConeFamily):
    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return ConeFamily.reward(obs, action, next_obs, z, xp) + 0.3 * obs[..., 4]


def test_wrong_compact_declaration_is_refused():
    from taskrl.relabel.base import _CHECKED_COMPACT

    env = WrongInputs()
    cache, _ = filled(env, np.random.default_rng(0), 3, 3)
    traj = rollouts(env, np.random.default_rng(1), 1)[0]
    _CHECKED_COMPACT.discard(WrongInputs)
    ctx = RelabelContext(env, 0.9, np.random.default_rng(2), cache=cache)
    with pytest.raises(TaskRLError, match="reward_inputs"):
        AIRRelabel(k=10).select([traj], ctx)
    AIRRelabel(k=10, compact=False).select([traj], ctx)


def test_ant_direction_compact_path_equals_generic():
    from taskrl.relabel.base import compact_reward
    from taskrl.tasks import make_family

    env = make_family("AntDirection:horizon=25")
    assert linear_reward(env) is None and compact_reward(env) is not None
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def episode(z):
        env.set_task(z)
        obs, _ = env.reset()
        rows, done = [], False
        while not done:
            a = rng.uniform(-1, 1, act_dim).astype(np.float32)
            nxt, _, term, trunc, _ = env.step(a)
            rows.append((obs, a, nxt))
            obs, done = nxt, term or trunc
        return Trajectory(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                          np.array([r[2] for r in rows]), np.zeros(len(rows), bool),
                          np.asarray(z, np.float32))

    trajs = [episode(z) for z in env.sample_tasks(rng, 12)]
    cache = TrajectoryCache(10, env.horizon, obs_dim, act_dim)
    for tr in trajs[:10]:
        cache.add(tr)
    pcts, outs = [], []
    for air in (AIRRelabel(k=50), AIRRelabel(k=50, compact=False)):
        ctx = RelabelContext(env, 0.99, np.random.default_rng(1), cache=cache)
        pcts.append(np.stack([air.percentiles(t, candidate_tasks(t, ctx, 50), ctx)
                              for t in trajs[10:]]))
        ctx = RelabelContext(env, 0.99, np.random.default_rng(1), cache=cache)
        outs.append(np.stack([o[0] for o in air.select(trajs[10:], ctx)]))
    np.testing.assert_array_equal(pcts[0], pcts[1])
    np.testing.assert_array_equal(outs[0], outs[1])
    assert len(np.unique(pcts[0])) > 2
    env.close()

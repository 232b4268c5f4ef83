"""ReplayBuffer (thesis 001, Algorithm 3 lines 6-9) and TrajectoryCache (Algorithm 4, D)."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.data import ReplayBuffer, Trajectory, TrajectoryCache
from taskrl.data.replay import FIELDS
from taskrl.data.trajectory import discounted_returns
from taskrl.tasks import PointReacher, PointTrajectory


def rollout(env, z, rng) -> tuple[Trajectory, list[float]]:
    """One random-action episode; returns the trajectory and the env's step rewards."""
    env.set_task(z)
    obs, _ = env.reset()
    rows = {"obs": [], "actions": [], "next_obs": [], "terminated": []}
    rewards = []
    done = False
    while not done:
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        rows["obs"].append(obs)
        rows["actions"].append(a)
        rows["next_obs"].append(nxt)
        rows["terminated"].append(term)
        rewards.append(r)
        obs, done = nxt, term or trunc
    traj = Trajectory(
        obs=np.asarray(rows["obs"], np.float32), actions=np.asarray(rows["actions"], np.float32),
        next_obs=np.asarray(rows["next_obs"], np.float32),
        terminated=np.asarray(rows["terminated"], bool), z=np.asarray(z, np.float32),
    )
    return traj, rewards


def step_reward(cls, traj: Trajectory, t: int, z: np.ndarray) -> float:
    """r(s_t, a_t, s_{t+1} | z) for one step with one task: the per-step reference."""
    family = cls() if isinstance(cls, type) else cls
    return float(family.reward(traj.obs[t], traj.actions[t], traj.next_obs[t], z))


def make_buffer(env, capacity):
    return ReplayBuffer(capacity, env.observation_space.shape[0], 2, env.task_dim)


# ---------------------------------------------------------------------------------------
# add_trajectory: original + relabeled copies, rewards recomputed per task
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [PointTrajectory, PointReacher], ids=lambda c: c.__name__)
def test_add_trajectory_stores_original_and_each_relabel(cls):
    env = cls()
    rng = np.random.default_rng(0)
    z, *relabels = env.sample_tasks(rng, 4)
    traj, env_rewards = rollout(env, z, rng)
    T = len(traj)
    buf = make_buffer(env, 1000)
    buf.add_trajectory(env, traj, [traj.z, *relabels])
    n_copies = 1 + len(relabels)
    assert len(buf) == n_copies * T == buf.size
    assert buf.pos == n_copies * T
    for c, task in enumerate([z, *relabels]):
        rows = slice(c * T, (c + 1) * T)
        np.testing.assert_array_equal(buf.obs[rows], traj.obs)
        np.testing.assert_array_equal(buf.actions[rows], traj.actions)
        np.testing.assert_array_equal(buf.next_obs[rows], traj.next_obs)
        np.testing.assert_array_equal(buf.terminated[rows], traj.terminated.astype(np.float32))
        np.testing.assert_array_equal(buf.tasks[rows], np.tile(task, (T, 1)))
        expected = [step_reward(cls, traj, t, task) for t in range(T)]
        np.testing.assert_allclose(buf.rewards[rows], expected, rtol=1e-5, atol=1e-6)
    # The original copy carries the env's own rewards (Algorithm 3, line 6).
    np.testing.assert_allclose(buf.rewards[:T], env_rewards, rtol=1e-5, atol=1e-6)
    # Relabeled copies have different rewards from the original (the copies are not clones).
    assert not np.allclose(buf.rewards[T : 2 * T], buf.rewards[:T])
    # Only the last step is terminal, in every copy.
    assert buf.terminated[: n_copies * T].sum() == n_copies
    assert np.all(buf.terminated[T - 1 :: T][:n_copies] == 1.0)


def test_add_trajectory_per_step_task_sets():
    env = PointReacher()
    rng = np.random.default_rng(1)
    z = env.sample_tasks(rng, 1)[0]
    traj, _ = rollout(env, z, rng)
    T = len(traj)
    per_step = env.sample_tasks(rng, T)  # (T, task_dim): a different task at every step
    buf = make_buffer(env, 100)
    buf.add_trajectory(env, traj, [traj.z, per_step])
    assert len(buf) == 2 * T
    np.testing.assert_array_equal(buf.tasks[T : 2 * T], per_step)
    expected = [step_reward(PointReacher, traj, t, per_step[t]) for t in range(T)]
    np.testing.assert_allclose(buf.rewards[T : 2 * T], expected, rtol=1e-5, atol=1e-6)


def test_add_trajectory_no_relabels_and_float64_tasks():
    env = PointTrajectory()
    rng = np.random.default_rng(2)
    traj, env_rewards = rollout(env, env.sample_tasks(rng, 1)[0], rng)
    buf = make_buffer(env, 100)
    buf.add_trajectory(env, traj, [traj.z.astype(np.float64)])
    assert len(buf) == len(traj)
    assert buf.tasks.dtype == np.float32 and buf.rewards.dtype == np.float32
    np.testing.assert_allclose(buf.rewards[: len(traj)], env_rewards, rtol=1e-5, atol=1e-6)


def test_gather_and_sample_indices():
    env = PointReacher()
    rng = np.random.default_rng(3)
    traj, _ = rollout(env, env.sample_tasks(rng, 1)[0], rng)
    buf = make_buffer(env, 100)
    buf.add_trajectory(env, traj, [traj.z])
    idx = buf.sample_indices(np.random.default_rng(4), (3, 7))
    assert idx.shape == (3, 7)
    assert idx.min() >= 0 and idx.max() < len(buf) == 20
    out = buf.gather(idx)
    assert set(out) == set(FIELDS)
    assert out["obs"].shape == (3, 7, 5) and out["actions"].shape == (3, 7, 2)
    assert out["rewards"].shape == (3, 7) and out["tasks"].shape == (3, 7, 6)
    np.testing.assert_array_equal(out["obs"], buf.obs[idx])
    np.testing.assert_array_equal(out["next_obs"], traj.next_obs[idx])
    # Seeded: same generator state, same indices.
    np.testing.assert_array_equal(idx, buf.sample_indices(np.random.default_rng(4), (3, 7)))


# ---------------------------------------------------------------------------------------
# FIFO ring
# ---------------------------------------------------------------------------------------
def _marked(start, n):
    """n transitions whose fields all encode their global index start..start+n-1."""
    k = np.arange(start, start + n, dtype=np.float32)
    return {
        "obs": np.stack([k, -k], 1), "actions": np.stack([k + 0.5], 1), "rewards": k * 2,
        "next_obs": np.stack([k + 1, -k - 1], 1), "terminated": (k % 2).astype(np.float32),
        "tasks": np.stack([k, k, k], 1),
    }


def test_fifo_wraparound_keeps_latest_capacity_items():
    cap = 10
    buf = ReplayBuffer(cap, obs_dim=2, act_dim=1, task_dim=3)
    total = 0
    for n in [3, 4, 6, 2, 9, 10, 1]:  # chunks that straddle the end of the ring
        buf.add_transitions(**_marked(total, n))
        total += n
        assert len(buf) == min(total, cap)
        assert buf.pos == total % cap
        # Slot j holds the newest item with index ≡ j (mod cap).
        live = np.arange(max(0, total - cap), total)
        for g in live:
            j = g % cap
            assert buf.obs[j, 0] == g and buf.obs[j, 1] == -g
            assert buf.actions[j, 0] == g + 0.5 and buf.rewards[j] == 2 * g
            assert buf.next_obs[j, 0] == g + 1 and buf.terminated[j] == g % 2
            np.testing.assert_array_equal(buf.tasks[j], [g, g, g])
    assert total > 3 * cap
    # The stored set is exactly the last `cap` items.
    assert sorted(buf.obs[:, 0].astype(int)) == list(range(total - cap, total))


def test_fifo_trajectories_overwrite_oldest():
    env = PointTrajectory()
    rng = np.random.default_rng(5)
    buf = make_buffer(env, 50)  # 15-step trajectories: the 4th add wraps around
    trajs = [rollout(env, z, rng)[0] for z in env.sample_tasks(rng, 4)]
    for tr in trajs:
        buf.add_trajectory(env, tr, [tr.z])
    assert len(buf) == 50 and buf.pos == 60 % 50
    # Trajectory 3 went to rows 45..49 then 0..9; trajectory 0 survives only in rows 10..14.
    np.testing.assert_array_equal(buf.obs[45:50], trajs[3].obs[:5])
    np.testing.assert_array_equal(buf.obs[0:10], trajs[3].obs[5:])
    np.testing.assert_array_equal(buf.obs[10:15], trajs[0].obs[10:])
    np.testing.assert_array_equal(buf.tasks[0:10], np.tile(trajs[3].z, (10, 1)))
    np.testing.assert_array_equal(buf.obs[15:30], trajs[1].obs)
    np.testing.assert_array_equal(buf.obs[30:45], trajs[2].obs)


# ---------------------------------------------------------------------------------------
# state_dict round trip
# ---------------------------------------------------------------------------------------
def test_replay_state_dict_round_trip():
    cap = 10
    a = ReplayBuffer(cap, obs_dim=2, act_dim=1, task_dim=3)
    a.add_transitions(**_marked(0, 7))
    a.add_transitions(**_marked(7, 6))  # wrapped: size 10, pos 3
    state = {k: np.array(v, copy=True) for k, v in a.state_dict().items()}
    assert int(state["size"]) == 10 and int(state["pos"]) == 3
    b = ReplayBuffer(cap, obs_dim=2, act_dim=1, task_dim=3)
    b.load_state_dict(state)
    assert (len(b), b.pos) == (len(a), a.pos)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    # Both continue identically (the write position was restored too).
    a.add_transitions(**_marked(13, 4))
    b.add_transitions(**_marked(13, 4))
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    rng_a, rng_b = np.random.default_rng(6), np.random.default_rng(6)
    ia, ib = a.sample_indices(rng_a, (5,)), b.sample_indices(rng_b, (5,))
    for name in FIELDS:
        np.testing.assert_array_equal(a.gather(ia)[name], b.gather(ib)[name])


def test_replay_state_dict_partial_buffer():
    a = ReplayBuffer(10, obs_dim=2, act_dim=1, task_dim=3)
    a.add_transitions(**_marked(0, 4))
    b = ReplayBuffer(10, obs_dim=2, act_dim=1, task_dim=3)
    b.load_state_dict(a.state_dict())
    assert len(b) == 4 and b.pos == 4
    np.testing.assert_array_equal(b.obs[:4, 0], [0, 1, 2, 3])


# ---------------------------------------------------------------------------------------
# TrajectoryCache
# ---------------------------------------------------------------------------------------
def _marked_traj(i, T, obs_dim=3, act_dim=2):
    base = (np.full((T, obs_dim), float(i + 1)) + np.arange(T)[:, None] / 100).astype(np.float32)
    return Trajectory(
        obs=base, actions=np.full((T, act_dim), -(i + 1), np.float32), next_obs=base + 0.5,
        terminated=np.arange(T) == T - 1, z=np.zeros(4, np.float32),
    )


def test_cache_ring_and_padding_mask():
    H, cap = 5, 3
    cache = TrajectoryCache(cap, H, obs_dim=3, act_dim=2)
    assert cache.size == 0 and cache.arrays()[0].shape == (0, H, 3)
    lengths = [5, 3, 5, 2, 4]
    trajs = [_marked_traj(i, T) for i, T in enumerate(lengths)]
    for n, tr in enumerate(trajs, start=1):
        cache.add(tr)
        assert cache.size == min(n, cap)
        assert cache.pos == n % cap
    # Slots hold trajectories 3, 4, 2 (trajectory i lives in slot i mod 3).
    for i in (2, 3, 4):
        s, T = i % cap, lengths[i]
        np.testing.assert_array_equal(cache.obs[s, :T], trajs[i].obs)
        np.testing.assert_array_equal(cache.actions[s, :T], trajs[i].actions)
        np.testing.assert_array_equal(cache.next_obs[s, :T], trajs[i].next_obs)
        np.testing.assert_array_equal(cache.mask[s], [1.0] * T + [0.0] * (H - T))
        # Padding is zero, even where a longer trajectory used to be (slot 0 held T = 5).
        assert np.all(cache.obs[s, T:] == 0) and np.all(cache.actions[s, T:] == 0)
        assert np.all(cache.next_obs[s, T:] == 0)
    obs, act, nxt, mask = cache.arrays()
    assert obs.shape == (3, H, 3) and act.shape == (3, H, 2) and mask.shape == (3, H)
    assert nxt.shape == (3, H, 3)
    assert mask.sum() == lengths[2] + lengths[3] + lengths[4]


def test_cache_arrays_partial():
    cache = TrajectoryCache(4, 5, obs_dim=3, act_dim=2)
    cache.add(_marked_traj(0, 5))
    cache.add(_marked_traj(1, 2))
    obs, _, _, mask = cache.arrays()
    assert obs.shape[0] == 2
    np.testing.assert_array_equal(mask, [[1, 1, 1, 1, 1], [1, 1, 0, 0, 0]])


def test_cache_state_dict_round_trip():
    a = TrajectoryCache(3, 5, obs_dim=3, act_dim=2)
    for i, T in enumerate([5, 3, 4, 2]):
        a.add(_marked_traj(i, T))
    b = TrajectoryCache(3, 5, obs_dim=3, act_dim=2)
    b.load_state_dict({k: np.array(v, copy=True) for k, v in a.state_dict().items()})
    assert (b.size, b.pos) == (a.size, a.pos) == (3, 1)
    for k in ("obs", "actions", "next_obs", "mask"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k))
    a.add(_marked_traj(9, 1))
    b.add(_marked_traj(9, 1))
    for k in ("obs", "actions", "next_obs", "mask"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k))


def test_discounted_returns_brute_force_with_mask():
    import jax.numpy as jnp

    env = PointReacher()
    rng = np.random.default_rng(7)
    cache = TrajectoryCache(4, env.horizon, obs_dim=5, act_dim=2)
    trajs = []
    for z in env.sample_tasks(rng, 4):
        tr, _ = rollout(env, z, rng)
        T = int(rng.integers(5, env.horizon + 1))  # some truncated: padding must not count
        tr = Trajectory(tr.obs[:T], tr.actions[:T], tr.next_obs[:T], tr.terminated[:T], tr.z)
        trajs.append(tr)
        cache.add(tr)
    tasks = env.sample_tasks(rng, 6)
    gamma = 0.9
    obs, act, nxt, mask = cache.arrays()
    got = discounted_returns(PointReacher(), obs, act, nxt, mask, tasks, gamma)
    got_j = discounted_returns(PointReacher(), jnp.asarray(obs), jnp.asarray(act), jnp.asarray(nxt),
                               jnp.asarray(mask), jnp.asarray(tasks), gamma, xp=jnp)
    expected = np.zeros((6, 4))
    for k, v in enumerate(tasks):
        for i, tr in enumerate(trajs):
            expected[k, i] = sum(gamma**t * step_reward(PointReacher, tr, t, v)
                                 for t in range(len(tr)))
    assert got.shape == (6, 4)
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(got_j), expected, rtol=1e-4, atol=1e-5)

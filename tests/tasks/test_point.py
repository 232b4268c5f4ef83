"""PointTrajectory and PointReacher against the formulas of docs/originals.md ("Generalized Hindsight").

Expected numbers are worked out by hand from the table in docs/originals.md:

* PointTrajectory: rotate p by θ to (x, y); α = x/d; r = 0 if α < 0 else
  α · N(y − a·sin(πx/d); σ = 0.05), on the pre-step position.
* PointReacher: w = (cos 2πu · sin φ, sin 2πu · sin φ, cos φ), φ = arccos(2v − 1);
  r = w0 (0.2 − ‖p − g‖) + w1 (−‖a‖) + w2 log10(‖p − o‖ + 0.01) / 5.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from taskrl.errors import TaskRLError
from taskrl.tasks import PointReacher, PointTrajectory, make_family

# Peak of the N(0, σ = 0.05) density: 1 / (0.05 · sqrt(2π)).
PDF_PEAK = 1.0 / (0.05 * math.sqrt(2.0 * math.pi))  # ≈ 7.978845608


def _traj_reward(obs_xy, z, next_xy=(0.9, -0.9), action=(0.3, -0.7)):
    obs = np.array([*obs_xy, 0.0], np.float32)
    nxt = np.array([*next_xy, 1 / 15], np.float32)
    return float(
        PointTrajectory.reward(obs, np.array(action, np.float32), nxt, np.array(z, np.float32))
    )


def _reacher_reward(next_xy, z, action=(0.0, 0.0), obs_xy=(0.0, 0.0), sparse=None):
    obs = np.array([*obs_xy, 0.0, 0.0, 0.0], np.float32)
    nxt = np.array([*next_xy, 0.0, 0.0, 0.05], np.float32)
    return float(PointReacher(sparse=sparse).reward(obs, np.array(action, np.float32), nxt,
                                                    np.array(z, np.float64)))


# ---------------------------------------------------------------------------------------
# PointTrajectory reward
# ---------------------------------------------------------------------------------------
class TestPointTrajectoryReward:
    def test_on_curve_theta0_flat(self):
        # θ = 0, d = 1, a = 0; p = (0.5, 0): x = 0.5, y = 0, α = 0.5, target y = 0.
        assert _traj_reward((0.5, 0.0), (0.0, 1.0, 0.0)) == pytest.approx(0.5 * PDF_PEAK, rel=1e-5)

    def test_on_sine_curve(self):
        # θ = 0, d = 0.8, a = 0.2; p = (0.4, 0.2): α = 0.4/0.8 = 0.5,
        # target y = 0.2 · sin(π · 0.4/0.8) = 0.2 · sin(π/2) = 0.2 = y  → density at its peak.
        assert _traj_reward((0.4, 0.2), (0.0, 0.8, 0.2)) == pytest.approx(0.5 * PDF_PEAK, rel=1e-5)

    def test_one_sigma_off_curve(self):
        # Same task, p = (0.4, 0.25): y − target = 0.05 = σ → density = peak · exp(−1/2).
        expected = 0.5 * PDF_PEAK * math.exp(-0.5)
        assert _traj_reward((0.4, 0.25), (0.0, 0.8, 0.2)) == pytest.approx(expected, rel=1e-4)

    def test_alpha_scales_reward(self):
        # θ = 0, d = 0.75, a = 0, p = (0.6, 0): α = 0.8, y = target = 0 (sin(0.8π)·0 = 0).
        assert _traj_reward((0.6, 0.0), (0.0, 0.75, 0.0)) == pytest.approx(0.8 * PDF_PEAK, rel=1e-5)

    def test_behind_start_is_zero(self):
        # α = −0.3 < 0 → r = 0, even though y is on the curve.
        assert _traj_reward((-0.3, 0.0), (0.0, 1.0, 0.0)) == 0.0

    def test_origin_is_zero(self):
        # α = 0 → r = 0 · pdf = 0.
        assert _traj_reward((0.0, 0.0), (0.3, 0.9, 0.1)) == pytest.approx(0.0, abs=1e-7)

    def test_rotation_quarter_turn(self):
        # θ = π/2: x = cos θ · px − sin θ · py = −py, y = sin θ · px + cos θ · py = px.
        # p = (0, −0.5) → (x, y) = (0.5, 0): α = 0.5 with d = 1, a = 0 → 0.5 · peak.
        z = (math.pi / 2, 1.0, 0.0)
        assert _traj_reward((0.0, -0.5), z) == pytest.approx(0.5 * PDF_PEAK, rel=1e-4)
        # p = (0, 0.5) → x = −0.5 → α < 0 → 0.
        assert _traj_reward((0.0, 0.5), z) == pytest.approx(0.0, abs=1e-7)
        # p = (0.5, 0) → (x, y) = (0, 0.5): α = 0 → 0.
        assert _traj_reward((0.5, 0.0), z) == pytest.approx(0.0, abs=1e-6)

    def test_rotation_half_turn(self):
        # θ = π: (x, y) = (−px, −py). p = (−0.45, 0) → x = 0.45, d = 0.9 → α = 0.5.
        z = (math.pi, 0.9, 0.0)
        assert _traj_reward((-0.45, 0.0), z) == pytest.approx(0.5 * PDF_PEAK, rel=1e-4)
        assert _traj_reward((0.45, 0.0), z) == 0.0

    def test_uses_pre_step_position_only(self):
        z = (0.2, 0.85, -0.15)
        base = _traj_reward((0.3, 0.05), z)
        assert base > 0
        # Changing next_obs and the action does not change the reward.
        assert _traj_reward((0.3, 0.05), z, next_xy=(-1.0, 1.0), action=(1.0, 1.0)) == base
        assert _traj_reward((0.3, 0.05), z, next_xy=(0.3, 0.05), action=(0.0, 0.0)) == base


# ---------------------------------------------------------------------------------------
# PointReacher reward
# ---------------------------------------------------------------------------------------
class TestPointReacherReward:
    @pytest.mark.parametrize(
        ("u", "v", "expected"),
        [
            (0.0, 1.0, (0.0, 0.0, 1.0)),  # φ = arccos(1) = 0
            (0.0, 0.5, (1.0, 0.0, 0.0)),  # φ = arccos(0) = π/2, cos 0 = 1
            (0.25, 0.5, (0.0, 1.0, 0.0)),  # 2πu = π/2
            (0.125, 0.5, (math.sqrt(0.5), math.sqrt(0.5), 0.0)),  # 2πu = π/4
            (0.0, 0.75, (math.sqrt(3) / 2, 0.0, 0.5)),  # φ = arccos(0.5) = π/3
        ],
    )
    def test_weights_hand_cases(self, u, v, expected):
        z = np.array([u, v, 0.0, 0.2, 0.0, 0.2])
        w = PointReacher.weights(z)
        np.testing.assert_allclose(np.array(w, dtype=np.float64), expected, atol=1e-7)

    def test_weights_on_positive_octant_of_sphere(self):
        env = PointReacher()
        z = env.sample_tasks(np.random.default_rng(1), 2000)
        w = np.stack(PointReacher.weights(z), axis=-1)
        np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-5)
        assert np.all(w >= -1e-6)

    def test_goal_and_obstacle_positions(self):
        z = np.array([0.0, 0.5, math.pi / 2, 0.3, math.pi, 0.2])
        np.testing.assert_allclose(PointReacher.goal(z), [0.0, 0.3], atol=1e-7)
        np.testing.assert_allclose(PointReacher.obstacle(z), [-0.2, 0.0], atol=1e-7)

    def test_goal_only(self):
        # w = (1, 0, 0); g = 0.2 · (cos 0, sin 0) = (0.2, 0); p = (0.5, 0): 0.2 − 0.3 = −0.1.
        z = (0.0, 0.5, 0.0, 0.2, math.pi, 0.2)
        assert _reacher_reward((0.5, 0.0), z, action=(1.0, 1.0)) == pytest.approx(-0.1, abs=1e-6)
        # p = (0.2, 0) is on the goal: 0.2 − 0 = 0.2.
        assert _reacher_reward((0.2, 0.0), z) == pytest.approx(0.2, abs=1e-6)
        # p = (0.2, 0.3): ‖p − g‖ = 0.3 → −0.1; p = (−0.1, 0.4): ‖(−0.3, 0.4)‖ = 0.5 → −0.3.
        assert _reacher_reward((0.2, 0.3), z) == pytest.approx(-0.1, abs=1e-6)
        assert _reacher_reward((-0.1, 0.4), z) == pytest.approx(-0.3, abs=1e-6)

    def test_energy_only(self):
        # w = (0, 1, 0): r = −‖a‖; a = (0.3, 0.4) → −0.5, independent of position.
        z = (0.25, 0.5, 0.0, 0.2, 0.0, 0.2)
        assert _reacher_reward((0.7, -0.2), z, action=(0.3, 0.4)) == pytest.approx(-0.5, abs=1e-6)
        assert _reacher_reward((0.0, 0.0), z, action=(-0.6, 0.8)) == pytest.approx(-1.0, abs=1e-6)

    def test_obstacle_only(self):
        # w = (0, 0, 1); o = 0.3 · (cos 0, sin 0) = (0.3, 0).
        z = (0.0, 1.0, 0.0, 0.2, 0.0, 0.3)
        # p = (0.3, 0.09): ‖p − o‖ + 0.01 = 0.1 → log10 = −1 → −1/5 = −0.2.
        assert _reacher_reward((0.3, 0.09), z, action=(1, 1)) == pytest.approx(-0.2, abs=1e-5)
        # p = (0.3, −0.99): 0.99 + 0.01 = 1 → log10 1 = 0.
        assert _reacher_reward((0.3, -0.99), z) == pytest.approx(0.0, abs=1e-5)
        # p = o: log10(0.01)/5 = −2/5 = −0.4.
        assert _reacher_reward((0.3, 0.0), z) == pytest.approx(-0.4, abs=1e-5)

    def test_mixed_weights(self):
        # u = 0, v = 0.75 → w = (√3/2, 0, 1/2). g = (0, 0.2) (θ_g = π/2), o = (−0.3, 0) (θ_o = π).
        # p = (0, 0.5): goal term 0.2 − 0.3 = −0.1; ‖p − o‖ = ‖(0.3, 0.5)‖ = √0.34.
        z = (0.0, 0.75, math.pi / 2, 0.2, math.pi, 0.3)
        expected = (math.sqrt(3) / 2) * (-0.1) + 0.5 * math.log10(math.sqrt(0.34) + 0.01) / 5
        got = _reacher_reward((0.0, 0.5), z, action=(0.5, 0.5))
        assert got == pytest.approx(expected, abs=1e-5)

    def test_sparse_goal_term(self):
        # The original's --sparse s: goal term s·exp(−d²/0.08²). w = (1, 0, 0), g = (0.2, 0).
        z = (0.0, 0.5, 0.0, 0.2, math.pi, 0.2)
        assert _reacher_reward((0.2, 0.0), z, sparse=1.0) == pytest.approx(1.0, abs=1e-6)
        # d = 0.08: exp(−1); d = 0.16 (p = (0.2, 0.16)): 2·exp(−4) with s = 2.
        assert _reacher_reward((0.28, 0.0), z, sparse=1.0) == pytest.approx(math.exp(-1), abs=1e-6)
        assert _reacher_reward((0.2, 0.16), z, sparse=2.0) == pytest.approx(2 * math.exp(-4),
                                                                            abs=1e-6)
        # the energy and obstacle terms are unchanged: w = (0, 1, 0) → −‖a‖ either way
        z_energy = (0.25, 0.5, 0.0, 0.2, 0.0, 0.2)
        assert _reacher_reward((0.7, -0.2), z_energy, action=(0.3, 0.4), sparse=1.0) == \
            pytest.approx(-0.5, abs=1e-6)

    @pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "x"])
    def test_sparse_must_be_a_positive_number(self, bad):
        with pytest.raises(TaskRLError, match="PointReacher.*sparse.*PointReacher options: "
                           "sparse|PointReacher option sparse="):
            make_family(f"PointReacher:sparse={bad}")

    def test_uses_post_step_position(self):
        z = (0.0, 0.5, 0.0, 0.2, math.pi, 0.2)  # goal only
        a = _reacher_reward((0.2, 0.0), z, obs_xy=(-0.9, 0.9))
        b = _reacher_reward((0.2, 0.0), z, obs_xy=(0.5, 0.5))
        assert a == b == pytest.approx(0.2, abs=1e-6)


# ---------------------------------------------------------------------------------------
# reward(batch) == env step reward; numpy == jax.numpy
# ---------------------------------------------------------------------------------------
def _random_rollouts(env, seed, n_episodes):
    rng = np.random.default_rng(seed)
    rows = {"obs": [], "actions": [], "next_obs": [], "tasks": [], "rewards": []}
    for z in env.sample_tasks(rng, n_episodes):
        env.set_task(z)
        obs, _ = env.reset()
        done = False
        while not done:
            raw = rng.uniform(-1.5, 1.5, size=2).astype(np.float32)  # beyond the box
            nxt, r, term, trunc, _ = env.step(raw)
            rows["obs"].append(obs)
            rows["actions"].append(np.clip(raw, -1.0, 1.0))  # the action the env applied
            rows["next_obs"].append(nxt)
            rows["tasks"].append(z)
            rows["rewards"].append(r)
            obs, done = nxt, term or trunc
    return {k: np.asarray(v, np.float32 if k != "rewards" else np.float64) for k, v in rows.items()}


def _sparse_reacher() -> PointReacher:
    return PointReacher(sparse=1.0)


FAMILIES = [PointTrajectory, PointReacher]
_IDS = ["PointTrajectory", "PointReacher"]
REWARD_FAMILIES = [*FAMILIES, _sparse_reacher]
"""The reward checks also run on the sparse goal term (``PointReacher:sparse=1``)."""
_REWARD_IDS = [*_IDS, "PointReacher-sparse"]


@pytest.mark.parametrize("cls", REWARD_FAMILIES, ids=_REWARD_IDS)
def test_batched_reward_equals_step_reward(cls):
    env = cls()
    data = _random_rollouts(env, seed=3, n_episodes=12)
    assert len(data["rewards"]) == 12 * env.horizon
    batched = env.reward(data["obs"], data["actions"], data["next_obs"], data["tasks"])
    assert batched.shape == data["rewards"].shape
    np.testing.assert_allclose(batched, data["rewards"], rtol=1e-5, atol=1e-6)
    # The check has teeth: rewards vary across the rollouts.
    assert np.std(data["rewards"]) > 1e-3


@pytest.mark.parametrize("cls", REWARD_FAMILIES, ids=_REWARD_IDS)
def test_reward_under_other_task_differs(cls):
    # Recomputing under different tasks gives different rewards (the relabeling premise).
    env = cls()
    data = _random_rollouts(env, seed=4, n_episodes=4)
    other = np.roll(data["tasks"], env.horizon, axis=0)
    r_other = env.reward(data["obs"], data["actions"], data["next_obs"], other)
    assert not np.allclose(r_other, data["rewards"])


@pytest.mark.parametrize("cls", REWARD_FAMILIES, ids=_REWARD_IDS)
def test_reward_jax_matches_numpy(cls):
    env = cls()
    rng = np.random.default_rng(5)
    obs_dim = env.observation_space.shape[0]
    obs = rng.uniform(-1, 1, size=(4, 7, obs_dim)).astype(np.float32)
    nxt = rng.uniform(-1, 1, size=(4, 7, obs_dim)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(4, 7, 2)).astype(np.float32)
    z = env.sample_tasks(rng, 4)[:, None, :]  # broadcasts over the 7 steps
    ref = env.reward(obs, act, nxt, z)
    assert ref.shape == (4, 7)
    got = env.reward(jnp.asarray(obs), jnp.asarray(act), jnp.asarray(nxt), jnp.asarray(z), xp=jnp)
    assert isinstance(got, jax.Array)
    np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-4, atol=1e-5)
    jitted = jax.jit(lambda o, a, n, t: env.reward(o, a, n, t, xp=jnp))
    np.testing.assert_allclose(np.asarray(jitted(obs, act, nxt, z)), ref, rtol=1e-4, atol=1e-5)


def test_point_trajectory_reward_broadcasts_tasks_over_batch():
    # (K, 1, d) tasks against (1, T, obs) data → (K, T), each row equal to a single-task call.
    rng = np.random.default_rng(6)
    obs = rng.uniform(-1, 1, size=(1, 9, 3)).astype(np.float32)
    act = np.zeros((1, 9, 2), np.float32)
    tasks = PointTrajectory().sample_tasks(rng, 5)
    out = PointTrajectory.reward(obs, act, obs, tasks[:, None, :])
    assert out.shape == (5, 9)
    for k in range(5):
        np.testing.assert_allclose(out[k], PointTrajectory.reward(obs[0], act[0], obs[0], tasks[k]))


# ---------------------------------------------------------------------------------------
# Dynamics, horizon, termination
# ---------------------------------------------------------------------------------------
def test_point_trajectory_dynamics_and_clipping():
    env = PointTrajectory()
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, [0.0, 0.0, 0.0])
    # pos += a/10 with a clipped to [-1, 1]: a = (5, −0.5) → (0.1, −0.05).
    obs, *_ = env.step(np.array([5.0, -0.5]))
    np.testing.assert_allclose(obs, [0.1, -0.05, 1 / 15], atol=1e-6)
    # Keep pushing +x: after 10 more steps x would be 1.1 → clipped to 1.
    for t in range(2, 13):
        obs, *_ = env.step(np.array([1.0, 0.0]))
        assert obs[2] == pytest.approx(t / 15)
    np.testing.assert_allclose(obs[:2], [1.0, -0.05], atol=1e-6)
    assert env.observation_space.contains(obs)


def test_point_reacher_dynamics_velocity_and_position_clip():
    env = PointReacher()
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, np.zeros(5))
    # v += a/20 (a clipped to 1 → +0.05 per step) clipped to 0.25; p += v clipped to 1.
    expected_v = [0.05, 0.10, 0.15, 0.20, 0.25, 0.25, 0.25]
    expected_p = [0.05, 0.15, 0.30, 0.50, 0.75, 1.00, 1.00]
    for t, (v, p) in enumerate(zip(expected_v, expected_p, strict=True), start=1):
        obs, *_ = env.step(np.array([10.0, 0.0]))  # clipped to (1, 0)
        np.testing.assert_allclose(obs, [p, 0.0, v, 0.0, t / 20], atol=1e-6)
        assert env.observation_space.contains(obs)
    # Reverse: v drops by 0.05 per step, from 0.25.
    obs, *_ = env.step(np.array([-1.0, -1.0]))
    np.testing.assert_allclose(obs[2:4], [0.20, -0.05], atol=1e-6)
    np.testing.assert_allclose(obs[:2], [1.0, -0.05], atol=1e-6)


def test_point_reacher_negative_velocity_clip():
    env = PointReacher()
    env.reset()
    for _ in range(8):
        obs, *_ = env.step(np.array([0.0, -1.0]))
    np.testing.assert_allclose(obs[3], -0.25, atol=1e-6)
    # p_y: −0.05 −0.15 −0.30 −0.50 −0.75 −1.00 (clip) −1 −1
    np.testing.assert_allclose(obs[1], -1.0, atol=1e-6)


@pytest.mark.parametrize(("cls", "horizon"), [(PointTrajectory, 15), (PointReacher, 20)])
def test_horizon_and_termination(cls, horizon):
    env = cls()
    assert env.horizon == horizon
    env.reset()
    rng = np.random.default_rng(7)
    for t in range(1, horizon + 1):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        assert isinstance(r, float)
        assert trunc is False
        assert term is (t == horizon)
        assert obs[-1] == pytest.approx(t / horizon)
        np.testing.assert_array_equal(info["task"], env.task)
    # A fresh reset restarts the clock.
    obs, _ = env.reset()
    assert obs[-1] == 0.0
    _, _, term, _, _ = env.step(np.zeros(2))
    assert term is False


@pytest.mark.parametrize("cls", FAMILIES, ids=_IDS)
def test_gymnasium_env_checker(cls):
    env = cls()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning is a failure too
        check_env(env, skip_render_check=True)
    assert isinstance(env, gym.Env)


def test_step_before_reset_raises():
    with pytest.raises(TaskRLError, match="reset"):
        PointReacher().step(np.zeros(2))


# ---------------------------------------------------------------------------------------
# Task distribution, eval tasks, set_task
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", FAMILIES, ids=_IDS)
def test_eval_tasks_fixed(cls):
    a = cls().eval_tasks()
    env = cls()
    env.reset(seed=123)
    env.set_task(env.sample_tasks(np.random.default_rng(9), 1)[0])
    np.random.seed(99)
    b = env.eval_tasks()
    c = env.eval_tasks()
    assert a.shape == (25, cls.task_dim)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(b, c)
    # 25 distinct tasks, not one repeated.
    assert len(np.unique(a, axis=0)) == 25
    assert make_family(cls.__name__).eval_tasks().tobytes() == a.tobytes()


def test_point_trajectory_task_ranges():
    z = PointTrajectory().sample_tasks(np.random.default_rng(10), 20_000)
    assert z.shape == (20_000, 3) and z.dtype == np.float32
    low = np.array([-math.pi, 0.75, -0.25], np.float32)
    high = np.array([math.pi, 1.0, 0.25], np.float32)
    assert np.all(z >= low) and np.all(z <= high)
    # The whole range is used (U[low, high], not a narrower one).
    span = high - low
    assert np.all(z.min(axis=0) - low <= 0.01 * span)
    assert np.all(high - z.max(axis=0) <= 0.01 * span)
    assert np.all(np.abs(z.mean(axis=0) - (low + high) / 2) <= 0.02 * span)


def test_point_reacher_task_ranges():
    env = PointReacher()
    z = env.sample_tasks(np.random.default_rng(11), 20_000)
    assert z.shape == (20_000, 6) and z.dtype == np.float32
    low = np.array([0.0, 0.5, -math.pi, 0.15, -math.pi, 0.15], np.float32)
    high = np.array([0.25, 1.0, math.pi, 0.3, math.pi, 0.3], np.float32)
    assert np.all(z >= low) and np.all(z <= high)
    span = high - low
    assert np.all(z.min(axis=0) - low <= 0.01 * span)
    assert np.all(high - z.max(axis=0) <= 0.01 * span)
    r_goal = np.linalg.norm(PointReacher.goal(z), axis=-1)
    r_obst = np.linalg.norm(PointReacher.obstacle(z), axis=-1)
    assert np.all((r_goal >= 0.15 - 1e-6) & (r_goal <= 0.3 + 1e-6))
    assert np.all((r_obst >= 0.15 - 1e-6) & (r_obst <= 0.3 + 1e-6))


@pytest.mark.parametrize("cls", FAMILIES, ids=_IDS)
def test_sample_tasks_seeded(cls):
    env = cls()
    a = env.sample_tasks(np.random.default_rng(12), 8)
    b = env.sample_tasks(np.random.default_rng(12), 8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, env.sample_tasks(np.random.default_rng(13), 8))


@pytest.mark.parametrize("cls", FAMILIES, ids=_IDS)
def test_set_task_wrong_size_raises(cls):
    env = cls()
    d = cls.task_dim
    for bad in (np.zeros(d + 1), np.zeros(d - 1), np.zeros((1, d))):
        with pytest.raises(TaskRLError, match=rf"\({d},\)"):
            env.set_task(bad)
    with pytest.raises(TaskRLError, match=rf"\({d},\)"):
        env.reset(options={"task": np.zeros(d + 2)})
    with pytest.raises(TaskRLError):
        env.set_task(np.full(d, np.nan))


@pytest.mark.parametrize("cls", FAMILIES, ids=_IDS)
def test_set_task_takes_effect(cls):
    env = cls()
    z = env.sample_tasks(np.random.default_rng(14), 1)[0]
    env.set_task(z)
    np.testing.assert_array_equal(env.task, z)
    _, info = env.reset()
    np.testing.assert_array_equal(info["task"], z)
    z2 = env.sample_tasks(np.random.default_rng(15), 1)[0]
    _, info = env.reset(options={"task": z2})
    np.testing.assert_array_equal(info["task"], z2)
    _, r, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(info["task"], z2)
    # The step reward is the one of the new task.
    o0 = np.zeros(env.observation_space.shape, np.float32)
    o1 = o0.copy()
    o1[-1] = 1 / env.horizon
    assert r == pytest.approx(float(env.reward(o0, np.zeros(2), o1, z2)), rel=1e-6, abs=1e-7)
    # The task vector is copied out (no aliasing of internal state).
    t = env.task
    t[:] = 0
    np.testing.assert_array_equal(env.task, z2)


# ---------------------------------------------------------------------------------------
# achieved_goal
# ---------------------------------------------------------------------------------------
def test_achieved_goal_inverts_goal():
    env = PointReacher()
    z = env.sample_tasks(np.random.default_rng(16), 500)
    g = PointReacher.goal(z)
    obs = np.concatenate([g, np.zeros((500, 3), np.float32)], axis=-1)
    ag = env.achieved_goal(obs)
    assert ag.shape == (500, 2)
    # (θ_g, r_g) recovered: same radius, same angle (θ_g ∈ [−π, π], arctan2 ∈ (−π, π]).
    np.testing.assert_allclose(ag, z[:, env.goal_slice], atol=1e-5)
    # And the relabeled goal sits exactly on the point: goal(achieved) = p.
    z2 = z.copy()
    z2[:, env.goal_slice] = ag
    np.testing.assert_allclose(PointReacher.goal(z2), g, atol=1e-6)
    # jax.numpy gives the same.
    np.testing.assert_allclose(np.asarray(env.achieved_goal(jnp.asarray(obs), xp=jnp)), ag,
                               atol=1e-6)


def test_achieved_goal_hand_case():
    env = PointReacher()
    obs = np.array([[0.0, 0.3, 0, 0, 0], [-0.2, 0.0, 0, 0, 0]], np.float32)
    np.testing.assert_allclose(env.achieved_goal(obs), [[math.pi / 2, 0.3], [math.pi, 0.2]],
                               atol=1e-6)


def test_achieved_goal_maximises_goal_term():
    # Relabeling the goal to the achieved position gives the maximal goal term 0.2.
    env = PointReacher()
    nxt = np.array([0.4, -0.35, 0.1, 0.0, 0.5], np.float32)
    z = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.2], np.float32)  # w = (1, 0, 0)
    z[env.goal_slice] = env.achieved_goal(nxt)
    assert float(env.reward(nxt, np.zeros(2), nxt, z)) == pytest.approx(0.2, abs=1e-6)


def test_point_trajectory_has_no_goal():
    env = PointTrajectory()
    assert env.goal_slice is None
    with pytest.raises(TaskRLError, match="goal"):
        env.achieved_goal(np.zeros((1, 3), np.float32))


@pytest.mark.parametrize("cls", [PointTrajectory, PointReacher])
def test_batch_returns_equal_one_env_per_task(cls):
    """The array path (all tasks at once) plays the same episodes as one env per task stepped
    through the gymnasium API: same returns, for a policy that reacts to the observation."""
    from taskrl.rollout import run_episodes

    env = cls()
    tasks = env.sample_tasks(np.random.default_rng(5), 40)
    w = np.random.default_rng(6).normal(size=(env.observation_space.shape[0], 2))

    def policy(obs):  # deterministic, state-dependent, sometimes outside [-1, 1] (clipped)
        return np.tanh(obs @ w) * 1.5

    batched = env.batch_returns(tasks, policy)
    ep = run_episodes([cls() for _ in tasks], lambda obs, first: policy(obs),
                      options=[{"task": z} for z in tasks])
    assert batched.shape == (40,) and np.ptp(batched) > 0.1
    np.testing.assert_allclose(batched, ep.returns, rtol=1e-6, atol=1e-6)
    assert env._obs is None and env._batch_shape == ()  # the env itself is untouched
    with pytest.raises(TaskRLError, match="task vector"):
        env.batch_returns(tasks[:, :-1], policy)


def test_batch_returns_need_batch_dynamics():
    from taskrl.tasks.conditioned import OneTaskFamily

    env = OneTaskFamily(gym.make("Pendulum-v1"), "Pendulum-v1")
    with pytest.raises(TaskRLError, match="does not step tasks as a batch"):
        env.batch_returns(np.zeros((2, env.task_dim), np.float32), lambda obs: obs)

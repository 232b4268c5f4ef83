"""Multi-task SAC (thesis 001 §3.3; V of Eq. 3.8): learning, Polyak target, value, checkpoints.

Compiling a jitted update costs seconds on 2 CPU cores, so the module shares two agents:
``trained`` (learns a 1-step task once) and ``fresh`` (unit checks with single updates; every
test that mutates it restores its state).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.sac import SACAgent, SACHyperparams

HIDDEN = (32, 32)
N_UPDATES, BATCH = 400, 128
Z_GRID = np.linspace(-0.8, 0.8, 9, dtype=np.float32)[:, None]
OBS1 = np.ones((9, 1), np.float32)


def bandit_batches(rng, n, b):
    """One-step task: obs ≡ 1, z ~ U[-1, 1], a ~ U[-1, 1] (off-policy data),
    r = −(a − z)², every transition terminal (so Q(s, a, z) should equal r)."""
    z = rng.uniform(-1, 1, (n, b, 1)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, b, 1)).astype(np.float32)
    ones = np.ones((n, b, 1), np.float32)
    return {
        "obs": ones, "actions": a, "rewards": -((a - z)[..., 0] ** 2), "next_obs": ones,
        "terminated": np.ones((n, b), np.float32), "tasks": z,
    }


@pytest.fixture(scope="module")
def trained():
    agent = SACAgent(1, 1, 1, SACHyperparams(hidden=HIDDEN, gamma=0.9, init_alpha=0.1), seed=0)
    before = agent.act(OBS1, Z_GRID, deterministic=True)
    metrics = agent.update_many(bandit_batches(np.random.default_rng(0), N_UPDATES, BATCH))
    return agent, before, metrics


@pytest.fixture(scope="module")
def fresh():
    return SACAgent(3, 2, 2, SACHyperparams(hidden=HIDDEN, gamma=0.9, tau=0.1), seed=1)


def small_batch(seed, b=16):
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(b, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (b, 2)).astype(np.float32),
        "rewards": rng.normal(size=b).astype(np.float32),
        "next_obs": rng.normal(size=(b, 3)).astype(np.float32),
        "terminated": (rng.random(b) < 0.3).astype(np.float32),
        "tasks": rng.uniform(-1, 1, (b, 2)).astype(np.float32),
    }


def leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


# ---------------------------------------------------------------------------------------
# Learning a trivial task
# ---------------------------------------------------------------------------------------
def test_sac_learns_one_step_task(trained):
    # The best action is a = z (reward 0, each unit of error costs error²). At init the
    # deterministic action is unrelated to z. After 400 updates it must track z: worst error
    # < 0.15 on z ∈ [−0.8, 0.8] (a loss of ≤ 0.0225 reward; the residual comes from the entropy
    # term, which with α ≈ 0.05 pulls tanh(mean) slightly toward 0) and it must be at least
    # 5× better on average than at init.
    agent, before, _ = trained
    after = agent.act(OBS1, Z_GRID, deterministic=True)
    err_before = np.abs(before - Z_GRID).mean()
    err_after = np.abs(after - Z_GRID)
    assert err_after.max() < 0.15, after.ravel()
    assert err_after.mean() < err_before / 5
    # Monotone in z, like the optimum a*(z) = z.
    assert np.all(np.diff(after[:, 0]) > 0)


def test_sac_critic_fits_terminal_rewards(trained):
    # Every transition is terminal, so the soft Bellman target is just r = −(a − z)².
    agent, _, _ = trained
    a = np.linspace(-0.9, 0.9, 7, dtype=np.float32)
    zz, aa = np.meshgrid(Z_GRID[:, 0], a, indexing="ij")
    z_in, a_in = zz.reshape(-1, 1), aa.reshape(-1, 1)
    q = np.asarray(agent.q.apply(agent.state.critic, np.ones_like(z_in), z_in, a_in))
    assert q.shape == (2, len(z_in))
    # Q spans [−2.9, 0]; a 32×32 MLP fit to noiseless targets after 400 steps: within
    # 0.05 + 10 % (a wrong target, e.g. bootstrapping past a terminal, would be off by ≫ that:
    # γ · V(s') adds a roughly constant offset of about −0.9 · α-weighted entropy terms).
    np.testing.assert_allclose(q, np.broadcast_to(-((a_in - z_in)[:, 0] ** 2), q.shape),
                               rtol=0.1, atol=0.05)


def test_update_many_metrics(trained):
    _, _, metrics = trained
    assert {"q_loss", "policy_loss", "alpha"} <= set(metrics)
    assert all(isinstance(v, float) and np.isfinite(v) for v in metrics.values())
    assert metrics["q_loss"] >= 0 and metrics["alpha"] > 0
    agent = trained[0]
    assert int(agent.state.updates) == N_UPDATES
    # Entropy tuning moved α down from 0.1 (target entropy −1 is far below a wide policy's).
    assert float(jnp.exp(agent.state.log_alpha)) < 0.1


# ---------------------------------------------------------------------------------------
# Polyak target (τ = 0.1 on a known case)
# ---------------------------------------------------------------------------------------
def test_target_moves_by_polyak_tau(fresh):
    agent = fresh
    saved = agent.state
    tau = agent.hp.tau
    try:
        s0 = agent.state
        for c, t in zip(leaves(s0.critic), leaves(s0.target_critic), strict=True):
            np.testing.assert_array_equal(c, t)  # target starts as a copy of the critic
        metrics = agent.update(small_batch(0))
        assert metrics["alpha"] == pytest.approx(agent.hp.init_alpha)  # α before the update
        s1 = agent.state
        agent.update(small_batch(1))
        s2 = agent.state
        assert int(s2.updates) == int(s0.updates) + 2
        for prev, cur in ((s0, s1), (s1, s2)):
            moved = False
            for t_old, c_new, t_new in zip(leaves(prev.target_critic), leaves(cur.critic),
                                           leaves(cur.target_critic), strict=True):
                # target' = τ · critic' + (1 − τ) · target
                np.testing.assert_allclose(t_new, tau * c_new + (1 - tau) * t_old,
                                           rtol=1e-5, atol=1e-7)
                moved |= not np.allclose(t_new, t_old)
            assert moved
        # The critic moved, and the target lags behind it (it is not a hard copy).
        assert any(not np.allclose(a, b) for a, b in
                   zip(leaves(s0.critic), leaves(s1.critic), strict=True))
        assert any(not np.allclose(a, b) for a, b in
                   zip(leaves(s2.critic), leaves(s2.target_critic), strict=True))
    finally:
        agent.state = saved


# ---------------------------------------------------------------------------------------
# value (Eq. 3.8) and act
# ---------------------------------------------------------------------------------------
def test_entropy_bonus_is_minus_alpha_log_prob_of_the_sampled_action(fresh):
    # The log-probability SAC's critic target uses (tanh_gaussian_sample), at the same action.
    from taskrl.distributions import tanh_gaussian_sample

    agent = fresh
    b = small_batch(3, b=9)
    mean, log_std = agent.policy.apply(agent.state.actor, b["obs"], b["tasks"])
    a, logp = tanh_gaussian_sample(jax.random.PRNGKey(4), mean, log_std)
    bonus = agent.entropy_bonus(b["obs"], b["tasks"], np.asarray(a))
    alpha = float(np.exp(agent.state.log_alpha))
    assert bonus.shape == (9,)
    # Away from saturation they agree to float precision; at |a| ≈ 1 − 2e-6 (two rows here)
    # float32 keeps only a few digits of 1 − |a|, so atanh(a) and log π drift by ~1e-2.
    inner = np.all(np.abs(np.asarray(a)) < 0.9999, axis=1)
    assert inner.sum() >= 6
    np.testing.assert_allclose(bonus[inner], -alpha * np.asarray(logp)[inner], rtol=1e-4,
                               atol=1e-4)
    np.testing.assert_allclose(bonus[~inner], -alpha * np.asarray(logp)[~inner], atol=0.05)


def test_value_is_min_twin_q_at_deterministic_action(fresh):
    agent = fresh
    b = small_batch(2, b=11)
    v = agent.value(b["obs"], b["tasks"])
    assert v.shape == (11,)
    mean, _ = agent.policy.apply(agent.state.actor, b["obs"], b["tasks"])
    q = np.asarray(agent.q.apply(agent.state.critic, b["obs"], b["tasks"], jnp.tanh(mean)))
    assert q.shape == (2, 11)
    assert not np.allclose(q[0], q[1])  # the two heads differ, so min is a real choice
    np.testing.assert_allclose(v, q.min(axis=0), rtol=1e-5, atol=1e-6)
    assert not np.allclose(v, q.max(axis=0))


def test_act_deterministic_is_tanh_mean(fresh):
    agent = fresh
    b = small_batch(3, b=9)
    a = agent.act(b["obs"], b["tasks"], deterministic=True)
    mean, _ = agent.policy.apply(agent.state.actor, b["obs"], b["tasks"])
    assert a.shape == (9, 2)
    np.testing.assert_allclose(a, np.tanh(np.asarray(mean)), rtol=1e-6, atol=1e-7)
    # Same call twice → same action (no hidden noise).
    np.testing.assert_array_equal(a, agent.act(b["obs"], b["tasks"], deterministic=True))
    # Within [−1, 1] even for huge inputs.
    big = agent.act(b["obs"] * 1e4, b["tasks"] * 1e4, deterministic=True)
    assert np.all(np.abs(big) <= 1.0)
    # A single unbatched observation works too.
    single = agent.act(b["obs"][0], b["tasks"][0], deterministic=True)
    np.testing.assert_allclose(single, a[0], rtol=1e-5, atol=1e-6)


def test_act_stochastic(fresh):
    agent = fresh
    b = small_batch(4, b=64)
    a1 = agent.act(b["obs"], b["tasks"], np.random.default_rng(5))
    a2 = agent.act(b["obs"], b["tasks"], np.random.default_rng(5))
    np.testing.assert_array_equal(a1, a2)  # seeded
    assert a1.shape == (64, 2) and np.all(np.abs(a1) <= 1.0)
    det = agent.act(b["obs"], b["tasks"], deterministic=True)
    assert not np.allclose(a1, det)
    with pytest.raises(ValueError, match="Generator"):
        agent.act(b["obs"], b["tasks"])


# ---------------------------------------------------------------------------------------
# Checkpoint leaves
# ---------------------------------------------------------------------------------------
def test_state_leaves_round_trip(fresh, trained):
    agent = fresh
    saved = agent.state
    try:
        b = small_batch(6, b=10)
        ckpt = [x.copy() for x in agent.state_leaves()]
        assert all(isinstance(x, np.ndarray) for x in ckpt)
        act0 = agent.act(b["obs"], b["tasks"], deterministic=True)
        agent.update(small_batch(7))
        after_update = agent.state_leaves()
        assert not np.array_equal(agent.act(b["obs"], b["tasks"], deterministic=True), act0)
        # Restore: identical actions, values, and an identical next update (RNG key restored).
        agent.load_state_leaves(ckpt)
        np.testing.assert_array_equal(agent.act(b["obs"], b["tasks"], deterministic=True), act0)
        agent.update(small_batch(7))
        for x, y in zip(agent.state_leaves(), after_update, strict=True):
            np.testing.assert_array_equal(x, y)
        # Into another agent built with a different seed.
        agent.load_state_leaves(ckpt)
        other = SACAgent(3, 2, 2, SACHyperparams(hidden=HIDDEN, gamma=0.9, tau=0.1), seed=99)
        assert not np.array_equal(other.act(b["obs"], b["tasks"], deterministic=True), act0)
        other.load_state_leaves(ckpt)
        np.testing.assert_array_equal(other.act(b["obs"], b["tasks"], deterministic=True), act0)
        np.testing.assert_array_equal(other.value(b["obs"], b["tasks"]),
                                      agent.value(b["obs"], b["tasks"]))
        for x, y in zip(other.state_leaves(), ckpt, strict=True):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
    finally:
        agent.state = saved


def test_load_state_leaves_rejects_wrong_checkpoint(fresh, trained):
    agent = fresh
    good = agent.state_leaves()
    with pytest.raises(ValueError, match="expected"):
        agent.load_state_leaves(good[:-1])
    with pytest.raises(ValueError, match="expected"):
        agent.load_state_leaves([*good, good[0]])
    # Another agent's leaves (different sizes) are rejected by shape.
    with pytest.raises(ValueError, match="shape"):
        agent.load_state_leaves(trained[0].state_leaves())
    # A rejected load leaves the state untouched.
    for x, y in zip(agent.state_leaves(), good, strict=True):
        np.testing.assert_array_equal(x, y)


# ---- rlkit's initialisation (issue 15 item 2) and bf16 layers -------------------------------
def test_rlkit_init_matches_the_original_code() -> None:
    """rlkit's Mlp / TanhGaussianPolicy / FlattenMlp: hidden weights U(±1/√f) with f the
    torch weight's size(0) (the layer's output width), hidden biases 0.1, output layers
    U(±1e-3) (policy) and U(±3e-3) (Q); the untrained policy then acts near 0."""
    hp = SACHyperparams(hidden=(64, 48), rlkit_init=True)
    agent = SACAgent(5, 2, 6, hp, seed=0)
    pi = agent.state.actor["params"]["MLP_0"]
    q = agent.state.critic["params"]["MLP_0"]
    for params, out_scale in ((pi, 1e-3), (q, 3e-3)):
        for i, width in enumerate(hp.hidden):
            kernel = np.asarray(params[f"Dense_{i}"]["kernel"])
            assert np.abs(kernel).max() <= 1 / np.sqrt(width)
            assert np.abs(kernel).max() > 0.9 / np.sqrt(width)  # uniform: reaches the bound
            np.testing.assert_array_equal(params[f"Dense_{i}"]["bias"], np.float32(0.1))
        last = params[f"Dense_{len(hp.hidden)}"]
        for name in ("kernel", "bias"):
            assert 0 < np.abs(np.asarray(last[name])).max() <= out_scale
    obs = np.random.default_rng(0).uniform(-1, 1, (100, 5)).astype(np.float32)
    z = np.random.default_rng(1).uniform(0, 1, (100, 6)).astype(np.float32)
    assert np.abs(agent.act(obs, z, deterministic=True)).max() < 0.02
    default = SACAgent(5, 2, 6, SACHyperparams(hidden=(64, 48)), seed=0)
    assert np.abs(default.act(obs, z, deterministic=True)).max() > 0.1  # Flax's default


def test_bf16_layers_keep_float32_parameters_and_outputs() -> None:
    hp = SACHyperparams(hidden=HIDDEN, bf16_matmul=True)
    agent = SACAgent(1, 1, 1, hp, seed=0)
    assert {np.asarray(x).dtype for x in jax.tree_util.tree_leaves(agent.state.actor)} == {
        np.dtype(np.float32)}
    metrics = agent.update_many(bandit_batches(np.random.default_rng(0), 4, 32))
    assert all(np.isfinite(v) for v in metrics.values())
    assert agent.value(OBS1, Z_GRID).dtype == np.float32


def test_torch_init_is_torch_linears_default() -> None:
    """``torch_init``: every layer's weights and biases U(±1/√fan_in), fan_in the layer's input
    width (torch.nn.Linear, SB3's nets), for the policy and both Q networks."""
    hp = SACHyperparams(hidden=(64, 48), torch_init=True)
    agent = SACAgent(5, 2, 6, hp, seed=0)
    for net, in_dim in ((agent.state.actor, 5 + 6), (agent.state.critic, 5 + 6 + 2)):
        for mlp in ("MLP_0", "MLP_1") if net is agent.state.critic else ("MLP_0",):
            params = net["params"][mlp]
            fan_ins = (in_dim, *hp.hidden)
            for i, fan_in in enumerate(fan_ins):
                bound = 1 / np.sqrt(fan_in)
                kernel = np.abs(np.asarray(params[f"Dense_{i}"]["kernel"]))
                bias = np.abs(np.asarray(params[f"Dense_{i}"]["bias"]))
                assert kernel.max() <= bound and 0 < bias.max() <= bound
                assert kernel.max() > 0.9 * bound  # uniform, ≥ 96 draws: reaches the bound
    with pytest.raises(ValueError, match="choose one"):
        SACAgent(5, 2, 6, SACHyperparams(hidden=(8,), torch_init=True, rlkit_init=True), 0)

"""PPO (thesis 001 §2.5, docs/originals.md "HiPPO"): GAE, L^CLIP, value loss, the observation
normaliser, learning a one-step contextual bandit, checkpoints.

Compiling the jitted update costs seconds on 2 CPU cores, so the module trains one agent once
(``trained``) and the other tests only read it or restore what they change.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.ppo import PPOAgent, PPOHyperparams
from taskrl.agents.ppo.losses import (
    clipped_surrogate_loss,
    gae,
    normalize_advantages,
    value_loss,
)
from taskrl.distributions import gaussian_entropy, gaussian_log_prob
from taskrl.nets.normalizer import init_obs_norm, update_obs_norm

N_ENVS, N_ITERS = 256, 40
Z_GRID = np.linspace(-0.8, 0.8, 9, dtype=np.float32)[:, None]


# ---- GAE ------------------------------------------------------------------------------
R = np.array([1.0, 2.0, 3.0, 4.0], np.float32)[:, None]
V = np.array([0.5, 1.0, 1.5, 2.0], np.float32)[:, None]
D = np.array([0.0, 1.0, 0.0, 0.0], np.float32)[:, None]  # episode ends after step 1
LAST_V = np.array([3.0], np.float32)
G, LAM = 0.9, 0.5


def gae_by_hand(gamma, lam):
    """Steps 0-1 are one finished episode, steps 2-3 an unfinished one bootstrapped by LAST_V."""
    d3 = 4.0 + gamma * 3.0 - 2.0
    d2 = 3.0 + gamma * 2.0 - 1.5
    d1 = 2.0 - 1.0  # terminal: no bootstrap from step 2's state
    d0 = 1.0 + gamma * 1.0 - 0.5
    a3 = d3
    a2 = d2 + gamma * lam * a3
    a1 = d1
    a0 = d0 + gamma * lam * a1
    return np.array([a0, a1, a2, a3])


def test_gae_hand_case():
    adv, targets = gae(R, V, D, LAST_V, G, LAM)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], gae_by_hand(G, LAM), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(targets), np.asarray(adv) + V, rtol=1e-6)


def test_gae_lambda_one_is_discounted_return_minus_value():
    adv, targets = gae(R, V, D, LAST_V, G, 1.0)
    returns = np.array([1 + G * 2, 2, 3 + G * 4 + G**2 * 3.0, 4 + G * 3.0])
    np.testing.assert_allclose(np.asarray(targets)[:, 0], returns, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], returns - V[:, 0], rtol=1e-6)


def test_gae_lambda_zero_is_td_error():
    adv, targets = gae(R, V, D, LAST_V, G, 0.0)
    next_v = np.array([1.0, 0.0, 2.0, 3.0])  # step 1's successor is masked
    td = R[:, 0] + G * next_v - V[:, 0]
    np.testing.assert_allclose(np.asarray(adv)[:, 0], td, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(targets)[:, 0], R[:, 0] + G * next_v, rtol=1e-6)


def test_gae_columns_are_independent_envs():
    r = np.stack([R[:, 0], R[::-1, 0]], axis=1)
    v = np.stack([V[:, 0], V[:, 0] * 2], axis=1)
    d = np.stack([D[:, 0], np.zeros(4, np.float32)], axis=1)
    adv, _ = gae(r, v, d, np.array([3.0, -1.0], np.float32), G, LAM)
    one, _ = gae(r[:, 1:], v[:, 1:], d[:, 1:], np.array([-1.0], np.float32), G, LAM)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], gae_by_hand(G, LAM), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(adv)[:, 1], np.asarray(one)[:, 0], rtol=1e-6)


# ---- surrogate, value loss, advantages ------------------------------------------------
@pytest.mark.parametrize(
    ("ratio", "adv", "expected"),
    [
        (1.05, 2.0, 1.05 * 2.0),  # inside the clip range: plain w·A
        (1.05, -2.0, 1.05 * -2.0),
        (1.5, 2.0, 1.1 * 2.0),  # w > 1 + ε, A > 0: clipped (no credit for moving further)
        (1.5, -2.0, 1.5 * -2.0),  # w > 1 + ε, A < 0: unclipped (the min keeps the penalty)
        (0.5, 2.0, 0.5 * 2.0),  # w < 1 − ε, A > 0: unclipped
        (0.5, -2.0, 0.9 * -2.0),  # w < 1 − ε, A < 0: clipped
    ],
)
def test_clipped_surrogate_hand_values(ratio, adv, expected):
    old = jnp.array([-1.3])
    loss, info = clipped_surrogate_loss(old + np.log(ratio), old, jnp.array([adv]), 0.1)
    np.testing.assert_allclose(float(loss), -expected, rtol=1e-5)
    assert float(info["clip_fraction"]) == (1.0 if abs(ratio - 1) > 0.1 else 0.0)


def test_clipped_surrogate_gradient_vanishes_when_clipped():
    old = jnp.zeros(2)
    grad = jax.grad(lambda lp: clipped_surrogate_loss(lp, old, jnp.array([1.0, -1.0]), 0.1)[0])
    g = np.asarray(grad(jnp.log(jnp.array([1.5, 1.5]))))
    assert g[0] == 0.0 and g[1] != 0.0  # A > 0 clipped; A < 0 still pushes the ratio down


def test_value_loss_plain_and_clipped():
    v, v_old, tgt = jnp.array([1.0, 3.0]), jnp.array([0.0, 2.9]), jnp.array([2.0, 3.0])
    np.testing.assert_allclose(float(value_loss(v, v_old, tgt)), 0.5 * (1.0 + 0.0) / 2)
    # clipped predictions 0.2 and 3.0: errors max(1, 3.24) and max(0, 0)
    np.testing.assert_allclose(float(value_loss(v, v_old, tgt, 0.2)), 0.5 * 3.24 / 2, rtol=1e-6)


def test_advantage_normalisation_and_gaussian_helpers():
    a = jnp.array([1.0, 2.0, 6.0])
    np.testing.assert_allclose(np.asarray(normalize_advantages(a)), [-2.0, -1.0, 3.0])
    s = np.asarray(normalize_advantages(a, scale=True))
    assert abs(s.mean()) < 1e-6 and abs(s.std() - 1) < 1e-5
    mean, log_std, x = jnp.array([0.5, -1.0]), jnp.log(jnp.array([2.0, 0.5])), jnp.array([1.0, 0.0])
    ref = sum(-0.5 * ((xi - m) / s_) ** 2 - np.log(s_) - 0.5 * np.log(2 * np.pi)
              for xi, m, s_ in zip([1.0, 0.0], [0.5, -1.0], [2.0, 0.5], strict=True))
    np.testing.assert_allclose(float(gaussian_log_prob(x, mean, log_std)), ref, rtol=1e-6)
    np.testing.assert_allclose(
        float(gaussian_entropy(log_std)), np.log(2.0 * 0.5) + np.log(2 * np.pi * np.e), rtol=1e-6
    )


# ---- observation normaliser -----------------------------------------------------------
def test_obs_normaliser_matches_numpy():
    rng = np.random.default_rng(0)
    chunks = [rng.normal(3.0, 2.0, (n, 4, 3)).astype(np.float32) for n in (5, 17, 1, 40)]
    norm = init_obs_norm(3)
    for c in chunks:
        norm = update_obs_norm(norm, jnp.asarray(c))
    allx = np.concatenate([c.reshape(-1, 3) for c in chunks]).astype(np.float64)
    np.testing.assert_allclose(np.asarray(norm.mean), allx.mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(norm.var), allx.var(0), rtol=1e-4)
    assert float(norm.count) == len(allx)


# ---- learning -------------------------------------------------------------------------
def bandit_rollout(agent, rng):
    """One-step contextual bandit: obs z ~ U[-0.8, 0.8], r = −(a − z)², every step terminal."""
    z = rng.uniform(-0.8, 0.8, (N_ENVS, 1)).astype(np.float32)
    a, logp, v = agent.act(z, rng)
    r = -((a - z)[:, 0] ** 2)
    return {
        "obs": z[None], "actions": a[None], "log_probs": logp[None], "values": v[None],
        "rewards": r[None].astype(np.float32), "dones": np.ones((1, N_ENVS), np.float32),
        "last_obs": z,
    }


HP = PPOHyperparams(policy_hidden=(32, 32), value_hidden=(32, 32), gamma=0.99)


@pytest.fixture(scope="module")
def trained():
    agent = PPOAgent(1, 1, HP, seed=0)
    rng = np.random.default_rng(0)
    before = agent.act_deterministic(Z_GRID)
    init_leaves = agent.state_leaves()
    history = [agent.update(bandit_rollout(agent, rng)) for _ in range(N_ITERS)]
    return agent, before, init_leaves, history


def test_initial_policy(trained):
    _, before, _, _ = trained
    fresh = PPOAgent(1, 1, HP, seed=0)
    _, log_std = fresh.policy.apply(fresh.state.policy, jnp.zeros((1, 1)))
    np.testing.assert_allclose(np.asarray(log_std), 0.0)  # std 1
    assert np.abs(before - Z_GRID).mean() > 0.05


def test_ppo_learns_bandit(trained):
    agent, _, _, history = trained
    err = np.abs(agent.act_deterministic(Z_GRID) - Z_GRID).max()
    assert err < 0.15, err
    assert history[-1]["std_mean"] < 0.7  # exploration noise shrinks from 1
    assert all(np.isfinite(list(h.values())).all() for h in history)
    assert 0.0 <= history[0]["clip_fraction"] <= 1.0
    assert int(agent.state.updates) == N_ITERS * HP.n_epochs * HP.n_minibatches
    # the normaliser saw every observation: U[-0.8, 0.8] has variance 0.64 / 3
    assert float(agent.state.obs_norm.count) == N_ITERS * N_ENVS
    assert abs(float(agent.state.obs_norm.var[0]) - 0.64 / 3) < 0.02


def test_act_log_probs_and_values(trained):
    agent = trained[0]
    a, logp, v = agent.act(Z_GRID, np.random.default_rng(1))
    assert a.shape == (9, 1) and logp.shape == (9,) and v.shape == (9,)
    mean, log_std, v_ref = (np.asarray(x) for x in agent._forward(agent.state, Z_GRID))
    ref = np.asarray(gaussian_log_prob(jnp.asarray(a), jnp.asarray(mean), jnp.asarray(log_std)))
    np.testing.assert_allclose(logp, ref, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(v, v_ref, rtol=1e-6)
    np.testing.assert_allclose(agent.value(Z_GRID), v_ref, rtol=1e-6)
    # values estimate the expected reward −(σ² + (μ − z)²) ≈ −σ²
    assert np.abs(v + np.exp(2 * log_std[:, 0])).max() < 0.15


def test_state_round_trip(trained):
    agent, _, init_leaves, _ = trained
    saved = agent.state_leaves()
    mean = agent.act_deterministic(Z_GRID)
    other = PPOAgent(1, 1, HP, seed=5)
    other.load_state_leaves(saved)
    np.testing.assert_array_equal(other.act_deterministic(Z_GRID), mean)
    for x, y in zip(other.state_leaves(), saved, strict=True):
        np.testing.assert_array_equal(x, y)
    agent.load_state_leaves(init_leaves)
    assert not np.allclose(agent.act_deterministic(Z_GRID), mean)
    agent.load_state_leaves(saved)
    np.testing.assert_array_equal(agent.act_deterministic(Z_GRID), mean)
    with pytest.raises(ValueError):
        PPOAgent(2, 1, HP, seed=0).load_state_leaves(saved)


def test_update_multistep_rollout_with_remainder():
    """T = 5 steps of 4 envs with episode ends mid-rollout; 20 samples into 3 minibatches of 6
    (2 left out per epoch). One call, finite metrics, the step counter and the key advance."""
    hp = PPOHyperparams(policy_hidden=(8,), value_hidden=(8,), n_minibatches=3, n_epochs=2,
                        value_clip=0.2, scale_advantages=True, max_grad_norm=0.5,
                        entropy_coef=0.01)
    agent = PPOAgent(3, 2, hp, seed=3)
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(5, 4, 3)).astype(np.float32)
    acts, logps, vals = zip(*(agent.act(o, rng) for o in obs), strict=True)
    rollout = {
        "obs": obs, "actions": np.stack(acts), "log_probs": np.stack(logps),
        "values": np.stack(vals), "rewards": rng.normal(size=(5, 4)).astype(np.float32),
        "dones": (rng.random((5, 4)) < 0.3).astype(np.float32),
        "last_obs": rng.normal(size=(4, 3)).astype(np.float32),
    }
    key0 = np.asarray(agent.state.key)
    metrics = agent.update(rollout)
    assert np.isfinite(list(metrics.values())).all()
    assert int(agent.state.updates) == 2 * 3
    assert not np.array_equal(np.asarray(agent.state.key), key0)
    np.testing.assert_allclose(np.asarray(agent.state.obs_norm.mean), obs.reshape(-1, 3).mean(0),
                               rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError):
        agent.update({k: v[:2] if k == "last_obs" else v[:1, :2] for k, v in rollout.items()})


def test_minibatch_advantage_normalisation_is_per_minibatch():
    """With one minibatch, normalising within it is the same as over the rollout; with several
    (SB3 / CleanRL's way) the updates differ."""
    rng = np.random.default_rng(7)
    obs = rng.normal(size=(8, 2, 3)).astype(np.float32)

    def run(n_minibatches: int, per_minibatch: bool) -> list[np.ndarray]:
        hp = PPOHyperparams(policy_hidden=(8,), value_hidden=(8,), n_minibatches=n_minibatches,
                            n_epochs=1, scale_advantages=True,
                            minibatch_advantage_norm=per_minibatch)
        agent = PPOAgent(3, 2, hp, seed=11)
        act_rng = np.random.default_rng(0)
        acts, logps, vals = zip(*(agent.act(o, act_rng) for o in obs), strict=True)
        agent.update({"obs": obs, "actions": np.stack(acts), "log_probs": np.stack(logps),
                      "values": np.stack(vals), "rewards": rng_rewards,
                      "dones": np.zeros((8, 2), np.float32),
                      "last_obs": np.zeros((2, 3), np.float32)})
        return agent.state_leaves()

    rng_rewards = rng.normal(size=(8, 2)).astype(np.float32)
    for a, b in zip(run(1, True), run(1, False), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert any(not np.allclose(a, b) for a, b in zip(run(4, True), run(4, False), strict=True))

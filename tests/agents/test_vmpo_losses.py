"""V-MPO losses (thesis 003 §2.2, Eq. 2.4-2.13) against hand computations and closed forms."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from taskrl.agents.vmpo import losses
from taskrl.agents.vmpo.losses import (
    VMPOHyperparams,
    VMPOMultipliers,
    advantages,
    gaussian_kl,
    gaussian_log_prob,
    init_multipliers,
    inverse_positive,
    kl_cov,
    kl_mean,
    lagrange_loss,
    policy_loss,
    positive,
    value_loss,
    vmpo_loss,
)

# Jitted once per shape: op-by-op dispatch costs seconds on a loaded 2-core machine.
nstep_returns = jax.jit(losses.nstep_returns, static_argnames="gamma")
top_half_mask = jax.jit(losses.top_half_mask, static_argnames="top_fraction")
e_step_weights = jax.jit(losses.e_step_weights)
temperature_loss = jax.jit(losses.temperature_loss, static_argnames="eps_eta")


# ---- n-step returns (Eq. 2.13) -------------------------------------------------------------
def test_nstep_returns_hand_case_with_episode_end():
    # γ = 0.5, r = [1, 2, 3, 4], episode ends after step 1, V(s_4) = 10:
    # G3 = 4 + 0.5·10 = 9, G2 = 3 + 0.5·9 = 7.5, G1 = 2 (end: no bootstrap), G0 = 1 + 0.5·2 = 2.
    # Second row, no end: G3 = 1 + 0.5·(−2) = 0, G2 = 1, G1 = 1.5, G0 = 1.75.
    rewards = jnp.array([[1.0, 2.0, 3.0, 4.0], [1.0, 1.0, 1.0, 1.0]])
    dones = jnp.array([[0, 1, 0, 0], [0, 0, 0, 0]])
    g = nstep_returns(rewards, dones, jnp.array([10.0, -2.0]), gamma=0.5)
    np.testing.assert_allclose(g, [[2.0, 2.0, 7.5, 9.0], [1.75, 1.5, 1.0, 0.0]], rtol=1e-6)


def test_nstep_returns_end_at_last_step_ignores_bootstrap():
    g = nstep_returns(jnp.array([[1.0, 1.0]]), jnp.array([[0.0, 1.0]]), jnp.array([99.0]), 0.9)
    np.testing.assert_allclose(g, [[1.9, 1.0]], rtol=1e-6)


def test_advantages_no_gradient():
    grad = jax.grad(lambda v: jnp.sum(advantages(jnp.array([3.0, 1.0]), v)))(jnp.ones(2))
    np.testing.assert_array_equal(grad, [0.0, 0.0])


# ---- E-step (Eq. 2.6-2.8) ------------------------------------------------------------------
def test_top_half_and_psi_hand_batch():
    adv = jnp.array([[3.0, -1.0], [2.0, 0.0]])  # flattened [3, −1, 2, 0] → D̃ = {3, 2}
    top = top_half_mask(adv)
    np.testing.assert_array_equal(top, [[True, False], [True, False]])
    # η = 1: softmax([3, 2]) = [e³, e²] / (e³ + e²) = [0.7310586, 0.2689414].
    psi = e_step_weights(adv, jnp.float32(1.0), top)
    np.testing.assert_allclose(psi, [[0.7310586, 0.0], [0.2689414, 0.0]], rtol=1e-6)
    # η = 2: softmax([1.5, 1]) = [0.6224593, 0.3775407].
    psi = e_step_weights(adv, jnp.float32(2.0), top)
    np.testing.assert_allclose(psi, [[0.6224593, 0.0], [0.3775407, 0.0]], rtol=1e-6)


def test_top_half_respects_mask_and_odd_counts():
    adv = jnp.array([5.0, 4.0, 3.0, 2.0, 1.0, 0.0])
    mask = jnp.array([0, 1, 1, 1, 1, 1])  # the 5 is padding; valid [4, 3, 2, 1, 0]
    top = jax.jit(top_half_mask)(adv, mask)  # floor(5 / 2) = 2 → {4, 3}
    np.testing.assert_array_equal(top, [False, True, True, False, False, False])
    np.testing.assert_array_equal(top_half_mask(jnp.array([7.0]), None), [True])
    ties = top_half_mask(jnp.array([1.0, 1.0, 1.0, 1.0]))
    assert int(ties.sum()) == 2


def test_temperature_loss_hand_value():
    adv = jnp.array([3.0, -1.0, 2.0, 0.0])
    top = top_half_mask(adv)
    # η = 1, ε_η = 0.01: 0.01 + log((e³ + e²)/2) = 0.01 + log(13.7373) = 2.6301145.
    np.testing.assert_allclose(temperature_loss(jnp.float32(1.0), adv, top, 0.01), 2.6301145,
                               rtol=1e-6)
    # η = 2: 2·0.01 + 2·log((e^1.5 + e^1)/2) = 0.02 + 2·1.2809298 = 2.5818596.
    np.testing.assert_allclose(temperature_loss(jnp.float32(2.0), adv, top, 0.01), 2.5818596,
                               rtol=1e-6)
    # ∂L/∂η = ε + log mean exp(A/η) − Σ ψ A/η.
    g = jax.jit(jax.grad(lambda e: temperature_loss(e, adv, top, 0.01)))(jnp.float32(1.0))
    psi = np.array([0.7310586, 0.2689414])
    np.testing.assert_allclose(g, 2.6301145 - psi @ np.array([3.0, 2.0]), rtol=1e-5)


def test_policy_loss_weighted_ml():
    psi = jnp.array([0.25, 0.0, 0.75])
    logp = jnp.array([-1.0, -100.0, -2.0])
    np.testing.assert_allclose(policy_loss(psi, logp), 0.25 + 1.5, rtol=1e-6)


def test_value_loss():
    v, g = jnp.array([[1.0, 2.0], [0.0, 0.0]]), jnp.array([[2.0, 0.0], [0.0, 4.0]])
    np.testing.assert_allclose(value_loss(v, g), 0.5 * (1 + 4 + 0 + 16) / 4, rtol=1e-6)
    mask = jnp.array([[1, 1], [0, 0]])
    np.testing.assert_allclose(value_loss(v, g, mask), 0.5 * (1 + 4) / 2, rtol=1e-6)


# ---- KL terms (Eq. 2.9-2.10) ---------------------------------------------------------------
def test_kl_closed_forms_by_hand():
    # d = 1, μ_old = 0, σ_old = 2, μ = 1: ½·1²/σ_old² = ½·1/4 = 0.125 (σ squared, not σ).
    np.testing.assert_allclose(kl_mean(jnp.zeros(1), jnp.full(1, 2.0), jnp.ones(1)), 0.125)
    # σ_old = 1, σ = 2: ½[1/4 − 1 + log 4] = 0.3181472.
    np.testing.assert_allclose(kl_cov(jnp.ones(1), jnp.full(1, 2.0)), 0.3181472, rtol=1e-6)
    # Diagonal, d = 2: the KLs sum over dimensions.
    mo, so = jnp.array([0.0, 1.0]), jnp.array([2.0, 1.0])
    m, s = jnp.array([1.0, 1.0]), jnp.array([2.0, 2.0])
    np.testing.assert_allclose(kl_mean(mo, so, m), 0.125, rtol=1e-6)
    np.testing.assert_allclose(kl_cov(so, s), 0.3181472, rtol=1e-6)
    # Full KL, σ = (2, 2): mean term ½·1/4 = 0.125 with Σ⁻¹ as well; total 0.4431472.
    np.testing.assert_allclose(gaussian_kl(mo, so, m, s), 0.4431472, rtol=1e-6)
    # Identical distributions: zero.
    np.testing.assert_allclose(gaussian_kl(mo, so, mo, so), 0.0, atol=1e-7)


@functools.partial(jax.jit, static_argnames="n")
def _mc_kl(key, mean_p, std_p, mean_q, std_q, n: int = 400_000):
    x = mean_p + std_p * jax.random.normal(key, (n, mean_p.shape[-1]))
    """Monte-Carlo KL(p ‖ q) = E_p[log p(x) − log q(x)] for diagonal Gaussians."""
    return jnp.mean(gaussian_log_prob(x, mean_p, std_p) - gaussian_log_prob(x, mean_q, std_q))


def test_kl_terms_against_monte_carlo():
    mo, so = jnp.array([0.3, -1.0, 0.0]), jnp.array([0.5, 1.5, 1.0])
    m, s = jnp.array([0.8, -0.2, 0.4]), jnp.array([0.8, 1.0, 1.3])
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    # Each decoupled term is the KL of π_old to π with only the mean / only the cov changed.
    np.testing.assert_allclose(kl_mean(mo, so, m), _mc_kl(k1, mo, so, m, so), atol=0.01)
    np.testing.assert_allclose(kl_cov(so, s), _mc_kl(k2, mo, so, mo, s), atol=0.01)
    full = gaussian_kl(mo, so, m, s)
    np.testing.assert_allclose(full, _mc_kl(k3, mo, so, m, s), atol=0.01)
    # Sum of the decoupled KLs vs the full KL: identical when only one of μ, Σ moved ...
    np.testing.assert_allclose(kl_mean(mo, so, m) + kl_cov(so, so), gaussian_kl(mo, so, m, so),
                               rtol=1e-6)
    np.testing.assert_allclose(kl_mean(mo, so, mo) + kl_cov(so, s), gaussian_kl(mo, so, mo, s),
                               rtol=1e-6)
    # ... and otherwise apart by exactly ½ Σ Δμ² (1/σ_old² − 1/σ²).
    gap = 0.5 * jnp.sum((m - mo) ** 2 * (1 / so**2 - 1 / s**2))
    np.testing.assert_allclose(kl_mean(mo, so, m) + kl_cov(so, s) - full, gap, rtol=1e-5)


# ---- Lagrange multipliers (Eq. 2.11) -------------------------------------------------------
def test_positive_parameterisation():
    raw = init_multipliers()
    for r in raw:
        np.testing.assert_allclose(positive(r), 1.0, rtol=1e-6)
    np.testing.assert_allclose(positive(inverse_positive(0.0075)), 0.0075, rtol=1e-5)
    assert positive(jnp.float32(-1e4)) >= np.float32(1e-8)


@pytest.mark.parametrize("kl_value, direction", [(0.5, +1), (1e-4, -1)])
def test_lagrange_multiplier_moves_with_constraint(kl_value, direction):
    eps = 0.0075
    kl = jnp.full((4, 3), kl_value)
    raw = inverse_positive(1.0)
    opt = optax.adam(1e-2)
    opt_state = opt.init(raw)
    grad_fn = jax.jit(jax.grad(lambda r: lagrange_loss(positive(r), kl, eps)))
    for _ in range(3):
        grad = grad_fn(raw)
        updates, opt_state = opt.update(grad, opt_state)
        raw = optax.apply_updates(raw, updates)
    moved = float(positive(raw)) - 1.0
    assert moved * direction > 0  # KL > ε → α grows; KL < ε → α shrinks


def test_lagrange_loss_value_and_policy_gradient():
    kl = jnp.array([0.1, 0.3])
    np.testing.assert_allclose(lagrange_loss(jnp.float32(2.0), kl, 0.05),
                               2.0 * (0.05 - 0.2) + 2.0 * 0.2, rtol=1e-6)
    # The policy sees sg[α]·KL: d/dμ = α·∂KL/∂μ = α·(μ − μ_old)/σ_old², averaged.
    mo, so = jnp.zeros((2, 1)), jnp.ones((2, 1))
    g = jax.grad(lambda m: lagrange_loss(jnp.float32(3.0), kl_mean(mo, so, m), 0.01))(
        jnp.array([[1.0], [2.0]])
    )
    np.testing.assert_allclose(g, [[1.5], [3.0]], rtol=1e-6)


# ---- total loss (Eq. 2.4-2.5) --------------------------------------------------------------
def test_vmpo_loss_combines_terms_and_is_differentiable():
    rng = np.random.default_rng(0)
    B, T, d = 3, 5, 2

    def f(*shape: int) -> jax.Array:
        return jnp.asarray(rng.normal(size=shape), jnp.float32)

    mean, mean_old, actions = f(B, T, d), f(B, T, d), f(B, T, d)
    std, std_old = jnp.exp(0.3 * f(B, T, d)), jnp.exp(0.3 * f(B, T, d))
    values = f(B, T)
    returns = nstep_returns(f(B, T), jnp.zeros((B, T)), f(B), 0.99)
    mask = jnp.ones((B, T)).at[0, -1].set(0.0)
    mult = init_multipliers()

    def total(params):
        m, s, v, mu = params
        return vmpo_loss(mu, m, s, mean_old, std_old, actions, v, returns, mask)

    def reference_policy_loss(m, s, v):
        adv = advantages(returns, v)
        psi = e_step_weights(adv, jnp.float32(1.0), top_half_mask(adv, mask))
        return -jnp.sum(psi * gaussian_log_prob(actions, m, s))

    params = (mean, std, values, mult)
    (loss, info), grads = jax.jit(jax.value_and_grad(total, has_aux=True))(params)
    parts = ("value_loss", "policy_loss", "temperature_loss", "alpha_mu_loss",
             "alpha_sigma_loss")
    np.testing.assert_allclose(loss, sum(info[k] for k in parts), rtol=1e-5)
    assert int(info["top_count"]) == 7  # floor(14 valid / 2)
    np.testing.assert_allclose(info["eta"], 1.0, rtol=1e-6)
    np.testing.assert_allclose(
        info["policy_loss"], jax.jit(reference_policy_loss)(mean, std, values), rtol=1e-5
    )
    for g in jax.tree.leaves(grads):
        assert np.all(np.isfinite(g))
    assert isinstance(grads[3], VMPOMultipliers)
    # Padding (mask 0) gets no policy / value gradient.
    np.testing.assert_array_equal(grads[2][0, -1], 0.0)
    np.testing.assert_array_equal(grads[0][0, -1], 0.0)


def test_hyperparams_defaults():
    hp = VMPOHyperparams()
    # Appendix B (common) and B.1 (Gym: B 64, n 40); one Adam unless multiplier_lr is set.
    assert (hp.lr, hp.gamma, hp.t_target, hp.batch_size) == (1e-4, 0.99, 100, 64)
    assert hp.segment_length == 40 and hp.multiplier_lr is None
    assert (hp.eps_eta, hp.eps_alpha_mu, hp.eps_alpha_sigma) == (0.01, 0.0075, 1e-5)
    assert (hp.eta_init, hp.alpha_mu_init, hp.alpha_sigma_init) == (1.0, 1.0, 1.0)
    assert hp.replay_ratio == 1.0 and hp.popart_beta == 1e-4 and hp.popart
    with pytest.raises(dataclasses.FrozenInstanceError):
        hp.lr = 1.0  # type: ignore[misc]


def test_per_dimension_kl_constraints_by_hand():
    """``per_dim_kl``: one Lagrange constraint per action dimension (acme's per_dim_constraining):
    L = Σ_i [α_i (ε − KL_i) + sg(α_i) KL_i] with KL_i the batch mean of dimension i's term, so
    ∂L/∂α_i = ε − KL_i; the summed KL of the one-constraint form is the sum of the KL_i."""
    from taskrl.agents.vmpo.losses import (
        kl_cov,
        kl_cov_per_dim,
        kl_mean,
        kl_mean_per_dim,
        lagrange_loss,
    )

    mean_old = jnp.zeros((1, 2, 2))
    std_old = jnp.ones((1, 2, 2))
    mean = jnp.array([[[1.0, 0.0], [0.0, 2.0]]])  # dim 0: ½ (1 + 0)/2; dim 1: ½ (0 + 4)/2
    std = jnp.array([[[1.0, 2.0], [1.0, 2.0]]])
    km = kl_mean_per_dim(mean_old, std_old, mean)
    np.testing.assert_allclose(jnp.mean(km, axis=(0, 1)), [0.25, 1.0])
    np.testing.assert_allclose(jnp.sum(km, -1), kl_mean(mean_old, std_old, mean))
    kc = kl_cov_per_dim(std_old, std)  # dim 1: ½ (1/4 − 1 + log 4)
    np.testing.assert_allclose(kc[0, 0], [0.0, 0.5 * (0.25 - 1 + np.log(4.0))], rtol=1e-6)
    np.testing.assert_allclose(jnp.sum(kc, -1), kl_cov(std_old, std), rtol=1e-6)
    alpha = jnp.array([2.0, 3.0])
    eps = 0.1
    loss = lagrange_loss(alpha, km, eps)
    np.testing.assert_allclose(loss, 2.0 * 0.1 + 3.0 * 0.1, rtol=1e-6)  # α(ε − KL) + α KL
    grad = jax.grad(lambda a: lagrange_loss(a, km, eps))(alpha)
    np.testing.assert_allclose(grad, [eps - 0.25, eps - 1.0], rtol=1e-6)
    mask = jnp.array([[1.0, 0.0]])  # only the first step: KL = (0.5, 0)
    np.testing.assert_allclose(jax.grad(lambda a: lagrange_loss(a, km, eps, mask))(alpha),
                               [eps - 0.5, eps - 0.0], rtol=1e-6)


def test_per_dim_agent_has_a_multiplier_per_action_dimension():
    from taskrl.agents.vmpo.losses import positive
    from taskrl.config import VMPOConfig
    from taskrl.trainers.vmpo import VMPOTrainer

    cfg = VMPOConfig(env="Ant-v5", core="mlp", d_model=16, n_envs=2, segment_length=5,
                     batch_size=2, t_target=5, per_dim_kl=True, alpha_sigma_init=100.0,
                     gae_lambda=0.95, total_steps=40, eval_episodes=1).validate()
    tr = VMPOTrainer(cfg)
    try:
        mult = tr.agent.state.multipliers
        assert mult.alpha_mu.shape == (8,) and mult.alpha_sigma.shape == (8,)
        np.testing.assert_allclose(positive(mult.alpha_sigma), 100.0, rtol=1e-5)
        for _ in range(3):
            metrics = tr.train_loop()
        assert all(np.isfinite(v) for v in metrics.values())
    finally:
        tr.close()

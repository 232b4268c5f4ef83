"""rlax / distrax as an oracle for V-MPO (thesis 003 §2.2, Eq. 2.4-2.13) and PopArt (§2.4).

On random inputs, values and gradients of our losses equal ``rlax.vmpo_loss`` (E-step weights,
temperature loss Eq. 2.8, policy loss Eq. 2.6, Lagrange losses Eq. 2.11), our n-step returns
equal ``rlax.discounted_returns`` (Eq. 2.13), our Gaussian log-density and decoupled KLs
(Eq. 2.9-2.10) equal distrax's, and our PopArt update equals ``rlax.popart`` (Eq. 2.22-2.23).

Deliberate differences, not compared here:
* rlax has no value loss: ours (Eq. 2.12) is subtracted from the total before comparing.
* rlax keeps the multipliers as constrained values and projects them (a clip); ours are
  softplus-parameterised raw scalars. Passing our ``positive`` as rlax's
  ``projection_operator`` makes the two the same function of the raw parameters.
* With a mask (rlax: ``restarting_weights``) rlax sizes the top half by *all* samples and does
  not mask the KL terms; ours sizes it by the valid samples and masks the KLs. So only
  unmasked batches are compared.
* rlax's PopArt step is β Σ (G − μ), unbounded; ours caps the per-batch step β n_k at 1. The
  comparison uses β n_k < 1, where they are the same formula.

Skipped when rlax (a test extra: rlax, distrax, tfp-nightly) is not installed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

rlax = pytest.importorskip("rlax")
distrax = pytest.importorskip("distrax")

from taskrl.agents.vmpo.losses import (
    VMPOMultipliers,
    gae_returns,
    gaussian_log_prob,
    kl_cov,
    kl_mean,
    nstep_returns,
    positive,
    vmpo_loss,
)
from taskrl.nets.popart import PopArtState, normalize, popart_update, unnormalize

B, T, D = 4, 6, 3
EPS = {"eps_eta": 0.01, "eps_alpha_mu": 0.0075, "eps_alpha_sigma": 1e-5}


def _batch(seed: int):
    rng = np.random.default_rng(seed)

    def f(*shape, scale=1.0, loc=0.0):
        return jnp.asarray(loc + scale * rng.normal(size=shape), jnp.float32)

    mean_old, mean = f(B, T, D), f(B, T, D)
    std_old = jnp.exp(f(B, T, D, scale=0.3))
    std = jnp.exp(f(B, T, D, scale=0.3))
    actions = mean_old + std_old * f(B, T, D)
    values, returns = f(B, T), f(B, T, scale=2.0)
    mult = VMPOMultipliers(eta=f(scale=0.5), alpha_mu=f(scale=0.5), alpha_sigma=f(scale=0.5))
    return mult, mean, std, mean_old, std_old, actions, values, returns


def ours(mult, mean, std, mean_old, std_old, actions, values, returns):
    """Our total loss without the value loss (rlax has none) and its parts."""
    loss, info = vmpo_loss(mult, mean, std, mean_old, std_old, actions, values, returns, **EPS)
    return loss - info["value_loss"], info


def theirs(mult, mean, std, mean_old, std_old, actions, values, returns):
    """rlax.vmpo_loss on the same quantities, projection = our softplus parameterisation."""
    logp = distrax.MultivariateNormalDiag(mean, std).log_prob(actions)
    old_mean_pi = distrax.MultivariateNormalDiag(mean, std_old)  # π with the old covariance
    old_cov_pi = distrax.MultivariateNormalDiag(mean_old, std)  # π with the old mean
    old = distrax.MultivariateNormalDiag(jax.lax.stop_gradient(mean_old),
                                         jax.lax.stop_gradient(std_old))
    kl_mu = old.kl_divergence(old_mean_pi)
    kl_sigma = old.kl_divergence(old_cov_pi)
    adv = jax.lax.stop_gradient(returns - values)
    loss, out = rlax.vmpo_loss(
        logp, adv,
        temperature_constraint=rlax.LagrangePenalty(mult.eta, EPS["eps_eta"]),
        kl_constraints=[(kl_mu, rlax.LagrangePenalty(mult.alpha_mu, EPS["eps_alpha_mu"])),
                        (kl_sigma, rlax.LagrangePenalty(mult.alpha_sigma,
                                                        EPS["eps_alpha_sigma"]))],
        projection_operator=positive, top_k_fraction=0.5,
    )
    # rlax's losses are per example (the temperature loss already aggregated): take the mean.
    return jnp.mean(loss), out


ARGNUMS = (0, 1, 2)  # multipliers, online mean, online std


@pytest.fixture(scope="module")
def both():
    ours_vg = jax.jit(jax.value_and_grad(ours, argnums=ARGNUMS, has_aux=True))
    theirs_vg = jax.jit(jax.value_and_grad(theirs, argnums=ARGNUMS, has_aux=True))
    return ours_vg, theirs_vg


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vmpo_loss_and_gradients_equal_rlax(both, seed):
    ours_vg, theirs_vg = both
    batch = _batch(seed)
    (l_ours, info), g_ours = ours_vg(*batch)
    (l_rlax, out), g_rlax = theirs_vg(*batch)
    np.testing.assert_allclose(l_ours, l_rlax, rtol=1e-5, atol=1e-5)
    # The parts: temperature loss (Eq. 2.8), policy loss (Eq. 2.6), Lagrange losses (Eq. 2.11).
    np.testing.assert_allclose(info["temperature_loss"], out.temperature_loss, rtol=1e-5)
    np.testing.assert_allclose(info["policy_loss"], jnp.mean(out.policy_loss), rtol=1e-5)
    np.testing.assert_allclose(info["alpha_mu_loss"] + info["alpha_sigma_loss"],
                               jnp.mean(out.kl_loss + out.alpha_loss), rtol=1e-5, atol=1e-7)
    assert float(info["top_count"]) == float(out.num_samples) == B * T // 2
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_rlax), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    # The multipliers' gradients are the ones that move η, α_μ, α_Σ: not all zero.
    assert all(abs(float(x)) > 0 for x in jax.tree.leaves(g_ours[0]))


def test_e_step_weights_equal_rlax():
    from taskrl.agents.vmpo.losses import e_step_weights, top_half_mask

    rng = np.random.default_rng(3)
    adv = jnp.asarray(rng.normal(size=(B, T)) * 3.0, jnp.float32)
    eta = jnp.float32(0.7)
    psi = e_step_weights(adv, eta, top_half_mask(adv))
    _, weights, _ = rlax.vmpo_compute_weights_and_temperature_loss(
        adv, jnp.ones_like(adv), jnp.ones_like(adv), rlax.LagrangePenalty(eta, 0.01),
        lambda x: x, 0.5)
    np.testing.assert_allclose(psi, weights, rtol=1e-5, atol=1e-7)


def test_log_prob_and_decoupled_kls_equal_distrax():
    _, mean, std, mean_old, std_old, actions, _, _ = _batch(4)
    np.testing.assert_allclose(gaussian_log_prob(actions, mean, std),
                               distrax.MultivariateNormalDiag(mean, std).log_prob(actions),
                               rtol=1e-5)
    old = distrax.MultivariateNormalDiag(mean_old, std_old)
    np.testing.assert_allclose(kl_mean(mean_old, std_old, mean),
                               old.kl_divergence(distrax.MultivariateNormalDiag(mean, std_old)),
                               rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(kl_cov(std_old, std),
                               old.kl_divergence(distrax.MultivariateNormalDiag(mean_old, std)),
                               rtol=1e-4, atol=1e-6)


def test_nstep_returns_equal_rlax_discounted_returns():
    rng = np.random.default_rng(5)
    rewards = jnp.asarray(rng.normal(size=(B, T)), jnp.float32)
    dones = jnp.asarray(rng.random((B, T)) < 0.2, jnp.float32)
    boot = jnp.asarray(rng.normal(size=B) * 5.0, jnp.float32)
    ours_g = nstep_returns(rewards, dones, boot, 0.97)
    theirs_g = jax.vmap(rlax.discounted_returns)(rewards, 0.97 * (1.0 - dones), boot)
    np.testing.assert_allclose(ours_g, theirs_g, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("lam", [0.0, 0.5, 0.95, 1.0])
def test_gae_returns_equal_rlax_truncated_gae(lam):
    """``gae_lambda``: G^λ − V equals ``rlax.truncated_generalized_advantage_estimation`` on each
    segment (values V(s_0..s_T), discounts γ (1 − done)); λ = 1 is the n-step return."""
    rng = np.random.default_rng(6)
    rewards = jnp.asarray(rng.normal(size=(B, T)), jnp.float32)
    dones = jnp.asarray(rng.random((B, T)) < 0.2, jnp.float32)
    values = jnp.asarray(rng.normal(size=(B, T)), jnp.float32)
    boot = jnp.asarray(rng.normal(size=B) * 5.0, jnp.float32)
    ours = gae_returns(rewards, dones, values, boot, 0.97, lam) - values
    theirs = jax.vmap(rlax.truncated_generalized_advantage_estimation, in_axes=(0, 0, None, 0))(
        rewards, 0.97 * (1.0 - dones), lam, jnp.concatenate([values, boot[:, None]], axis=1))
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)
    if lam == 1.0:
        np.testing.assert_allclose(gae_returns(rewards, dones, values, boot, 0.97, 1.0),
                                   nstep_returns(rewards, dones, boot, 0.97), rtol=1e-5,
                                   atol=1e-5)


def test_popart_update_equals_rlax():
    K, H, N = 3, 5, 40
    beta, lb, ub = 1e-3, 1e-4, 1e6  # β n_k < 1: the uncapped regime, where both are Eq. 2.22
    rng = np.random.default_rng(6)
    init, update = rlax.popart(K, beta, lb, ub)
    state_r = init()
    state_o = PopArtState(mu=jnp.zeros(K), nu=jnp.ones(K))
    kernel = jnp.asarray(rng.normal(size=(H, K)), jnp.float32)
    bias = jnp.asarray(rng.normal(size=K), jnp.float32)
    params_r, params_o = {"w": kernel, "b": bias}, {"kernel": kernel, "bias": bias}
    for i in range(4):
        targets = jnp.asarray(rng.normal(20.0 * (i + 1), 10.0, size=N), jnp.float32)
        ids = jnp.asarray(rng.integers(0, K - 1, size=N), jnp.int32)  # task K-1 is absent
        params_r, state_r = update(params_r, state_r, targets, ids)
        state_o, params_o = popart_update(state_o, params_o, targets, ids, beta, None, lb, ub)
        np.testing.assert_allclose(state_o.mu, state_r.shift, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(state_o.nu, state_r.second_moment, rtol=1e-5)
        sigma = jnp.sqrt(jnp.clip(state_o.nu - state_o.mu**2, lb**2, ub**2))
        np.testing.assert_allclose(sigma, state_r.scale, rtol=1e-5)
        np.testing.assert_allclose(params_o["kernel"], params_r["w"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(params_o["bias"], params_r["b"], rtol=1e-5, atol=1e-6)
        x = jnp.asarray(rng.normal(size=N) * 30.0, jnp.float32)
        # rlax's (internal) normalize / unnormalize: (x − shift) / scale and scale x + shift.
        np.testing.assert_allclose(normalize(state_o, x, ids),
                                   (x - state_r.shift[ids]) / state_r.scale[ids],
                                   rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(unnormalize(state_o, x, ids),
                                   state_r.scale[ids] * x + state_r.shift[ids], rtol=1e-5,
                                   atol=1e-4)
    assert float(state_r.shift[0]) > 1.0  # the statistics really moved


# ---- the categorical policy (Song et al. 2019's one KL bound, discrete actions) ----------------
@pytest.mark.parametrize("seed", [0, 1])
def test_categorical_vmpo_loss_and_gradients_equal_rlax(seed):
    """rlax.vmpo_loss with one KL constraint, KL(π_old ‖ π) of distrax Categoricals, against
    our vmpo_categorical_loss: values and gradients in the multipliers and the logits."""
    from taskrl.agents.vmpo.losses import vmpo_categorical_loss

    rng = np.random.default_rng(10 + seed)
    n = 4
    logits = jnp.asarray(rng.normal(size=(B, T, n)), jnp.float32)
    logits_old = jnp.asarray(rng.normal(size=(B, T, n)), jnp.float32)
    actions = jnp.asarray(rng.integers(0, n, (B, T)), jnp.int32)
    values = jnp.asarray(rng.normal(size=(B, T)), jnp.float32)
    returns = jnp.asarray(2.0 * rng.normal(size=(B, T)), jnp.float32)
    mult = VMPOMultipliers(*(jnp.float32(x) for x in rng.normal(size=3) * 0.5))

    def ours_fn(m, lg):
        loss, info = vmpo_categorical_loss(m, lg, logits_old, actions, values, returns,
                                           eps_eta=0.01, eps_alpha=0.005)
        return loss - info["value_loss"], info

    def theirs_fn(m, lg):
        pi = distrax.Categorical(logits=lg)
        old = distrax.Categorical(logits=jax.lax.stop_gradient(logits_old))
        loss, _ = rlax.vmpo_loss(
            pi.log_prob(actions), jax.lax.stop_gradient(returns - values),
            temperature_constraint=rlax.LagrangePenalty(m.eta, 0.01),
            kl_constraints=[(old.kl_divergence(pi), rlax.LagrangePenalty(m.alpha_mu, 0.005))],
            projection_operator=positive, top_k_fraction=0.5)
        return jnp.mean(loss), None

    (l_ours, info), g_ours = jax.value_and_grad(ours_fn, argnums=(0, 1), has_aux=True)(mult, logits)
    (l_rlax, _), g_rlax = jax.value_and_grad(theirs_fn, argnums=(0, 1), has_aux=True)(mult, logits)
    np.testing.assert_allclose(l_ours, l_rlax, rtol=1e-5, atol=1e-6)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_rlax), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    assert float(g_ours[0].alpha_sigma) == 0.0 and abs(float(g_ours[0].alpha_mu)) > 0
    assert float(info["kl_cov"]) == 0.0 and float(info["kl_mean"]) > 0

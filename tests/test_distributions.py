"""taskrl.distributions against hand-computed values and jax.scipy.stats.norm."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.stats import norm

from taskrl.distributions import (
    gaussian_entropy,
    gaussian_kl,
    gaussian_kl_std,
    gaussian_log_prob,
    gaussian_log_prob_from_noise,
    gaussian_log_prob_std,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
    tanh_log_det_jacobian,
)


def test_log_prob_hand_case() -> None:
    # x = (1, 0), μ = (0, 1), σ = (1, 2): z = (1, −0.5);
    # −½(1 + 0.25) − (0 + log 2) − log 2π = −0.625 − log 2 − log 2π.
    x, mean, std = jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]), jnp.array([1.0, 2.0])
    ref = -0.625 - math.log(2.0) - math.log(2 * math.pi)
    np.testing.assert_allclose(float(gaussian_log_prob(x, mean, jnp.log(std))), ref, rtol=1e-6)
    np.testing.assert_allclose(float(gaussian_log_prob_std(x, mean, std)), ref, rtol=1e-6)


def test_log_prob_matches_scipy_norm_with_broadcasting() -> None:
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    x = jax.random.normal(k1, (5, 4, 3)) * 2.0
    mean = jax.random.normal(k2, (4, 3))
    log_std = jax.random.normal(k3, (3,)) * 0.5
    ref = jnp.sum(norm.logpdf(x, mean, jnp.exp(log_std)), axis=-1)
    assert gaussian_log_prob(x, mean, log_std).shape == (5, 4)
    np.testing.assert_allclose(gaussian_log_prob(x, mean, log_std), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(gaussian_log_prob_std(x, mean, jnp.exp(log_std)), ref,
                               rtol=1e-5, atol=1e-5)


def test_log_prob_from_noise_numpy_and_jax() -> None:
    rng = np.random.default_rng(0)
    mean, log_std = rng.normal(size=(6, 2)), rng.normal(size=2) * 0.3
    eps = rng.standard_normal((6, 2))
    x = mean + np.exp(log_std) * eps
    out = gaussian_log_prob_from_noise(eps, log_std)
    assert isinstance(out, np.ndarray) and out.dtype == np.float64  # stays on the host
    ref = np.sum(np.asarray(norm.logpdf(x, mean, np.exp(log_std)), np.float64), axis=-1)
    np.testing.assert_allclose(out, ref, rtol=1e-5)
    np.testing.assert_allclose(gaussian_log_prob_from_noise(jnp.asarray(eps), log_std), ref,
                               rtol=1e-5)


def test_entropy_hand_case_and_monte_carlo() -> None:
    log_std = jnp.array([0.0, math.log(0.5)])
    ref = math.log(0.5) + math.log(2 * math.pi * math.e)  # two dims: Σ log σ + 2 · ½ log 2πe
    np.testing.assert_allclose(float(gaussian_entropy(log_std)), ref, rtol=1e-6)
    x = jax.random.normal(jax.random.PRNGKey(1), (200_000, 2)) * jnp.exp(log_std)
    mc = -jnp.mean(gaussian_log_prob(x, 0.0, log_std))
    np.testing.assert_allclose(float(mc), ref, atol=1e-2)


def test_kl_hand_case_zero_and_monte_carlo() -> None:
    # 1-d: KL(N(0, 1) ‖ N(1, 2²)) = log 2 + (1 + 1)/8 − ½ = log 2 − 0.25.
    np.testing.assert_allclose(
        float(gaussian_kl(jnp.zeros(1), jnp.zeros(1), jnp.ones(1), jnp.log(2.0) * jnp.ones(1))),
        math.log(2.0) - 0.25, rtol=1e-6)
    mp, lp = jnp.array([0.3, -1.0]), jnp.array([0.1, -0.4])
    mq, lq = jnp.array([-0.2, 0.5]), jnp.array([-0.3, 0.2])
    np.testing.assert_allclose(float(gaussian_kl(mp, lp, mp, lp)), 0.0, atol=1e-7)
    x = mp + jnp.exp(lp) * jax.random.normal(jax.random.PRNGKey(2), (400_000, 2))
    mc = jnp.mean(gaussian_log_prob(x, mp, lp) - gaussian_log_prob(x, mq, lq))
    np.testing.assert_allclose(float(gaussian_kl(mp, lp, mq, lq)), float(mc), rtol=1e-2)
    np.testing.assert_allclose(float(gaussian_kl_std(mp, jnp.exp(lp), mq, jnp.exp(lq))),
                               float(gaussian_kl(mp, lp, mq, lq)), rtol=1e-5)


def test_tanh_log_det_is_stable_and_exact() -> None:
    u = jnp.array([[-30.0, -2.0, 0.0, 0.7, 30.0]])
    naive = jnp.log(1.0 - jnp.tanh(u[:, 1:4]) ** 2)
    np.testing.assert_allclose(tanh_log_det_jacobian(u[:, 1:4]), jnp.sum(naive, -1), rtol=1e-5)
    assert bool(jnp.isfinite(tanh_log_det_jacobian(u)).all())  # naive form is −inf at ±30


def test_tanh_log_det_with_eps_is_rlkit_and_sb3s_bounded_form() -> None:
    u = jnp.array([[0.0, 0.5, -2.0], [3.0, -1.0, 1.0]])  # float32 1 − tanh² is coarse beyond
    # hand case: log(1 − tanh²u + 1e-6) per dimension
    want = np.log(1.0 - np.tanh(np.asarray(u, np.float64)) ** 2 + 1e-6).sum(-1)
    np.testing.assert_allclose(tanh_log_det_jacobian(u, 1e-6), want, rtol=1e-5)
    # bounded below by log eps per dimension, where the exact form keeps falling
    sat = jnp.full((1, 3), 30.0)
    assert float(tanh_log_det_jacobian(sat, 1e-6)[0]) >= 3 * math.log(1e-6) - 1e-3
    assert float(tanh_log_det_jacobian(sat)[0]) < 3 * math.log(1e-6) - 100.0
    # and flat there: no gradient pushes a saturated action back
    grad = jax.grad(lambda x: tanh_log_det_jacobian(x, 1e-6).sum())(sat)
    assert float(jnp.abs(grad).max()) < 1e-6
    # unsaturated, the two forms agree
    small = jnp.array([[0.1, -0.3, 0.7]])
    np.testing.assert_allclose(tanh_log_det_jacobian(small, 1e-6), tanh_log_det_jacobian(small),
                               atol=1e-5)


def test_tanh_gaussian_sample_density() -> None:
    key = jax.random.PRNGKey(3)
    mean, log_std = jnp.array([[0.2, -0.5], [1.0, 0.0]]), jnp.array([[-0.5, 0.1], [0.0, -1.0]])
    a, logp = tanh_gaussian_sample(key, mean, log_std)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    np.testing.assert_allclose(a, jnp.tanh(u), rtol=1e-6)
    # change of variables by hand: log N(u) − Σ log(1 − tanh²u)
    ref = jnp.sum(norm.logpdf(u, mean, jnp.exp(log_std)) - jnp.log(1 - jnp.tanh(u) ** 2), -1)
    np.testing.assert_allclose(logp, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tanh_gaussian_log_prob(a, mean, log_std), logp, rtol=1e-3,
                               atol=1e-3)

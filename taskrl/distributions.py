"""Diagonal Gaussians and the tanh-squashed Gaussian, written once for every agent.

One argument order throughout, that of ``jax.scipy.stats.norm.logpdf(x, loc, scale)``: the
point first, then the mean, then the scale. The scale is a **log** standard deviation in the
plain functions (PPO, HiPPO and SAC parametrise their policies by log σ) and a standard
deviation σ in the ``*_std`` variants (V-MPO's policy head outputs σ = softplus(·)). Every
density is over the last axis, ``(..., d) → (...)``: the d action dimensions are independent,
so log-densities, entropies and KLs are sums over that axis.

Used by: PPO (the policy log-likelihood and entropy of L^CLIP, Schulman et al. 2017; thesis
001 §2.5), HiPPO (the skills' log π_l(a|s,z), thesis 001 §2.5), V-MPO (log π_θ(a|s) of the
M-step, thesis 003 Eq. 2.6), SAC (the tanh-squashed policy, Haarnoja et al. 2018, Appendix C)
and the skill-diversity check (thesis 001 Eq. 2.3–2.4).

The functions only use arithmetic operators, ``.sum`` and ``log`` / ``exp`` of the array's own
library where they must, so :func:`gaussian_log_prob_from_noise` also runs on NumPy arrays on the
host (PPO's ``act``) with NumPy's float64 arithmetic.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

LOG_2PI = math.log(2.0 * math.pi)
"""log 2π."""
LOG_2PIE = math.log(2.0 * math.pi * math.e)
"""log 2πe."""


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log N(x; μ, diag σ²) = Σ_i [−½ ((x_i − μ_i)/σ_i)² − log σ_i − ½ log 2π], with
    σ = exp(``log_std``); ``(..., d) → (...)`` (leading axes broadcast)."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * LOG_2PI, axis=-1)


def gaussian_log_prob_std(x: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
    """:func:`gaussian_log_prob` with the standard deviation σ (> 0) instead of log σ."""
    z = (x - mean) / std
    return jnp.sum(-0.5 * z**2 - jnp.log(std) - 0.5 * LOG_2PI, axis=-1)


def gaussian_log_prob_from_noise(eps, log_std):
    """log N(μ + σ ε; μ, diag σ²) = Σ_i [−½ ε_i² − log σ_i − ½ log 2π] for a sample drawn as
    x = μ + σ ε: the density of a reparameterised sample without recomputing (x − μ)/σ.
    ``(..., d) → (...)``; NumPy in, NumPy out (the array's own ``sum``)."""
    return (-0.5 * eps**2 - log_std - 0.5 * LOG_2PI).sum(axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """H[N(μ, diag σ²)] = Σ_i (log σ_i + ½ log 2πe); ``(..., d) → (...)``."""
    return jnp.sum(log_std + 0.5 * LOG_2PIE, axis=-1)


def gaussian_kl(
    mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array, log_std_q: jax.Array
) -> jax.Array:
    """KL(p ‖ q) of diagonal Gaussians p = N(μ_p, σ_p²), q = N(μ_q, σ_q²):
    Σ_i [log σ_q,i − log σ_p,i + (σ_p,i² + (μ_p,i − μ_q,i)²) / (2 σ_q,i²) − ½];
    ``(..., d) → (...)``. (V-MPO's decoupled mean / covariance KLs, thesis 003 Eq. 2.9–2.10,
    are in :mod:`taskrl.agents.vmpo.losses`.)"""
    var_ratio = jnp.exp(2.0 * (log_std_p - log_std_q))
    maha = (mean_p - mean_q) ** 2 * jnp.exp(-2.0 * log_std_q)
    return jnp.sum(log_std_q - log_std_p + 0.5 * (var_ratio + maha) - 0.5, axis=-1)


def gaussian_kl_std(
    mean_p: jax.Array, std_p: jax.Array, mean_q: jax.Array, std_q: jax.Array
) -> jax.Array:
    """:func:`gaussian_kl` with standard deviations: ½ Σ_i [r_i + (μ_p,i − μ_q,i)² / σ_q,i² − 1
    − log r_i], r = σ_p² / σ_q²; ``(..., d) → (...)``."""
    ratio = (std_p / std_q) ** 2
    return 0.5 * jnp.sum(ratio + (mean_p - mean_q) ** 2 / std_q**2 - 1.0 - jnp.log(ratio), axis=-1)


def tanh_log_det_jacobian(u: jax.Array, eps: float | None = None) -> jax.Array:
    """Σ_i log |d tanh(u_i)/du_i| = Σ_i log(1 − tanh(u_i)²), written stably as
    Σ_i 2 (log 2 − u_i − softplus(−2 u_i)); ``(..., d) → (...)``. With ``eps``, instead
    Σ_i log(1 − tanh(u_i)² + eps), as rlkit's ``TanhNormal`` (the Generalized Hindsight code)
    and Stable-Baselines3's ``SquashedDiagGaussianDistribution`` compute it (both eps = 1e-6):
    bounded by log eps per dimension, and flat in u once the action saturates."""
    if eps is not None:
        return jnp.sum(jnp.log(1.0 - jnp.tanh(u) ** 2 + eps), axis=-1)
    return jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)


def tanh_gaussian_sample(
    key: jax.Array, mean: jax.Array, log_std: jax.Array, logdet_eps: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised a = tanh(u), u = μ + σ ε, ε ~ N(0, I) (SAC, Haarnoja et al. 2018,
    Appendix C): returns ``(a, log π(a))`` with log π(a) = log N(u; μ, σ²) − Σ log(1 − tanh²u),
    ``a: (..., d)``, ``log π: (...)``; ``logdet_eps`` as in :func:`tanh_log_det_jacobian`."""
    eps = jax.random.normal(key, mean.shape)
    u = mean + jnp.exp(log_std) * eps
    return jnp.tanh(u), (gaussian_log_prob_from_noise(eps, log_std)
                         - tanh_log_det_jacobian(u, logdet_eps))


def tanh_gaussian_log_prob(a: jax.Array, mean: jax.Array, log_std: jax.Array,
                           eps: float = 1e-6, logdet_eps: float | None = None) -> jax.Array:
    """log π(a) of the tanh-squashed Gaussian at a given action ``a`` ∈ (−1, 1)^d, through
    u = atanh(a) (clipped to ±(1 − ``eps``) so that actions on the boundary stay finite);
    ``logdet_eps`` as in :func:`tanh_log_det_jacobian`."""
    u = jnp.arctanh(jnp.clip(a, -1.0 + eps, 1.0 - eps))
    return gaussian_log_prob(u, mean, log_std) - tanh_log_det_jacobian(u, logdet_eps)


# ---- categorical (discrete actions: PPO and V-MPO on Discrete spaces) --------------------------
def categorical_log_prob(actions: jax.Array, logits: jax.Array) -> jax.Array:
    """log π(a) = log softmax(logits)[a]; ``actions (...)`` integer-valued (any dtype),
    ``logits (..., n) → (...)``."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    idx = actions.astype(jnp.int32)[..., None]
    return jnp.take_along_axis(logp, idx, axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array) -> jax.Array:
    """H[π] = −Σ_k π_k log π_k; ``(..., n) → (...)``."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def categorical_kl(logits_p: jax.Array, logits_q: jax.Array) -> jax.Array:
    """KL(p ‖ q) = Σ_k p_k (log p_k − log q_k); ``(..., n) → (...)``."""
    logp = jax.nn.log_softmax(logits_p, axis=-1)
    logq = jax.nn.log_softmax(logits_q, axis=-1)
    return jnp.sum(jnp.exp(logp) * (logp - logq), axis=-1)


def sample_categorical(log_probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One action index per row of ``log_probs (N, n)`` (host arrays), by the inverse CDF of
    π = exp(log_probs) with one uniform draw per row; ``(N,)`` int."""
    cdf = np.cumsum(np.exp(np.asarray(log_probs, np.float64)), axis=-1)
    u = rng.random((len(cdf), 1)) * cdf[:, -1:]
    return np.minimum((cdf < u).sum(axis=-1), cdf.shape[-1] - 1)

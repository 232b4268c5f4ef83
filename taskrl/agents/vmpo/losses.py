"""V-MPO losses (Song et al. 2019) as written in thesis 003 §2.2, Eq. 2.4-2.13.

Layout: batch-major segments, ``(B, T)`` for per-step scalars and ``(B, T, d)`` for
per-step action-distribution parameters, with an optional ``mask: (B, T)`` (1 for real
steps). Policies are diagonal Gaussians given by ``(mean, std)``: the **standard deviation**,
not its log and not the variance; every KL below squares it (the original Learning-to-be-Taught code fed a std to a KL
that expected a variance; that is deliberately not reproduced).

Lagrange multipliers η, α_μ, α_Σ are kept as unconstrained raw scalars
(:class:`VMPOMultipliers`) and mapped to ``softplus(raw) + 1e-8`` (:func:`positive`), so they
are always ≥ 1e-8 (the original code's floor) while the gradient never vanishes at the floor, which
a clamp-after-step projection would do. The thesis fixes only the initial values (1.0) and
says nothing about the parameterisation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from taskrl.agents.vmpo.hyperparams import (  # noqa: F401  (re-exported)
    EPS_ALPHA_MU,
    EPS_ALPHA_SIGMA,
    EPS_ETA,
    VMPOHyperparams,
)
from taskrl.distributions import gaussian_log_prob_std

sg = jax.lax.stop_gradient

MIN_MULTIPLIER = 1e-8


class VMPOMultipliers(NamedTuple):
    """Raw (unconstrained) Lagrange parameters, scalars; the multipliers are ``positive(raw)``."""

    eta: jax.Array
    alpha_mu: jax.Array
    alpha_sigma: jax.Array


def positive(raw: jax.Array) -> jax.Array:
    """The multiplier for a raw parameter: ``softplus(raw) + 1e-8`` (> 0, ≥ 1e-8)."""
    return jax.nn.softplus(raw) + MIN_MULTIPLIER


def inverse_positive(value: float | jax.Array) -> jax.Array:
    """The raw parameter with ``positive(raw) == value`` (``value > 1e-8``)."""
    v = jnp.asarray(value, jnp.float32) - MIN_MULTIPLIER
    return v + jnp.log(-jnp.expm1(-v))  # log(exp(v) − 1), stable for large v


def init_multipliers(
    eta: float = 1.0, alpha_mu: float = 1.0, alpha_sigma: float = 1.0, dims: int | None = None
) -> VMPOMultipliers:
    """Raw parameters whose multipliers start at η₀, α_μ0, α_Σ0 (thesis: all 1.0); ``dims``:
    one α_μ and one α_Σ per action dimension (``per_dim_kl``), else scalars."""
    shape = () if dims is None else (dims,)
    return VMPOMultipliers(
        eta=inverse_positive(eta), alpha_mu=jnp.full(shape, inverse_positive(alpha_mu)),
        alpha_sigma=jnp.full(shape, inverse_positive(alpha_sigma)),
    )


def _masked_mean(x: jax.Array, mask: jax.Array | None) -> jax.Array:
    if mask is None:
        return jnp.mean(x)
    m = mask.astype(x.dtype)
    return jnp.sum(x * m) / jnp.maximum(jnp.sum(m), 1.0)


# ---- returns and advantages (thesis 003 Eq. 2.13) ----------------------------------------------------
def nstep_returns(
    rewards: jax.Array, dones: jax.Array, bootstrap_value: jax.Array, gamma: float
) -> jax.Array:
    """G_l = Σ_{k=l}^{t+n−1} γ^{k−l} r_k + γ^{t+n−l} V(s_{t+n}) over each segment (thesis 003 Eq. 2.13).

    ``rewards, dones: (B, T)``, ``bootstrap_value: (B,)`` the value of the state after the
    segment's last step. ``dones[b, t] = 1`` when the transition at step t ended an episode:
    the return at t is cut there (no bootstrap, nothing from the next episode); a time-limit
    end counts as an end (the thesis' agents observe the remaining trial time). Computed
    backwards as ``G_t = r_t + γ (1 − done_t) G_{t+1}``, ``G_T = V(s_T)``; returns ``(B, T)``
    without gradient.
    """
    disc = gamma * (1.0 - dones.astype(rewards.dtype))

    def step(carry: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        r, d = x
        g = r + d * carry
        return g, g

    _, g = jax.lax.scan(
        step, bootstrap_value.astype(rewards.dtype), (rewards.T, disc.T), reverse=True
    )
    return sg(g.T)


def gae_returns(
    rewards: jax.Array, dones: jax.Array, values: jax.Array, bootstrap_value: jax.Array,
    gamma: float, lam: float
) -> jax.Array:
    """λ-returns G^λ_t = A_t + V(s_t), A the truncated GAE(λ) of Schulman et al. (2016) over
    each segment: δ_t = r_t + γ (1 − done_t) V(s_{t+1}) − V(s_t),
    A_t = δ_t + γ λ (1 − done_t) A_{t+1}, with V(s_T) = ``bootstrap_value`` after the last
    step. ``rewards, dones, values: (B, T)``, ``bootstrap_value: (B,)``; returns ``(B, T)``
    without gradient. λ = 1 gives :func:`nstep_returns`; λ = 0 one-step TD targets.
    """
    disc = gamma * (1.0 - dones.astype(rewards.dtype))
    v_next = jnp.concatenate([values[:, 1:], bootstrap_value[:, None]], axis=1)
    delta = rewards + disc * v_next - values

    def step(carry: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        d, k = x
        a = d + lam * k * carry
        return a, a

    _, adv = jax.lax.scan(step, jnp.zeros_like(bootstrap_value, rewards.dtype),
                          (delta.T, disc.T), reverse=True)
    return sg(adv.T + values)


def advantages(returns: jax.Array, values: jax.Array) -> jax.Array:
    """A(s_t, a_t) = G_t − V(s_t), without gradient (§2.2, after thesis 003 Eq. 2.13). ``(B, T)``."""
    return sg(returns - values)


# ---- E-step: top half and ψ (thesis 003 Eq. 2.6-2.8) -------------------------------------------------
def top_half_mask(
    adv: jax.Array, mask: jax.Array | None = None, top_fraction: float = 0.5
) -> jax.Array:
    """D̃: the ``floor(top_fraction · n)`` valid samples with the highest advantages (≥ 1 if
    any is valid; ties go to the earlier sample in row-major order). Returns bool, ``adv``'s
    shape. Works under ``jit`` with a data-dependent ``mask``.
    """
    a = jnp.reshape(adv, (-1,))
    n = a.shape[0]
    valid = jnp.ones((n,), bool) if mask is None else jnp.reshape(mask, (-1,)) > 0
    n_valid = jnp.sum(valid)
    k = jnp.maximum(jnp.floor(top_fraction * n_valid).astype(jnp.int32), jnp.minimum(n_valid, 1))
    order = jnp.argsort(-jnp.where(valid, a, -jnp.inf), stable=True)  # best first
    ranks = jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    return jnp.reshape((ranks < k) & valid, adv.shape)


def e_step_weights(adv: jax.Array, eta: jax.Array, top: jax.Array) -> jax.Array:
    """ψ(s, a) = exp(A/η) / Σ_{D̃} exp(A/η) on D̃, 0 elsewhere (thesis 003 Eq. 2.7); no gradient.

    ``adv, top: (B, T)`` (``top`` from :func:`top_half_mask`), ``eta`` the positive
    temperature. ψ sums to 1 over the whole batch.
    """
    logits = jnp.where(top, sg(adv) / sg(eta), -jnp.inf)
    psi = jax.nn.softmax(jnp.reshape(logits, (-1,)))
    return sg(jnp.where(top, jnp.reshape(psi, adv.shape), 0.0))


def temperature_loss(
    eta: jax.Array, adv: jax.Array, top: jax.Array, eps_eta: float = EPS_ETA
) -> jax.Array:
    """L_η = η ε_η + η log((1/|D̃|) Σ_{D̃} exp(A/η)) (thesis 003 Eq. 2.8), differentiable in ``eta``.

    ``adv, top: (B, T)``; the advantages carry no gradient.
    """
    a = jnp.where(top, sg(adv), 0.0)
    logits = jnp.where(top, a / eta, -jnp.inf)
    count = jnp.maximum(jnp.sum(top), 1).astype(a.dtype)
    log_mean_exp = jax.nn.logsumexp(jnp.reshape(logits, (-1,))) - jnp.log(count)
    return eta * eps_eta + eta * log_mean_exp


# ---- diagonal Gaussians (thesis 003 Eq. 2.9-2.10) -----------------------------------------------------
gaussian_log_prob = gaussian_log_prob_std
"""log N(a; μ, diag(σ²)) summed over the last axis, ``(actions, mean, std)``:
``(..., d) → (...)`` (:func:`taskrl.distributions.gaussian_log_prob_std`)."""


def kl_mean(mean_old: jax.Array, std_old: jax.Array, mean: jax.Array) -> jax.Array:
    """D^μ_KL = ½ (μ − μ_old)ᵀ Σ_old⁻¹ (μ − μ_old) = ½ Σ_i (μ_i − μ_old,i)² / σ_old,i² (thesis 003 Eq. 2.9).

    Equals KL(N(μ_old, Σ_old) ‖ N(μ, Σ_old)). ``(..., d) → (...)``.
    """
    return 0.5 * jnp.sum((mean - mean_old) ** 2 / std_old**2, axis=-1)


def kl_cov(std_old: jax.Array, std: jax.Array) -> jax.Array:
    """D^Σ_KL = ½ [Tr(Σ⁻¹ Σ_old) − d + log |Σ| / |Σ_old|] (thesis 003 Eq. 2.10), Σ = diag(σ²):
    ½ Σ_i [σ_old,i² / σ_i² − 1 + log(σ_i² / σ_old,i²)].

    Equals KL(N(μ_old, Σ_old) ‖ N(μ_old, Σ)). ``(..., d) → (...)``.
    """
    ratio = (std_old / std) ** 2
    return 0.5 * jnp.sum(ratio - 1.0 - jnp.log(ratio), axis=-1)


def kl_mean_per_dim(mean_old: jax.Array, std_old: jax.Array, mean: jax.Array) -> jax.Array:
    """The terms of :func:`kl_mean` per action dimension, ``(..., d) → (..., d)``."""
    return 0.5 * (mean - mean_old) ** 2 / std_old**2


def kl_cov_per_dim(std_old: jax.Array, std: jax.Array) -> jax.Array:
    """The terms of :func:`kl_cov` per action dimension, ``(..., d) → (..., d)``."""
    ratio = (std_old / std) ** 2
    return 0.5 * (ratio - 1.0 - jnp.log(ratio))


def gaussian_kl(
    mean_old: jax.Array, std_old: jax.Array, mean: jax.Array, std: jax.Array
) -> jax.Array:
    """Full KL(N(μ_old, Σ_old) ‖ N(μ, Σ)) of diagonal Gaussians, ``(..., d) → (...)``.

    = ½ [Tr(Σ⁻¹ Σ_old) + (μ − μ_old)ᵀ Σ⁻¹ (μ − μ_old) − d + log |Σ|/|Σ_old|]; it differs from
    ``kl_mean + kl_cov`` only in using Σ⁻¹ instead of Σ_old⁻¹ in the mean term.
    """
    ratio = (std_old / std) ** 2
    return 0.5 * jnp.sum(ratio + (mean - mean_old) ** 2 / std**2 - 1.0 - jnp.log(ratio), axis=-1)


# ---- M-step losses (thesis 003 Eq. 2.6, 2.11, 2.12) --------------------------------------------------
def policy_loss(psi: jax.Array, log_prob: jax.Array) -> jax.Array:
    """L_π = −Σ_{D̃} ψ(s, a) log π_θ(a|s) (thesis 003 Eq. 2.6). ``psi, log_prob: (B, T)``."""
    return -jnp.sum(sg(psi) * log_prob)


def lagrange_loss(
    alpha: jax.Array, kl: jax.Array, eps: float, mask: jax.Array | None = None
) -> jax.Array:
    """L_α = (1/|D|) Σ_D [α (ε − sg[KL]) + sg[α] KL] (thesis 003 Eq. 2.11). ``kl, mask: (B, T)``.

    ∂/∂α = ε − mean KL, so descent raises α while the KL exceeds ε and lowers it otherwise;
    the policy sees the penalty sg[α] KL. Per action dimension (``kl: (B, T, d)``, ``alpha:
    (d,)``): one such constraint per dimension, summed, Σ_i [α_i (ε − sg[KL_i]) + sg[α_i] KL_i].
    """
    if kl.ndim == 3:
        m = jnp.ones(kl.shape[:2], kl.dtype) if mask is None else mask.astype(kl.dtype)
        kl_avg = jnp.sum(kl * m[..., None], axis=(0, 1)) / jnp.maximum(jnp.sum(m), 1.0)  # (d,)
        return jnp.sum(alpha * (eps - sg(kl_avg)) + sg(alpha) * kl_avg)
    kl_avg = _masked_mean(kl, mask)
    return alpha * (eps - sg(kl_avg)) + sg(alpha) * kl_avg


def value_loss(
    values: jax.Array, returns: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """L_V = (1 / 2|D|) Σ_D (V(s_t) − G_t)² (thesis 003 Eq. 2.12); ``returns`` carry no gradient."""
    return 0.5 * _masked_mean((values - sg(returns)) ** 2, mask)


def vmpo_loss(
    multipliers: VMPOMultipliers, mean: jax.Array, std: jax.Array, mean_old: jax.Array,
    std_old: jax.Array, actions: jax.Array, values: jax.Array, returns: jax.Array,
    mask: jax.Array | None = None, *, eps_eta: float = EPS_ETA,
    eps_alpha_mu: float = EPS_ALPHA_MU, eps_alpha_sigma: float = EPS_ALPHA_SIGMA,
    top_fraction: float = 0.5, adv: jax.Array | None = None, per_dim: bool = False,
) -> tuple[jax.Array, dict[str, Any]]:
    """L = L_V + L_π + L_η + L^μ_αμ + L^Σ_αΣ (thesis 003 Eq. 2.4-2.5, 2.11).

    ``mean, std``: the online policy π_θ; ``mean_old, std_old``: π_θold on the same states
    (gradient stopped here); all ``(B, T, d)``, std = standard deviation. ``actions: (B, T, d)``;
    ``values: (B, T)`` V_ϕ(s_t) (gradient flows), ``returns: (B, T)`` from
    :func:`nstep_returns`; ``mask: (B, T)``. ``adv`` overrides G − V (e.g. when values and
    returns are PopArt-normalised but the advantages should not be). ``per_dim``: the KL
    constraints per action dimension (``multipliers.alpha_mu`` / ``alpha_sigma`` of shape
    ``(d,)``; acme's ``per_dim_constraining``). Returns ``(loss, info)``.
    """
    mean_old, std_old = sg(mean_old), sg(std_old)
    eta = positive(multipliers.eta)
    alpha_mu = positive(multipliers.alpha_mu)
    alpha_sigma = positive(multipliers.alpha_sigma)

    a = advantages(returns, values) if adv is None else sg(adv)
    top = top_half_mask(a, mask, top_fraction)
    psi = e_step_weights(a, eta, top)

    logp = gaussian_log_prob(actions, mean, std)
    l_pi = policy_loss(psi, logp)
    l_eta = temperature_loss(eta, a, top, eps_eta)
    if per_dim:
        kl_mu = kl_mean_per_dim(mean_old, std_old, mean)
        kl_sigma = kl_cov_per_dim(std_old, std)
    else:
        kl_mu = kl_mean(mean_old, std_old, mean)
        kl_sigma = kl_cov(std_old, std)
    l_alpha_mu = lagrange_loss(alpha_mu, kl_mu, eps_alpha_mu, mask)
    l_alpha_sigma = lagrange_loss(alpha_sigma, kl_sigma, eps_alpha_sigma, mask)
    if per_dim:  # report per-dimension KLs as their mean over dimensions
        kl_mu, kl_sigma = jnp.mean(kl_mu, axis=-1), jnp.mean(kl_sigma, axis=-1)
    l_v = value_loss(values, returns, mask)

    loss = l_v + l_pi + l_eta + l_alpha_mu + l_alpha_sigma
    info = {
        "loss": loss, "value_loss": l_v, "policy_loss": l_pi, "temperature_loss": l_eta,
        "alpha_mu_loss": l_alpha_mu, "alpha_sigma_loss": l_alpha_sigma,
        "kl_mean": _masked_mean(kl_mu, mask), "kl_cov": _masked_mean(kl_sigma, mask),
        "eta": eta, "alpha_mu": alpha_mu, "alpha_sigma": alpha_sigma,
        "adv_mean": _masked_mean(a, mask), "top_count": jnp.sum(top),
        "policy_std": _masked_mean(jnp.mean(std, axis=-1), mask),
        "adv_std": jnp.sqrt(_masked_mean((a - _masked_mean(a, mask)) ** 2, mask)),
        # Effective sample size of the E-step weights, 1 / Σ ψ² (|D̃| when ψ is uniform on D̃).
        "e_step_ess": 1.0 / jnp.maximum(jnp.sum(psi**2), 1e-30),
    }
    return loss, info


def vmpo_categorical_loss(
    multipliers: VMPOMultipliers, logits: jax.Array, logits_old: jax.Array, actions: jax.Array,
    values: jax.Array, returns: jax.Array, mask: jax.Array | None = None, *,
    eps_eta: float = EPS_ETA, eps_alpha: float = EPS_ALPHA_MU, top_fraction: float = 0.5,
    adv: jax.Array | None = None,
) -> tuple[jax.Array, dict[str, Any]]:
    """V-MPO for a categorical policy (Song et al. 2019, §4.2 and their discrete experiments):
    L = L_V + L_π + L_η + L_α, with thesis 003 Eq. 2.4-2.8 and 2.12 unchanged and one trust
    region instead of the Gaussian's two: L_α = α (ε_α − sg[KL]) + sg[α] KL (thesis 003 Eq.
    2.11's form) with KL = KL(π_old(·|s) ‖ π_θ(·|s)) over the actions.

    ``logits, logits_old: (B, T, n)`` (the old ones without gradient), ``actions: (B, T)``
    action indices; ``multipliers.alpha_mu`` is α (``alpha_sigma`` is unused and gets no
    gradient). Returns ``(loss, info)`` with the Gaussian loss's keys (``kl_mean`` the KL,
    ``kl_cov`` 0; ``policy_entropy`` in place of ``policy_std``)."""
    from taskrl.distributions import categorical_entropy, categorical_kl, categorical_log_prob

    logits_old = sg(logits_old)
    eta = positive(multipliers.eta)
    alpha = positive(multipliers.alpha_mu)
    a = advantages(returns, values) if adv is None else sg(adv)
    top = top_half_mask(a, mask, top_fraction)
    psi = e_step_weights(a, eta, top)
    l_pi = policy_loss(psi, categorical_log_prob(actions, logits))
    l_eta = temperature_loss(eta, a, top, eps_eta)
    kl = categorical_kl(logits_old, logits)
    l_alpha = lagrange_loss(alpha, kl, eps_alpha, mask)
    l_v = value_loss(values, returns, mask)
    loss = l_v + l_pi + l_eta + l_alpha
    zero = jnp.zeros((), loss.dtype)
    info = {
        "loss": loss, "value_loss": l_v, "policy_loss": l_pi, "temperature_loss": l_eta,
        "alpha_mu_loss": l_alpha, "alpha_sigma_loss": zero,
        "kl_mean": _masked_mean(kl, mask), "kl_cov": zero,
        "eta": eta, "alpha_mu": alpha, "alpha_sigma": positive(multipliers.alpha_sigma),
        "adv_mean": _masked_mean(a, mask), "top_count": jnp.sum(top),
        "policy_entropy": _masked_mean(categorical_entropy(logits), mask),
        "adv_std": jnp.sqrt(_masked_mean((a - _masked_mean(a, mask)) ** 2, mask)),
        "e_step_ess": 1.0 / jnp.maximum(jnp.sum(psi**2), 1e-30),
    }
    return loss, info

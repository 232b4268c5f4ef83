"""PPO losses (Schulman et al. 2017) as used by HiPPO (thesis 001 §2.5).

Layout: time-major rollouts, ``(T, N)`` for per-step scalars (T steps of N parallel envs);
the loss functions take flat minibatches ``(B,)``. Every loss is written to be **minimised**
(so the clipped surrogate returns −L^CLIP).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

sg = jax.lax.stop_gradient


def gae(
    rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array,
    gamma: float, lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation (Schulman et al. 2016).

    δ_t = r_t + γ (1 − d_t) V(s_{t+1}) − V(s_t),   Â_t = δ_t + γ λ (1 − d_t) Â_{t+1},
    value targets R_t = Â_t + V(s_t). ``d_t = 1`` when the episode ended after step t: neither
    the value nor the advantage of the next (reset) state crosses that boundary.
    ``V(s_T)`` is ``last_value``, the bootstrap of the state after the last step.
    λ = 1 gives Monte-Carlo returns minus V (HiPPO's setting); λ = 0 the one-step TD error.

    ``rewards, values, dones: (T, N)``; ``last_value: (N,)``. Returns ``(advantages,
    targets)``, both ``(T, N)``.
    """
    rewards, values = jnp.asarray(rewards), jnp.asarray(values)
    not_done = 1.0 - jnp.asarray(dones, rewards.dtype)
    next_values = jnp.concatenate([values[1:], jnp.asarray(last_value)[None]], axis=0)
    deltas = rewards + gamma * not_done * next_values - values

    def step(carry, x):
        delta, nd = x
        adv = delta + gamma * lam * nd * carry
        return adv, adv

    _, adv = jax.lax.scan(step, jnp.zeros_like(deltas[0]), (deltas, not_done), reverse=True)
    return adv, adv + values


def normalize_advantages(adv: jax.Array, scale: bool = False, eps: float = 1e-8) -> jax.Array:
    """Â − mean(Â) (HiPPO centres only, docs/originals.md); also ÷ (std(Â) + eps) when ``scale``."""
    adv = adv - jnp.mean(adv)
    if scale:
        adv = adv / (jnp.std(adv) + eps)
    return adv


def clipped_surrogate_loss(
    log_prob: jax.Array, old_log_prob: jax.Array, adv: jax.Array, clip_eps: float
) -> tuple[jax.Array, dict[str, Any]]:
    """−L^CLIP(θ) = −E_t min{w_t A_t, clip(w_t, 1 − ε, 1 + ε) A_t} (thesis 001 §2.5),
    w_t = π_θ(a_t|s_t) / π_θold(a_t|s_t) = exp(log π − log π_old).

    ``log_prob, old_log_prob, adv: (B,)``. ``info``: the share of clipped samples and the
    approximate KL E[(w − 1) − log w] (non-negative, Schulman's k3 estimator).
    """
    log_ratio = log_prob - sg(old_log_prob)
    ratio = jnp.exp(log_ratio)
    adv = sg(adv)
    objective = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv)
    loss = -jnp.mean(objective)
    info = {
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32)),
        "approx_kl": jnp.mean(ratio - 1.0 - log_ratio),
    }
    return loss, info


def value_loss(
    values: jax.Array, old_values: jax.Array, targets: jax.Array, clip_eps: float | None = None
) -> jax.Array:
    """½ E[(V(s) − R)²]; with ``clip_eps`` the clipped form of the OpenAI baselines,
    ½ E[max{(V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²}]. All ``(B,)``."""
    targets, old_values = sg(targets), sg(old_values)
    err = (values - targets) ** 2
    if clip_eps is not None:
        clipped = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
        err = jnp.maximum(err, (clipped - targets) ** 2)
    return 0.5 * jnp.mean(err)

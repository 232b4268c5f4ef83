"""SAC losses (Haarnoja et al. 2018, as used in thesis 001 §3.3)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp


def critic_loss(
    q: jax.Array, reward: jax.Array, terminated: jax.Array, next_q_target: jax.Array,
    next_logp: jax.Array, alpha: jax.Array, gamma: float,
) -> tuple[jax.Array, dict[str, Any]]:
    """Σ_i E[(Q_i(s, a, z) − y)²], y = r + γ (1 − d)(min_i Q̄_i(s', a', z) − α log π(a'|s', z)).

    ``q, next_q_target: (2, B)``; the rest ``(B,)``.
    """
    soft_next = jnp.min(next_q_target, axis=0) - alpha * next_logp
    y = jax.lax.stop_gradient(reward + gamma * (1.0 - terminated) * soft_next)
    loss = jnp.mean(jnp.sum((q - y[None]) ** 2, axis=0))
    return loss, {"q_loss": loss, "q_mean": jnp.mean(q)}


def actor_loss(q_new: jax.Array, logp: jax.Array, alpha: jax.Array) -> jax.Array:
    """E[α log π(a|s, z) − min_i Q_i(s, a, z)] with a ~ π reparameterised. ``q_new: (2, B)``."""
    return jnp.mean(alpha * logp - jnp.min(q_new, axis=0))


def temperature_loss(log_alpha: jax.Array, logp: jax.Array, target_entropy: float) -> jax.Array:
    """Automatic entropy tuning: −E[log α · (log π + H̄)], target H̄ = −|A|."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + target_entropy))

"""Task-conditioned SAC networks: tanh-Gaussian policy π(a|s, z) and twin Q(s, a, z)."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.mlp import MLP, concat

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class Policy(nn.Module):
    """Returns the pre-tanh Gaussian ``(mean, log_std)`` for input ``[s, z]``."""

    hidden: Sequence[int]
    act_dim: int

    @nn.compact
    def __call__(self, obs: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden, 2 * self.act_dim)(concat(obs, z))
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinQ(nn.Module):
    """Two independent Q networks on ``[s, z, a]``; returns ``(2, ...)``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array, z: jax.Array, action: jax.Array) -> jax.Array:
        x = concat(obs, z, action)
        q1 = MLP(self.hidden, 1)(x)[..., 0]
        q2 = MLP(self.hidden, 1)(x)[..., 0]
        return jnp.stack([q1, q2])


def sample_tanh_gaussian(
    mean: jax.Array, log_std: jax.Array, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised a = tanh(u), u ~ N(mean, std); returns ``(a, log π(a))``."""
    std = jnp.exp(log_std)
    eps = jax.random.normal(key, mean.shape)
    u = mean + std * eps
    logp_u = jnp.sum(-0.5 * eps**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)
    # log|d tanh(u)/du| = log(1 - tanh(u)^2), written stably.
    log_det = jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)
    return jnp.tanh(u), logp_u - log_det

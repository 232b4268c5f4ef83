"""PPO networks (rllab style, as in the HiPPO originals): a Gaussian MLP policy with a
state-independent log-std (initial std 1) and a value MLP, both with tanh hidden layers."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.mlp import MLP


class GaussianPolicy(nn.Module):
    """``obs (..., d)`` → ``(mean, log_std)``, both ``(..., act_dim)``; log-std is one learned
    vector (initialised to ``init_log_std``, 0 ⇒ std 1) broadcast over the batch."""

    hidden: Sequence[int]
    act_dim: int
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = MLP(self.hidden, self.act_dim, activation=nn.tanh)(obs)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (self.act_dim,)
        )
        return mean, jnp.broadcast_to(log_std, mean.shape)


class ValueNet(nn.Module):
    """``obs (..., d)`` → V(s) ``(...)``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden, 1, activation=nn.tanh)(obs)[..., 0]

"""Task-conditioned SAC networks: tanh-Gaussian policy π(a|s, z) and twin Q(s, a, z)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.distributions import tanh_gaussian_sample
from taskrl.nets.critics import TwinQ
from taskrl.nets.mlp import MLP, concat

__all__ = ["Policy", "TwinQ", "sample_tanh_gaussian"]

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class Policy(nn.Module):
    """Returns the pre-tanh Gaussian ``(mean, log_std)`` for input ``[s, z]``."""

    hidden: Sequence[int]
    act_dim: int
    weight_init: str = "flax"
    dtype: Any = None

    @nn.compact
    def __call__(self, obs: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
        # rlkit's TanhGaussianPolicy: mean and log-std heads U(±1e-3).
        out = MLP(self.hidden, 2 * self.act_dim, weight_init=self.weight_init, out_scale=1e-3,
                  dtype=self.dtype)(concat(obs, z))
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


def sample_tanh_gaussian(
    mean: jax.Array, log_std: jax.Array, key: jax.Array, logdet_eps: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised a = tanh(u), u ~ N(mean, std); returns ``(a, log π(a))``
    (:func:`taskrl.distributions.tanh_gaussian_sample`)."""
    return tanh_gaussian_sample(key, mean, log_std, logdet_eps)

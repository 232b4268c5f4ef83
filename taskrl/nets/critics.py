"""Task-conditioned twin Q networks Q_1, Q_2(s, a, z) (SAC and TD3 share them)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.mlp import MLP, concat


class TwinQ(nn.Module):
    """Two independent Q networks on ``[s, z, a]``; returns ``(2, ...)``. ``weight_init`` and
    ``dtype``: :class:`~taskrl.nets.mlp.MLP`'s (rlkit's Q output layer: U(±3e-3))."""

    hidden: Sequence[int]
    weight_init: str = "flax"
    dtype: Any = None

    @nn.compact
    def __call__(self, obs: jax.Array, z: jax.Array, action: jax.Array) -> jax.Array:
        x = concat(obs, z, action)
        q1 = MLP(self.hidden, 1, weight_init=self.weight_init, out_scale=3e-3, dtype=self.dtype)(x)
        q2 = MLP(self.hidden, 1, weight_init=self.weight_init, out_scale=3e-3, dtype=self.dtype)(x)
        q1, q2 = q1[..., 0], q2[..., 0]
        return jnp.stack([q1, q2])

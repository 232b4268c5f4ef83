"""Plain MLP (Flax linen)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    """``hidden`` ReLU layers followed by a linear layer of ``out_dim`` units."""

    hidden: Sequence[int]
    out_dim: int
    activation: Callable[[jax.Array], jax.Array] = nn.relu

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = self.activation(nn.Dense(width)(x))
        return nn.Dense(self.out_dim)(x)


def concat(*xs: jax.Array) -> jax.Array:
    return jnp.concatenate(xs, axis=-1)

"""Plain MLP (Flax linen)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def uniform_init(bound: float) -> Callable[..., jax.Array]:
    """Initialiser drawing from U(−bound, bound)."""

    def init(key: jax.Array, shape: Sequence[int], dtype: Any = jnp.float32) -> jax.Array:
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class MLP(nn.Module):
    """``hidden`` ReLU layers followed by a linear layer of ``out_dim`` units.

    ``rlkit_init``: the initialisation of rlkit's ``Mlp`` (the Generalized Hindsight code,
    thesis 001 ch. 3) instead of Flax's default: hidden weights U(±1/√f) with rlkit's
    ``fanin_init`` f = ``weight.size(0)`` of the torch weight, i.e. the layer's *output* width
    (rlkit's quirk, kept), hidden biases 0.1, output weights and biases U(±``out_scale``)
    (rlkit: 3e-3 for Q networks, 1e-3 for the SAC policy). ``dtype``: the computation dtype
    of the layers (e.g. bfloat16; parameters stay float32, the output is cast to float32)."""

    hidden: Sequence[int]
    out_dim: int
    activation: Callable[[jax.Array], jax.Array] = nn.relu
    rlkit_init: bool = False
    out_scale: float = 3e-3
    dtype: Any = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            kw = ({"kernel_init": uniform_init(1.0 / math.sqrt(width)),
                   "bias_init": nn.initializers.constant(0.1)} if self.rlkit_init else {})
            x = self.activation(nn.Dense(width, dtype=self.dtype, **kw)(x))
        kw = ({"kernel_init": uniform_init(self.out_scale),
               "bias_init": uniform_init(self.out_scale)} if self.rlkit_init else {})
        out = nn.Dense(self.out_dim, dtype=self.dtype, **kw)(x)
        return out if self.dtype is None else out.astype(jnp.float32)


def concat(*xs: jax.Array) -> jax.Array:
    return jnp.concatenate(xs, axis=-1)

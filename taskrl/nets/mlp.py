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


INIT_SCHEMES = ("flax", "rlkit", "torch")
"""The initialisations :class:`MLP` knows (its ``weight_init`` attribute)."""


def torch_linear_init(fan_in: int) -> dict[str, Callable[..., jax.Array]]:
    """``torch.nn.Linear``'s default initialisation (Stable-Baselines3's SAC and TD3 nets):
    weights and biases U(±1/√fan_in) (kaiming-uniform with a = √5 gives that bound)."""
    bound = 1.0 / math.sqrt(fan_in)
    return {"kernel_init": uniform_init(bound), "bias_init": uniform_init(bound)}


class MLP(nn.Module):
    """``hidden`` ReLU layers followed by a linear layer of ``out_dim`` units.

    ``weight_init`` (one of :data:`INIT_SCHEMES`): ``"flax"``, Flax's defaults (LeCun-normal weights,
    variance 1/fan_in, zero biases); ``"torch"``, :func:`torch_linear_init` on every layer
    (variance 1/(3 fan_in)); ``"rlkit"``, the initialisation of rlkit's ``Mlp`` (the
    Generalized Hindsight code, thesis 001 ch. 3): hidden weights U(±1/√f) with rlkit's
    ``fanin_init`` f = ``weight.size(0)`` of the torch weight, i.e. the layer's *output* width
    (rlkit's quirk, kept), hidden biases 0.1, output weights and biases U(±``out_scale``)
    (rlkit: 3e-3 for Q networks, 1e-3 for the SAC policy). ``dtype``: the computation dtype
    of the layers (e.g. bfloat16; parameters stay float32, the output is cast to float32)."""

    hidden: Sequence[int]
    out_dim: int
    activation: Callable[[jax.Array], jax.Array] = nn.relu
    weight_init: str = "flax"
    out_scale: float = 3e-3
    dtype: Any = None

    def _layer_init(self, fan_in: int, width: int, output: bool) -> dict[str, Any]:
        if self.weight_init == "torch":
            return torch_linear_init(fan_in)
        if self.weight_init == "rlkit":
            if output:
                return {"kernel_init": uniform_init(self.out_scale),
                        "bias_init": uniform_init(self.out_scale)}
            return {"kernel_init": uniform_init(1.0 / math.sqrt(width)),
                    "bias_init": nn.initializers.constant(0.1)}
        if self.weight_init != "flax":
            raise ValueError(f"weight_init={self.weight_init!r} is unknown; valid: {', '.join(INIT_SCHEMES)}")
        return {}

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            kw = self._layer_init(x.shape[-1], width, output=False)
            x = self.activation(nn.Dense(width, dtype=self.dtype, **kw)(x))
        kw = self._layer_init(x.shape[-1], self.out_dim, output=True)
        out = nn.Dense(self.out_dim, dtype=self.dtype, **kw)(x)
        return out if self.dtype is None else out.astype(jnp.float32)


def concat(*xs: jax.Array) -> jax.Array:
    return jnp.concatenate(xs, axis=-1)

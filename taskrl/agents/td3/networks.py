"""TD3 networks: a deterministic task-conditioned policy a = tanh(MLP([s, z])); twin Q."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.critics import TwinQ
from taskrl.nets.mlp import MLP, concat

__all__ = ["DeterministicPolicy", "TwinQ"]


class DeterministicPolicy(nn.Module):
    """μ(s, z) ∈ [-1, 1]^act_dim."""

    hidden: Sequence[int]
    act_dim: int
    weight_init: str = "flax"
    dtype: Any = None

    @nn.compact
    def __call__(self, obs: jax.Array, z: jax.Array) -> jax.Array:
        # rlkit's TanhMlpPolicy: output layer U(±3e-3).
        return jnp.tanh(MLP(self.hidden, self.act_dim, weight_init=self.weight_init,
                            out_scale=3e-3, dtype=self.dtype)(concat(obs, z)))

"""PPO networks (rllab style, as in the HiPPO originals): a Gaussian MLP policy with a
state-independent log-std (initial std 1) and a value MLP, both with tanh hidden layers; a
categorical policy (logits) for Discrete action spaces.

With ``ortho_init`` the dense layers get SB3's / CleanRL's orthogonal initialisation (gain √2
on the hidden layers, 0.01 on the policy mean, 1 on the value output, zero biases; Andrychowicz
et al. 2021 §3 found it among the choices that matter for on-policy MuJoCo control)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.mlp import MLP


class OrthoMLP(nn.Module):
    """tanh MLP with orthogonal kernels: gain √2 on the ``hidden`` layers, ``out_gain`` on the
    final linear layer of ``out_dim`` units; biases zero."""

    hidden: Sequence[int]
    out_dim: int
    out_gain: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.tanh(nn.Dense(width, kernel_init=nn.initializers.orthogonal(math.sqrt(2)))(x))
        return nn.Dense(self.out_dim, kernel_init=nn.initializers.orthogonal(self.out_gain))(x)


def _mlp(hidden: Sequence[int], out_dim: int, ortho: bool, out_gain: float) -> nn.Module:
    return OrthoMLP(hidden, out_dim, out_gain) if ortho else MLP(hidden, out_dim,
                                                                  activation=nn.tanh)


class GaussianPolicy(nn.Module):
    """``obs (..., d)`` → ``(mean, log_std)``, both ``(..., act_dim)``; log-std is one learned
    vector (initialised to ``init_log_std``, 0 ⇒ std 1) broadcast over the batch."""

    hidden: Sequence[int]
    act_dim: int
    init_log_std: float = 0.0
    ortho_init: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = _mlp(self.hidden, self.act_dim, self.ortho_init, 0.01)(obs)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (self.act_dim,)
        )
        return mean, jnp.broadcast_to(log_std, mean.shape)


class CategoricalPolicy(nn.Module):
    """``obs (..., d)`` → logits ``(..., n_actions)`` of a categorical policy over a Discrete
    action space (output gain 0.01 with ``ortho_init``: a near-uniform start, as SB3's)."""

    hidden: Sequence[int]
    n_actions: int
    ortho_init: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return _mlp(self.hidden, self.n_actions, self.ortho_init, 0.01)(obs)


class ValueNet(nn.Module):
    """``obs (..., d)`` → V(s) ``(...)``."""

    hidden: Sequence[int]
    ortho_init: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return _mlp(self.hidden, 1, self.ortho_init, 1.0)(obs)[..., 0]

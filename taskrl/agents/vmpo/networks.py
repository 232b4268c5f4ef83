"""V-MPO network: a memory core, then a policy head and a PopArt value head (thesis 003 App. B/C).

``core`` is one of :func:`taskrl.nets.cores.make_core`'s kinds (``gtrxl`` | ``gru`` | ``mlp``).
Policy head: MLP(256) → mean (tanh-squashed when ``tanh_mean``, App. C) and std = softplus
(+1e-4; App. B says "softmax", ORIGINALS.md softplus: a per-dimension softplus is meant).
Value head: MLP(256) → :class:`~taskrl.nets.popart.PopArtHead` with one normalised output per
task.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.cores import make_core
from taskrl.nets.popart import PopArtHead

MIN_STD = 1e-4


class VMPONetwork(nn.Module):
    act_dim: int
    core_kind: str = "mlp"
    core_kwargs: tuple[tuple[str, Any], ...] = ()
    head_hidden: int = 256
    num_tasks: int = 1
    tanh_mean: bool = False

    def setup(self) -> None:
        self.core = make_core(self.core_kind, **dict(self.core_kwargs))  # type: ignore[arg-type]
        self.pi_hidden = nn.Dense(self.head_hidden)
        self.pi_out = nn.Dense(2 * self.act_dim)
        self.v_hidden = nn.Dense(self.head_hidden)
        self.v_out = PopArtHead(self.num_tasks)

    def initial_state(self, batch: int) -> Any:
        return self.core.initial_state(batch)

    def heads(self, h: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Core features ``(..., d)`` → mean, std ``(..., act_dim)``, normalised values ``(..., K)``."""
        out = self.pi_out(nn.relu(self.pi_hidden(h)))
        mean, raw_std = jnp.split(out, 2, axis=-1)
        if self.tanh_mean:
            mean = jnp.tanh(mean)
        std = jax.nn.softplus(raw_std) + MIN_STD
        return mean, std, self.v_out(nn.relu(self.v_hidden(h)))

    def features(self, obs: jax.Array, state: Any, resets: jax.Array) -> jax.Array:
        """The core's features ``(B, T, d)`` of a segment pass (what :meth:`heads` reads)."""
        return self.core(obs, state, resets)[0]

    def __call__(self, obs: jax.Array, state: Any, resets: jax.Array):
        """Segment pass: ``obs: (B, T, d)``, ``resets: (B, T)`` → (mean, std, v_norm, state)."""
        h, state = self.core(obs, state, resets)
        return (*self.heads(h), state)

    def step(self, obs: jax.Array, state: Any, reset: jax.Array):
        """One acting step with the cached core state: ``obs: (B, d)``, ``reset: (B,)``."""
        h, state = self.core.step(obs, state, reset)
        return (*self.heads(h), state)

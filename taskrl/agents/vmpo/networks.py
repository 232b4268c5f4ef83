"""V-MPO network: a memory core, then a policy head and a PopArt value head (thesis 003 App. B/C).

``core`` is one of :func:`taskrl.nets.cores.make_core`'s kinds (``gtrxl`` | ``gru`` | ``mlp``).
Policy head: MLP(256) → mean (tanh-squashed when ``tanh_mean``, App. C) and std = softplus
(+1e-4; App. B says "softmax", docs/originals.md softplus: a per-dimension softplus is meant).
Value head: MLP(256) → :class:`~taskrl.nets.popart.PopArtHead` with one normalised output per
task.

Options beside the thesis' network (all off by default): ``std_offset`` shifts the softplus so
the std starts elsewhere (``init_std``), ``state_dependent_std=False`` replaces the std output
by one learned value per action dimension, and ``separate_value_torso`` gives the value head
its own MLP core; then :meth:`VMPONetwork.features` returns both cores' features side by side.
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
    std_offset: float = 0.0
    """Added to the std pre-activation: std = softplus(raw + offset) + 1e-4."""
    state_dependent_std: bool = True
    separate_value_torso: bool = False
    n_actions: int | None = None
    """A categorical policy over this many actions (a Discrete space): :meth:`heads` returns
    (logits, log-probabilities, values) instead of (mean, std, values)."""

    def setup(self) -> None:
        self.core = make_core(self.core_kind, **dict(self.core_kwargs))  # type: ignore[arg-type]
        if self.separate_value_torso:
            self.v_core = make_core(self.core_kind, **dict(self.core_kwargs))  # type: ignore[arg-type]
        self.pi_hidden = nn.Dense(self.head_hidden)
        if self.n_actions is not None:
            self.pi_out = nn.Dense(self.n_actions)
        else:
            self.pi_out = nn.Dense(2 * self.act_dim if self.state_dependent_std else self.act_dim)
        if not self.state_dependent_std and self.n_actions is None:
            self.raw_std = self.param("raw_std", nn.initializers.zeros, (self.act_dim,))
        self.v_hidden = nn.Dense(self.head_hidden)
        self.v_out = PopArtHead(self.num_tasks)

    def initial_state(self, batch: int) -> Any:
        return self.core.initial_state(batch)

    def heads(self, h: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Core features ``(..., d)`` → mean, std ``(..., act_dim)``, normalised values ``(..., K)``
        (with ``separate_value_torso`` ``h`` is ``(..., 2d)``: the policy's, then the value's)."""
        h_pi, h_v = jnp.split(h, 2, axis=-1) if self.separate_value_torso else (h, h)
        out = self.pi_out(nn.relu(self.pi_hidden(h_pi)))
        if self.n_actions is not None:
            return out, jax.nn.log_softmax(out, axis=-1), self.v_out(nn.relu(self.v_hidden(h_v)))
        if self.state_dependent_std:
            mean, raw_std = jnp.split(out, 2, axis=-1)
        else:
            mean, raw_std = out, jnp.broadcast_to(self.raw_std, out.shape)
        if self.tanh_mean:
            mean = jnp.tanh(mean)
        std = jax.nn.softplus(raw_std + self.std_offset) + MIN_STD
        return mean, std, self.v_out(nn.relu(self.v_hidden(h_v)))

    def _cores(self, obs: jax.Array, state: Any, resets: jax.Array, step: bool) -> tuple[jax.Array, Any]:
        h, new_state = (self.core.step if step else self.core)(obs, state, resets)
        if self.separate_value_torso:  # an MLP core: its state is () and stays so
            h = jnp.concatenate([h, (self.v_core.step if step else self.v_core)(obs, state, resets)[0]], -1)
        return h, new_state

    def features(self, obs: jax.Array, state: Any, resets: jax.Array) -> jax.Array:
        """The core's features ``(B, T, d)`` of a segment pass (what :meth:`heads` reads)."""
        return self._cores(obs, state, resets, step=False)[0]

    def step_features(self, obs: jax.Array, state: Any, reset: jax.Array) -> jax.Array:
        """The core's features ``(B, d)`` at one acting step (what :meth:`heads` reads there),
        with the cached core state: ``obs: (B, d_in)``, ``reset: (B,)``."""
        return self._cores(obs, state, reset, step=True)[0]

    def __call__(self, obs: jax.Array, state: Any, resets: jax.Array):
        """Segment pass: ``obs: (B, T, d)``, ``resets: (B, T)`` → (mean, std, v_norm, state)."""
        h, state = self._cores(obs, state, resets, step=False)
        return (*self.heads(h), state)

    def step(self, obs: jax.Array, state: Any, reset: jax.Array):
        """One acting step with the cached core state: ``obs: (B, d)``, ``reset: (B,)``."""
        h, state = self._cores(obs, state, reset, step=True)
        return (*self.heads(h), state)


def softplus_inverse(y: float) -> float:
    """x with softplus(x) = y (y > 0): the ``std_offset`` that starts the std at y."""
    import math

    return float(y + math.log(-math.expm1(-y)))

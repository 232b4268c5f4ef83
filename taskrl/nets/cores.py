"""Memory cores behind one interface, so that GTrXL / GRU / memoryless ablations are one switch.

A core maps per-step inputs to per-step features, carrying a recurrent ``state`` across
segments and starting afresh at episode boundaries:

* ``core.initial_state(batch) -> state`` (a pytree; needs no params),
* ``core.apply(params, x: (B, T, d_in), state, resets: (B, T)) -> (out: (B, T, d_model), state)``
  over a segment (``resets[b, t]``: step ``t`` is the first of a new episode),
* ``core.apply(params, x: (B, d_in), state, reset: (B,), method="step")`` for one acting
  step, equal to the segment call on the same inputs,
* ``core.d_model``, the feature width.

Kinds (:func:`make_core`):

* ``"gtrxl"``: :class:`~taskrl.nets.gtrxl.GTrXL` (thesis 003, Eq. 2.18-2.20); the state is its
  per-layer memory, :class:`GTrXLState`.
* ``"gru"``: a GRU (Cho et al. 2014) of width ``d_model``; the hidden state is zeroed at resets.
* ``"mlp"``: a memoryless ReLU MLP applied per step; the state is ``()``.

All kinds take ``d_model`` and ``input_layer_norm`` (LayerNorm on the raw inputs, thesis 003
App. C), so switching ``kind`` keeps the feature width and the input normalisation.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.nets.gtrxl import GTrXL

CoreKind = Literal["gtrxl", "gru", "mlp"]


class GTrXLState(NamedTuple):
    """GTrXL memory: ``memory: (L, B, M, D)`` layer inputs, ``valid: (B, M)`` bool."""

    memory: jax.Array
    valid: jax.Array


class GTrXLCore(nn.Module):
    """:class:`~taskrl.nets.gtrxl.GTrXL` as a core; ``state`` is a :class:`GTrXLState`."""

    num_layers: int = 6
    d_model: int = 64
    num_heads: int = 4
    mlp_ratio: int = 4
    memory_len: int = 64
    gate_bias: float = 2.0
    input_layer_norm: bool = True
    rel_pos: Literal["shift", "table"] = "shift"

    def setup(self) -> None:
        self.net = GTrXL(
            self.num_layers, self.d_model, self.num_heads, self.mlp_ratio, self.memory_len,
            self.gate_bias, self.input_layer_norm, self.rel_pos,
        )

    def initial_state(self, batch: int) -> GTrXLState:
        """Empty memory: zeros ``(L, B, M, D)``, all-False ``(B, M)``."""
        shape = (self.num_layers, batch, self.memory_len, self.d_model)
        return GTrXLState(jnp.zeros(shape, jnp.float32), jnp.zeros((batch, self.memory_len), bool))

    def __call__(
        self, x: jax.Array, state: GTrXLState, resets: jax.Array
    ) -> tuple[jax.Array, GTrXLState]:
        """``x: (B, T, d_in)``, ``resets: (B, T)`` -> ``(B, T, d_model)``, next state."""
        out, memory, valid = self.net(x, state.memory, state.valid, resets)
        return out, GTrXLState(memory, valid)

    def step(
        self, x: jax.Array, state: GTrXLState, reset: jax.Array
    ) -> tuple[jax.Array, GTrXLState]:
        """``x: (B, d_in)``, ``reset: (B,)`` -> ``(B, d_model)``, next state."""
        out, memory, valid = self.net.step(x, state.memory, state.valid, reset)
        return out, GTrXLState(memory, valid)


class GRUCore(nn.Module):
    """GRU of width ``d_model`` over time; the hidden ``state: (B, d_model)`` is zeroed at resets.

    ``r = σ(W_r x + U_r h + b_r)``, ``z = σ(W_z x + U_z h + b_z)``,
    ``n = tanh(W_n x + b_n + r ⊙ (U_n h + b'_n))``, ``h' = (1 − z) ⊙ n + z ⊙ h`` (the cuDNN /
    PyTorch form). The input products of the whole segment are one matrix product outside the
    time scan; only the hidden product is sequential.
    """

    d_model: int = 64
    input_layer_norm: bool = True

    def initial_state(self, batch: int) -> jax.Array:
        return jnp.zeros((batch, self.d_model), jnp.float32)

    @nn.compact
    def __call__(
        self, x: jax.Array, state: jax.Array, resets: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """``x: (B, T, d_in)``, ``resets: (B, T)`` -> ``(B, T, d_model)``, ``(B, d_model)``."""
        d = self.d_model
        if self.input_layer_norm:
            x = nn.LayerNorm(name="ln_in")(x)
        xi = nn.Dense(3 * d, name="input")(x)  # input parts of [r, z, n], (B, T, 3d)
        w_h = self.param("hidden_kernel", nn.initializers.orthogonal(), (d, 3 * d))
        b_h = self.param("hidden_bias", nn.initializers.zeros, (3 * d,))

        def cell(h: jax.Array, inp: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
            xi_t, reset_t = inp
            h = jnp.where(reset_t[:, None], 0.0, h)
            hh = h @ w_h + b_h
            r = jax.nn.sigmoid(xi_t[:, :d] + hh[:, :d])
            z = jax.nn.sigmoid(xi_t[:, d : 2 * d] + hh[:, d : 2 * d])
            n = jnp.tanh(xi_t[:, 2 * d :] + r * hh[:, 2 * d :])
            h = (1.0 - z) * n + z * h
            return h, h

        state, out = jax.lax.scan(cell, state, (jnp.swapaxes(xi, 0, 1), resets.T))
        return jnp.swapaxes(out, 0, 1), state

    def step(self, x: jax.Array, state: jax.Array, reset: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``x: (B, d_in)``, ``reset: (B,)`` -> ``(B, d_model)``, ``(B, d_model)``."""
        out, state = self(x[:, None], state, reset[:, None])
        return out[:, 0], state


class MLPCore(nn.Module):
    """Memoryless ablation: ``num_layers`` ReLU layers of width ``d_model`` per step; state ``()``."""

    d_model: int = 64
    num_layers: int = 2
    input_layer_norm: bool = True

    def initial_state(self, batch: int) -> tuple[()]:
        del batch
        return ()

    @nn.compact
    def __call__(
        self, x: jax.Array, state: tuple[()], resets: jax.Array
    ) -> tuple[jax.Array, tuple[()]]:
        """``x: (B, T, d_in)`` (or ``(B, d_in)``) -> ``(..., d_model)``; ``resets`` is unused."""
        del resets
        if self.input_layer_norm:
            x = nn.LayerNorm(name="ln_in")(x)
        for i in range(self.num_layers):
            x = nn.relu(nn.Dense(self.d_model, name=f"dense_{i}")(x))
        return x, state

    def step(
        self, x: jax.Array, state: tuple[()], reset: jax.Array
    ) -> tuple[jax.Array, tuple[()]]:
        """``x: (B, d_in)`` -> ``(B, d_model)``."""
        return self(x, state, reset)


_CORES: dict[str, type[nn.Module]] = {"gtrxl": GTrXLCore, "gru": GRUCore, "mlp": MLPCore}


def make_core(kind: CoreKind, **kwargs: Any) -> nn.Module:
    """Build a core by name: ``make_core("gtrxl", num_layers=6, d_model=64, ...)``.

    ``kwargs`` are the fields of the chosen class (:class:`GTrXLCore`, :class:`GRUCore`,
    :class:`MLPCore`); an unknown kind or field raises ``ValueError`` listing the valid ones.
    """
    if kind not in _CORES:
        raise ValueError(f"unknown core kind {kind!r}; valid: {sorted(_CORES)}")
    cls = _CORES[kind]
    fields = [f for f in cls.__dataclass_fields__ if f not in ("parent", "name")]
    unknown = sorted(set(kwargs) - set(fields))
    if unknown:
        raise ValueError(f"unknown {kind} core option(s) {unknown}; valid: {fields}")
    return cls(**kwargs)

"""Gated Transformer-XL (thesis 003, §2.3.1-2.3.2, Eq. 2.18-2.20) in Flax linen.

One GTrXL layer (Eq. 2.20), with ``E`` the layer input ``(B, T, D)`` and ``M`` its memory
``(B, M, D)`` (the layer's inputs at the ``M`` steps before the segment)::

    Ẽ = LayerNorm([sg(M), E])                       keys/values over K = M + T positions
    Q, K, V = W_Q Ẽ[M:], W_K Ẽ, W_V Ẽ
    A = (Q + u) Kᵀ + (Q + v) Rᵀ                     R = W_R Φ, Φ sinusoids of distance (thesis 003 Eq. 2.18)
    Ŷ = Concat_h(MaskedSoftmax(A / √d_k) V) W_O
    Ȳ = g_MHA(E, ReLU(Ŷ))                           GRU gate, thesis 003 Eq. 2.19
    Ē = W_2 ReLU(W_1 LayerNorm(Ȳ) + b_1) + b_2
    E' = g_MLP(Ȳ, Ē)

LayerNorm sits only on the inputs of attention and of the MLP, so the residual path
``E → g → g → E'`` has none; with the gate bias ``b_g = 2`` each gate starts close to passing
its residual input through (``z = σ(−2) ≈ 0.12`` for small pre-activations, ≈ 0.18 on average
for unit-scale inputs), so the initial network is close to the input projection (Parisotto et
al. 2019; ``tests/nets/test_gtrxl.py`` measures how close).

Attention span and masks (what this module guarantees):

* **Sliding window.** Step ``t`` attends to itself and to the ``M = memory_len`` steps before
  it, whether those lie in the memory or earlier in the segment. So the context of a step does
  not depend on where it falls in a segment, the learner sees exactly what the actor saw, and
  acting needs only a cache of the last ``M`` inputs per layer: :meth:`GTrXL.step` over a
  sequence equals :meth:`GTrXL.__call__` over the same sequence, segment by segment or in one
  piece, to float rounding. (Transformer-XL's segment-level recurrence would give step ``t``
  ``M + t`` keys, which an actor can only reproduce by caching ``M + T`` steps.)
* **Episodes.** ``resets[b, t]`` marks the first step of a new episode. Step ``t`` never
  attends to a position before the latest reset at or before ``t``, in the segment or in the
  memory, and the memory handed to the next segment keeps only the positions of the episode
  still running (the others are zeroed and flagged invalid). So the memory of a new episode
  is empty, the masked counterpart of the thesis' zero-initialised memory (App. C).
* **Stop-gradient.** Memory enters as ``sg(M)`` (Eq. 2.18) and leaves stop-gradiented.

Relative positions (Transformer-XL): the position term ``(Q + v) Rᵀ`` needs, for query ``t``
and key ``k``, the embedding of their distance ``M + t − k ∈ [0, M]``. ``rel_pos="shift"``
scores each query against the ``M + 1`` distances, ``(B, H, T, M + 1)``, and skews that into
key order with a pad + reshape (no gather): cheapest, the default. ``rel_pos="table"``
contracts against a precomputed ``(T, K)`` table of projected embeddings instead. Both give
the same numbers (tests check it); ``benchmarks/gtrxl_throughput.py`` times them.

Shapes: ``B`` batch, ``T`` segment length, ``M`` memory length, ``K = M + T``, ``L`` layers,
``D = d_model``, ``H`` heads, ``d_k = D / H``.
"""

from __future__ import annotations

from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

RelPos = Literal["shift", "table"]
_NEG = -1e30


def sinusoid_embedding(distances: np.ndarray, dim: int) -> np.ndarray:
    """Sinusoid encoding Φ of integer distances (Vaswani et al. 2017): ``(P,) -> (P, dim)``.

    ``Φ[p] = [sin(d_p ω_0), ..., sin(d_p ω_{dim/2-1}), cos(d_p ω_0), ...]``,
    ``ω_i = 10000^(−2i/dim)`` (the Transformer-XL layout).
    """
    inv_freq = 1.0 / (10000.0 ** (np.arange(0, dim, 2, dtype=np.float64) / dim))
    angles = np.asarray(distances, np.float64)[:, None] * inv_freq[None, :]
    return np.concatenate([np.sin(angles), np.cos(angles)], axis=-1).astype(np.float32)


def attention_mask(
    memory_valid: jax.Array, resets: jax.Array, memory_len: int
) -> tuple[jax.Array, jax.Array]:
    """Which keys each query may attend to, and which positions the next memory keeps.

    Key ``k`` indexes ``[memory, segment]`` (memory slot ``j`` at position ``j``, segment step
    ``t`` at ``M + t``). Query ``t`` may attend to ``k`` iff ``t ≤ k ≤ M + t`` (itself and the
    ``M`` steps before it), ``k`` is valid, and ``k`` is at or after the latest reset at or
    before ``t``.

    Args:
        memory_valid: ``(B, M)`` bool, memory slots holding steps of the current episode.
        resets: ``(B, T)`` bool, first step of a new episode.
        memory_len: ``M``.

    Returns:
        ``mask: (B, T, M + T)`` bool and ``new_memory_valid: (B, M)`` bool (the validity of the
        last ``M`` positions as seen after the segment's last step).
    """
    m = memory_len
    b, t = resets.shape
    q_pos = m + jnp.arange(t)  # (T,)
    k_pos = jnp.arange(m + t)  # (K,)
    # Position of the latest reset at or before each query (0 if none in the segment).
    episode_start = jax.lax.cummax(jnp.where(resets, q_pos[None, :], 0), axis=1)  # (B, T)
    key_valid = jnp.concatenate([memory_valid, jnp.ones((b, t), bool)], axis=1)  # (B, K)
    window = (k_pos[None, :] <= q_pos[:, None]) & (k_pos[None, :] >= q_pos[:, None] - m)
    in_episode = k_pos[None, None, :] >= episode_start[:, :, None]  # (B, T, K)
    mask = window[None] & key_valid[:, None, :] & in_episode
    keep = key_valid & (k_pos[None, :] >= episode_start[:, -1:])  # (B, K)
    return mask, keep[:, t:]


def _skew(scores: jax.Array, memory_len: int) -> jax.Array:
    """Relative → absolute key order without a gather (the Transformer-XL "rel shift").

    ``scores[..., t, j]`` scores query ``t`` against distance ``M − j`` (``j = 0..M``). Returns
    ``out[..., t, k] = scores[..., t, k − t]`` for ``t ≤ k ≤ M + t`` (zeros elsewhere):
    ``(..., T, M + 1) -> (..., T, M + T)``. Padding each row to ``M + T + 1`` columns and reading
    the flat buffer back with ``M + T`` columns shifts row ``t`` right by ``t``.
    """
    *lead, t, p = scores.shape
    k = memory_len + t
    padded = jnp.pad(scores, [(0, 0)] * len(lead) + [(0, 0), (0, k + 1 - p)])
    flat = padded.reshape(*lead, t * (k + 1))[..., : t * k]
    return flat.reshape(*lead, t, k)


def _sigmoid(x: jax.Array) -> jax.Array:
    """σ(x) written as ``(1 + tanh(x / 2)) / 2``: the same function, no division (faster on
    XLA:CPU)."""
    return 0.5 * jnp.tanh(0.5 * x) + 0.5


class GRUGate(nn.Module):
    """GRU-type gating ``g(x, y)`` (thesis 003, Eq. 2.19).

    ``r = σ(W_r y + U_r x)``, ``z = σ(W_z y + U_z x − b_g)``, ``ĥ = tanh(W_g y + U_g (r ⊙ x))``,
    ``g = (1 − z) ⊙ x + z ⊙ ĥ``; ``b_g`` is a learned ``(D,)`` vector initialised to
    ``gate_bias``. ``x`` is the residual stream, ``y`` the sub-layer output, both ``(..., D)``.
    ``W_{r,z,g}`` and ``U_{r,z}`` are fused into two matrix products.
    """

    gate_bias: float = 2.0

    @nn.compact
    def __call__(self, x: jax.Array, y: jax.Array) -> jax.Array:
        d = x.shape[-1]
        wy = nn.Dense(3 * d, use_bias=False, name="W_rzg")(y)
        ux = nn.Dense(2 * d, use_bias=False, name="U_rz")(x)
        b_g = self.param("b_g", nn.initializers.constant(self.gate_bias), (d,))
        # jnp.split, not three slices: its gradient is one concatenate instead of three pads
        # and two adds (≈ 5 % of a thesis-size learner update on XLA:CPU, same values).
        w_r, w_z, w_g = jnp.split(wy, 3, axis=-1)
        u_r, u_z = jnp.split(ux, 2, axis=-1)
        r = _sigmoid(w_r + u_r)
        z = _sigmoid(w_z + u_z - b_g)
        self.sow("intermediates", "z", z)  # read with mutable=["intermediates"]
        h = jnp.tanh(w_g + nn.Dense(d, use_bias=False, name="U_g")(r * x))
        return x + z * (h - x)


class RelMultiHeadAttention(nn.Module):
    """Multi-head attention with Transformer-XL relative positions (thesis 003, Eq. 2.18).

    ``A = (Q + u) Kᵀ + (Q + v) Rᵀ``, ``R = W_R Φ``; returns ``Ŷ = Concat_h(W V) W_O``.
    """

    num_heads: int
    memory_len: int
    rel_pos: RelPos = "shift"

    @nn.compact
    def __call__(self, h: jax.Array, bias: jax.Array) -> jax.Array:
        """``h: (B, M + T, D)`` LayerNormed ``[memory, segment]``; ``bias: (B, 1, T, M + T)``,
        0 where attention is allowed and −1e30 where masked (see :func:`attention_mask`).

        Returns ``(B, T, D)``.
        """
        _, k_len, d = h.shape
        m, nh = self.memory_len, self.num_heads
        t = k_len - m
        dk = d // nh
        init = nn.initializers.lecun_normal()
        w_q = self.param("W_Q", init, (d, nh, dk))
        w_kv = self.param("W_KV", init, (d, 2, nh, dk))
        w_r = self.param("W_R", init, (d, nh, dk))
        w_o = self.param("W_O", init, (nh, dk, d))
        u = self.param("u", nn.initializers.zeros, (nh, dk))
        v = self.param("v", nn.initializers.zeros, (nh, dk))

        # Scale 1/√d_k folded into the queries; the mask enters as an additive bias.
        scale = 1.0 / np.sqrt(dk)
        q = jnp.einsum("btd,dhe->bhte", h[:, m:], w_q)
        kv = jnp.einsum("bkd,dche->cbhke", h, w_kv)
        keys, values = kv[0], kv[1]
        content = jnp.einsum("bhte,bhke->bhtk", (q + u[:, None]) * scale, keys)
        q_v = (q + v[:, None]) * scale
        if self.rel_pos == "shift":
            # Distances M, M-1, ..., 0 (column j ↔ distance M − j).
            phi = jnp.asarray(sinusoid_embedding(np.arange(m, -1, -1), d))
            r = jnp.einsum("pd,dhe->hpe", phi, w_r)
            position = _skew(jnp.einsum("bhte,hpe->bhtp", q_v, r), m)
        elif self.rel_pos == "table":
            dist = np.clip(m + np.arange(t)[:, None] - np.arange(k_len)[None, :], 0, m)
            phi = jnp.asarray(sinusoid_embedding(dist.reshape(-1), d).reshape(t, k_len, d))
            r = jnp.einsum("tkd,dhe->htke", phi, w_r)
            position = jnp.einsum("bhte,htke->bhtk", q_v, r)
        else:
            raise ValueError(f"rel_pos must be 'shift' or 'table', got {self.rel_pos!r}")
        scores = content + position + bias
        # Softmax with the normalisation applied after the value product ((B, H, T, d_k)
        # divisions instead of (B, H, T, K)).
        e = jnp.exp(scores - jax.lax.stop_gradient(jnp.max(scores, axis=-1, keepdims=True)))
        out = jnp.einsum("bhtk,bhke->bhte", e, values) / jnp.sum(e, axis=-1, keepdims=True)
        return jnp.einsum("bhte,hed->btd", out, w_o)


class GTrXLLayer(nn.Module):
    """One GTrXL layer (thesis 003, Eq. 2.20).

    ``e: (B, T, D)`` is the layer's input, ``memory: (B, M, D)`` its input at the ``M`` steps
    before the segment; attends over ``[sg(M), E]`` and returns ``(out: (B, T, D), next
    memory: (B, M, D))``, the last ``M`` rows of ``[M, E]``. The (carry, per-layer input) ->
    (carry, per-layer output) signature is what :func:`flax.linen.scan` scans over layers.
    """

    num_heads: int
    mlp_ratio: int
    memory_len: int
    gate_bias: float = 2.0
    rel_pos: RelPos = "shift"

    @nn.compact
    def __call__(self, e: jax.Array, memory: jax.Array, bias: jax.Array
                 ) -> tuple[jax.Array, jax.Array]:
        d, t = e.shape[-1], e.shape[1]
        ctx = jnp.concatenate([memory, e], axis=1)
        h = nn.LayerNorm(name="ln_attn")(ctx)
        y_hat = RelMultiHeadAttention(self.num_heads, self.memory_len, self.rel_pos, name="mha")(
            h, bias
        )
        y_bar = GRUGate(self.gate_bias, name="gate_mha")(e, nn.relu(y_hat))
        ff = nn.LayerNorm(name="ln_mlp")(y_bar)
        ff = nn.Dense(d, name="mlp_out")(nn.relu(nn.Dense(self.mlp_ratio * d, name="mlp_in")(ff)))
        return GRUGate(self.gate_bias, name="gate_mlp")(y_bar, ff), ctx[:, t:]


SCANNED_LAYERS = "layers"
"""Name of the scanned layer stack in the params: ``params[...]["layers"]`` holds every
layer's parameters stacked on a leading axis of size ``num_layers``."""


def _is_gtrxl(tree: dict[str, Any], keys: list[str]) -> bool:
    return "embed" in tree and all(k in tree for k in keys)


def _map_gtrxl_dicts(tree: Any, convert: Any, keys: list[str]) -> Any:
    """``tree`` with ``convert`` applied to every dict holding a GTrXL's params (an ``embed``
    entry beside ``keys``), recursing through dicts, lists, tuples and NamedTuples."""
    if isinstance(tree, dict):
        out = {k: _map_gtrxl_dicts(v, convert, keys) for k, v in tree.items()}
        return convert(out) if _is_gtrxl(out, keys) else out
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):  # NamedTuple (optax states)
        return type(tree)(*(_map_gtrxl_dicts(v, convert, keys) for v in tree))
    if isinstance(tree, (list, tuple)):
        return type(tree)(_map_gtrxl_dicts(v, convert, keys) for v in tree)
    return tree


def has_scanned_layers(tree: Any) -> bool:
    """Whether a GTrXL's params in ``tree`` are in the scanned layout (``layers``)."""
    found = []

    def mark(d: dict[str, Any]) -> dict[str, Any]:
        found.append(True)
        return d

    _map_gtrxl_dicts(tree, mark, [SCANNED_LAYERS])
    return bool(found)


def stack_layer_params(tree: Any, num_layers: int) -> Any:
    """Per-layer GTrXL parameters (``layer_0`` ... ``layer_{L-1}``, the loop layout) stacked
    into the scanned layout (``layers``, a leading layer axis), wherever a GTrXL's params sit
    in ``tree``: the params, their target copy, optimiser moments that mirror them (a
    checkpoint of one layout read by a model of the other: ``VMPOTrainer.upgrade_checkpoint_arrays``)."""
    names = [f"layer_{i}" for i in range(num_layers)]

    def convert(d: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in d.items() if k not in names}
        out[SCANNED_LAYERS] = jax.tree.map(lambda *xs: jnp.stack(xs), *[d[n] for n in names])
        return out

    return _map_gtrxl_dicts(tree, convert, names)


def unstack_layer_params(tree: Any, num_layers: int) -> Any:
    """The inverse of :func:`stack_layer_params`: scanned ``layers`` split into ``layer_i``."""

    def convert(d: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in d.items() if k != SCANNED_LAYERS}
        for i in range(num_layers):
            out[f"layer_{i}"] = jax.tree.map(lambda x, i=i: x[i], d[SCANNED_LAYERS])
        return out

    return _map_gtrxl_dicts(tree, convert, [SCANNED_LAYERS])


class GTrXL(nn.Module):
    """Gated Transformer-XL over segments with per-layer memory (thesis 003, Eq. 2.18-2.20).

    The defaults are the thesis' Meta-World model (App. C): 6 layers, ``d_model`` 64, 4 heads,
    feed-forward ``4 × d_model`` ReLU, gate bias 2, memory 64, LayerNorm on the observations.

    ``apply(params, x, memory, memory_valid, resets)``:

    * ``x: (B, T, d_in)`` inputs; ``resets: (B, T)`` bool, True at the first step of an episode.
    * ``memory: (L, B, M, D)``, the input of each layer at the last ``M`` steps before the
      segment (oldest first); ``memory_valid: (B, M)`` bool. Start from :meth:`initial_memory`.
    * returns ``(out: (B, T, D), new_memory: (L, B, M, D), new_memory_valid: (B, M))``, the
      memory for the next segment (stop-gradiented).

    :meth:`step` is the same computation for one step (``T = 1``), which is all an actor
    needs: feeding a sequence step by step equals feeding it as segments.
    """

    num_layers: int = 6
    d_model: int = 64
    num_heads: int = 4
    mlp_ratio: int = 4
    memory_len: int = 64
    gate_bias: float = 2.0
    input_layer_norm: bool = True
    """LayerNorm on the raw inputs before the input projection (thesis 003 App. C)."""
    rel_pos: RelPos = "shift"
    """Relative-position formulation: ``"shift"`` (skewed scores) or ``"table"``."""
    scan_layers: bool = False
    """True: the layers under :func:`flax.linen.scan` (params stacked under ``layers``, one
    layer body compiled); False (default): a Python loop of ``layer_0`` ... Both compute the
    same function (tested); :func:`stack_layer_params` / :func:`unstack_layer_params` convert
    the params. The loop is the default because it is faster here: the scanned update takes
    1.11x the loop's time on XLA:CPU (benchmarks/results/gtrxl_throughput.json,
    ``scan_over_loop_paired_median``)."""

    @property
    def context_length(self) -> int:
        """How far back an output can see: ``num_layers × memory_len`` steps. Each layer's
        step ``t`` attends to its input at ``t − M … t`` (the sliding window above), so the
        output at ``t`` depends on the network's input at ``t − L·M`` and on nothing earlier
        (tested). An instruction shown more than this many steps before a trial step cannot
        reach that step's action (thesis 003's App. C model: 6 × 64 = 384 steps; the small
        ``-quick`` / ML1 core: 2 × 64 = 128, about half a 250-step Meta-World trial)."""
        return self.num_layers * self.memory_len

    def initial_memory(self, batch: int) -> tuple[jax.Array, jax.Array]:
        """Empty memory: ``(zeros (L, B, M, D), all-False (B, M))``. Needs no params."""
        shape = (self.num_layers, batch, self.memory_len, self.d_model)
        return jnp.zeros(shape, jnp.float32), jnp.zeros((batch, self.memory_len), bool)

    @nn.compact
    def __call__(
        self, x: jax.Array, memory: jax.Array, memory_valid: jax.Array, resets: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        if self.d_model % self.num_heads:
            raise ValueError(f"d_model {self.d_model} not divisible by {self.num_heads} heads")
        mask, new_valid = attention_mask(memory_valid, resets, self.memory_len)
        bias = jnp.where(mask, 0.0, _NEG)[:, None]  # (B, 1, T, K), shared by all layers
        memory = jax.lax.stop_gradient(jnp.where(memory_valid[None, :, :, None], memory, 0.0))
        if self.input_layer_norm:
            x = nn.LayerNorm(name="ln_in")(x)
        e = nn.Dense(self.d_model, name="embed")(x)
        layer = (self.num_heads, self.mlp_ratio, self.memory_len, self.gate_bias, self.rel_pos)
        if self.scan_layers:  # one layer body, scanned over the stacked params
            stack = nn.scan(GTrXLLayer, variable_axes={"params": 0}, split_rngs={"params": True},
                            in_axes=(0, nn.broadcast), length=self.num_layers)
            e, new_memory = stack(*layer, name=SCANNED_LAYERS)(e, memory, bias)
        else:
            per_layer = []
            for i in range(self.num_layers):
                e, m_i = GTrXLLayer(*layer, name=f"layer_{i}")(e, memory[i], bias)
                per_layer.append(m_i)
            new_memory = jnp.stack(per_layer)
        new_memory = jnp.where(new_valid[None, :, :, None], new_memory, 0.0)
        return e, jax.lax.stop_gradient(new_memory), new_valid

    def step(
        self, x: jax.Array, memory: jax.Array, memory_valid: jax.Array, reset: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """One acting step on the cached memory: ``x: (B, d_in)``, ``reset: (B,)`` bool.

        Returns ``(out: (B, D), new_memory: (L, B, M, D), new_memory_valid: (B, M))``; costs one
        query against ``M + 1`` keys per layer (nothing is recomputed).
        """
        out, memory, memory_valid = self(x[:, None], memory, memory_valid, reset[:, None])
        return out[:, 0], memory, memory_valid

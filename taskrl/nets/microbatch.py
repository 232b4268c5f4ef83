"""A network's forward pass and parameter gradients over a batch taken in ``k`` micro-batches.

The learner of V-MPO (``learner_microbatches``) uses it for the memory core: the loss couples
the whole batch (the top-half E-step, thesis 003 Eq. 2.6-2.8), so the core's features are
computed chunk by chunk without gradient (:func:`chunked_apply`), the loss and its gradient
with respect to the features are taken on the whole batch, and the features' cotangents are
pulled back through the core chunk by chunk (:func:`chunked_vjp`, recomputing each chunk's
forward pass). The result is the full-batch gradient (summation order aside); what changes is
that XLA works on ``B / k`` rows at a time, which on CPU keeps the GTrXL's (B, H, T, M + T)
score tensors small (``benchmarks/gtrxl_throughput.py`` measures it).

``axes``: for each argument a pytree (or one int for all leaves) of the batch axis of each
leaf, e.g. ``GTrXLState(1, 0)`` for the GTrXL memory ``(L, B, M, D)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp


def _leaf_axes(tree: Any, axes: Any) -> Any:
    if isinstance(axes, int):
        return jax.tree_util.tree_map(lambda _: axes, tree)
    return axes


def split_batch(tree: Any, axes: Any, k: int) -> Any:
    """Each leaf ``x`` with batch axis ``a`` of size B → ``(k, …)`` with the chunk's rows at
    ``a`` of each ``x[j]`` (chunk j = rows ``j·B/k … (j+1)·B/k − 1``). B must divide by k."""

    def one(x: jax.Array, a: int) -> jax.Array:
        b = x.shape[a]
        if b % k:
            raise ValueError(f"batch of {b} does not split into {k} micro-batches; "
                             "choose learner_microbatches dividing the batch size")
        x = jnp.moveaxis(x, a, 0).reshape(k, b // k, *x.shape[:a], *x.shape[a + 1:])
        return jnp.moveaxis(x, 1, a + 1)

    return jax.tree_util.tree_map(one, tree, _leaf_axes(tree, axes))


def merge_batch(tree: Any) -> Any:
    """Inverse of :func:`split_batch` for batch-first leaves ``(k, B/k, …)`` → ``(B, …)``."""
    return jax.tree_util.tree_map(lambda x: x.reshape(x.shape[0] * x.shape[1], *x.shape[2:]),
                                  tree)


def chunked_apply(fn: Callable[..., Any], params: Any, args: tuple[Any, ...],
                  axes: tuple[Any, ...], k: int) -> Any:
    """``fn(params, *args)`` (outputs batch-first) computed over ``k`` micro-batches in turn."""
    chunks = tuple(split_batch(a, ax, k) for a, ax in zip(args, axes, strict=True))
    return merge_batch(jax.lax.map(lambda ch: fn(params, *ch), chunks))


def chunked_vjp(fn: Callable[..., Any], params: Any, args: tuple[Any, ...],
                axes: tuple[Any, ...], cotangent: Any, k: int) -> Any:
    """The gradient Σ_j J_j(params)ᵀ c_j of ``fn(params, *args)`` (outputs batch-first) for the
    output cotangent ``cotangent``: each micro-batch's forward pass is recomputed and pulled
    back in turn (``lax.scan``), the parameter gradients summed."""
    chunks = tuple(split_batch(a, ax, k) for a, ax in zip(args, axes, strict=True))
    cots = split_batch(cotangent, 0, k)

    def body(acc: Any, x: tuple[Any, Any]) -> tuple[Any, None]:
        ch, cot = x
        _, pull = jax.vjp(lambda p: fn(p, *ch), params)
        return jax.tree_util.tree_map(jnp.add, acc, pull(cot)[0]), None

    zero = jax.tree_util.tree_map(jnp.zeros_like, params)
    grads, _ = jax.lax.scan(body, zero, (chunks, cots))
    return grads

"""Agent state pytrees ↔ flat lists of numpy arrays (checkpoints hold arrays, never pickle)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def state_to_leaves(state: Any) -> list[np.ndarray]:
    """The leaves of ``state`` in pytree order, as numpy arrays."""
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]


def state_from_leaves(template: Any, leaves: list[np.ndarray]) -> Any:
    """Rebuild a pytree shaped like ``template`` from :func:`state_to_leaves` output.

    Raises ``ValueError`` when the count or a shape does not match (a checkpoint of another
    agent or configuration)."""
    ref, treedef = jax.tree_util.tree_flatten(template)
    if len(leaves) != len(ref):
        raise ValueError(f"checkpoint has {len(leaves)} agent arrays, expected {len(ref)}")
    for got, want in zip(leaves, ref, strict=True):
        if got.shape != want.shape:
            raise ValueError(f"checkpoint array shape {got.shape} != expected {want.shape}")
    return jax.tree_util.tree_unflatten(
        treedef, [jnp.asarray(x, dtype=w.dtype) for x, w in zip(leaves, ref, strict=True)]
    )

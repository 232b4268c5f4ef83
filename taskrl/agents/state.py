"""Agent state pytrees ↔ flat lists of numpy arrays (checkpoints hold arrays, never pickle)."""

from __future__ import annotations

import copy
from collections.abc import Callable, Hashable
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


INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}
"""XLA options for functions that run once: parameter initialisation is a chain of small
threefry / truncated-normal computations whose optimised compile (about 0.7 s each on 2 CPU
cores) costs more than running them unoptimised; level 0 compiles a 1-layer GTrXL's init in
2.0 s instead of 4.2 s (op by op, eagerly: 9.7 s). The values may differ from the optimised
program's in the last bit (float reassociation), never more."""


def jit_init(fn: Any) -> Any:
    """``jax.jit`` of a state initialiser ``fn(seed) -> state`` (or any function called once
    per agent), compiled at XLA optimisation level 0 (:data:`INIT_COMPILER_OPTIONS`): one
    compile for the whole initial state instead of one per eager operation."""
    return jax.jit(fn, compiler_options=INIT_COMPILER_OPTIONS)


_SHARED: dict[tuple[Any, ...], tuple[Any, ...]] = {}


def shared_functions(agent: Any, key: Hashable,
                     build: Callable[[Any], tuple[Any, ...]]) -> tuple[Any, ...]:
    """The jitted functions of every agent of ``agent``'s class with settings ``key``:
    ``build(template)`` on first use (e.g. ``lambda t: (jax.jit(t._update_impl), ...)``), the
    cached tuple after, so a second agent in a process (a resumed run, a test's reference run,
    another seed of a vectorised group) neither traces nor compiles again. ``key`` must hold
    everything the functions read from the agent (dims, hyperparameters, networks).
    ``template`` is a shallow copy of the agent without its ``state`` attribute, so the cache
    keeps no agent's parameters alive (the functions take the state as an argument)."""
    full = (type(agent), key)
    if full not in _SHARED:
        template = copy.copy(agent)
        vars(template).pop("state", None)
        _SHARED[full] = build(template)
    return _SHARED[full]

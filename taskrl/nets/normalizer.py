"""Running observation normaliser (shared by the PPO and HiPPO agents).

The state is three arrays — mean, population variance and sample count — held in the agent's
state pytree, so it is checkpointed with the other state leaves (no pickle) and a resumed run
continues with exactly the same statistics. Updates use the parallel-variance merge of Chan et
al. (1979), so feeding a rollout in one batch or in pieces gives the same statistics (up to
float rounding), and from the empty state one update is exactly the batch mean / variance.

Observations are normalised as clip((o − mean) / sqrt(var + 1e-8), ±clip), as rllab's
``normalize_obs`` and the OpenAI-baselines ``VecNormalize`` do (the HiPPO originals,
docs/originals.md "HiPPO"; SB3's MuJoCo settings).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

NORM_EPS = 1e-8
"""Added to the variance before the square root."""


class ObsNormState(NamedTuple):
    """Running mean / (population) variance of observations over ``count`` samples."""

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_obs_norm(obs_dim: int) -> ObsNormState:
    """The empty state: mean 0, variance 1 (identity transform before any update), count 0."""
    return ObsNormState(jnp.zeros(obs_dim), jnp.ones(obs_dim), jnp.zeros(()))


def update_obs_norm(norm: ObsNormState, obs: jax.Array) -> ObsNormState:
    """Merge the statistics of ``obs (..., d)`` (any leading axes) into ``norm`` (Chan et al.'s
    parallel update); from an empty state this is exactly the batch mean / variance."""
    x = jnp.reshape(obs, (-1, obs.shape[-1])).astype(jnp.float32)
    n = jnp.asarray(x.shape[0], jnp.float32)
    b_mean, b_var = jnp.mean(x, axis=0), jnp.var(x, axis=0)
    total = norm.count + n
    delta = b_mean - norm.mean
    mean = norm.mean + delta * n / total
    m2 = norm.var * norm.count + b_var * n + delta**2 * norm.count * n / total
    return ObsNormState(mean, m2 / total, total)


def apply_obs_norm(norm: ObsNormState, obs: jax.Array, clip: float) -> jax.Array:
    """clip((o − mean) / sqrt(var + 1e-8), ±clip) for ``obs (..., d)``."""
    return jnp.clip((obs - norm.mean) / jnp.sqrt(norm.var + NORM_EPS), -clip, clip)


def maybe_normalize(norm: ObsNormState, obs: jax.Array, enabled: bool, clip: float) -> jax.Array:
    """:func:`apply_obs_norm` when ``enabled`` (a Python bool: decided at trace time), else
    ``obs`` unchanged — the agents' ``normalize_obs`` / ``obs_clip`` settings."""
    return apply_obs_norm(norm, obs, clip) if enabled else obs

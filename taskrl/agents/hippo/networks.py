"""HiPPO networks (docs/originals.md "HiPPO"), Flax linen, tanh hidden layers throughout.

* :class:`Manager` — categorical MLP (32, 32) over the full observation plus time-remaining,
  returning logits over the n skills.
* :class:`SkillPolicy` — **one** Gaussian MLP (64, 64) shared by all skills, over the
  robot-only observation plus time-remaining joined bilinearly with the one-hot skill,
  input ``[o, z, vec(o ⊗ z)]``; state-independent log-std per action dimension, initial std 1
  (it is :class:`taskrl.agents.ppo.networks.GaussianPolicy` on the bilinear features).
* :class:`LatentBaseline` — b(s, z), an MLP (32, 32) on ``[vec(o ⊗ z), o, z]``.

Order of vec(o ⊗ z): row-major over the outer product ``o[:, None] * z[None, :]``, i.e.
entry ``i · n + j`` is ``o_i z_j`` (index i of the observation outer, j of the skill inner).
With a one-hot z = e_k this is o copied into block k (entries ``k, n + k, 2n + k, …``) and
zeros elsewhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from taskrl.agents.ppo.networks import GaussianPolicy, ValueNet
from taskrl.nets.mlp import MLP


def outer_features(o: jax.Array, z: jax.Array) -> jax.Array:
    """vec(o ⊗ z): ``o (..., d)``, ``z (..., n)`` → ``(..., d · n)``, entry ``i·n + j`` =
    ``o_i z_j``. Leading axes broadcast."""
    o, z = jnp.asarray(o), jnp.asarray(z)
    lead = jnp.broadcast_shapes(o.shape[:-1], z.shape[:-1])
    outer = o[..., :, None] * z[..., None, :]
    return jnp.broadcast_to(outer, (*lead, *outer.shape[-2:])).reshape(
        *lead, o.shape[-1] * z.shape[-1]
    )


def _broadcast_cat(*xs: jax.Array) -> jax.Array:
    lead = jnp.broadcast_shapes(*(x.shape[:-1] for x in xs))
    return jnp.concatenate([jnp.broadcast_to(x, (*lead, x.shape[-1])) for x in xs], axis=-1)


def bilinear_features(o: jax.Array, z_onehot: jax.Array) -> jax.Array:
    """The skill input ``[o, z, vec(o ⊗ z)]``: ``(..., d)``, ``(..., n)`` → ``(..., d + n + d·n)``."""
    o, z = jnp.asarray(o), jnp.asarray(z_onehot, jnp.asarray(o).dtype)
    return _broadcast_cat(o, z, outer_features(o, z))


def baseline_features(o: jax.Array, z_onehot: jax.Array) -> jax.Array:
    """The baseline input ``[vec(o ⊗ z), o, z]``: ``(..., d + n + d·n)`` like
    :func:`bilinear_features` but with the outer-product block first (docs/originals.md)."""
    o, z = jnp.asarray(o), jnp.asarray(z_onehot, jnp.asarray(o).dtype)
    return _broadcast_cat(outer_features(o, z), o, z)


def with_time(obs: jax.Array, time_remaining: jax.Array) -> jax.Array:
    """``[obs, time_remaining]``: ``(..., d)``, ``(...)`` → ``(..., d + 1)``."""
    obs = jnp.asarray(obs)
    return _broadcast_cat(obs, jnp.asarray(time_remaining, obs.dtype)[..., None])


class Manager(nn.Module):
    """π_h(z | s): ``obs (..., d)`` (full observation), ``time_remaining (...)`` → skill
    logits ``(..., n_skills)``; the MLP sees ``[obs, time_remaining]``."""

    n_skills: int
    hidden: Sequence[int] = (32, 32)

    @nn.compact
    def __call__(self, obs: jax.Array, time_remaining: jax.Array) -> jax.Array:
        return MLP(self.hidden, self.n_skills, activation=nn.tanh)(
            with_time(obs, time_remaining)
        )


class SkillPolicy(nn.Module):
    """π_l(a | s, z): ``robot_obs (..., d)``, ``time_remaining (...)``, ``z_onehot (..., n)``
    → ``(mean, log_std)``, both ``(..., act_dim)``. With ``o = [robot_obs, time_remaining]``
    the Gaussian MLP's input is ``bilinear_features(o, z)``; the log-std is one learned vector
    (state- and skill-independent), initialised to ``init_log_std`` (0 ⇒ std 1)."""

    act_dim: int
    hidden: Sequence[int] = (64, 64)
    init_log_std: float = 0.0

    @nn.compact
    def __call__(
        self, robot_obs: jax.Array, time_remaining: jax.Array, z_onehot: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        x = bilinear_features(with_time(robot_obs, time_remaining), z_onehot)
        return GaussianPolicy(self.hidden, self.act_dim, self.init_log_std)(x)


class LatentBaseline(nn.Module):
    """b(s, z): ``obs (..., d)``, ``z_onehot (..., n)`` → ``(...)``, a tanh MLP on
    ``baseline_features(obs, z) = [vec(obs ⊗ z), obs, z]``. ``obs`` is whatever the caller
    conditions the baseline on (e.g. the full observation plus time-remaining, see
    :func:`with_time`)."""

    hidden: Sequence[int] = (32, 32)

    @nn.compact
    def __call__(self, obs: jax.Array, z_onehot: jax.Array) -> jax.Array:
        return ValueNet(self.hidden)(baseline_features(obs, z_onehot))

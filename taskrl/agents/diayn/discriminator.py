"""DIAYN's skill discriminator q_φ(z | s) (Eysenbach et al. 2019, Eq. 2 and Algorithm 1).

With a uniform skill prior p(z) = 1/n the pseudo-reward of a transition into s' under skill z is

    r_z(s') = log q_φ(z | s') − log p(z) = log q_φ(z | s') + log n,

(≤ log n; 0 where q is at chance), and φ maximises E[log q_φ(z | s')] (cross-entropy on the
visited (s', z) pairs). q is an MLP (ReLU) on features of s' — the robot-only observation or
the ground-truth position (:class:`taskrl.config.DIAYNConfig`'s ``disc_input``) — standardised by
a running normaliser kept in the discriminator's state (checkpointed with it). Everything is
jitted once per shapes and settings for every instance (``shared_functions``); randomness comes
from the state's PRNG key, so training is reproducible and resumable.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.state import jit_init, shared_functions, state_from_leaves, state_to_leaves
from taskrl.nets.mlp import MLP
from taskrl.nets.normalizer import ObsNormState, apply_obs_norm, init_obs_norm, update_obs_norm


class DiscriminatorState(NamedTuple):
    params: Any
    opt_state: Any
    norm: ObsNormState
    key: jax.Array


class Discriminator:
    """q_φ(z | features) over ``n_skills`` skills; ``features (..., feat_dim)``."""

    def __init__(self, feat_dim: int, n_skills: int, hidden: Sequence[int], lr: float,
                 seed: int, clip: float = 10.0) -> None:
        self.feat_dim, self.n_skills, self.clip = feat_dim, n_skills, clip
        self.net = MLP(tuple(hidden), n_skills)
        self.opt = optax.adam(lr)
        init, self._reward, self._update = shared_functions(
            self, (feat_dim, n_skills, tuple(hidden), lr, clip), lambda t: (
                jit_init(t._init_state), jax.jit(t._reward_impl),
                jax.jit(t._update_impl, static_argnums=(3, 4))))
        self.state = init(seed)

    def _init_state(self, seed: jax.Array) -> DiscriminatorState:
        key, k_init = jax.random.split(jax.random.PRNGKey(seed))
        params = self.net.init(k_init, jnp.zeros((1, self.feat_dim)))
        return DiscriminatorState(params, self.opt.init(params), init_obs_norm(self.feat_dim),
                                  key)

    # ---- state ------------------------------------------------------------------------
    def state_leaves(self) -> list[np.ndarray]:
        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        self.state = state_from_leaves(self.state, leaves)

    # ---- q(z|s) -----------------------------------------------------------------------
    def _logits(self, params, norm, feats):
        return self.net.apply(params, apply_obs_norm(norm, feats, self.clip))

    def _reward_impl(self, state: DiscriminatorState, feats, z):
        logp = jax.nn.log_softmax(self._logits(state.params, state.norm, feats), axis=-1)
        logq = jnp.take_along_axis(logp, z[..., None].astype(jnp.int32), axis=-1)[..., 0]
        correct = jnp.argmax(logp, axis=-1) == z
        return logq + jnp.log(self.n_skills), correct

    def reward(self, feats: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(log q(z|s') − log p(z), q's argmax == z)`` for ``feats (..., d)``, ``z (...)``."""
        r, correct = self._reward(self.state, jnp.asarray(feats, jnp.float32), jnp.asarray(z))
        return np.asarray(r, np.float32), np.asarray(correct)

    # ---- learning ---------------------------------------------------------------------
    def _update_impl(self, state: DiscriminatorState, feats, z, n_updates: int,
                     batch_size: int):
        norm = update_obs_norm(state.norm, feats)
        key, k = jax.random.split(state.key)
        idx = jax.random.randint(k, (n_updates, batch_size), 0, feats.shape[0])

        def loss_fn(params, i):
            logp = jax.nn.log_softmax(self._logits(params, norm, feats[i]), axis=-1)
            picked = jnp.take_along_axis(logp, z[i][:, None].astype(jnp.int32), axis=-1)
            return -jnp.mean(picked), jnp.mean(jnp.argmax(logp, -1) == z[i])

        def step(carry, i):
            params, opt_state = carry
            (loss, acc), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, i)
            upd, opt_state = self.opt.update(grads, opt_state, params)
            return (optax.apply_updates(params, upd), opt_state), (loss, acc)

        (params, opt_state), (loss, acc) = jax.lax.scan(
            step, (state.params, state.opt_state), idx)
        metrics = {"disc_loss": jnp.mean(loss), "disc_train_accuracy": jnp.mean(acc)}
        return DiscriminatorState(params, opt_state, norm, key), metrics

    def update(self, feats: np.ndarray, z: np.ndarray, n_updates: int,
               batch_size: int) -> dict[str, float]:
        """Merge ``feats (B, d)`` into the normaliser, then ``n_updates`` Adam steps on the
        cross-entropy −log q(z|s) of minibatches of ``batch_size`` drawn from ``(feats, z)``."""
        self.state, metrics = self._update(self.state, jnp.asarray(feats, jnp.float32),
                                           jnp.asarray(z, jnp.int32), n_updates, batch_size)
        return {k: float(v) for k, v in metrics.items()}

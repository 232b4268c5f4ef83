"""Multi-task SAC agent: policy and twin Q conditioned on z (thesis 001 §3.3).

The whole update (critic, actor, temperature, Polyak target) is one jitted function, and
``update_many`` runs a stack of minibatches through it with ``lax.scan`` in a single call.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.offpolicy import JittedOffPolicyAgent
from taskrl.agents.sac.hyperparams import SACHyperparams
from taskrl.agents.sac.losses import actor_loss, critic_loss, temperature_loss
from taskrl.agents.sac.networks import Policy, TwinQ, sample_tanh_gaussian
from taskrl.agents.state import shared_functions
from taskrl.distributions import tanh_gaussian_log_prob


class SACState(NamedTuple):
    actor: Any
    critic: Any
    target_critic: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    key: jax.Array
    updates: jax.Array


class SACAgent(JittedOffPolicyAgent):
    """``act``, ``update``/``update_many``, ``value`` and a checkpointable ``state``."""

    def __init__(self, obs_dim: int, act_dim: int, task_dim: int, hp: SACHyperparams, seed: int):
        self.obs_dim, self.act_dim, self.task_dim, self.hp = obs_dim, act_dim, task_dim, hp
        self.target_entropy = (-float(act_dim) if hp.target_entropy is None
                               else float(hp.target_entropy))
        dtype = hp.compute_dtype()
        self.policy = Policy(hp.hidden, act_dim, hp.init_scheme(), dtype)
        self.q = TwinQ(hp.hidden, hp.init_scheme(), dtype)
        self.opt = optax.adam(hp.lr)
        self._setup((obs_dim, act_dim, task_dim, hp), seed)
        (self._entropy_bonus,) = shared_functions(
            self, (obs_dim, act_dim, task_dim, hp, "entropy_bonus"),
            lambda t: (jax.jit(t._entropy_bonus_impl),))

    # ---- state ------------------------------------------------------------------------
    def _init_state(self, seed: int) -> SACState:
        key = jax.random.PRNGKey(seed)
        key, k_pi, k_q = jax.random.split(key, 3)
        o = jnp.zeros((1, self.obs_dim))
        z = jnp.zeros((1, self.task_dim))
        a = jnp.zeros((1, self.act_dim))
        actor = self.policy.init(k_pi, o, z)
        critic = self.q.init(k_q, o, z, a)
        log_alpha = jnp.asarray(np.log(self.hp.init_alpha), jnp.float32)
        return SACState(
            actor=actor, critic=critic, target_critic=critic, log_alpha=log_alpha,
            actor_opt=self.opt.init(actor), critic_opt=self.opt.init(critic),
            alpha_opt=self.opt.init(log_alpha), key=key, updates=jnp.zeros((), jnp.int32),
        )

    # ---- acting -----------------------------------------------------------------------
    def act(
        self, obs: np.ndarray, task: np.ndarray, rng: np.random.Generator | None = None,
        deterministic: bool = False,
    ) -> np.ndarray:
        """a ~ π(·|s, z), or tanh(mean) when ``deterministic``. ``obs: (B, obs_dim)`` or 1-D."""
        return self.act_from(self._policy_out(self.state.actor, obs, task), rng, deterministic)

    def act_from(self, outputs: Any, rng: np.random.Generator | None = None,
                 deterministic: bool = False) -> np.ndarray:
        """The action from the policy network's ``(mean, log_std)`` (:meth:`act` without the
        network call; the vectorised trainer computes the outputs of every seed at once)."""
        mean, log_std = np.asarray(outputs[0]), np.asarray(outputs[1])
        if deterministic:
            return np.tanh(mean)
        if rng is None:
            raise ValueError("stochastic act() needs a numpy Generator")
        return np.tanh(mean + np.exp(log_std) * rng.standard_normal(mean.shape)).astype(np.float32)

    def value(self, obs: np.ndarray, task: np.ndarray) -> np.ndarray:
        """V(s, z) = min(Q1, Q2)(s, π_det(s, z), z) (thesis 001, Eq. 3.8). ``(B,)``."""
        return np.asarray(self._value(self.state, obs, task))

    def _value_impl(self, state: SACState, obs: jax.Array, task: jax.Array) -> jax.Array:
        mean, _ = self.policy.apply(state.actor, obs, task)
        return jnp.min(self.q.apply(state.critic, obs, task, jnp.tanh(mean)), axis=0)

    def entropy_bonus(self, obs: np.ndarray, task: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """−α log π(a|s, z) for each row: the soft-value term that SAC's critic target adds at
        every step after the first (Haarnoja et al. 2018; :func:`critic_loss`), which a
        Monte-Carlo estimate of :meth:`value` needs besides the rewards. ``(B,)``."""
        return np.asarray(self._entropy_bonus(self.state, obs, task, actions))

    def _entropy_bonus_impl(self, state: SACState, obs: jax.Array, task: jax.Array,
                            actions: jax.Array) -> jax.Array:
        mean, log_std = self.policy.apply(state.actor, obs, task)
        logp = tanh_gaussian_log_prob(actions, mean, log_std,
                                      logdet_eps=self.hp.tanh_logdet_eps)
        return -jnp.exp(state.log_alpha) * logp

    # ---- learning ---------------------------------------------------------------------
    def _update_many_impl(self, state: SACState, batches: dict[str, jax.Array]):
        state, metrics = jax.lax.scan(self._update_one, state, batches)
        return state, jax.tree_util.tree_map(jnp.mean, metrics)

    def _update_one(self, state: SACState, batch: dict[str, jax.Array]):
        hp = self.hp
        key, k_next, k_new = jax.random.split(state.key, 3)
        obs, z, act = batch["obs"], batch["tasks"], batch["actions"]
        alpha = jnp.exp(state.log_alpha)

        # Critic (soft Bellman backup with the target network).
        next_mean, next_log_std = self.policy.apply(state.actor, batch["next_obs"], z)
        next_a, next_logp = sample_tanh_gaussian(next_mean, next_log_std, k_next,
                                                 hp.tanh_logdet_eps)
        next_q = self.q.apply(state.target_critic, batch["next_obs"], z, next_a)

        def q_loss_fn(critic):
            q = self.q.apply(critic, obs, z, act)
            return critic_loss(
                q, batch["rewards"], batch["terminated"], next_q, next_logp, alpha, hp.gamma
            )

        (q_loss, q_info), q_grads = jax.value_and_grad(q_loss_fn, has_aux=True)(state.critic)
        q_updates, critic_opt = self.opt.update(q_grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, q_updates)

        # Actor (reparameterised, against the current critic before this step's update).
        def pi_loss_fn(actor):
            mean, log_std = self.policy.apply(actor, obs, z)
            a_new, logp = sample_tanh_gaussian(mean, log_std, k_new, hp.tanh_logdet_eps)
            q_new = self.q.apply(state.critic, obs, z, a_new)
            return actor_loss(q_new, logp, alpha), logp

        (pi_loss, logp), pi_grads = jax.value_and_grad(pi_loss_fn, has_aux=True)(state.actor)
        pi_updates, actor_opt = self.opt.update(pi_grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, pi_updates)

        # Temperature.
        a_loss, a_grad = jax.value_and_grad(temperature_loss)(
            state.log_alpha, logp, self.target_entropy
        )
        a_updates, alpha_opt = self.opt.update(a_grad, state.alpha_opt, state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, a_updates)

        target = optax.incremental_update(critic, state.target_critic, hp.tau)
        new_state = SACState(
            actor=actor, critic=critic, target_critic=target, log_alpha=log_alpha,
            actor_opt=actor_opt, critic_opt=critic_opt, alpha_opt=alpha_opt, key=key,
            updates=state.updates + 1,
        )
        metrics = {
            "q_loss": q_loss, "q_mean": q_info["q_mean"], "policy_loss": pi_loss,
            "alpha_loss": a_loss, "alpha": alpha, "entropy": -jnp.mean(logp),
        }
        return new_state, metrics



"""Multi-task TD3 agent (Fujimoto et al. 2018): twin critics, target policy smoothing,
delayed actor and target updates; policy and critics conditioned on z.

Implements :class:`taskrl.agents.offpolicy.OffPolicyAgent`. As in SAC, a stack of minibatches
runs through one jitted ``lax.scan`` (``update_many``); the actor and the target networks move
on every ``policy_delay``-th critic update (``lax.cond`` inside the scan, so the delay counts
across calls and survives a checkpoint).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.offpolicy import JittedOffPolicyAgent
from taskrl.agents.td3.hyperparams import TD3Hyperparams
from taskrl.agents.td3.losses import actor_loss, critic_loss, smoothed_target_action
from taskrl.agents.td3.networks import DeterministicPolicy, TwinQ


class TD3State(NamedTuple):
    actor: Any
    critic: Any
    target_actor: Any
    target_critic: Any
    actor_opt: Any
    critic_opt: Any
    key: jax.Array
    updates: jax.Array


class TD3Agent(JittedOffPolicyAgent):
    """``act``, ``update`` / ``update_many``, ``value`` and a checkpointable ``state``."""

    stochastic_critic_policy = False

    def __init__(self, obs_dim: int, act_dim: int, task_dim: int, hp: TD3Hyperparams,
                 seed: int) -> None:
        self.obs_dim, self.act_dim, self.task_dim, self.hp = obs_dim, act_dim, task_dim, hp
        dtype = hp.compute_dtype()
        self.policy = DeterministicPolicy(hp.hidden, act_dim, hp.init_scheme(), dtype)
        self.q = TwinQ(hp.hidden, hp.init_scheme(), dtype)
        self.opt = optax.adam(hp.lr)
        self._setup((obs_dim, act_dim, task_dim, hp), seed)

    # ---- state ------------------------------------------------------------------------
    def _init_state(self, seed: int) -> TD3State:
        key, k_pi, k_q = jax.random.split(jax.random.PRNGKey(seed), 3)
        o, z = jnp.zeros((1, self.obs_dim)), jnp.zeros((1, self.task_dim))
        actor = self.policy.init(k_pi, o, z)
        critic = self.q.init(k_q, o, z, jnp.zeros((1, self.act_dim)))
        return TD3State(actor=actor, critic=critic, target_actor=actor, target_critic=critic,
                        actor_opt=self.opt.init(actor), critic_opt=self.opt.init(critic),
                        key=key, updates=jnp.zeros((), jnp.int32))

    # ---- acting -----------------------------------------------------------------------
    def act(self, obs: np.ndarray, task: np.ndarray, rng: np.random.Generator | None = None,
            deterministic: bool = False) -> np.ndarray:
        """clip(μ(s, z) + N(0, σ_explore²), −1, 1), or μ(s, z) when ``deterministic``."""
        return self.act_from(self._policy_out(self.state.actor, obs, task), rng, deterministic)

    def act_from(self, outputs: Any, rng: np.random.Generator | None = None,
                 deterministic: bool = False) -> np.ndarray:
        """The action from the policy network's μ(s, z) (:meth:`act` without the network
        call)."""
        mu = np.asarray(outputs)
        if deterministic:
            return mu
        if rng is None:
            raise ValueError("stochastic act() needs a numpy Generator")
        noise = self.hp.exploration_noise * rng.standard_normal(mu.shape)
        return np.clip(mu + noise, -1.0, 1.0).astype(np.float32)

    def value(self, obs: np.ndarray, task: np.ndarray) -> np.ndarray:
        """V(s, z) = min(Q1, Q2)(s, μ(s, z), z) (thesis 001, Eq. 3.8 with TD3's policy)."""
        return np.asarray(self._value(self.state, obs, task))

    def _value_impl(self, state: TD3State, obs: jax.Array, task: jax.Array) -> jax.Array:
        a = self.policy.apply(state.actor, obs, task)
        return jnp.min(self.q.apply(state.critic, obs, task, a), axis=0)

    # ---- learning ---------------------------------------------------------------------
    def _update_many_impl(self, state: TD3State, batches: dict[str, jax.Array]):
        state, m = jax.lax.scan(self._update_one, state, batches)
        n_actor = jnp.maximum(jnp.sum(m.pop("actor_updated")), 1.0)
        out = jax.tree_util.tree_map(jnp.mean, m)
        out["policy_loss"] = jnp.sum(m["policy_loss"]) / n_actor
        return state, out

    def _update_one(self, state: TD3State, batch: dict[str, jax.Array]):
        hp = self.hp
        key, k_noise = jax.random.split(state.key)
        obs, z, act = batch["obs"], batch["tasks"], batch["actions"]

        # Critic: clipped double-Q target with target policy smoothing.
        next_a = smoothed_target_action(self.policy.apply(state.target_actor, batch["next_obs"], z),
                                        k_noise, hp.policy_noise, hp.noise_clip)
        next_q = self.q.apply(state.target_critic, batch["next_obs"], z, next_a)

        def q_loss_fn(critic):
            q = self.q.apply(critic, obs, z, act)
            return critic_loss(q, batch["rewards"], batch["terminated"], next_q, hp.gamma)

        (q_loss, q_info), q_grads = jax.value_and_grad(q_loss_fn, has_aux=True)(state.critic)
        q_updates, critic_opt = self.opt.update(q_grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, q_updates)
        updates = state.updates + 1

        # Delayed actor update against the new critic, then both targets (Algorithm 1).
        def actor_step(_):
            def pi_loss_fn(actor):
                q1 = self.q.apply(critic, obs, z, self.policy.apply(actor, obs, z))[0]
                return actor_loss(q1)

            pi_loss, grads = jax.value_and_grad(pi_loss_fn)(state.actor)
            pi_updates, actor_opt = self.opt.update(grads, state.actor_opt, state.actor)
            actor = optax.apply_updates(state.actor, pi_updates)
            return (actor, actor_opt,
                    optax.incremental_update(actor, state.target_actor, hp.tau),
                    optax.incremental_update(critic, state.target_critic, hp.tau), pi_loss)

        def skip(_):
            return (state.actor, state.actor_opt, state.target_actor, state.target_critic,
                    jnp.zeros((), jnp.float32))

        due = updates % hp.policy_delay == 0
        actor, actor_opt, target_actor, target_critic, pi_loss = jax.lax.cond(
            due, actor_step, skip, None)
        new_state = TD3State(actor=actor, critic=critic, target_actor=target_actor,
                             target_critic=target_critic, actor_opt=actor_opt,
                             critic_opt=critic_opt, key=key, updates=updates)
        metrics = {"q_loss": q_loss, "q_mean": q_info["q_mean"], "policy_loss": pi_loss,
                   "actor_updated": due.astype(jnp.float32)}
        return new_state, metrics

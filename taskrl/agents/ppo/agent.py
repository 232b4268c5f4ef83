"""Flat PPO agent (the baseline of thesis 001 §2.5; settings from docs/originals.md "HiPPO").

``update(rollout)`` is one jitted call: GAE (λ = 1 by default) on the whole rollout, advantage
centring over the batch, then ``n_epochs`` × ``n_minibatches`` Adam steps on
−L^CLIP + c_V · value loss − c_H · entropy, as a ``lax.scan`` over epochs (each drawing a fresh
permutation with ``jax.random`` from the state's key) of a ``lax.scan`` over minibatches
(:func:`taskrl.agents.onpolicy.minibatch_epochs`, shared with HiPPO); finally the observation normaliser absorbs the rollout's observations (after the epochs, so
the ratios start at exactly 1: the rollout was collected with the old statistics).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.onpolicy import (
    bootstrap_truncated_rewards,
    minibatch_epochs,
    n_minibatches_for,
)
from taskrl.agents.ppo.hyperparams import PPOHyperparams
from taskrl.agents.ppo.losses import (
    clipped_surrogate_loss,
    gae,
    normalize_advantages,
    value_loss,
)
from taskrl.agents.ppo.networks import CategoricalPolicy, GaussianPolicy, ValueNet
from taskrl.agents.state import jit_init, shared_functions, state_from_leaves, state_to_leaves
from taskrl.distributions import (
    categorical_entropy,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_log_prob,
    gaussian_log_prob_from_noise,
    sample_categorical,
)
from taskrl.nets.normalizer import ObsNormState, init_obs_norm, maybe_normalize, update_obs_norm


class PPOState(NamedTuple):
    policy: Any
    value: Any
    opt_state: Any
    obs_norm: ObsNormState
    key: jax.Array
    updates: jax.Array


class PPOAgent:
    """``act`` / ``act_deterministic``, ``update(rollout)`` and a checkpointable ``state``.

    A rollout is a dict of time-major arrays from N envs over T steps: ``obs (T, N, d)`` (raw
    observations), ``actions (T, N, a)``, ``log_probs``, ``values``, ``rewards``, ``dones``
    (all ``(T, N)``; ``log_probs``/``values`` as returned by :meth:`act`; ``dones`` 1 when the
    episode ended after that step) and ``last_obs (N, d)``, the observation after the last
    step (its value bootstraps unfinished episodes). Optional time-limit keys (plan interface
    2): ``truncated (T, N)`` bool, the episode was cut by its time limit after step t, and
    ``final_obs (T, N, d)``, its last observation (anything finite elsewhere); at those steps
    the reward becomes r_t + γ V(final_obs_t) with the value parameters the update starts
    from, and ``dones`` stays 1 (:func:`taskrl.agents.onpolicy.bootstrap_truncated_rewards`).
    Without them a time limit is a termination (the old behaviour).

    With ``n_actions`` the policy is categorical over that many actions (a Discrete space):
    ``actions (T, N, 1)`` hold the action index as a float, the entropy and log-likelihood are
    the categorical ones and :meth:`act_deterministic` is the argmax.
    """

    def __init__(self, obs_dim: int, act_dim: int, hp: PPOHyperparams, seed: int,
                 n_actions: int | None = None) -> None:
        self.obs_dim, self.act_dim, self.hp = obs_dim, act_dim, hp
        self.n_actions = n_actions
        if n_actions is not None:
            if act_dim != 1:
                raise ValueError("a categorical policy acts with one action index (act_dim 1)")
            self.policy = CategoricalPolicy(hp.policy_hidden, n_actions, hp.ortho_init)
        else:
            self.policy = GaussianPolicy(hp.policy_hidden, act_dim, hp.init_log_std,
                                         hp.ortho_init)
        self.value_net = ValueNet(hp.value_hidden, hp.ortho_init)
        opt = optax.adam(hp.lr, eps=hp.adam_eps)
        if hp.max_grad_norm is not None:
            opt = optax.chain(optax.clip_by_global_norm(hp.max_grad_norm), opt)
        self.opt = opt
        init, self._forward, self._update = shared_functions(
            self, (obs_dim, act_dim, hp, n_actions), lambda t: (
                jit_init(t._init_state), jax.jit(t._forward_impl), jax.jit(t._update_impl)))
        self.state = init(seed)

    # ---- state ------------------------------------------------------------------------
    def _init_state(self, seed: int) -> PPOState:
        key = jax.random.PRNGKey(seed)
        key, k_pi, k_v = jax.random.split(key, 3)
        o = jnp.zeros((1, self.obs_dim))
        policy, value = self.policy.init(k_pi, o), self.value_net.init(k_v, o)
        return PPOState(
            policy=policy, value=value, opt_state=self.opt.init((policy, value)),
            obs_norm=init_obs_norm(self.obs_dim), key=key, updates=jnp.zeros((), jnp.int32),
        )

    def state_leaves(self) -> list[np.ndarray]:
        """The agent state as a flat list of arrays (for checkpoints; no pickle)."""
        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        self.state = state_from_leaves(self.state, leaves)

    # ---- acting -----------------------------------------------------------------------
    def _norm(self, norm: ObsNormState, obs: jax.Array) -> jax.Array:
        return maybe_normalize(norm, obs, self.hp.normalize_obs, self.hp.obs_clip)

    def _forward_impl(self, state: PPOState, obs: jax.Array):
        x = self._norm(state.obs_norm, obs)
        out = self.policy.apply(state.policy, x)
        if self.n_actions is not None:  # (logits, log-probabilities)
            out = (out, jax.nn.log_softmax(out, axis=-1))
        return (*out, self.value_net.apply(state.value, x))

    def act(
        self, obs: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """a ~ π(·|s) for ``obs (N, obs_dim)``: returns ``actions (N, act_dim)``,
        ``log_probs (N,)`` = log π(a|s) and ``values (N,)`` = V(s) (all float32)."""
        first, second, values = (np.asarray(x) for x in self._forward(self.state, obs))
        if self.n_actions is not None:  # first: logits, second: log-probabilities
            idx = sample_categorical(second, rng)
            log_probs = np.take_along_axis(second, idx[:, None], axis=-1)[:, 0]
            return (idx[:, None].astype(np.float32), log_probs.astype(np.float32),
                    values.astype(np.float32))
        mean, log_std = first, second
        eps = rng.standard_normal(mean.shape)
        actions = (mean + np.exp(log_std) * eps).astype(np.float32)
        log_probs = gaussian_log_prob_from_noise(eps, log_std)
        return actions, log_probs.astype(np.float32), values.astype(np.float32)

    def act_deterministic(self, obs: np.ndarray) -> np.ndarray:
        """The policy mean μ(s) (categorical: the most probable action), ``(N, act_dim)``."""
        out = np.asarray(self._forward(self.state, obs)[0])
        if self.n_actions is not None:
            return np.argmax(out, axis=-1)[:, None].astype(np.float32)
        return out

    def value(self, obs: np.ndarray) -> np.ndarray:
        """V(s), ``(N,)``."""
        return np.asarray(self._forward(self.state, obs)[2])

    # ---- learning ---------------------------------------------------------------------
    def update(self, rollout: dict[str, np.ndarray]) -> dict[str, float]:
        """All ``n_epochs`` × ``n_minibatches`` PPO steps on ``rollout`` in one jitted call;
        returns metrics averaged over the steps (plus rollout statistics)."""
        self.state, metrics = self._update(self.state, rollout)
        return {k: float(v) for k, v in metrics.items()}

    def _update_impl(self, state: PPOState, rollout: dict[str, jax.Array]):
        hp = self.hp
        obs = rollout["obs"]
        last_obs = self._norm(state.obs_norm, rollout["last_obs"])
        last_value = self.value_net.apply(state.value, last_obs)
        rewards = rollout["rewards"]
        if "truncated" in rollout:  # time limits: r_t + γ V(final_obs_t), done stays 1
            final_values = self.value_net.apply(
                state.value, self._norm(state.obs_norm, rollout["final_obs"]))
            rewards = bootstrap_truncated_rewards(rewards, rollout["truncated"], final_values,
                                                  hp.gamma)
        adv, targets = gae(rewards, rollout["values"], rollout["dones"], last_value,
                           hp.gamma, hp.gae_lambda)
        batch_size = adv.size
        flat = {
            "obs": self._norm(state.obs_norm, obs.reshape(batch_size, -1)),
            "actions": rollout["actions"].reshape(batch_size, -1),
            "log_probs": rollout["log_probs"].reshape(batch_size),
            "values": rollout["values"].reshape(batch_size),
            "targets": targets.reshape(batch_size),
            "adv": (adv.reshape(batch_size) if hp.minibatch_advantage_norm
                    else normalize_advantages(adv.reshape(batch_size), hp.scale_advantages)),
        }
        n_mb = n_minibatches_for(batch_size, hp.n_minibatches, hp.minibatch_size)

        def loss_fn(params, batch):
            policy, value = params
            if self.n_actions is not None:
                logits = self.policy.apply(policy, batch["obs"])
                logp = categorical_log_prob(batch["actions"][..., 0], logits)
                entropy = categorical_entropy(logits)
            else:
                mean, log_std = self.policy.apply(policy, batch["obs"])
                logp = gaussian_log_prob(batch["actions"], mean, log_std)
                entropy = gaussian_entropy(log_std)
            adv = (normalize_advantages(batch["adv"], hp.scale_advantages)
                   if hp.minibatch_advantage_norm else batch["adv"])
            pi_loss, info = clipped_surrogate_loss(logp, batch["log_probs"], adv, hp.clip_eps)
            v = self.value_net.apply(value, batch["obs"])
            v_loss = value_loss(v, batch["values"], batch["targets"], hp.value_clip)
            ent_loss = -hp.entropy_coef * jnp.mean(entropy)
            loss = pi_loss + hp.value_coef * v_loss + ent_loss
            info = {**info, "policy_loss": pi_loss, "value_loss": v_loss,
                    "entropy": jnp.mean(entropy), "loss": loss}
            return loss, info

        key, k_epochs = jax.random.split(state.key)
        params, opt_state, info = minibatch_epochs(
            loss_fn, self.opt, (state.policy, state.value), state.opt_state, flat, k_epochs,
            hp.n_epochs, n_mb)
        metrics = jax.tree_util.tree_map(jnp.mean, info)
        metrics.update({"adv_mean_raw": jnp.mean(adv), "target_mean": jnp.mean(targets)})
        if self.n_actions is None:
            metrics["std_mean"] = jnp.mean(jnp.exp(params[0]["params"]["log_std"]))
        new_state = PPOState(
            policy=params[0], value=params[1], opt_state=opt_state,
            obs_norm=update_obs_norm(state.obs_norm, obs), key=key,
            updates=state.updates + hp.n_epochs * n_mb,
        )
        return new_state, metrics

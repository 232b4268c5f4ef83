"""Option-Critic agent for continuous actions (Bacon, Harb and Precup 2017, "The Option-Critic
Architecture", Algorithm 1; the synchronous n-step form of Harb et al. 2018).

Networks (tanh MLPs on the standardised observation): the option values Q_Ω(s, ·) ``(n,)``,
the terminations β_ω(s) = sigmoid(·) ``(n,)`` and the intra-option Gaussian policies
π_ω(a | s) (means ``(n, act_dim)``, one state-independent log-std vector per option).

Acting (:meth:`OptionCriticAgent.act`): the option in force ω terminates at s with probability
β_ω(s) (always at an episode's first step); a new option is ε-greedy on Q_Ω(s, ·); then
a ~ π_ω(· | s). Randomness comes from the caller's numpy Generator (reproducible, resumable).

Learning (one jitted :meth:`OptionCriticAgent.update` per rollout of T steps of N envs), with
G_t the n-step return along the rollout, G_t = r_t + γ (1 − d_t) G_{t+1}, bootstrapped at the end
and at time-limit truncations from U(s', ω_t) = (1 − β_ω(s')) Q_Ω(s', ω) + β_ω(s') V_Ω(s'),
V_Ω(s) = (1 − ε) max_ω Q_Ω(s, ω) + ε mean_ω Q_Ω(s, ω) (the ε-greedy policy's value):

* critic: ½ (Q_Ω(s_t, ω_t) − G_t)²;
* intra-option policy gradient (Bacon et al. Theorem 1): −log π_ω(a_t | s_t) (G_t − Q_Ω(s_t, ω_t))
  − c_H H[π_ω(· | s_t)];
* termination gradient (Theorem 2): β_ω(s_{t+1}) (Q_Ω(s_{t+1}, ω_t) − V_Ω(s_{t+1}) + ξ), where
  the episode goes on after step t.

Targets and advantages are held fixed (stop-gradient) within an update.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.onpolicy import minibatch_epochs
from taskrl.agents.option_critic.hyperparams import OptionCriticHyperparams
from taskrl.agents.state import jit_init, shared_functions, state_from_leaves, state_to_leaves
from taskrl.distributions import gaussian_entropy, gaussian_log_prob
from taskrl.nets.mlp import MLP
from taskrl.nets.normalizer import ObsNormState, init_obs_norm, maybe_normalize, update_obs_norm

sg = jax.lax.stop_gradient


class OptionNets(nn.Module):
    """``obs (..., d)`` → ``q (..., n)``, ``beta (..., n)`` in (0, 1), ``mean (..., n, a)``,
    ``log_std (n, a)``."""

    n_options: int
    act_dim: int
    hidden: tuple[int, ...]
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array):
        q = MLP(self.hidden, self.n_options, activation=nn.tanh, name="q")(x)
        beta = nn.sigmoid(MLP(self.hidden, self.n_options, activation=nn.tanh,
                              name="termination")(x))
        mean = MLP(self.hidden, self.n_options * self.act_dim, activation=nn.tanh,
                   name="policy")(x).reshape(*x.shape[:-1], self.n_options, self.act_dim)
        log_std = self.param("log_std", nn.initializers.constant(self.init_log_std),
                             (self.n_options, self.act_dim))
        return q, beta, mean, log_std


class OCState(NamedTuple):
    params: Any
    opt_state: Any
    obs_norm: ObsNormState
    key: jax.Array


class OptionCriticAgent:
    """Option-Critic with ``act`` / ``update(rollout)`` and a checkpointable state.

    A rollout is a dict of time-major arrays over T steps of N envs: ``obs (T, N, d)``,
    ``options (T, N)`` int, ``actions (T, N, a)``, ``rewards``, ``dones`` (T, N),
    ``truncated (T, N)`` bool with ``final_obs (T, N, d)``, and ``last_obs (N, d)`` /
    ``last_options (N,)``: the state after the rollout and the option in force there."""

    def __init__(self, obs_dim: int, act_dim: int, hp: OptionCriticHyperparams,
                 seed: int) -> None:
        self.obs_dim, self.act_dim, self.hp = obs_dim, act_dim, hp
        self.nets = OptionNets(hp.n_options, act_dim, tuple(hp.hidden), hp.init_log_std)
        self.opt = optax.chain(optax.clip_by_global_norm(hp.max_grad_norm), optax.adam(hp.lr))
        init, self._act, self._update = shared_functions(
            self, (obs_dim, act_dim, hp), lambda t: (
                jit_init(t._init_state), jax.jit(t._act_impl), jax.jit(t._update_impl)))
        self.state = init(seed)

    def _init_state(self, seed: jax.Array) -> OCState:
        key, k_init = jax.random.split(jax.random.PRNGKey(seed))
        params = self.nets.init(k_init, jnp.zeros((1, self.obs_dim)))
        return OCState(params, self.opt.init(params), init_obs_norm(self.obs_dim), key)

    # ---- state ------------------------------------------------------------------------
    def state_leaves(self) -> list[np.ndarray]:
        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        self.state = state_from_leaves(self.state, leaves)

    # ---- acting -----------------------------------------------------------------------
    def _apply(self, params, norm, obs):
        return self.nets.apply(params, maybe_normalize(norm, obs, self.hp.normalize_obs,
                                                       self.hp.obs_clip))

    def _v(self, q):
        eps = self.hp.option_epsilon
        return (1.0 - eps) * jnp.max(q, axis=-1) + eps * jnp.mean(q, axis=-1)

    def _act_impl(self, state: OCState, obs, prev_option, first, u_term, u_greedy,
                  random_option, noise, deterministic):
        q, beta, mean, log_std = self._apply(state.params, state.obs_norm, obs)
        n = self.hp.n_options
        prev = jnp.clip(prev_option, 0, n - 1)
        beta_prev = jnp.take_along_axis(beta, prev[:, None], axis=-1)[:, 0]
        terminate = first | jnp.where(deterministic, beta_prev >= 0.5, u_term < beta_prev)
        greedy = jnp.argmax(q, axis=-1)
        explore = (u_greedy < self.hp.option_epsilon) & ~deterministic
        new = jnp.where(explore, random_option, greedy)
        option = jnp.where(terminate, new, prev).astype(jnp.int32)
        m = jnp.take_along_axis(mean, option[:, None, None], axis=1)[:, 0]
        ls = log_std[option]
        action = jnp.where(deterministic, m, m + jnp.exp(ls) * noise)
        return option, action, terminate

    def act(self, obs: np.ndarray, prev_option: np.ndarray, first: np.ndarray,
            rng: np.random.Generator, deterministic: bool = False):
        """One step of ``N`` envs: ``(option (N,), action (N, a), terminated (N,))``.
        ``deterministic``: terminate where β ≥ ½, greedy options, mean actions."""
        n = obs.shape[0]
        u_term = rng.random(n).astype(np.float32)
        u_greedy = rng.random(n).astype(np.float32)
        random_option = rng.integers(self.hp.n_options, size=n).astype(np.int32)
        noise = rng.standard_normal((n, self.act_dim)).astype(np.float32)
        out = self._act(self.state, obs.astype(np.float32), prev_option.astype(np.int32),
                        first.astype(bool), u_term, u_greedy, random_option, noise,
                        deterministic)
        return tuple(np.asarray(x) for x in out)

    # ---- learning ---------------------------------------------------------------------
    def update(self, rollout: dict[str, np.ndarray]) -> dict[str, float]:
        self.state, metrics = self._update(self.state, rollout)
        return {k: float(v) for k, v in metrics.items()}

    def _u(self, q, beta, option):
        """U(s', ω) = (1 − β_ω(s')) Q_Ω(s', ω) + β_ω(s') V_Ω(s')."""
        q_w = jnp.take_along_axis(q, option[..., None], axis=-1)[..., 0]
        b_w = jnp.take_along_axis(beta, option[..., None], axis=-1)[..., 0]
        return (1.0 - b_w) * q_w + b_w * self._v(q)

    def _update_impl(self, state: OCState, rollout: dict[str, jax.Array]):
        hp = self.hp
        T, N = rollout["rewards"].shape
        norm = state.obs_norm
        options = rollout["options"].astype(jnp.int32)
        dones = rollout["dones"].astype(jnp.float32)
        # bootstrap values (fixed during the update)
        q_last, b_last, *_ = self._apply(state.params, norm, rollout["last_obs"])
        last_u = self._u(q_last, b_last, options[-1])
        q_fin, b_fin, *_ = self._apply(state.params, norm, rollout["final_obs"])
        fin_u = self._u(q_fin, b_fin, options)
        rewards = jnp.where(rollout["truncated"], rollout["rewards"] + hp.gamma * fin_u,
                            rollout["rewards"])

        def backward(g, x):
            r, d = x
            g = r + hp.gamma * (1.0 - d) * g
            return g, g

        _, returns = jax.lax.scan(backward, last_u, (rewards, dones), reverse=True)
        next_obs = jnp.concatenate([rollout["obs"][1:], rollout["last_obs"][None]], axis=0)
        B = T * N
        batch = {
            "obs": rollout["obs"].reshape(B, -1), "next_obs": next_obs.reshape(B, -1),
            "options": options.reshape(B), "actions": rollout["actions"].reshape(B, -1),
            "returns": sg(returns).reshape(B), "goes_on": (1.0 - dones).reshape(B),
        }

        def loss_fn(params, b):
            q, _, mean, log_std = self._apply(params, norm, b["obs"])
            w = b["options"]
            q_w = jnp.take_along_axis(q, w[:, None], axis=-1)[:, 0]
            m = jnp.take_along_axis(mean, w[:, None, None], axis=1)[:, 0]
            ls = log_std[w]
            logp = gaussian_log_prob(b["actions"], m, ls)
            adv = sg(b["returns"] - q_w)
            policy_loss = -jnp.mean(logp * adv)
            entropy = jnp.mean(gaussian_entropy(ls))
            critic_loss = 0.5 * jnp.mean((q_w - b["returns"]) ** 2)
            q_n, beta_n, *_ = self._apply(params, norm, b["next_obs"])
            q_nw = jnp.take_along_axis(q_n, w[:, None], axis=-1)[:, 0]
            beta_nw = jnp.take_along_axis(beta_n, w[:, None], axis=-1)[:, 0]
            term_adv = sg(q_nw - self._v(q_n) + hp.termination_reg)
            term_loss = jnp.sum(beta_nw * term_adv * b["goes_on"]) / jnp.maximum(
                jnp.sum(b["goes_on"]), 1.0)
            loss = (policy_loss - hp.entropy_coef * entropy + hp.value_coef * critic_loss
                    + hp.termination_coef * term_loss)
            return loss, {"loss": loss, "policy_loss": policy_loss, "critic_loss": critic_loss,
                          "termination_loss": term_loss, "entropy": entropy,
                          "termination_prob": jnp.mean(beta_nw), "q_mean": jnp.mean(q_w)}

        key, k = jax.random.split(state.key)
        params, opt_state, info = minibatch_epochs(loss_fn, self.opt, state.params,
                                                   state.opt_state, batch, k, hp.n_epochs,
                                                   hp.n_minibatches)
        metrics = jax.tree_util.tree_map(jnp.mean, info)
        metrics["return_mean"] = jnp.mean(returns)
        return OCState(params, opt_state, update_obs_norm(norm, rollout["obs"]), key), metrics

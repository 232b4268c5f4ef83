"""HiPPO agent (thesis 001 §2.5, Algorithms 1–2; settings from docs/originals.md "HiPPO").

Acting (Algorithm 1, lines 4–7): at the steps where the time-commitment schedule
(:class:`~taskrl.agents.hippo.commitment.TimeCommitment`) calls for a decision the manager
draws ``z ~ π_h(·|s, time_remaining)``; every step the one bilinear skill network draws
``a ~ π_l(·|robot_obs, time_remaining, z)``. One jitted call per env step serves all envs;
the randomness (Gumbel noise for z, Gaussian noise for a) comes from the caller's numpy
Generator, so a run is reproducible and resumable.

Learning (Algorithm 2, lines 5–7): ``update(rollout)`` is one jitted call — GAE (λ = 1) with
the latent-dependent baseline b(s, z) (Lemma 2), advantages centred over the batch, then
``n_epochs`` × ``n_minibatches`` Adam steps on −L^CLIP_HiPPO (or HierVPG's unclipped
surrogate) + c_V · baseline loss, see :mod:`taskrl.agents.hippo.losses`. The manager's
advantage at a decision step kp is the same array as the skills' (A(s_kp, z_kp), as written
in the thesis and done by the original code). With ``latent_baseline=False`` (the Fig 2.4
ablation) the baseline is b(s), a state-only MLP on the same inputs without z.

Skills can be frozen (``train_skills=False``: manager-only training, Fig 2.6) and the manager
too (``train_manager=False``); :meth:`HiPPOAgent.load_skills` copies pretrained skill
parameters in (with the normaliser statistics of the robot part they were trained with).
``update(rollout, train_skills=False)`` freezes the skills for one update whatever the settings
and :meth:`HiPPOAgent.reset_manager` re-initialises the manager: MLSH's schedule (thesis 001
§2.6, :mod:`taskrl.trainers.hippo`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.hippo.hyperparams import HiPPOHyperparams
from taskrl.agents.hippo.losses import categorical_log_prob, hiervpg_loss, hippo_loss
from taskrl.agents.hippo.networks import LatentBaseline, Manager, SkillPolicy, with_time
from taskrl.agents.onpolicy import bootstrap_truncated_rewards, minibatch_epochs
from taskrl.agents.ppo.losses import gae, normalize_advantages
from taskrl.agents.ppo.networks import ValueNet
from taskrl.agents.state import jit_init, shared_functions, state_from_leaves, state_to_leaves
from taskrl.distributions import gaussian_log_prob
from taskrl.nets.normalizer import ObsNormState, init_obs_norm, maybe_normalize, update_obs_norm


class HiPPOState(NamedTuple):
    manager: Any
    skills: Any
    baseline: Any
    opt_state: Any
    obs_norm: ObsNormState
    key: jax.Array
    updates: jax.Array


class HiPPOAgent:
    """Manager + skills + baseline with ``act``, ``update(rollout)`` and a checkpointable state.

    Observations are the env's full observation ``obs (N, obs_dim)`` whose first
    ``robot_obs_dim`` entries are the robot-only part the skills see (our Gather and Block envs
    put it first). A rollout is a dict of time-major arrays over T steps of N envs:
    ``obs (T, N, d)``, ``time_remaining (T, N)``, ``decision (T, N)`` (bool), ``z (T, N)``
    (int), ``actions (T, N, a)``, ``skill_log_probs``, ``manager_log_probs`` (0 where no
    decision), ``values``, ``rewards``, ``dones`` (all ``(T, N)``) and ``last_values (N,)``,
    the bootstrap value of the state after the last step (:meth:`bootstrap_value`).
    Optional time-limit keys (plan interface 2): ``truncated (T, N)`` bool and ``final_obs
    (T, N, d)``; at truncated steps the reward becomes r_t + γ b(final_obs_t, z_t) with the
    skill in force (see :meth:`_final_values`), ``dones`` stays 1. Without them a time limit
    is a termination (the old behaviour).
    """

    def __init__(self, obs_dim: int, robot_obs_dim: int, act_dim: int, hp: HiPPOHyperparams,
                 seed: int) -> None:
        if not 0 < robot_obs_dim <= obs_dim:
            raise ValueError(f"need 0 < robot_obs_dim <= obs_dim, got {robot_obs_dim}, {obs_dim}")
        if hp.objective not in ("hippo", "hiervpg"):
            raise ValueError(f"objective={hp.objective!r}; valid: hippo, hiervpg")
        self.obs_dim, self.robot_obs_dim, self.act_dim, self.hp = (
            obs_dim, robot_obs_dim, act_dim, hp)
        self.manager = Manager(hp.n_skills, hp.manager_hidden)
        self.skills = SkillPolicy(act_dim, hp.skill_hidden, hp.init_log_std)
        self.baseline = LatentBaseline(hp.baseline_hidden) if hp.latent_baseline else ValueNet(
            hp.baseline_hidden)
        self.opt = optax.adam(hp.lr)
        init, self._act, self._values, self._update, self._update_frozen = shared_functions(
            self, (obs_dim, robot_obs_dim, act_dim, hp), lambda t: (
                jit_init(t._init_state), jax.jit(t._act_impl), jax.jit(t._values_impl),
                jax.jit(t._update_impl),
                jax.jit(lambda st, r: t._update_impl(st, r, freeze_skills=True))))
        self.state = init(seed)

    # ---- state ------------------------------------------------------------------------
    def _init_state(self, seed: int) -> HiPPOState:
        key = jax.random.PRNGKey(seed)
        key, k_m, k_s, k_b = jax.random.split(key, 4)
        o, t = jnp.zeros((1, self.obs_dim)), jnp.zeros((1,))
        z = jnp.zeros((1, self.hp.n_skills))
        manager = self.manager.init(k_m, o, t)
        skills = self.skills.init(k_s, o[:, : self.robot_obs_dim], t, z)
        baseline = self._baseline_init(k_b, o, t, z)
        params = (manager, skills, baseline)
        return HiPPOState(manager, skills, baseline, self.opt.init(params),
                          init_obs_norm(self.obs_dim), key, jnp.zeros((), jnp.int32))

    def _baseline_init(self, key, o, t, z):
        x = with_time(o, t)
        return self.baseline.init(key, x, z) if self.hp.latent_baseline else self.baseline.init(
            key, x)

    def state_leaves(self) -> list[np.ndarray]:
        """The agent state as a flat list of arrays (for checkpoints; no pickle)."""
        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        self.state = state_from_leaves(self.state, leaves)

    def load_skills(self, skill_params: Any, robot_norm: ObsNormState | None = None) -> None:
        """Replace the skill network's parameters (pretrained skills); shapes must match.

        ``robot_norm``: the normaliser statistics the skills were trained with (of at least
        ``robot_obs_dim`` entries); its first ``robot_obs_dim`` means / variances replace this
        agent's, so the pretrained skills see their inputs standardised as in training. The
        sample count stays this agent's (0 for a new agent): the first update then takes this
        env's own statistics."""
        self.state = self.state._replace(
            skills=state_from_leaves(self.state.skills, state_to_leaves(skill_params)))
        if robot_norm is not None and self.hp.normalize_obs:
            r, norm = self.robot_obs_dim, self.state.obs_norm
            self.state = self.state._replace(obs_norm=norm._replace(
                mean=norm.mean.at[:r].set(jnp.asarray(robot_norm.mean)[:r]),
                var=norm.var.at[:r].set(jnp.asarray(robot_norm.var)[:r])))

    def reset_manager(self, seed: int) -> None:
        """Re-initialise the manager's parameters (from ``seed``) and its Adam moments (MLSH
        starts a new master policy for every new task); skills and baseline keep theirs."""
        o, t = jnp.zeros((1, self.obs_dim)), jnp.zeros((1,))
        manager = self.manager.init(jax.random.PRNGKey(seed), o, t)
        adam, *rest = self.state.opt_state
        fresh = self.opt.init((manager, self.state.skills, self.state.baseline))[0]
        adam = adam._replace(mu=(fresh.mu[0], *adam.mu[1:]), nu=(fresh.nu[0], *adam.nu[1:]))
        self.state = self.state._replace(manager=manager, opt_state=(adam, *rest))

    # ---- networks ---------------------------------------------------------------------
    def _norm(self, norm: ObsNormState, obs: jax.Array) -> jax.Array:
        return maybe_normalize(norm, obs, self.hp.normalize_obs, self.hp.obs_clip)

    def _baseline_value(self, params, x_norm, time_remaining, z_onehot):
        x = with_time(x_norm, time_remaining)
        if self.hp.latent_baseline:
            return self.baseline.apply(params, x, z_onehot)
        return self.baseline.apply(params, x)

    def _skill_dist(self, params, x_norm, time_remaining, z_onehot):
        return self.skills.apply(params, x_norm[..., : self.robot_obs_dim], time_remaining,
                                 z_onehot)

    def _act_impl(self, state: HiPPOState, obs, time_remaining, decision, z_prev, gumbel, eps,
                  deterministic):
        x = self._norm(state.obs_norm, obs)
        logits = self.manager.apply(state.manager, x, time_remaining)
        z_new = jnp.argmax(jnp.where(deterministic, logits, logits + gumbel), axis=-1)
        z = jnp.where(decision, z_new, z_prev).astype(jnp.int32)
        z_onehot = jax.nn.one_hot(z, self.hp.n_skills)
        mean, log_std = self._skill_dist(state.skills, x, time_remaining, z_onehot)
        actions = jnp.where(deterministic, mean, mean + jnp.exp(log_std) * eps)
        skill_logp = gaussian_log_prob(actions, mean, log_std)
        manager_logp = jnp.where(decision, categorical_log_prob(logits, z), 0.0)
        values = self._baseline_value(state.baseline, x, time_remaining, z_onehot)
        return z, actions, skill_logp, manager_logp, values

    def act(self, obs: np.ndarray, time_remaining: np.ndarray, decision: np.ndarray,
            z_prev: np.ndarray, rng: np.random.Generator, deterministic: bool = False):
        """One step for ``N`` envs (thesis 001 Algorithm 1, lines 5 and 7).

        ``obs (N, obs_dim)``, ``time_remaining (N,)``, ``decision (N,)`` bool, ``z_prev (N,)``
        the skill in force (ignored where ``decision``). Returns ``z (N,)`` int32,
        ``actions (N, act_dim)``, ``skill_log_probs (N,)`` = log π_l(a|s,z),
        ``manager_log_probs (N,)`` = log π_h(z|s) at decisions (0 elsewhere), ``values (N,)``
        = b(s, z). ``deterministic``: argmax skill and mean action.
        """
        n = obs.shape[0]
        gumbel = rng.gumbel(size=(n, self.hp.n_skills)).astype(np.float32)
        eps = rng.standard_normal((n, self.act_dim)).astype(np.float32)
        out = self._act(self.state, obs, time_remaining, decision, z_prev, gumbel, eps,
                        deterministic)
        return tuple(np.asarray(x) for x in out)

    def _values_impl(self, state: HiPPOState, obs, time_remaining, decision, z_cur):
        x = self._norm(state.obs_norm, obs)
        n = self.hp.n_skills
        keep = self._baseline_value(state.baseline, x, time_remaining,
                                    jax.nn.one_hot(z_cur, n))
        if not self.hp.latent_baseline:
            return keep
        probs = jax.nn.softmax(self.manager.apply(state.manager, x, time_remaining), axis=-1)
        all_z = self._baseline_value(state.baseline, x[:, None], time_remaining[:, None],
                                     jnp.eye(n)[None])
        return jnp.where(decision, jnp.sum(probs * all_z, axis=-1), keep)

    def bootstrap_value(self, obs: np.ndarray, time_remaining: np.ndarray,
                        decision: np.ndarray, z_cur: np.ndarray) -> np.ndarray:
        """Value of the states after a rollout, ``(N,)``: b(s, z) where the skill ``z_cur``
        stays in force, and E_{z ~ π_h}[b(s, z)] where the next step is a decision (with a
        state-only baseline simply b(s))."""
        return np.asarray(self._values(self.state, obs, time_remaining, decision, z_cur))

    # ---- learning ---------------------------------------------------------------------
    def update(self, rollout: dict[str, np.ndarray],
               train_skills: bool | None = None) -> dict[str, float]:
        """All ``n_epochs`` × ``n_minibatches`` steps on ``rollout`` in one jitted call
        (thesis 001 Algorithm 2, line 7); returns metrics averaged over the steps.
        ``train_skills=False`` freezes the skills for this update (MLSH's warm-up) even if the
        settings train them; None follows the settings."""
        frozen = train_skills is False and self.hp.train_skills
        update = self._update_frozen if frozen else self._update
        self.state, metrics = update(self.state, rollout)
        return {k: float(v) for k, v in metrics.items()}

    def _final_values(self, state: HiPPOState, rollout: dict[str, jax.Array]) -> jax.Array:
        """Baseline value of ``final_obs_t`` had the episode gone on after its time limit,
        ``(T, N)``: the skill z_t stays in force with its commitment counted one step on,
        b(s', z_t, (k − 1)/P_max) where k = time_remaining_t · P_max ≥ 2 steps were left; where
        the commitment ends with step t (k = 1) the next step is a manager decision and the
        value is E_{z ~ π_h}[b(s', z, p̄/P_max)] at the mean period p̄ (as
        :meth:`bootstrap_value` does with the drawn period). State-only baseline: b(s', t')."""
        hp = self.hp
        shape = rollout["rewards"].shape
        k = jnp.round(rollout["time_remaining"] * hp.p_max)
        goes_on = k >= 2
        t_next = jnp.where(goes_on, (k - 1) / hp.p_max, hp.mean_period / hp.p_max)
        flat = lambda x: x.reshape(-1, *x.shape[2:])
        values = self._values_impl(state, flat(rollout["final_obs"]), flat(t_next),
                                   flat(~goes_on), flat(rollout["z"]).astype(jnp.int32))
        return values.reshape(shape)

    def _update_impl(self, state: HiPPOState, rollout: dict[str, jax.Array],
                     freeze_skills: bool = False):
        hp = self.hp
        train_skills = hp.train_skills and not freeze_skills
        rewards = rollout["rewards"]
        if "truncated" in rollout:  # time limits: r_t + γ b(final_obs_t, z_t), done stays 1
            rewards = bootstrap_truncated_rewards(rewards, rollout["truncated"],
                                                  self._final_values(state, rollout), hp.gamma)
        adv, targets = gae(rewards, rollout["values"], rollout["dones"],
                           rollout["last_values"], hp.gamma, hp.gae_lambda)
        B = adv.size
        flat = {
            "x": self._norm(state.obs_norm, rollout["obs"].reshape(B, -1)),
            "time_remaining": rollout["time_remaining"].reshape(B),
            "decision": rollout["decision"].reshape(B).astype(jnp.float32),
            "z": rollout["z"].reshape(B).astype(jnp.int32),
            "actions": rollout["actions"].reshape(B, -1),
            "skill_log_probs": rollout["skill_log_probs"].reshape(B),
            "manager_log_probs": rollout["manager_log_probs"].reshape(B),
            "values": rollout["values"].reshape(B),
            "targets": targets.reshape(B),
            "adv": normalize_advantages(adv.reshape(B)),
        }
        n_mb = hp.n_minibatches
        mb = B // n_mb
        if mb == 0:
            raise ValueError(f"rollout of {B} steps < n_minibatches = {n_mb}")
        objective = hippo_loss if hp.objective == "hippo" else hiervpg_loss
        clip_kw = {"clip_eps": hp.clip_eps} if hp.objective == "hippo" else {}

        def loss_fn(params, batch):
            manager, skills, baseline = params
            z_onehot = jax.nn.one_hot(batch["z"], hp.n_skills)
            mean, log_std = self._skill_dist(skills, batch["x"], batch["time_remaining"],
                                             z_onehot)
            logits = self.manager.apply(manager, batch["x"], batch["time_remaining"])
            values = self._baseline_value(baseline, batch["x"], batch["time_remaining"],
                                          z_onehot)
            return objective(
                gaussian_log_prob(batch["actions"], mean, log_std), batch["skill_log_probs"],
                batch["adv"], categorical_log_prob(logits, batch["z"]),
                batch["manager_log_probs"], batch["adv"], batch["decision"], hp.mean_period,
                values=values, old_values=batch["values"], targets=batch["targets"],
                value_coef=hp.value_coef, **clip_kw,
            )

        def grad_mask(grads):
            g_m, g_s, g_b = grads
            zeros = lambda g: jax.tree_util.tree_map(jnp.zeros_like, g)
            return (g_m if hp.train_manager else zeros(g_m),
                    g_s if train_skills else zeros(g_s), g_b)

        key, k_epochs = jax.random.split(state.key)
        params0 = (state.manager, state.skills, state.baseline)
        params, opt_state, info = minibatch_epochs(
            loss_fn, self.opt, params0, state.opt_state, flat, k_epochs, hp.n_epochs, n_mb,
            grad_mask=grad_mask)
        if freeze_skills and hp.train_skills:
            # Zero gradients alone would still move skills whose Adam moments are non-zero
            # (after joint iterations): keep their parameters and moments as they were.
            params = (params[0], state.skills, params[2])
            adam, *rest = opt_state
            old = state.opt_state[0]
            adam = adam._replace(mu=(adam.mu[0], old.mu[1], adam.mu[2]),
                                 nu=(adam.nu[0], old.nu[1], adam.nu[2]))
            opt_state = (adam, *rest)
        metrics = jax.tree_util.tree_map(jnp.mean, info)
        metrics.update({
            "adv_mean_raw": jnp.mean(adv), "target_mean": jnp.mean(targets),
            "skill_std_mean": jnp.mean(jnp.exp(params[1]["params"]["GaussianPolicy_0"]
                                               ["log_std"])),
            "decision_fraction": jnp.mean(flat["decision"]),
        })
        new_state = HiPPOState(params[0], params[1], params[2], opt_state,
                               update_obs_norm(state.obs_norm, rollout["obs"]), key,
                               state.updates + hp.n_epochs * n_mb)
        return new_state, metrics

"""V-MPO agent (thesis 003, Algorithm 1 / 2): online params θ, φ, behaviour params θ_old,
Lagrange multipliers, PopArt statistics and one Adam optimiser, updated by one jitted step.

The learner step (Algorithm 2, lines 7-9) on a batch of segments:
1. n-step returns G (Eq. 2.13) bootstrapped from the online value at the segment's last state
   (or GAE(λ) targets, ``gae_lambda``);
2. PopArt statistics update on G and the output-preserving head rescaling (Eq. 2.22-2.23);
3. the loss of Eq. 2.4 on normalised values/targets, with advantages (G − V)/σ_task so that
   the temperature sees one scale for every task; KL terms against π_old (thesis 003 Eq. 2.9-2.11);
4. Adam on (θ, φ, η, α_μ, α_Σ) (a second Adam for the multipliers with ``multiplier_lr``); π_old ← π every ``t_target`` learner steps (line 3 / 4).

With ``normalize_obs`` every observation reaching the network, acting or learning, is first
standardised by the running statistics in the state (:mod:`taskrl.nets.normalizer`), which
:meth:`VMPOAgent.observe` updates with each stored segment; the replay keeps raw observations.

With ``learner_microbatches`` k > 1 the memory core runs over the batch in k chunks
(:mod:`taskrl.nets.microbatch`): the same update, computed chunk by chunk.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from taskrl.agents.state import (
    jit_init,
    shared_functions,
    state_from_leaves,
    state_to_leaves,
)
from taskrl.agents.vmpo.hyperparams import VMPOHyperparams
from taskrl.agents.vmpo.losses import (
    VMPOMultipliers,
    gae_returns,
    init_multipliers,
    nstep_returns,
    vmpo_categorical_loss,
    vmpo_loss,
)
from taskrl.agents.vmpo.networks import VMPONetwork
from taskrl.distributions import sample_categorical
from taskrl.nets.microbatch import chunked_apply, chunked_vjp
from taskrl.nets.normalizer import ObsNormState, init_obs_norm, maybe_normalize, update_obs_norm
from taskrl.nets.popart import (
    PopArtState,
    init_popart,
    normalize,
    popart_update,
    select_task,
    unnormalize,
)

sg = jax.lax.stop_gradient


class VMPOState(NamedTuple):
    params: Any
    target_params: Any
    multipliers: VMPOMultipliers
    popart: PopArtState
    opt_state: Any
    learner_steps: jax.Array
    obs_norm: ObsNormState


def state_batch_axis(state: Any) -> Any:
    """Batch axis of each core-state leaf: GTrXL memory is ``(L, B, M, D)``, the rest batch-first."""
    from taskrl.nets.cores import GTrXLState

    if isinstance(state, GTrXLState):
        return GTrXLState(1, 0)
    return jax.tree_util.tree_map(lambda _: 0, state)


def make_optimizer(settings: VMPOHyperparams) -> optax.GradientTransformation:
    """Adam on ``(network params, multipliers)``: one Adam at ``lr`` (thesis 003 Algorithm 1,
    line 7), or, with ``multiplier_lr`` or ``max_grad_norm``, one Adam for the network (after
    clipping its gradient to the global norm) and a second for the raw multipliers."""
    if settings.multiplier_lr is None and settings.max_grad_norm is None:
        return optax.adam(settings.lr)
    net = optax.adam(settings.lr)
    if settings.max_grad_norm is not None:
        net = optax.chain(optax.clip_by_global_norm(settings.max_grad_norm), net)
    mult_lr = settings.lr if settings.multiplier_lr is None else settings.multiplier_lr
    return optax.multi_transform({"net": net, "multipliers": optax.adam(mult_lr)},
                                 ("net", "multipliers"))


class VMPOAgent:
    def __init__(self, obs_dim: int, act_dim: int, net: VMPONetwork, settings: VMPOHyperparams,
                 seed: int) -> None:
        self.obs_dim, self.act_dim, self.net, self.settings = obs_dim, act_dim, net, settings
        self.opt = make_optimizer(settings)
        (init, self._learn, self._step, self._value, self._observe,
         self._features) = shared_functions(
            self, (obs_dim, act_dim, net, settings), lambda t: (
                jit_init(t._init), jax.jit(t._learn_impl), jax.jit(t._step_impl),
                jax.jit(t._value_impl), jax.jit(update_obs_norm), jax.jit(t._features_impl)))
        self.state = init(seed)

    def _init(self, seed: int) -> VMPOState:
        key = jax.random.PRNGKey(seed)
        obs = jnp.zeros((1, 2, self.obs_dim))
        state0 = self.initial_core_state(1)
        params = self.net.init(key, obs, state0, jnp.zeros((1, 2), bool))
        s = self.settings
        mult = init_multipliers(s.eta_init, s.alpha_mu_init, s.alpha_sigma_init,
                                dims=self.act_dim if s.per_dim_kl else None)
        return VMPOState(
            params=params, target_params=params, multipliers=mult,
            popart=init_popart(self.net.num_tasks),
            opt_state=self.opt.init((params, mult)), learner_steps=jnp.zeros((), jnp.int32),
            obs_norm=init_obs_norm(self.obs_dim),
        )

    def initial_core_state(self, batch: int) -> Any:
        from taskrl.nets.cores import make_core

        return make_core(self.net.core_kind, **dict(self.net.core_kwargs)).initial_state(batch)

    def _norm(self, norm: ObsNormState, obs: jax.Array) -> jax.Array:
        return maybe_normalize(norm, obs, self.settings.normalize_obs, self.settings.obs_clip)

    def observe(self, obs: np.ndarray) -> None:
        """Merge stored observations ``(..., obs_dim)`` into the running normaliser (a no-op
        without ``normalize_obs``)."""
        if self.settings.normalize_obs:
            self.state = self.state._replace(obs_norm=self._observe(
                self.state.obs_norm, jnp.asarray(obs, jnp.float32)))

    # ---- acting ----------------------------------------------------------------------
    def _step_impl(self, params, norm, obs, core_state, reset):
        mean, std, _, core_state = self.net.apply(params, self._norm(norm, obs), core_state, reset,
                                                  method=VMPONetwork.step)
        return mean, std, core_state

    def _features_impl(self, params, norm, obs, core_state, reset):
        return self.net.apply(params, self._norm(norm, obs), core_state, reset,
                              method=VMPONetwork.step_features)

    def core_features(self, obs: np.ndarray, core_state: Any, reset: np.ndarray) -> np.ndarray:
        """The online network's core features ``(N, d)`` at this step, from the cached core
        state (what its heads read; :mod:`taskrl.analysis.goal_probe` decodes goals from
        them). Does not advance the state: :meth:`act` does."""
        return np.asarray(self._features(self.state.params, self.state.obs_norm, obs,
                                         core_state, reset))

    def act(self, obs: np.ndarray, core_state: Any, reset: np.ndarray,
            rng: np.random.Generator | None, deterministic: bool = False,
            behaviour: bool = True, params: Any = None) -> tuple[np.ndarray, Any]:
        """Sample a ~ π_old(·|history) (``behaviour``) or the online mean; one step per env.

        ``obs: (N, obs_dim)``, ``reset: (N,)`` bool; returns actions ``(N, act_dim)`` and the
        next core state (the cached memory: no recomputation of the segment). ``params``
        overrides the choice (a snapshot, when a learner thread updates the state meanwhile)."""
        if params is None:
            params = self.state.target_params if behaviour else self.state.params
        mean, std, core_state = self._step(params, self.state.obs_norm, obs, core_state, reset)
        mean = np.asarray(mean)
        if self.net.n_actions is not None:  # (logits, log-probabilities): an action index
            if deterministic:
                return np.argmax(mean, axis=-1)[:, None].astype(np.float32), core_state
            if rng is None:
                raise ValueError("stochastic act() needs a numpy Generator")
            idx = sample_categorical(np.asarray(std), rng)
            return idx[:, None].astype(np.float32), core_state
        if deterministic:
            return mean, core_state
        if rng is None:
            raise ValueError("stochastic act() needs a numpy Generator")
        return (mean + np.asarray(std) * rng.standard_normal(mean.shape)).astype(np.float32), core_state

    def _value_impl(self, params, popart, norm, obs, core_state, task_ids):
        reset = jnp.zeros(obs.shape[:1], bool)
        _, _, v_norm, _ = self.net.apply(params, self._norm(norm, obs), core_state, reset,
                                         method=VMPONetwork.step)
        return unnormalize(popart, select_task(v_norm, task_ids), task_ids)

    def bootstrap_value(self, obs: np.ndarray, core_state: Any, task_ids: np.ndarray,
                        params: Any = None) -> np.ndarray:
        """V(obs) de-normalised by the task's PopArt statistics (thesis 003 Eq. 2.21), ``(N,)``.

        ``obs: (N, obs_dim)`` is the observation that follows the step just acted on with
        ``core_state`` (the cached core state *after* that :meth:`act`), in the same episode
        (no reset): e.g. the ``final_obs`` of a time-limit truncation, whose value the trainer
        adds as γ·V(final_obs) to the truncated step's reward. ``task_ids: (N,)`` is the task of
        ``obs`` (the episode that ended; ignored when the value head has one output). The
        core state is not advanced (the caller keeps its own). ``params`` default to the
        online params θ (thesis 003 Eq. 2.13 bootstraps from the online value)."""
        if params is None:
            params = self.state.params
        tid = np.asarray(task_ids, np.int32)
        if self.net.num_tasks == 1:
            tid = np.zeros_like(tid)
        value = self._value(params, self.state.popart, self.state.obs_norm,
                            np.asarray(obs, np.float32), core_state, tid)
        return np.asarray(value, np.float32)

    # ---- learning --------------------------------------------------------------------
    def learn(self, batch: dict[str, np.ndarray], core_state: Any) -> dict[str, float]:
        """One learner step on segments ``batch`` (fields ``(B, n + 1, ...)``; the last step
        only provides the bootstrap state) starting from ``core_state``."""
        self.state, info = self._learn(self.state, batch, core_state)
        return {k: float(v) for k, v in info.items()}

    def _learn_impl(self, state: VMPOState, batch: dict[str, jax.Array], core_state: Any):
        s = self.settings
        obs, resets = self._norm(state.obs_norm, batch["obs"]), batch["resets"]
        task_ids = batch["task_ids"].astype(jnp.int32)
        n = obs.shape[1] - 1
        rewards, dones, actions = batch["rewards"][:, :n], batch["dones"][:, :n], batch["actions"][:, :n]
        tid = task_ids[:, :n]
        k = s.learner_microbatches
        inputs = (obs, core_state, resets)
        axes = (0, state_batch_axis(core_state), 0)

        def features(p: Any, *x: Any) -> jax.Array:
            return self.net.apply(p, *x, method=VMPONetwork.features)

        def heads(p: Any, h: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
            return self.net.apply(p, h, method=VMPONetwork.heads)

        # 1. n-step returns from the online value at the last state (thesis 003 Eq. 2.13), or
        # GAE(λ) targets over the segment (``gae_lambda``).
        if k == 1:
            _, _, v_norm, _ = self.net.apply(state.params, obs, core_state, resets)
        else:  # the core's features in micro-batches, kept for the loss below
            h = sg(chunked_apply(features, state.params, inputs, axes, k))
            v_norm = heads(state.params, h)[2]
        values = unnormalize(state.popart, select_task(v_norm, task_ids), task_ids)
        if s.gae_lambda is None:
            returns = nstep_returns(rewards, dones, sg(values[:, n]), s.gamma)
        else:
            returns = gae_returns(rewards, dones, sg(values[:, :n]), sg(values[:, n]), s.gamma,
                                  s.gae_lambda)

        # 2. PopArt (thesis 003 Eq. 2.22-2.23): statistics, then the head keeps its unnormalised outputs.
        inner = state.params["params"]
        beta = s.popart_beta if s.popart else 0.0  # popart=False: μ = 0, σ = 1 throughout
        popart, head = popart_update(state.popart, inner["v_out"], returns, tid, beta)
        params = {**state.params, "params": {**inner, "v_out": head}}
        target_norm = normalize(popart, returns, tid)

        # 3. π_old on the same histories (no gradient).
        if k == 1:
            mean_old, std_old, _, _ = self.net.apply(state.target_params, obs, core_state, resets)
        else:
            mean_old, std_old, _ = heads(state.target_params, chunked_apply(
                features, state.target_params, inputs, axes, k))
        mean_old, std_old = sg(mean_old[:, :n]), sg(std_old[:, :n])

        def loss_of_outputs(mean, std, vn, mult):
            vn = select_task(vn, task_ids)[:, :n]
            adv = target_norm - sg(vn)
            if self.net.n_actions is not None:  # mean: the logits (the one KL bound ε_αμ)
                return vmpo_categorical_loss(
                    mult, mean[:, :n], mean_old, actions[..., 0], vn, target_norm,
                    eps_eta=s.eps_eta, eps_alpha=s.eps_alpha_mu, top_fraction=s.top_fraction,
                    adv=adv)
            return vmpo_loss(
                mult, mean[:, :n], std[:, :n], mean_old, std_old, actions, vn, target_norm,
                eps_eta=s.eps_eta, eps_alpha_mu=s.eps_alpha_mu, eps_alpha_sigma=s.eps_alpha_sigma,
                top_fraction=s.top_fraction, adv=adv, per_dim=s.per_dim_kl,
            )

        if k == 1:
            def loss_fn(p, mult):
                mean, std, vn, _ = self.net.apply(p, obs, core_state, resets)
                return loss_of_outputs(mean, std, vn, mult)

            (loss, info), grads = jax.value_and_grad(loss_fn, argnums=(0, 1), has_aux=True)(
                params, state.multipliers
            )
        else:  # the loss on the whole batch's features, then the core pulled back per chunk
            def loss_of_features(p, mult, h):
                return loss_of_outputs(*heads(p, h), mult)

            (loss, info), (g_params, g_mult, g_h) = jax.value_and_grad(
                loss_of_features, argnums=(0, 1, 2), has_aux=True)(params, state.multipliers, h)
            g_core = chunked_vjp(features, params, inputs, axes, g_h, k)
            grads = (jax.tree_util.tree_map(jnp.add, g_params, g_core), g_mult)
        updates, opt_state = self.opt.update(grads, state.opt_state, (params, state.multipliers))
        params, mult = optax.apply_updates((params, state.multipliers), updates)

        # 4. π_old ← π every t_target learner steps.
        steps = state.learner_steps + 1
        refresh = steps % s.t_target == 0
        target = jax.tree_util.tree_map(
            lambda new, old: jnp.where(refresh, new, old), params, state.target_params
        )
        info = {k: jnp.mean(v) for k, v in info.items()}
        info.update({"loss": loss, "return_mean": jnp.mean(returns),
                     "popart_sigma": jnp.mean(jnp.sqrt(jnp.maximum(popart.nu - popart.mu**2, 1e-8)))})
        return VMPOState(params, target, mult, popart, opt_state, steps, state.obs_norm), info

    # ---- checkpoint state ------------------------------------------------------------
    def state_leaves(self) -> list[np.ndarray]:
        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        self.state = state_from_leaves(self.state, leaves)

"""HiPPO and HierVPG losses (thesis 001 §2.5; docs/originals.md "HiPPO"), written to be minimised.

Flat minibatches ``(B,)`` of env steps. At step t the manager's skill is z_t (the one it chose
at the last decision step kp ≤ t), ``decision_t = 1`` iff the manager chose at step t. Ratios

    w_{l,t} = π_l(a_t | s_t, z_t) / π_l,old(a_t | s_t, z_t)       (every step)
    w_{h,t} = π_h(z_t | s_t) / π_h,old(z_t | s_t)                 (decision steps only)

HiPPO's clipped surrogate L^CLIP_HiPPO (thesis Eq. after Algorithm 2) sums a manager term over
the decisions k and a skill term over all steps t. Per env step (÷ B) it reads, with the
manager's mean over decisions rescaled by the mean period p̄ = (P_min + P_max)/2 as in the
original code (Σ_k ≈ (B / p̄) · mean_k):

    loss = −(1/p̄) · Σ_t d_t min{w_{h,t} A^h_t, clip(w_{h,t}, 1 ± ε) A^h_t} / max(Σ_t d_t, 1)
           − (1/B) · Σ_t min{w_{l,t} A^l_t, clip(w_{l,t}, 1 ± ε) A^l_t}
           + c_V · ½ (1/B) Σ_t (b(s_t, z_t) − R_t)²

A^l_t = R_t − b(s_t, z_t) uses the latent-dependent baseline (unbiased by Lemma 2; GAE λ = 1,
centred). A^h_t = A(s_kp, z_kp) is read at the decision steps (``manager_adv``; the caller may
pass the same array as ``skill_adv``, as the original code does, or one with a state-only
baseline b_h(s)); entries at non-decision steps are ignored.

HierVPG (the thesis's ĝ before PPO) is the same with the likelihood-ratio surrogate w·A in
place of the clipped min: ∇(w·A) at w = 1 is ∇log π · A, so its gradient at the old policy
equals HiPPO's, and differs once ratios leave [1 − ε, 1 + ε].
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from taskrl.agents.ppo.losses import clipped_surrogate_loss, value_loss

sg = jax.lax.stop_gradient


def categorical_log_prob(logits: jax.Array, z: jax.Array) -> jax.Array:
    """log π_h(z | s) from ``logits (..., n)`` and integer skills ``z (...)`` → ``(...)``."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return jnp.take_along_axis(logp, jnp.asarray(z, jnp.int32)[..., None], axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array) -> jax.Array:
    """H[softmax(logits)]: ``(..., n)`` → ``(...)``."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def likelihood_ratio_loss(
    log_prob: jax.Array, old_log_prob: jax.Array, adv: jax.Array, clip_eps: float = 0.0
) -> tuple[jax.Array, dict[str, Any]]:
    """−E_t[w_t A_t], w_t = exp(log π − sg(log π_old)), the unclipped (vanilla policy-gradient)
    surrogate; ``clip_eps`` is unused (same signature as ``clipped_surrogate_loss``)."""
    del clip_eps
    log_ratio = log_prob - sg(old_log_prob)
    ratio = jnp.exp(log_ratio)
    loss = -jnp.mean(ratio * sg(adv))
    return loss, {"approx_kl": jnp.mean(ratio - 1.0 - log_ratio)}


def _hier_loss(
    surrogate,
    skill_log_prob, old_skill_log_prob, skill_adv,
    manager_log_prob, old_manager_log_prob, manager_adv, decision,
    mean_period, clip_eps, values, old_values, targets, value_coef, value_clip,
):
    skill_loss, skill_info = surrogate(skill_log_prob, old_skill_log_prob, skill_adv, clip_eps)

    # Manager: the surrogates are means over B, the mask enters through A·d (d ∈ {0, 1},
    # so min{w A d, clip(w) A d} = d · min{w A, clip(w) A}); rescale B-mean → decision mean.
    mask = jnp.asarray(decision, jnp.float32)
    n_dec = jnp.maximum(jnp.sum(mask), 1.0)
    batch = mask.size
    log_prob_h = jnp.where(mask > 0, manager_log_prob, sg(old_manager_log_prob))
    man_sum, _ = surrogate(log_prob_h, old_manager_log_prob, manager_adv * mask, clip_eps)
    manager_loss = man_sum * (batch / n_dec)
    log_ratio_h = sg(log_prob_h - old_manager_log_prob)
    ratio_h = jnp.exp(log_ratio_h)
    manager_info = {
        "manager_clip_fraction": jnp.sum(mask * (jnp.abs(ratio_h - 1.0) > clip_eps)) / n_dec,
        "manager_approx_kl": jnp.sum(mask * (ratio_h - 1.0 - log_ratio_h)) / n_dec,
        "n_decisions": jnp.sum(mask),
    }

    loss = manager_loss / mean_period + skill_loss
    info = {"manager_loss": manager_loss, "skill_loss": skill_loss, **manager_info,
            **{f"skill_{k}": v for k, v in skill_info.items()}}
    if values is not None:
        v_loss = value_loss(values, old_values, targets, value_clip)
        loss = loss + value_coef * v_loss
        info["value_loss"] = v_loss
    info["loss"] = loss
    return loss, info


def hippo_loss(
    skill_log_prob: jax.Array, old_skill_log_prob: jax.Array, skill_adv: jax.Array,
    manager_log_prob: jax.Array, old_manager_log_prob: jax.Array, manager_adv: jax.Array,
    decision: jax.Array, mean_period: float, clip_eps: float,
    values: jax.Array | None = None, old_values: jax.Array | None = None,
    targets: jax.Array | None = None, value_coef: float = 0.5, value_clip: float | None = None,
) -> tuple[jax.Array, dict[str, Any]]:
    """−L^CLIP_HiPPO (+ c_V · baseline loss): see the module docstring. All arrays ``(B,)``:
    ``skill_log_prob`` = log π_l(a_t|s_t,z_t) under the current parameters, ``old_*`` from
    the rollout, ``manager_log_prob`` = log π_h(z_t|s_t) (only read where ``decision``),
    ``decision`` bool/0-1; ``values`` = b(s_t, z_t) with ``old_values`` / ``targets`` for the
    (optionally clipped) value loss, left out when ``values`` is None. Returns
    ``(loss, info)``; ``info["manager_loss"]`` is the manager's mean over decision steps
    *before* the ÷ p̄, ``info["skill_loss"]`` the skill term, ``info["value_loss"]`` the
    baseline's ½ MSE (unweighted), plus clip fractions / approximate KLs of both levels and
    ``n_decisions``."""
    return _hier_loss(
        clipped_surrogate_loss, skill_log_prob, old_skill_log_prob, skill_adv,
        manager_log_prob, old_manager_log_prob, manager_adv, decision, mean_period, clip_eps,
        values, old_values, targets, value_coef, value_clip,
    )


def hiervpg_loss(
    skill_log_prob: jax.Array, old_skill_log_prob: jax.Array, skill_adv: jax.Array,
    manager_log_prob: jax.Array, old_manager_log_prob: jax.Array, manager_adv: jax.Array,
    decision: jax.Array, mean_period: float,
    values: jax.Array | None = None, old_values: jax.Array | None = None,
    targets: jax.Array | None = None, value_coef: float = 0.5, value_clip: float | None = None,
) -> tuple[jax.Array, dict[str, Any]]:
    """HierVPG: :func:`hippo_loss` with −w·A instead of the clipped min at both levels (same
    arguments, no ``clip_eps``)."""
    return _hier_loss(
        likelihood_ratio_loss, skill_log_prob, old_skill_log_prob, skill_adv,
        manager_log_prob, old_manager_log_prob, manager_adv, decision, mean_period, 0.0,
        values, old_values, targets, value_coef, value_clip,
    )

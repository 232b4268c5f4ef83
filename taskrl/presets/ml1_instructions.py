"""Presets for thesis 003's central comparison at this machine's scale: Meta-World ML1 (one task
class, hidden goals, 50 train and 50 other test goals) with demonstrations, with language, or
with rewards only (Fig 5.3's arms), the same learner and core for every arm.

ML1 hides the goal from the observation and draws a new goal per task, so a rewards-only agent
must find it by exploring within an episode's trials, while a demonstration shows it. Settings:
the ``-quick`` Meta-World schedule of :mod:`taskrl.presets.instructions_fig5_3` (GTrXL with 2
layers, d_model 64, memory 64, segment 32, 20 envs, batch 32, T_target 10, lr 3e-4, replay
ratio 4, tanh mean, observation LayerNorm, PopArt, 3 trials per episode, action repeat 2), 3M
env steps, evaluation every 100k on the train and test goals (10 episodes each). ``-gru``: the
same with a GRU core of width 128 (a cheaper memory).

``-gym-learner``: the V-MPO settings that learn on Gym (``GYM_LEARNER``, from ``vmpo-hopper``'s
:data:`~taskrl.presets.vmpo_gym.REFERENCE_MULTIPLIERS`): a second Adam for the multipliers at
1e-2, one learned std per action dimension, gradient-norm clipping at 0.5, and Stoix's bounds and
initial multipliers (ε_η 0.05; ε_μ 0.05, ε_Σ 5e-4 per action dimension; η, α_μ from 10, α_Σ from
500). The plain presets keep thesis 003's bounds (the ``-quick`` schedule): on reach-v3 at 500k
env steps both learn alike (test-goal success 0.4-0.6 in every arm, 1 seed per arm;
``results/ml1_reach_check_*.json``), so the thesis' settings stay the default here. The Gym-only
options (observation normaliser, separate value torso) stay off in both: the GTrXL core has the
observation LayerNorm and one torso (``-obsnorm`` below swaps the LayerNorm for the normaliser).

``ml1-<class>-goal-visible`` is rewards only with the goal left in every trial's observation
(Meta-World's goal-observable task; not in the thesis): the same learner on the same goals with
nothing to infer, so it bounds what an instruction can add at the budget, and tells a learner
that cannot reach the goals from a memory that does not find them.

``-obsnorm`` (every mode, goal-visible included): PPO's running observation normaliser (each
feature standardised by its running mean and std, clipped at ±10) in place of the per-sample
observation LayerNorm, nothing else changed. The LayerNorm standardises each observation across
its own features, so what reaches the core is the observation's shape, not where the hand and
the goal are: with the goal in view the plain preset reaches test-goal success 0.46 at 500k env
steps (3 seeds, ``results/ml1_reach_goal_visible_500k.json``), the normaliser 1.0 by 400k
(``results/ml1_reach_goal_visible_obsnorm_500k.json``). Not in the thesis (appendix C has the
LayerNorm, for ML10's dense rewards in the observation)."""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import VMPOConfig
from taskrl.presets.instructions_fig5_3 import QUICK
from taskrl.presets.vmpo_gym import REFERENCE_MULTIPLIERS

GYM_LEARNER_FIELDS = ("multiplier_lr", "state_dependent_std", "max_grad_norm", "per_dim_kl",
                      "eps_eta", "eps_alpha_mu", "eps_alpha_sigma", "eta_init", "alpha_mu_init",
                      "alpha_sigma_init")
GYM_LEARNER = {f: getattr(REFERENCE_MULTIPLIERS, f) for f in GYM_LEARNER_FIELDS}
"""``vmpo-hopper``'s learner settings that carry over to a GTrXL core (module docstring)."""

ML1 = replace(QUICK, total_steps=3_000_000, eval_every=100_000, checkpoint_every=100_000,
              eval_episodes=10)
"""The ``-quick`` Meta-World schedule with thesis 003 appendix C's bounds and one Adam."""

ML1_GYM_LEARNER = replace(ML1, **GYM_LEARNER)
""":data:`ML1` with the V-MPO settings that learn on Gym (the ``-gym-learner`` presets)."""

#: preset task key → Meta-World class
CLASSES = {"reach": "reach-v3", "push": "push-v3", "pick-place": "pick-place-v3"}
MODES = {"demo": "demonstrations", "language": "language instructions",
         "rewards": "rewards only (no instruction phase)"}


def presets() -> dict[str, tuple[VMPOConfig, str]]:
    out: dict[str, tuple[VMPOConfig, str]] = {}
    for key, cls in CLASSES.items():
        for mode, what in MODES.items():
            name = f"ml1-{key}-{mode}"
            cfg = replace(ML1, preset=name, env=f"ML1:task={cls},mode={mode},n_trials=3")
            out[name] = (cfg, (f"Fig 5.3 at small scale: ML1 {cls} with {what}; small GTrXL, "
                              f"{cfg.total_steps:.0e} env steps"))
            gru = replace(cfg, preset=f"{name}-gru", core="gru", d_model=128)
            out[f"{name}-gru"] = (gru, f"ML1 {cls} with {what}; GRU core (128)")
            gym = replace(ML1_GYM_LEARNER, preset=f"{name}-gym-learner", env=cfg.env)
            out[f"{name}-gym-learner"] = (gym, (f"ML1 {cls} with {what}; small GTrXL with "
                                               "vmpo-hopper's learner settings"))
            out[f"{name}-obsnorm"] = (_obsnorm(cfg), (f"ML1 {cls} with {what}; small GTrXL, "
                                                      "running observation normaliser"))
        visible = replace(ML1, preset=f"ml1-{key}-goal-visible",
                          env=f"ML1:task={cls},mode=rewards,n_trials=3,trial_show_goal=true")
        out[visible.preset] = (visible, (f"ML1 {cls}, rewards only with the goal in every trial's "
                                         "observation: the upper bound of the comparison"))
        out[f"{visible.preset}-obsnorm"] = (_obsnorm(visible), (
            f"ML1 {cls}, rewards only with the goal shown; running observation normaliser"))
    return out


def _obsnorm(cfg: VMPOConfig) -> VMPOConfig:
    """``cfg`` with the running observation normaliser instead of the input LayerNorm
    (the ``-obsnorm`` presets, module docstring)."""
    return replace(cfg, preset=f"{cfg.preset}-obsnorm", normalize_obs=True,
                   input_layer_norm=False)

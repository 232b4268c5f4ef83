"""V-MPO presets on plain gymnasium tasks (the parity benchmark's V-MPO rows).

Network as thesis 003 appendix B.1 (Song et al. 2019's Gym setting): a plain MLP torso on the
raw observation (no observation LayerNorm, that is appendix C's Meta-World setting), then
policy and PopArt value heads of 256; here a 2 × 256 torso (the cores module has one width
per core; Song et al.: 512-256), γ 0.99, ε_η 0.01, ε_αμ 0.0075, ε_αΣ 1e-5, η₀ = α₀ = 1.

Appendix B.1's schedule (B 64 segments of n 40, lr 1e-4 for network and multipliers, π_old
every 100 learner steps, replay ratio 1) takes one learner step per 2560 env steps and so
≈ 40 learner steps and no π_old refresh in 100k env steps; Song et al. trained for billions
of steps. ``vmpo-hopper-appb1`` keeps exactly that, so the paper's configuration can be run
and compared. The other presets keep the algorithm and the bounds but use a schedule for
budgets of 1e5-1e6 env steps: B 16 segments, replay ratio 4 (Algorithm 2, §5.1), lr 3e-4,
π_old every 10 learner steps and a multiplier learning rate of 1e-2 (a second Adam; at 1e-4 η
cannot reach the scale of the advantages in a few hundred learner steps).

The continuous-action presets add four changes around the network that the Hopper diagnosis
supports (BENCHMARKS.md, "V-MPO on Hopper-v5"; ``benchmarks/results/vmpo_variants2.json``, 5 seeds
× 1M env steps: 1423 ± 198 against 606 ± 160, and the covariance bound then holds): PPO's running
observation normaliser, one learned std per action dimension instead of a std head (the KL_Σ
excess was per-state jitter of that head), gradient-norm clipping at 0.5 and a separate value
torso. Not in the thesis; each is its own option (``normalize_obs``, ``state_dependent_std``,
``max_grad_norm``, ``separate_value_torso``). The discrete-action presets (categorical policy,
one KL bound) keep the plain network, which learns CartPole faster here.

``vmpo-hopper-rr16`` adds a schedule on top (``HIGH_RATIO``): 16 learner steps per segment
(replay ratio 16, Algorithm 2) on batches of 4 segments, GAE(λ 0.95) targets, π_old every 256
learner steps and ε_αμ 0.015. The bounds hold per π_old period, so refreshing π_old less often
per env step keeps the std from collapsing at a high replay ratio (vmpo_variants3/4), and the
wider ε_αμ gives the mean back the movement per env step that the rarer refresh takes away. On
seeds 0-4 it ended at 2503 ± 515 against 1423 ± 198 (vmpo_variants5); on 10 seeds the two are
within the seed spread (1661 ± 382 and 1339 ± 233, vmpo_variants6_10seeds) and on the held-out
seeds 5-9 the small-budget schedule is ahead, so ``vmpo-hopper`` keeps the small-budget schedule,
which also takes half the wall clock (parity: 211 s against 424 s per 1M run).

``vmpo-hopper`` then takes the bounds and initial multipliers of Stoix's continuous V-MPO
(``REFERENCE_MULTIPLIERS``; vmpo_variants7_stoix, 5 seeds × 1M: 2911 ± 128 against 1423 ± 198 on
the same seeds; ``vmpo-hopper-thesis-bounds`` keeps the earlier settings). The large initial
multipliers carry the gain: the same bounds with the thesis' initial multipliers of 1 end
near the old preset (vmpo_variants8_stoix_eps). They are a setting for budgets of ~1M env steps:
η and α_μ come down from 10 only slowly at the multiplier learning rate, and InvertedPendulum-v5
does not learn with them in the slow test's 80k env steps (it does with the thesis' initial
values), so ``vmpo-invertedpendulum`` keeps :data:`CONTINUOUS`; so does ``vmpo-halfcheetah``,
where they end lower (vmpo_variants10_halfcheetah_ref, 5 seeds × 1M: 1769 ± 241 against
2323 ± 426 with the thesis' bounds; the std they hold at 0.69 falls to 0.57 under the thesis'
bounds, which HalfCheetah gains from). ``vmpo-ant`` puts ``vmpo-hopper``'s settings on Ant-v5
(a body that falls over, as Hopper's does) at 3M env steps, for Fig 5.1's replay ratios at the
budget the Hopper run says is needed (ratio 4 crosses PPO's 500k return at ≈ 0.7M on Hopper).
It does not learn Ant (vmpo_replay_ratio_ant, 3 seeds × 3M: both ratios end below the untrained
policy's standing still; with the std held at 0.69 the control cost per step exceeds the alive
bonus, and with ``init_std=0.3`` the mean policy still ends below standing at 1M:
vmpo_variants11_ant_std). On the ten seeds held out from the choice (5-14) the gain shrinks: 0.62 of taskrl
PPO's final return (parity_vmpo_hopper_heldout; 0.85 over all 15 seeds, parity.json). On those
seeds a faster multiplier Adam (3e-2), 16x the learner steps per env step, a tanh-squashed mean
and a fixed std of 0.3 do not close it (vmpo_variants13-15): the runs that learn reach PPO's
return, and the gap is the share of seeds whose final policies fall early (hopper_gaits_vmpo13).

Since 2026-12-25 ``vmpo-hopper`` runs the network's Adam at 1e-3 (``FAST_ADAM``): on seeds
5-14 it ends at 2429 ± 298 against 1887 ± 416 at 3e-4, mean over the run 1376 against 992
(vmpo_variants16_heldout10; PPO's std starting at 1.0 and free to move did nothing there).
Those seeds chose it, so its parity with PPO was measured on seeds 15-19, which took no part:
0.80 [0.44, 1.20] of taskrl PPO's final return (parity_vmpo_hopper_seeds15to19; at 3e-4 the
held-out seeds gave 0.62). ``vmpo-hopper-lr3e4`` keeps the settings before, the
control of the passes that ran as ``vmpo-hopper`` until then; ``vmpo-ant`` keeps them too.
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import VMPOConfig

GYM = VMPOConfig(
    core="mlp", input_layer_norm=False, d_model=256, core_layers=2, n_envs=16,
    segment_length=40, batch_size=16, replay_ratio=4.0, t_target=10, lr=3e-4,
    multiplier_lr=1e-2, eval_episodes=5,
)
"""The small-budget schedule on the thesis network (the discrete-action presets)."""

CONTINUOUS = replace(GYM, normalize_obs=True, state_dependent_std=False, max_grad_norm=0.5,
                     separate_value_torso=True)
"""The small-budget schedule with the four network changes of the Hopper diagnosis."""

REFERENCE_MULTIPLIERS = replace(CONTINUOUS, per_dim_kl=True, eps_eta=0.05, eps_alpha_mu=0.05,
                                eps_alpha_sigma=5e-4, eta_init=10.0, alpha_mu_init=10.0,
                                alpha_sigma_init=500.0)
""":data:`CONTINUOUS` with the bounds and initial multipliers of Stoix's continuous V-MPO: ε_η
0.05; ε_μ 0.05 and ε_Σ 5e-4 per action dimension; η and α_μ starting at 10, α_Σ at 500 (Stoix
starts them at softplus(10) and softplus(500)); module docstring."""

FAST_ADAM = replace(REFERENCE_MULTIPLIERS, lr=1e-3)
""":data:`REFERENCE_MULTIPLIERS` with the network's Adam at 1e-3 instead of 3e-4 (module
docstring): ``vmpo-hopper`` since 2026-12-25."""

HIGH_RATIO = replace(CONTINUOUS, batch_size=4, replay_ratio=16.0, gae_lambda=0.95, t_target=256,
                     eps_alpha_mu=0.015)
"""16 learner steps per segment, π_old every 256 of them, a wider mean bound (module docstring)."""

APPB1 = VMPOConfig(
    core="mlp", input_layer_norm=False, d_model=256, core_layers=2, n_envs=16,
    segment_length=40, batch_size=64, replay_ratio=1.0, t_target=100, lr=1e-4, eval_episodes=5,
)
"""Thesis 003 appendix B.1 as written (one Adam at 1e-4 for everything, Algorithm 1)."""

# name → (base, env, total env steps, evaluation / checkpoint interval, what)
_ENVS: dict[str, tuple[VMPOConfig, str, int, int, str]] = {
    "vmpo-invertedpendulum": (CONTINUOUS, "InvertedPendulum-v5", 100_000, 10_000,
                              ("small-budget schedule, normaliser / global std / clipping / "
                              "separate value torso")),
    "vmpo-hopper": (FAST_ADAM, "Hopper-v5", 1_000_000, 20_000,
                    ("small-budget schedule at lr 1e-3, normaliser / global std / clipping / "
                     "separate value torso, Stoix's bounds and initial multipliers")),
    "vmpo-hopper-lr3e4": (REFERENCE_MULTIPLIERS, "Hopper-v5", 1_000_000, 20_000,
                          ("small-budget schedule, normaliser / global std / clipping / "
                           "separate value torso, Stoix's bounds and initial multipliers "
                           "(vmpo-hopper until 2026-12-25, the control of the diagnosis' "
                           "sixth to ninth passes)")),
    "vmpo-hopper-thesis-bounds": (CONTINUOUS, "Hopper-v5", 1_000_000, 20_000,
                                  ("small-budget schedule, normaliser / global std / clipping / "
                                   "separate value torso, the thesis' bounds (vmpo-hopper until "
                                   "2026-12-24)")),
    "vmpo-hopper-rr16": (HIGH_RATIO, "Hopper-v5", 1_000_000, 20_000,
                         ("replay ratio 16 with π_old every 256 learner steps, GAE(0.95), ε_αμ "
                          "0.015, normaliser / global std / clipping / separate value torso")),
    "vmpo-halfcheetah": (CONTINUOUS, "HalfCheetah-v5", 1_000_000, 20_000,
                         ("small-budget schedule, normaliser / global std / clipping / separate "
                         "value torso")),
    "vmpo-ant": (REFERENCE_MULTIPLIERS, "Ant-v5", 3_000_000, 100_000,
                 ("vmpo-hopper's settings (Stoix's bounds and initial multipliers) on Ant, "
                  "for Fig 5.1's replay ratios at the budget Hopper says is needed")),
    "vmpo-hopper-appb1": (APPB1, "Hopper-v5", 1_000_000, 20_000,
                          "thesis 003 appendix B.1's settings exactly"),
    # Discrete actions: a categorical policy with one KL bound (ε_αμ; Song et al. 2019)
    "vmpo-cartpole": (GYM, "CartPole-v1", 100_000, 5_000, "small-budget schedule"),
    "vmpo-acrobot": (GYM, "Acrobot-v1", 300_000, 15_000, "small-budget schedule"),
}


def presets() -> dict[str, tuple[VMPOConfig, str]]:
    out: dict[str, tuple[VMPOConfig, str]] = {}
    for name, (base, env, steps, every, what) in _ENVS.items():
        cfg = replace(base, preset=name, env=env, total_steps=steps, eval_every=every,
                      checkpoint_every=every)
        out[name] = (cfg, (f"V-MPO on {env}, MLP core (thesis 003 App. B.1 network), {what}, "
                          f"{steps:.0e} env steps"))
    return out

"""V-MPO presets on plain gymnasium MuJoCo tasks (the parity benchmark's V-MPO rows).

Network as thesis 003 appendix B.1 (Song et al. 2019's Gym setting): a plain MLP torso on the
raw observation (no observation LayerNorm, that is appendix C's Meta-World setting), then
policy and PopArt value heads of 256; here a 2 × 256 torso (the cores module has one width
per core; Song et al.: 512-256), γ 0.99, ε_η 0.01, ε_αμ 0.0075, ε_αΣ 1e-5, η₀ = α₀ = 1.

Appendix B.1's schedule (B 64 segments of n 40, lr 1e-4 for network and multipliers, π_old
every 100 learner steps, replay ratio 1) takes one learner step per 2560 env steps and so
≈ 40 learner steps and no π_old refresh in 100k env steps; Song et al. trained for billions
of steps. These presets keep the algorithm and the bounds but use a schedule for budgets of
1e5-1e6 env steps: B 16 segments, replay ratio 4 (Algorithm 2, §5.1), lr 3e-4, π_old every
10 learner steps and a multiplier learning rate of 1e-2 (a second Adam; at 1e-4 η cannot
reach the scale of the advantages in a few hundred learner steps).
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import VMPOConfig

GYM = VMPOConfig(
    core="mlp", input_layer_norm=False, d_model=256, core_layers=2, n_envs=16,
    segment_length=40, batch_size=16, replay_ratio=4.0, t_target=10, lr=3e-4,
    multiplier_lr=1e-2, eval_episodes=5,
)

# name → (env, total env steps, evaluation / checkpoint interval)
_ENVS: dict[str, tuple[str, int, int]] = {
    "vmpo-invertedpendulum": ("InvertedPendulum-v5", 100_000, 10_000),
    "vmpo-hopper": ("Hopper-v5", 1_000_000, 20_000),
    # Discrete actions: a categorical policy with one KL bound (ε_αμ; Song et al. 2019)
    "vmpo-cartpole": ("CartPole-v1", 100_000, 5_000),
    "vmpo-acrobot": ("Acrobot-v1", 300_000, 15_000),
}


def presets() -> dict[str, tuple[VMPOConfig, str]]:
    out: dict[str, tuple[VMPOConfig, str]] = {}
    for name, (env, steps, every) in _ENVS.items():
        cfg = replace(GYM, preset=name, env=env, total_steps=steps, eval_every=every,
                      checkpoint_every=every)
        desc = (f"V-MPO on {env}, MLP core without observation LayerNorm (thesis 003 App. "
                f"B.1), small-budget schedule, {steps:.0e} env steps")
        out[name] = (cfg, desc)
    return out

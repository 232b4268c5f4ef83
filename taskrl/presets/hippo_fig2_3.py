"""Thesis 001 Fig 2.3-2.5 (HiPPO chapter) on Snake Gather, Ant Gather, Hopper Block and
HalfCheetah Block: flat PPO, PPO with action repeat 10, HiPPO with random p ∈ [5, 15]
(``hippo-*``), HiPPO p = 10 (``hippo-p10-*``), HiPPO p = 1 (``hippo-p1-*``), HiPPO without the
latent-dependent baseline (``hippo-nolatent-*``, Fig 2.4) and HierVPG (``hiervpg-*``, Fig 2.5).

Original budgets (docs/originals.md "HiPPO"): Gather batch 1e5 env steps per iteration, horizon
5000, 2000 iterations; Block batch 5e4, horizon 1000 (the same batches for HiPPO, 6 skills).
``-quick`` variants (8 envs × 256 steps per iteration, 200k env steps, 500-step Gather
episodes) fit this 2-core machine; they keep the thesis' γ, λ, clip and epochs but take the
learning rate :data:`QUICK_LR` (the thesis' 3e-3 belongs to its 5e4–1e5-step batches).
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import HiPPOConfig, PPOConfig, RunConfig

ENVS = {
    "snakegather": ("SnakeGather", 20, 5000, 2000),
    "antgather": ("AntGather", 20, 5000, 2000),
    "hopperblock": ("HopperBlock", 50, 1000, 2000),
    "halfcheetahblock": ("HalfCheetahBlock", 50, 1000, 2000),
}
QUICK_GATHER_STEPS = 500

QUICK_LR = 3e-4
"""Learning rate of the ``-quick`` PPO / HiPPO / DIAYN presets (our choice, SB3's PPO default
for its 2048-step batches). At the quick batch of 2048 env steps (40 Adam steps per iteration)
the thesis' 3e-3 does not optimise: on HalfCheetah Block (seed 0, 600k env steps) flat PPO ran
at clip fractions 0.6–0.85 and approximate KL up to 0.6 per iteration and HiPPO's skills at
0.5–0.8, HiPPO's deterministic evaluation ended at 0.0; at 3e-4 the clip fractions are
0.2–0.4 (KL ≈ 0.005) and HiPPO's evaluation reached 2.5 walls."""

#: HiPPO variants: preset prefix → (HiPPOConfig overrides, description)
HIPPO_VARIANTS: dict[str, tuple[dict, str]] = {
    "hippo": ({}, "HiPPO, random p in [5, 15]"),
    "hippo-p10": ({"p_min": 10, "p_max": 10}, "HiPPO, fixed p = 10"),
    "hippo-p1": ({"p_min": 1, "p_max": 1}, "HiPPO, p = 1 (manager acts every step)"),
    "hippo-nolatent": ({"latent_baseline": False}, "HiPPO, random p, state-only baseline"),
    "hiervpg": ({"objective": "hiervpg"}, "HierVPG (no clipping), random p"),
}


def presets() -> dict[str, tuple[RunConfig, str]]:
    out: dict[str, tuple[RunConfig, str]] = {}
    for key, (env, n_envs, horizon, iters) in ENVS.items():
        opt = f":max_episode_steps={horizon}" if "Gather" in env else f":horizon={horizon}"
        quick_opt = f":max_episode_steps={QUICK_GATHER_STEPS}" if "Gather" in env else ""
        full = PPOConfig(env=env + opt, n_envs=n_envs, rollout_length=horizon,
                         total_steps=n_envs * horizon * iters, eval_every=n_envs * horizon * 20,
                         checkpoint_every=n_envs * horizon * 10)
        quick = PPOConfig(env=env + quick_opt, n_envs=8, rollout_length=256, total_steps=200_000,
                          eval_every=20_480, checkpoint_every=40_960, lr=QUICK_LR)
        for variant, repeat in (("ppo", 1), ("ppo-repeat", 10)):
            what = "flat PPO" if repeat == 1 else "PPO with action repeat 10"
            name = f"{variant}-{key}"
            out[name] = (replace(full, preset=name, action_repeat=repeat),
                         f"Fig 2.3-2.5 baseline: {what} on {env}, original budget")
            out[name + "-quick"] = (replace(quick, preset=name + "-quick", action_repeat=repeat),
                                    f"{what} on {env}, 200k env steps (fits this machine)")
        shared = ("env", "n_envs", "rollout_length", "total_steps", "eval_every",
                  "checkpoint_every", "lr")
        for prefix, (overrides, what) in HIPPO_VARIANTS.items():
            name = f"{prefix}-{key}"
            for suffix, base, budget in (("", full, "original budget"),
                                         ("-quick", quick, "200k env steps")):
                cfg = HiPPOConfig(preset=name + suffix, **{k: getattr(base, k) for k in shared},
                                  **overrides)
                fig = "Fig 2.4" if prefix == "hippo-nolatent" else (
                    "Fig 2.5" if prefix == "hiervpg" else "Fig 2.3")
                out[name + suffix] = (cfg, f"{fig}: {what} on {env}, {budget}")
    return out

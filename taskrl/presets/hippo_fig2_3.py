"""Flat baselines of thesis 001 Fig 2.3-2.5 (HiPPO chapter): flat PPO and PPO with action repeat
on Snake Gather, Ant Gather, Hopper Block and HalfCheetah Block.

Original budgets (ORIGINALS.md "HiPPO"): Gather batch 1e5 env steps per iteration, horizon
5000, 2000 iterations; Block batch 5e4, horizon 1000. ``-quick`` variants (8 envs × 256 steps
per iteration, 200k env steps, 500-step Gather episodes) fit this 2-core machine. The HiPPO
presets themselves come with the HiPPO trainer.
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import PPOConfig

ENVS = {
    "snakegather": ("SnakeGather", 20, 5000, 2000),
    "antgather": ("AntGather", 20, 5000, 2000),
    "hopperblock": ("HopperBlock", 50, 1000, 2000),
    "halfcheetahblock": ("HalfCheetahBlock", 50, 1000, 2000),
}
QUICK_GATHER_STEPS = 500


def presets() -> dict[str, tuple[PPOConfig, str]]:
    out: dict[str, tuple[PPOConfig, str]] = {}
    for key, (env, n_envs, horizon, iters) in ENVS.items():
        opt = f":max_episode_steps={horizon}" if "Gather" in env else f":horizon={horizon}"
        quick_opt = f":max_episode_steps={QUICK_GATHER_STEPS}" if "Gather" in env else ""
        full = PPOConfig(env=env + opt, n_envs=n_envs, rollout_length=horizon,
                         total_steps=n_envs * horizon * iters, eval_every=n_envs * horizon * 20,
                         checkpoint_every=n_envs * horizon * 10)
        quick = PPOConfig(env=env + quick_opt, n_envs=8, rollout_length=256, total_steps=200_000,
                          eval_every=20_480, checkpoint_every=40_960)
        for variant, repeat in (("ppo", 1), ("ppo-repeat", 10)):
            what = "flat PPO" if repeat == 1 else "PPO with action repeat 10"
            name = f"{variant}-{key}"
            out[name] = (replace(full, preset=name, action_repeat=repeat),
                         f"Fig 2.3-2.5 baseline: {what} on {env}, original budget")
            out[name + "-quick"] = (replace(quick, preset=name + "-quick", action_repeat=repeat),
                                    f"{what} on {env}, 200k env steps (fits this machine)")
    return out

"""SAC and TD3 on plain gymnasium MuJoCo envs (one-task families, relabeler none).

These are the learners' trust checks against Stable-Baselines3 (``benchmarks/parity.py``),
with SB3 / rl-zoo's MuJoCo settings: 256-256 nets, lr 3e-4, γ 0.99, τ 0.005, batch 256,
replay 1e6, 10 000 warm-up steps, one gradient step per env step (here: 1000 updates after
each 1000-step episode, the hindsight trainer's loop of whole episodes), SAC's automatic
temperature from α = 1 with target entropy −|A|, and torch.nn.Linear's initialisation
(``torch_init``: U(±1/√fan_in) weights and biases, as SB3's nets start); TD3 (Fujimoto et
al. 2018 §6.1): exploration noise 0.1, smoothing 0.2 clipped at 0.5, actor every 2 critic
updates. Evaluation: 5 deterministic episodes.
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import GHConfig

ENVS = {"halfcheetah": "HalfCheetah-v5", "hopper": "Hopper-v5", "walker2d": "Walker2d-v5",
        "ant": "Ant-v5", "invertedpendulum": "InvertedPendulum-v5"}

BASE = GHConfig(
    relabeler="none", hidden=(256, 256), torch_init=True, lr=3e-4, gamma=0.99, tau=5e-3, batch_size=256,
    replay_size=1_000_000, warmup_steps=10_000, steps_per_loop=1000, updates_per_loop=1000,
    total_steps=1_000_000, eval_every=10_000, checkpoint_every=50_000,
)


def presets() -> dict[str, tuple[GHConfig, str]]:
    out: dict[str, tuple[GHConfig, str]] = {}
    for key, env in ENVS.items():
        for agent in ("sac", "td3"):
            name = f"{agent}-{key}"
            cfg = replace(BASE, preset=name, env=env, agent=agent)
            desc = f"{agent.upper()} on {env} (one-task family), SB3 / rl-zoo settings"
            out[name] = (cfg, desc + ", 1e6 env steps")
    return out

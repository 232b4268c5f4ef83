"""Presets for thesis 003's central comparison at this machine's scale: Meta-World ML1 (one task
class, hidden goals, 50 train and 50 other test goals) with demonstrations, with language, or
with rewards only (Fig 5.3's arms), the same learner and core for every arm.

ML1 hides the goal from the observation and draws a new goal per task, so a rewards-only agent
must find it by exploring within an episode's trials, while a demonstration shows it. Settings:
the ``-quick`` Meta-World schedule of :mod:`taskrl.presets.instructions_fig5_3` (GTrXL with 2
layers, d_model 64, memory 64, segment 32, 20 envs, batch 32, T_target 10, lr 3e-4, replay
ratio 4, tanh mean, observation LayerNorm, PopArt, 3 trials per episode, action repeat 2), 3M
env steps, evaluation every 100k on the train and test goals (10 episodes each). ``-gru``: the
same with a GRU core of width 128 (a cheaper memory)."""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import VMPOConfig
from taskrl.presets.instructions_fig5_3 import QUICK

ML1 = replace(QUICK, total_steps=3_000_000, eval_every=100_000, checkpoint_every=100_000,
              eval_episodes=10)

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
    return out

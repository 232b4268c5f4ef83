"""Presets for thesis 001, Figure 3.4 (c) Fetch, (d) HalfCheetahMultiObjective, (e) AntDirection.

``gh-<family>-<strategy>`` with the Generalized Hindsight code's SAC settings (docs/originals.md,
"SAC settings used"): 256-256 nets, batch 256, 100 gradient steps per train loop, lr 3e-3,
τ 5e-3, 1000 warm-up steps; Fetch γ 0.98, 250 env steps per loop, replay 2.5e5; HalfCheetah and
Ant γ 0.99, 1000 env steps per loop, replay 1e6; K = 100 candidates, AIR cache N = 500; 25 fixed
evaluation tasks (the families' ``eval_tasks``; Ant's evenly spaced). Strategies: none, random
(IU), advantage, air, and her for Fetch (its goal part). The thesis does not state the x-axis
budget of Fig 3.4 in text; ``total_steps`` here is ours.

``gh-<family>-<strategy>-quick``: the same settings at a budget sized for this 2-core machine
(HalfCheetah / Ant 100k env steps, Fetch 50k; evaluation every 10k / 5k). The AntDirection quick
variants also keep N = 500 (AIR is the expensive strategy there: the Ant reward is not linear in
z, see taskrl/tasks/ant_direction.py).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from taskrl.config import GHConfig
from taskrl.presets.gh_fig3_4 import DESCRIPTIONS

_SHARED: dict[str, Any] = {
    "hidden": (256, 256), "batch_size": 256, "updates_per_loop": 100, "lr": 3e-3, "tau": 5e-3,
    "warmup_steps": 1000, "n_candidates": 100, "cache_size": 500,
}

FETCH = GHConfig(env="Fetch", gamma=0.98, steps_per_loop=250, replay_size=250_000,
                 total_steps=500_000, eval_every=10_000, checkpoint_every=50_000, **_SHARED)
HALF_CHEETAH = GHConfig(env="HalfCheetahMultiObjective", gamma=0.99, steps_per_loop=1000,
                        replay_size=1_000_000, total_steps=1_000_000, eval_every=20_000,
                        checkpoint_every=100_000, **_SHARED)
ANT = replace(HALF_CHEETAH, env="AntDirection")

QUICK: dict[str, dict[str, Any]] = {
    "fetch": {"total_steps": 50_000, "eval_every": 5_000, "checkpoint_every": 10_000},
    "halfcheetahmultiobjective": {"total_steps": 100_000, "eval_every": 10_000,
                                  "checkpoint_every": 20_000},
    "antdirection": {"total_steps": 100_000, "eval_every": 10_000, "checkpoint_every": 20_000},
}
FIGURE = {"fetch": "c", "halfcheetahmultiobjective": "d", "antdirection": "e"}


def presets() -> dict[str, tuple[GHConfig, str]]:
    out: dict[str, tuple[GHConfig, str]] = {}
    for base, key, labels in (
        (FETCH, "fetch", ("none", "random", "her", "advantage", "air")),
        (HALF_CHEETAH, "halfcheetahmultiobjective", ("none", "random", "advantage", "air")),
        (ANT, "antdirection", ("none", "random", "advantage", "air")),
    ):
        for label in labels:
            name = f"gh-{key}-{label}"
            desc = f"thesis 001 Fig 3.4{FIGURE[key]} {base.env}: {DESCRIPTIONS[label]}"
            out[name] = (replace(base, preset=name, relabeler=label), desc)
            quick = replace(base, preset=f"{name}-quick", relabeler=label, **QUICK[key])
            size = f"{quick.total_steps // 1000}k env steps (sized for 2 CPU cores)"
            out[f"{name}-quick"] = (quick, f"{desc}; {size}")
    return out

"""Presets for thesis 001, Figure 3.4 (a) PointTrajectory and (b) PointReacher.

Hyperparameters follow the Generalized Hindsight code (docs/originals.md, "SAC settings used").
The thesis does not give the x-axis budget of Fig 3.4 in text; ``total_steps`` here is ours.
Evaluation: 500 fixed random tasks (the original evaluated the point envs on random tasks).
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import GHConfig

POINT_TRAJECTORY = GHConfig(
    env="PointTrajectory", hidden=(400, 300), batch_size=128, gamma=0.90, steps_per_loop=75,
    updates_per_loop=100, replay_size=100_000, total_steps=30_000, eval_every=1500,
    checkpoint_every=3000, eval_tasks=500,
)
POINT_REACHER = GHConfig(
    env="PointReacher", hidden=(300, 300, 300), batch_size=256, gamma=0.97, steps_per_loop=20,
    updates_per_loop=100, replay_size=2000, total_steps=20_000, eval_every=1000,
    checkpoint_every=2000, eval_tasks=500,
)

POINT_REACHER_SPARSE = replace(POINT_REACHER, env="PointReacher:sparse=1")
"""Fig 3.4b with the original code's sparse goal term 1·exp(−d²/0.08²) (its ``--sparse 1``)
instead of the dense 0.2 − d; everything else as :data:`POINT_REACHER`."""

DESCRIPTIONS = {
    "none": "no relabeling (plain multi-task SAC)",
    "random": "IU: one random task z' ~ T per trajectory",
    "her": "HER future strategy on the goal part of z",
    "max_reward": "maximum-reward relabeling (thesis 001 Eq. 3.6)",
    "advantage": "advantage relabeling (thesis 001 Algorithm 5)",
    "air": "approximate-IRL relabeling, K=100, N=500 (thesis 001 Algorithm 4)",
}


def presets() -> dict[str, tuple[GHConfig, str]]:
    out: dict[str, tuple[GHConfig, str]] = {}
    for base, env_key, labels in (
        (POINT_TRAJECTORY, "pointtrajectory", ("none", "random", "advantage", "air")),
        (POINT_REACHER, "pointreacher", ("none", "random", "her", "advantage", "air")),
        (POINT_REACHER_SPARSE, "pointreacher-sparse",
         ("none", "random", "her", "advantage", "air")),
    ):
        for label in labels:
            name = f"gh-{env_key}-{label}"
            desc = f"thesis 001 Fig 3.4{'a' if env_key == 'pointtrajectory' else 'b'} {base.env}: "
            out[name] = (replace(base, preset=name, relabeler=label), desc + DESCRIPTIONS[label])
    # The sparse goal term: where AIR's lead over None shows at this budget (5 seeds, AIR
    # +10.6 s.e. of the difference; none on the dense term: benchmarks/results/gh_goal_term.json)
    quick = replace(
        POINT_REACHER_SPARSE, preset="quickstart", relabeler="air", hidden=(128, 128),
        updates_per_loop=40, total_steps=8000, eval_every=500, checkpoint_every=2000,
    )
    out["quickstart"] = (
        quick, ("AIR on PointReacher (sparse goal term), small nets and budget: about a minute "
                "on 2 CPU cores")
    )
    return out

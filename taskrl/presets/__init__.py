"""Preset registry: name → (config, one-line description). One module per thesis figure."""

from __future__ import annotations

from taskrl.config import RunConfig
from taskrl.errors import TaskRLError
from taskrl.presets import (
    gh_fig3_4,
    gh_mujoco,
    hippo_baselines,
    hippo_fig2_3,
    instructions_fig5_3,
    offpolicy_gym,
    ppo_gym,
    vmpo_fig5_1,
    vmpo_gym,
)

PRESETS: dict[str, tuple[RunConfig, str]] = {
    **gh_fig3_4.presets(), **gh_mujoco.presets(), **hippo_fig2_3.presets(),
    **hippo_baselines.presets(), **vmpo_fig5_1.presets(),
    **instructions_fig5_3.presets(), **ppo_gym.presets(), **vmpo_gym.presets(), **offpolicy_gym.presets(),
}


def get_preset(name: str) -> RunConfig:
    if name not in PRESETS:
        raise TaskRLError(
            f"unknown preset {name!r}; valid: {', '.join(PRESETS)} (see `taskrl list`)"
        )
    return PRESETS[name][0]


__all__ = ["PRESETS", "get_preset"]

"""Preset registry: name → (config, one-line description). One module per thesis figure."""

from __future__ import annotations

import difflib

from taskrl.config import RunConfig
from taskrl.errors import TaskRLError
from taskrl.presets import (
    gh_fig3_4,
    gh_mujoco,
    hippo_baselines,
    hippo_fig2_3,
    instructions_fig5_3,
    ml1_instructions,
    offpolicy_gym,
    ppo_gym,
    vmpo_fig5_1,
    vmpo_gym,
)

PRESETS: dict[str, tuple[RunConfig, str]] = {
    **gh_fig3_4.presets(), **gh_mujoco.presets(), **hippo_fig2_3.presets(),
    **hippo_baselines.presets(), **vmpo_fig5_1.presets(),
    **instructions_fig5_3.presets(), **ml1_instructions.presets(), **ppo_gym.presets(), **vmpo_gym.presets(), **offpolicy_gym.presets(),
}


def get_preset(name: str) -> RunConfig:
    if name not in PRESETS:
        raise TaskRLError(unknown_preset_message(name))
    return PRESETS[name][0]


def unknown_preset_message(name: str) -> str:
    """One line for an unknown preset: the closest names (a typo), or else the name prefixes
    the presets start with; ``taskrl list`` shows all of them with a description."""
    close = difflib.get_close_matches(name, list(PRESETS), n=5, cutoff=0.6)
    if close:
        hint = f"did you mean {', '.join(close)}?"
    else:
        prefixes = dict.fromkeys(p.split("-")[0] + ("-" if "-" in p else "") for p in PRESETS)
        hint = f"preset names start with {', '.join(prefixes)}"
    return f"unknown preset {name!r}; {hint} (`taskrl list` shows all {len(PRESETS)})"


__all__ = ["PRESETS", "get_preset"]

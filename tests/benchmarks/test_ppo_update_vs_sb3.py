"""taskrl's PPO update equals Stable-Baselines3's on the same weights and data (SB3 as the
oracle of the whole learning rule: GAE with time-limit bootstrapping, the clipped objective,
per-batch advantage normalisation, the value weight, the gradient-norm clip and Adam)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import ppo_update_vs_sb3 as check
from _fresh_process import in_fresh_process


@pytest.mark.parametrize("preset", ["ppo-hopper", "ppo-halfcheetah"])
def test_one_update_matches_sb3(preset: str) -> None:
    # HalfCheetah never terminates: 1100 steps hold one time-limit truncation to bootstrap
    res = in_fresh_process(check.compare, preset=preset, steps=1100, epochs=3, seed=1)
    if preset == "ppo-halfcheetah":
        assert res["truncations"] == 1
    else:
        assert res["episodes_ended"] > 5  # the untrained hopper falls: terminations
    assert res["gae_advantage_max_abs_diff"] < 1e-4 * max(1.0, res["advantage_abs_max"])
    assert res["gae_return_max_abs_diff"] < 1e-3
    # every parameter moved, and taskrl's move equals SB3's to float32 noise
    for name, p in res["params"].items():
        assert p["max_abs_change_sb3"] > 1e-5, name
        assert p["diff_over_change"] < 5e-3, (name, p)

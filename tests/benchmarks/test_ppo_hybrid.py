"""The hybrid of ``benchmarks/ppo_hybrid.py`` (SB3 collects, taskrl's PPO updates) trains as
SB3's own ``train()`` does on the same buffer: the diagnostic compares collection sides only if
its rollout conversion and weight copies are exact."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import ppo_hybrid


def test_hybrid_train_equals_sb3_train() -> None:
    # the untrained hopper falls every ~20 steps: episode starts all through the buffer, and a
    # time-limit bootstrap is SB3's own (already in the buffer's rewards), so not re-checked
    res = ppo_hybrid.check_train("ppo-hopper", steps=512, epochs=3, seed=3)
    for name, p in res.items():
        assert p["max_abs_change"] > 1e-5, name
        assert p["diff_over_change"] < 5e-3, (name, p)

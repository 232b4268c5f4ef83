"""The hybrid of ``benchmarks/ppo_hybrid.py`` (SB3 collects, taskrl's PPO updates) trains as
SB3's own ``train()`` does on the same buffer: the diagnostic compares collection sides only if
its rollout conversion and weight copies are exact."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "investigations"))

import ppo_hybrid
from _fresh_process import in_fresh_process


def test_hybrid_train_equals_sb3_train() -> None:
    # the untrained hopper falls every ~20 steps: episode starts all through the buffer, and a
    # time-limit bootstrap is SB3's own (already in the buffer's rewards), so not re-checked
    res = in_fresh_process(ppo_hybrid.check_train, preset="ppo-hopper", steps=512, epochs=3,
                           seed=3)
    for name, p in res.items():
        assert p["max_abs_change"] > 1e-5, name
        assert p["diff_over_change"] < 5e-3, (name, p)


def _run(seed: int, returns: list[float]) -> dict:
    return {"seed": seed, "checkpoints": [{"env_steps": 50_000 * i, "eval_return": r}
                                          for i, r in enumerate(returns)]}


def test_pool_counts_each_run_once(tmp_path: Path) -> None:
    import json

    a, b = [0.0, 100, 900, 950, 980, 990, 999], [0.0, 300, 2000, 2500, 3000, 3100, 3200]
    hybrid_file = {"preset": "ppo-hopper", "steps": 300_000, "arms": {
        "sb3": {"runs": [_run(2, b), _run(3, a)]},
        "taskrl": {"runs": [_run(0, a)]},
        "sb3-collect+taskrl-update": {"runs": [_run(0, b), _run(1, b)]}}}
    parity_file = {"pairs": {"ppo-hopper": {"env_steps": 300_000, "runs": [_run(0, a), _run(1, a)],
                                            "peer_runs": [_run(2, b), _run(4, a)]}}}
    (tmp_path / "ppo_hybrid.json").write_text(json.dumps(hybrid_file))
    (tmp_path / "parity.json").write_text(json.dumps(parity_file))
    res = ppo_hybrid.pool(tmp_path, "ppo-hopper", 300_000)
    (tmp_path / "ppo_hybrid_pooled.json").write_text(json.dumps(res))  # not a source itself
    assert ppo_hybrid.pool(tmp_path, "ppo-hopper", 300_000)["arms"] == res["arms"]
    arms = res["arms"]
    # SB3 seed 2 is in both files with the same curve: once; taskrl seed 0 in both: once
    assert arms["sb3"]["n"] == 3 and sorted(arms["sb3"]["seeds"]) == [2, 3, 4]
    assert arms["taskrl"]["n"] == 2
    assert arms["taskrl"]["runs_below_1000_at_every_late_eval"] == 2
    assert arms["taskrl"]["late_mean"] == pytest.approx(np.mean(a[-5:]))
    lo, hi = arms["sb3"]["final_ci95"]
    assert lo <= arms["sb3"]["final_mean"] <= hi
    assert arms["sb3-collect+taskrl-update"]["welch_p_vs_taskrl_finals"] < 1e-3

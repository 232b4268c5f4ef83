"""``benchmarks/investigations/ml1_goal_blind.py``: the scripted reach policy with the true goal
against the same policy aimed at the mean train goal, on ML1's real test goals."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "investigations"))

import ml1_goal_blind as gb


@pytest.mark.slow
def test_the_true_goal_solves_reach_and_a_fixed_target_does_not(tmp_path: Path) -> None:
    gb.main(["--out-dir", str(tmp_path), "--name", "blind"])
    res = json.loads((tmp_path / "blind.json").read_text())
    assert res["test_goals"] == 50 and len(res["mean_train_goal"]) == 3
    assert res["oracle_success"] >= 0.9  # the scripted policy solves reach when it sees the goal
    assert res["goal_blind_success"] < res["oracle_success"] - 0.5
    assert 0.0 <= res["share_within_success_radius_of_mean"] < 0.5
    assert min(res["test_goal_std"]) > 0.01  # the goals differ on every axis

"""``benchmarks/gh_mujoco.py``: every setting in the overrides, the margin in standard errors
by hand, and a quick AntDirection run end to end with its direction-following metric."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import gh_mujoco

from taskrl.report.stats import margin_in_se


def test_the_overrides_write_every_setting_that_differs_from_the_preset():
    assert gh_mujoco.overrides("AntDirection", 450_000, False, quick=False) == [
        "total_steps=450000", "eval_every=45000", "checkpoint_every=150000",
        "replay_size=900000", "own_candidate=false"]
    # the earlier 150k run's settings
    assert gh_mujoco.overrides("AntDirection", 150_000, True, quick=False) == [
        "total_steps=150000", "eval_every=15000", "checkpoint_every=50000",
        "replay_size=300000", "own_candidate=true"]


def test_margin_in_standard_errors_by_hand():
    # means 3 and 1; sample variances 2 and 2 over 2 and 2: se = √(2/2 + 2/2) = √2
    assert margin_in_se([2.0, 4.0], [0.0, 2.0]) == (2.0, pytest.approx(2.0 / np.sqrt(2.0)))
    assert margin_in_se([2.0], [0.0, 2.0]) == (1.0, None)


@pytest.mark.slow
def test_quick_ant_run_reports_the_direction_velocity(tmp_path):
    gh_mujoco.main(["--quick", "--families", "AntDirection", "--jobs", "2",
                    "--root", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out")])
    res = json.loads((tmp_path / "out" / "gh_mujoco_quick.json").read_text())
    rows = res["envs"]["AntDirection"]
    assert set(rows) == set(gh_mujoco.STRATEGIES)
    for row in rows.values():
        assert len(row["final_returns"]) == 1
        assert np.isfinite(row["final_direction_velocity_mean"])
    assert res["overrides"]["AntDirection"][-1] == "own_candidate=false"

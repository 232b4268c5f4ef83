"""``benchmarks/gh_mujoco.py``: every setting in the overrides and the margin in standard errors
by hand (AntDirection's direction metric is tested with the family and both hindsight
trainers: tests/tasks/test_mujoco_families.py, tests/trainers/test_hindsight_vectorized.py)."""

from __future__ import annotations

import sys
from pathlib import Path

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
    # --set comes last, so it wins over the script's own settings
    assert gh_mujoco.overrides("AntDirection", 150_000, False, quick=False,
                               extra=["updates_per_loop=1000", "eval_every=5000"])[-2:] == [
        "updates_per_loop=1000", "eval_every=5000"]


def test_a_set_without_an_equals_sign_is_a_one_line_error(tmp_path: Path):
    with pytest.raises(SystemExit, match="--set takes KEY=VALUE"):
        gh_mujoco.main(["--set", "updates_per_loop", "--root", str(tmp_path), "--out-dir",
                        str(tmp_path)])
    assert not list(tmp_path.iterdir())


def test_margin_in_standard_errors_by_hand():
    # means 3 and 1; sample variances 2 and 2 over 2 and 2: se = √(2/2 + 2/2) = √2
    assert margin_in_se([2.0, 4.0], [0.0, 2.0]) == (2.0, pytest.approx(2.0 / 2.0**0.5))
    assert margin_in_se([2.0], [0.0, 2.0]) == (1.0, None)


@pytest.mark.parametrize("strategies", ["advantage,air", "none,hindsight"])
def test_a_strategy_subset_without_none_or_with_an_unknown_name_is_a_one_line_error(
        strategies: str, tmp_path: Path):
    with pytest.raises(SystemExit, match="--strategies must include none"):
        gh_mujoco.main(["--strategies", strategies, "--root", str(tmp_path), "--out-dir",
                        str(tmp_path)])
    assert not list(tmp_path.iterdir())  # nothing trained, nothing written


def test_her_outside_the_goal_families_is_a_one_line_error(tmp_path: Path):
    with pytest.raises(SystemExit, match="--strategies her needs --families within"):
        gh_mujoco.main(["--families", "Fetch,AntDirection", "--strategies", "none,her",
                        "--root", str(tmp_path), "--out-dir", str(tmp_path)])
    assert not list(tmp_path.iterdir())

"""benchmarks/gh_value_error.py without training: which seed dirs it reads, and its summary
over seeds (the analysis itself: tests/analysis/test_value_error.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import gh_value_error


def test_seed_dirs_with_a_checkpoint_in_numeric_order(tmp_path) -> None:
    for name, ckpt in [("seed10", True), ("seed2", True), ("seed3", False), ("seed0", True)]:
        (tmp_path / name / "checkpoints").mkdir(parents=True)
        if ckpt:
            (tmp_path / name / "checkpoints" / "ckpt_0000000100.npz").write_bytes(b"")
    assert [d.name for d in gh_value_error.seed_dirs(tmp_path)] == ["seed0", "seed2", "seed10"]


def _row(adv_bias: float, adv_hat: float, adv_mc: float, rand_bias: float) -> dict:
    return {"strategies": {
        "advantage": {"bias_mean": adv_bias, "advantage_hat_mean": adv_hat,
                      "advantage_mc_mean": adv_mc},
        "random": {"bias_mean": rand_bias}, "own": {"bias_mean": 0.0}}}


def test_summary_over_seeds() -> None:
    s = gh_value_error.summarise([_row(-0.6, 1.5, 0.9, 0.0), _row(-0.4, 1.0, 0.6, 0.1)])
    assert s["advantage"]["bias_mean"] == pytest.approx(-0.5)
    assert s["advantage"]["bias_std"] == pytest.approx(0.1414214, rel=1e-6)
    assert s["random"]["bias_mean"] == pytest.approx(0.05)
    assert s["advantage_error_share"] == pytest.approx((0.6 / 1.5 + 0.4 / 1.0) / 2)
    # A share is undefined where the estimated advantage is not positive: left out.
    assert gh_value_error.summarise([_row(-0.1, -0.2, 0.0, 0.0)])["advantage_error_share"] is None


def test_groups_of_the_results_file_are_kept_only_at_the_same_settings() -> None:
    previous = {"env": "PointReacher", "tasks": 200, "rollouts": 16,
                "meta": {"date": "2026-12-20T06:50:17+0000"},
                "groups": {"none": {"seeds": [], "summary": {}}}}
    kept = gh_value_error.kept_groups(previous, "PointReacher", 200, 16)
    assert kept["none"]["kept_from"] == "2026-12-20T06:50:17+0000"
    assert gh_value_error.kept_groups(previous, "PointReacher", 100, 16) == {}
    assert gh_value_error.kept_groups(previous, "PointTrajectory", 200, 16) == {}
    assert gh_value_error.kept_groups(None, "PointReacher", 200, 16) == {}

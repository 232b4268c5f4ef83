"""``benchmarks/ml1_instructions.py``: the arm summary and the success ratio on hand-made curves,
and a tiny run end to end."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import ml1_instructions as ml1


def _run(tmp_path: Path, name: str, test: list[float], train: list[float]) -> Path:
    d = tmp_path / name
    d.mkdir()
    rows = [{"env_steps": 100 * i, "eval/test/success": t, "eval/train/success": r}
            for i, (t, r) in enumerate(zip(test, train, strict=True))]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return d


def test_arm_summary_and_ratio_by_hand(tmp_path: Path) -> None:
    a = _run(tmp_path, "a", [0.0, 0.2, 0.4], [0.1, 0.3, 0.6])
    b = _run(tmp_path, "b", [0.0, 0.4, 0.6], [0.1, 0.5, 0.8])
    s = ml1.summarise_arm([a, b])
    assert s["curve_steps"] == [0, 100, 200]
    assert s["test_success_mean"] == pytest.approx([0.0, 0.3, 0.5])
    assert s["final_test_success"]["mean"] == pytest.approx(0.5)
    assert s["final_test_success"]["per_seed"] == [0.4, 0.6]
    assert s["final_train_success"]["mean"] == pytest.approx(0.7)
    lo, hi = s["final_test_success"]["ci95"]
    assert 0.4 <= lo <= 0.5 <= hi <= 0.6
    assert ml1.success_ratio(0.5, 0.0) == pytest.approx(50.0)  # the 0.01 floor
    assert ml1.success_ratio(0.5, 0.25) == pytest.approx(2.0)


@pytest.mark.slow
def test_tiny_run_end_to_end(tmp_path: Path) -> None:
    argv = ["--task", "reach", "--modes", "demo,rewards", "--suffix=-gru", "--steps", "640",
            "--eval-every", "640", "--seeds", "1", "--jobs", "2", "--extra", "n_envs=2",
            "--extra", "eval_episodes=1", "--root", str(tmp_path / "runs"),
            "--out-dir", str(tmp_path / "out"), "--name", "tiny", "--probe-episodes", "10"]
    ml1.main(argv)
    res = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert set(res["arms"]) == {"demo", "rewards"}
    assert "success_ratio_demo_vs_rewards" in res
    assert res["arms"]["demo"]["curve_steps"][-1] >= 640
    probe = res["arms"]["rewards"]["goal_probe"]
    assert len(probe["r2_mean"]) == 3 and len(probe["per_seed"]) == 1  # 3 trial starts
    assert res["wall_clock_s_per_million_env_steps"] > 0


def test_steady_cost_comes_from_the_last_two_checkpoints_times(tmp_path: Path) -> None:
    ckpts = tmp_path / "run" / "checkpoints"
    ckpts.mkdir(parents=True)
    assert ml1.steady_seconds_per_million(tmp_path / "run") is None
    for steps, t in ((10_000, 1000.0), (20_000, 1030.0), (40_000, 1090.0)):
        f = ckpts / f"ckpt_{steps:010d}.npz"
        f.write_bytes(b"")
        os.utime(f, (t, t))
    # 60 s for the last 20 000 env steps: 3000 s per million
    assert ml1.steady_seconds_per_million(tmp_path / "run") == pytest.approx(3000.0)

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


def _run(tmp_path: Path, name: str, test: list[float], train: list[float],
         returns: list[float] | None = None) -> Path:
    d = tmp_path / name
    d.mkdir()
    rows = [{"env_steps": 100 * i, "eval/test/success": t, "eval/train/success": r}
            for i, (t, r) in enumerate(zip(test, train, strict=True))]
    for row, ret in zip(rows, returns or [], strict=False):
        row["eval/test/return"] = ret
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
    assert "test_return_mean" not in s  # no returns logged: no return curve


def test_arm_summary_return_curve_on_the_shared_steps(tmp_path: Path) -> None:
    a = _run(tmp_path, "a", [0.0, 0.2, 0.4], [0.1, 0.3, 0.6], returns=[10.0, 30.0, 50.0])
    b = _run(tmp_path, "b", [0.0, 0.4], [0.1, 0.5], returns=[20.0, 60.0])
    s = ml1.summarise_arm([a, b])
    assert s["curve_steps"] == [0, 100]
    assert s["test_return_per_seed"] == [[10.0, 30.0], [20.0, 60.0]]
    assert s["test_return_mean"] == pytest.approx([15.0, 45.0])


def test_ratio_curve_at_the_shared_evaluations() -> None:
    arm = {"curve_steps": [0, 100, 200], "test_success_mean": [0.0, 0.6, 0.8]}
    rewards = {"curve_steps": [0, 100], "test_success_mean": [0.0, 0.2]}
    curve = ml1.ratio_curve(arm, rewards)
    assert curve["env_steps"] == [0, 100]
    assert curve["ratio"] == pytest.approx([0.0, 3.0])  # 0 / floor 0.01, then 0.6 / 0.2


def test_final_success_by_trial_reads_each_seeds_last_test_evaluation(tmp_path: Path) -> None:
    rows = [{"env_steps": 0, "eval/test/success": 0.0, "eval/test/success/trial_0": 0.0,
             "eval/test/success/trial_1": 0.0},
            {"env_steps": 50, "train/loss": 1.0},  # a learner row between evaluations
            {"env_steps": 100, "eval/test/success": 0.5, "eval/test/success/trial_0": 0.8,
             "eval/test/success/trial_1": 0.2}]
    a, b = tmp_path / "a", tmp_path / "b"
    for d, last in ((a, rows), (b, [{**rows[2], "eval/test/success/trial_0": 0.4,
                                     "eval/test/success/trial_1": 0.6}])):
        d.mkdir()
        (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in last))
    split = ml1.final_per_trial([a, b])
    assert split["per_seed"] == [[0.8, 0.2], [0.4, 0.6]]
    assert split["mean"] == pytest.approx([0.6, 0.4])


@pytest.mark.slow
def test_tiny_run_end_to_end(tmp_path: Path) -> None:
    argv = ["--task", "reach", "--modes", "demo,rewards", "--suffix=-gru", "--steps", "640",
            "--eval-every", "640", "--seeds", "1", "--jobs", "2", "--extra", "n_envs=2",
            "--extra", "eval_episodes=1", "--root", str(tmp_path / "runs"),
            "--out-dir", str(tmp_path / "out"), "--name", "tiny", "--probe-episodes", "10",
            "--paths-episodes", "2"]
    ml1.main(argv)
    res = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert set(res["arms"]) == {"demo", "rewards"}
    assert "success_ratio_demo_vs_rewards" in res
    assert res["arms"]["demo"]["curve_steps"][-1] >= 640
    probe = res["arms"]["rewards"]["goal_probe"]
    assert len(probe["r2_mean"]) == 3 and len(probe["per_seed"]) == 1  # 3 trial starts
    assert len(res["arms"]["demo"]["final_test_success_per_trial"]["mean"]) == 3
    paths = res["arms"]["demo"]["goal_paths"]
    assert len(paths["mean"]) == 3 and {"hit_own", "hit_other"} <= set(paths["mean"][0])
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


class _Queued(Exception):
    """Raised by the stand-in queue: the test checks what would train, not the training."""


def _short_run(d: Path, overrides: list[str]) -> None:
    """A run dir as ``taskrl train ml1-reach-rewards`` leaves it after a 500k budget."""
    import yaml

    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset
    (d / "checkpoints").mkdir(parents=True)
    config = apply_overrides(get_preset("ml1-reach-rewards"), ["seed=0", *overrides])
    (d / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
    (d / "metrics.jsonl").write_text(json.dumps({"env_steps": 500_480}) + "\n")


def test_a_run_made_for_fewer_steps_trains_on_only_with_the_same_settings(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _short_run(tmp_path / "rewards" / "seed0", ["total_steps=500000", "eval_every=100000",
                                                "checkpoint_every=100000", "max_grad_norm=1.0"])
    queued: list = []

    def queue(trials, jobs):
        queued.extend(trials)
        raise _Queued

    monkeypatch.setattr(ml1, "run_queue", queue)
    argv = ["--modes", "rewards", "--seeds", "1", "--steps", "1000000", "--probe-episodes", "0",
            "--root", str(tmp_path), "--out-dir", str(tmp_path / "out")]
    with pytest.raises(_Queued):
        ml1.main([*argv, "--extra", "max_grad_norm=1.0"])
    assert queued[0].resume and queued[0].overrides == ("total_steps=1000000",)
    # without the --extra the run was made with, training it on would mix two settings
    with pytest.raises(SystemExit, match=r"ml1_instructions: .* was trained with other settings "
                       r"\(max_grad_norm: 1\.0 in the run, None asked\); pass the same --extra"):
        ml1.main(argv)

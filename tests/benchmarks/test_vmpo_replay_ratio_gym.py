"""``benchmarks/vmpo_replay_ratio_gym.py``: the per-seed figures on a hand-made curve, and a tiny
two-ratio run end to end."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import vmpo_replay_ratio_gym as rr


def _run_dir(tmp_path: Path, curve: list[tuple[int, float]]) -> Path:
    import yaml

    from taskrl.presets import get_preset

    d = tmp_path / "run"
    d.mkdir()
    cfg = get_preset("vmpo-hopper")
    rows = [{"env_steps": s, "eval_return": r, "learner_steps": s // 10,
             "kl_cov": (s / 100) * cfg.eps_alpha_sigma, "kl_mean": cfg.eps_alpha_mu,
             "policy_std": 0.5, "alpha_sigma": 0.01 * s} for s, r in curve]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (d / "config.yaml").write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    return d


def test_seed_summary_by_hand(tmp_path: Path) -> None:
    d = _run_dir(tmp_path, [(0, 0.0), (100, 50.0), (200, 150.0), (300, 90.0)])
    s = rr.seed_summary(d, threshold=100.0, budget=300)
    assert s["steps_to_threshold"] == 200.0  # the first evaluation at or above 100
    # trapezoids: 100·25 + 100·100 + 100·120 = 24500, over the budget 300
    assert s["auc"] == pytest.approx(24500 / 300)
    assert s["final"] == 90.0 and s["learner_steps"] == 30
    # learner rows after 10 % of the budget (steps 100, 200, 300): KL_Σ / ε_Σ 1, 2, 3
    assert s["kl_sigma_over_eps"] == pytest.approx(2.0)
    assert s["kl_mu_over_eps"] == pytest.approx(1.0) and s["policy_std"] == pytest.approx(0.5)
    assert s["final_alpha_sigma"] == pytest.approx(3.0)
    never = rr.seed_summary(d, threshold=1000.0, budget=300)
    assert never["steps_to_threshold"] is None
    summary = rr.summarise([s, never])
    assert summary["reached"] == 1
    assert summary["steps_to_threshold"]["mean"] == 200.0
    assert summary["steps_to_threshold"]["values"] == [200.0, None]
    assert summary["final"]["mean"] == 90.0
    assert summary["kl_sigma_over_eps"] == pytest.approx(2.0)


@pytest.mark.slow
def test_tiny_run_end_to_end(tmp_path: Path) -> None:
    argv = ["--preset", "vmpo-invertedpendulum", "--ratios", "1,2", "--steps", "1280",
            "--eval-every", "640", "--seeds", "1", "--jobs", "2", "--threshold", "5",
            "--root", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--name", "tiny"]
    rr.main(argv)
    res = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert list(res["ratios"]) == ["1", "2"] and res["threshold"] == 5
    assert res["ratios"]["2"]["learner_steps"] > res["ratios"]["1"]["learner_steps"]
    cfg = (tmp_path / "runs" / "replay2" / "seed0" / "config.yaml").read_text()
    assert "replay_ratio: 2.0" in cfg

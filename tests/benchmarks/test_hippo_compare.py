"""benchmarks/hippo_compare.py's summary without training: final and step-0 evaluations, the
HiPPO methods' improvement over the start, and the final train return from the last 10 % of
each run's training episodes."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import hippo_compare


def _run(d: Path, evals: list[tuple[int, float]], train: list[tuple[int, float]]) -> None:
    d.mkdir(parents=True)
    rows = [{"env_steps": s, "eval_return": r} for s, r in evals]
    rows += [{"env_steps": s, "train_return": r} for s, r in train]
    rows.sort(key=lambda r: r["env_steps"])
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_summary_of_a_hippo_method_and_a_baseline(tmp_path) -> None:
    # HiPPO: seed 0 from 0 to 3 walls, seed 1 from 1 to 2; train episodes at 100 and 950 / 1000
    _run(tmp_path / "hippo-scratch" / "seed0", [(0, 0.0), (500, 1.0), (1000, 3.0)],
         [(100, 9.0), (950, 2.0), (1000, 4.0)])
    _run(tmp_path / "hippo-scratch" / "seed1", [(0, 1.0), (1000, 2.0)], [(1000, 1.0)])
    _run(tmp_path / "ppo" / "seed0", [(0, 0.0), (1000, 0.0)], [])
    _run(tmp_path / "ppo" / "seed1", [(0, 0.0), (1000, 1.0)], [(200, 5.0)])
    res, lines = hippo_compare.summarise(tmp_path, ["hippo-scratch", "ppo"], 2, "halfcheetahblock")
    h = res["methods"]["hippo-scratch"]
    assert h["preset"] == "hippo-halfcheetahblock-quick"
    assert h["final_return"] == {"mean": 2.5, "std": 0.5}
    assert h["start_return"] == {"mean": 0.5, "std": 0.5}
    assert h["hippo_improvement_over_start"] == {"mean": 2.0, "std": 1.0}
    assert h["final_train_return_per_seed"] == [3.0, 1.0]  # the 9.0 at 100 steps is not in it
    assert h["final_env_steps"] == [1000, 1000]
    p = res["methods"]["ppo"]
    assert "hippo_improvement_over_start" not in p  # a flat baseline has no such entry
    assert math.isnan(p["final_train_return_per_seed"][0])  # no training episode ended
    assert math.isnan(p["final_train_return_per_seed"][1])  # its only episode ended early
    assert len(lines) == 4 and "+2.00 ± 1.00" in lines[2]


def test_a_missing_run_is_an_error_not_a_silent_row(tmp_path) -> None:
    _run(tmp_path / "ppo" / "seed0", [(0, 0.0), (1000, 1.0)], [])
    with pytest.raises(SystemExit, match="ppo/seed1 has no evaluation yet"):
        hippo_compare.summarise(tmp_path, ["ppo"], 2, "hopperblock")
    _run(tmp_path / "ppo" / "seed1", [], [(10, 1.0)])
    with pytest.raises(SystemExit, match="ppo/seed1 has no evaluation yet"):
        hippo_compare.summarise(tmp_path, ["ppo"], 2, "hopperblock")

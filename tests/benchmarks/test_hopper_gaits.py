"""``benchmarks/investigations/hopper_gaits.py``: a trained run's policy played on Hopper-v5, the
episode facts consistent with each other and with the run's own evaluation."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "investigations"))

import hopper_gaits


@pytest.mark.slow
def test_a_tiny_runs_gait_matches_its_evaluation(tmp_path: Path) -> None:
    import taskrl
    from taskrl.run import read_metrics

    run = taskrl.train("vmpo-hopper", run_dir=tmp_path / "run", total_steps=640, eval_every=640,
                       checkpoint_every=640)
    hopper_gaits.main([str(run.run_dir), "--episodes", "2", "--name", "g",
                       "--out-dir", str(tmp_path / "out")])
    res = json.loads((tmp_path / "out" / "g.json").read_text())["runs"][0]
    assert 1 <= res["steps"] <= 1000
    assert res["fell"] in (0.0, 0.5, 1.0)
    assert res["return_per_step"] == pytest.approx(res["return"] / res["steps"])
    assert len(res["share_at_action_bound"]) == 3
    assert all(0.0 <= s <= 1.0 for s in res["share_at_action_bound"])
    # the evaluation's 5 episodes with the same checkpoint, policy and reset seeds give the
    # return the run logged
    five = hopper_gaits.play_run(run.run_dir, 5)
    last = [r for r in read_metrics(run.run_dir) if "eval_return" in r][-1]
    assert five["return"] == pytest.approx(last["eval_return"], rel=1e-4)

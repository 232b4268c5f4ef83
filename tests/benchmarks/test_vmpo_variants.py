"""``benchmarks/vmpo_variants.py``: variant parsing, and a tiny two-variant run end to end."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import vmpo_variants as vv


def test_parse_variant() -> None:
    assert vv.parse_variant("rr16=replay_ratio=16") == ("rr16", ["replay_ratio=16"])
    assert vv.parse_variant("g=gae_lambda=0.95,per_dim_kl=true") == (
        "g", ["gae_lambda=0.95", "per_dim_kl=true"])
    for bad in ("rr16", "control=replay_ratio=2", "x=", "x=replay_ratio"):
        with pytest.raises(SystemExit, match="expected NAME=key=value"):
            vv.parse_variant(bad)


@pytest.mark.slow
def test_tiny_run_end_to_end(tmp_path: Path) -> None:
    argv = ["--preset", "vmpo-invertedpendulum", "--steps", "1280", "--eval-every", "640",
            "--seeds", "2", "--jobs", "2", "--variant", "gae=gae_lambda=0.95,per_dim_kl=true",
            "--root", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--name", "tiny"]
    vv.main(argv)
    res = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert list(res["variants"]) == ["control", "gae"]
    for v in res["variants"].values():
        assert v["seeds"] == 2 and len(v["final_returns"]) == 2
        assert v["kl_sigma_over_eps"] is not None and v["kl_sigma_over_eps"] >= 0
        assert len(v["multipliers"]["alpha_sigma"]) == 3
    assert res["variants"]["gae"]["overrides"] == ["gae_lambda=0.95", "per_dim_kl=true"]
    cfg = (tmp_path / "runs" / "gae" / "seed1" / "config.yaml").read_text()
    assert "gae_lambda: 0.95" in cfg and "per_dim_kl: true" in cfg
    assert "KL_Σ / ε_Σ" in (tmp_path / "out" / "tiny.md").read_text()
    # Summarised again over fewer seeds: nothing trains, only seeds 0 … n−1 count (a linked-in
    # control may hold more), and the wall clock stays the invocation's that trained the runs
    vv.main([*argv[:7], "1", *argv[8:]])
    again = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert again["variants"]["gae"]["seeds"] == 1
    assert again["variants"]["gae"]["final_returns"] == res["variants"]["gae"]["final_returns"][:1]
    assert again["wall_clock_s"] == res["wall_clock_s"]
    assert again["summary_of_runs_made_by"]["command"] == res["meta"]["command"]
    # A later seed range on its own (held-out seeds): only seed 1 counts
    vv.main([*argv[:7], "1", "--first-seed", "1", *argv[8:]])
    late = json.loads((tmp_path / "out" / "tiny.json").read_text())
    assert late["seeds"] == [1]
    assert late["variants"]["gae"]["final_returns"] == res["variants"]["gae"]["final_returns"][1:]


def test_negative_first_seed_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--first-seed -1: give a seed ≥ 0"):
        vv.main(["--first-seed", "-1", "--root", str(tmp_path / "runs"),
                 "--out-dir", str(tmp_path / "out")])
    assert not (tmp_path / "runs").exists()

"""taskrl's SAC update against Stable-Baselines3's on the same weights, batches and noise
(benchmarks/sac_update_vs_sb3.py): with SB3's log-det form the critic, target critic and
temperature follow SB3's to float noise; the actor differs by the documented ordering (SB3's
actor loss sees the critic after its update)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "investigations"))

import sac_update_vs_sb3 as check
from _fresh_process import in_fresh_process


def test_sac_update_follows_sb3() -> None:
    res = in_fresh_process(check.compare, updates=10, logdet_eps=1e-6, seed=0)
    assert res["alpha_taskrl"] == pytest.approx(res["alpha_sb3"], rel=1e-5)
    assert res["alpha_taskrl"] < 1.0  # the temperature moved
    for net, bound in (("critic", 1e-2), ("target_critic", 1e-2), ("actor", 5e-2)):
        r = res[net]
        assert r["max_abs_change_sb3"] > 1e-5, net
        assert r["l2_diff_over_change"] < bound, (net, r)

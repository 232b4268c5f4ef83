"""Fixtures of the analysis tests: a tiny trained PointReacher hindsight run."""

from __future__ import annotations

from pathlib import Path

import pytest

from taskrl.config import GHConfig
from taskrl.run import Run


@pytest.fixture(scope="session")
def gh_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An AIR run of 80 env steps with a checkpoint (``taskrl fidelity`` / ``value-error``
    read it; the tests check that they leave it unchanged)."""
    cfg = GHConfig(preset="fidelity-test", env="PointReacher", relabeler="air", hidden=(16,),
                   batch_size=16, updates_per_loop=2, warmup_steps=40, total_steps=80,
                   eval_every=80, checkpoint_every=80, cache_size=4, n_candidates=8,
                   replay_size=500).validate()
    run_dir = tmp_path_factory.mktemp("fidelity") / "gh"
    Run.create(cfg, run_dir).train(progress=False)
    return run_dir

"""Fixtures of the sweep tests: uninterrupted reference runs of the tiny trial."""

from __future__ import annotations

from pathlib import Path

import pytest
from sweep_helpers import TRIAL

from taskrl.sweeps import LocalBackend, TrialState, run_trials, seed_trials


@pytest.fixture(scope="session")
def references(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Uninterrupted runs of seeds 0-1 of :data:`TRIAL` (``<dir>/seed<N>``), local processes."""
    out = tmp_path_factory.mktemp("references")
    results = run_trials(LocalBackend(jobs=2, poll_interval=0.2),
                         seed_trials("quickstart", TRIAL, range(2), out), echo=None)
    bad = [(r.trial.name, r.error) for r in results if r.state is not TrialState.DONE]
    assert not bad, bad
    return out

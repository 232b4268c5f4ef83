"""Fixtures of the report tests: the fake sweep of :mod:`fake_sweeps` with its page written."""

from __future__ import annotations

import pytest
from fake_sweeps import FakeSweep, build_fake_sweep


@pytest.fixture(scope="session")
def fake_sweep(tmp_path_factory: pytest.TempPathFactory) -> FakeSweep:
    """The fake sweep with its page written once (``taskrl report ... --html``'s function)."""
    from taskrl.report.html import write_html_reports

    sweep = build_fake_sweep(tmp_path_factory.mktemp("report"))
    (sweep.html,) = write_html_reports([sweep.root], sweep.root.parent / "out", [sweep.extra])
    return sweep

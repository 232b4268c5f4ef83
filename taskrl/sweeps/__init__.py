"""Sweeps: many ordinary taskrl runs behind a :class:`~taskrl.sweeps.base.SweepBackend`.

``taskrl sweep --backend NAME`` and the benchmarks make a backend through the registry,
``taskrl.registry.SWEEP_BACKENDS.make(name, jobs=...)``: ``local``
(:mod:`taskrl.sweeps.local`) and ``ray`` (:mod:`taskrl.sweeps.ray_backend`, the ``[ray]`` extra).
Adding a backend is one module with a class that follows
:class:`~taskrl.sweeps.base.SweepBackend` plus one ``SWEEP_BACKENDS.register`` line here. The
``taskrl sweep`` command (grid × seeds, manifest, ``--resume``) is :mod:`taskrl.sweeps.command`.
"""

from __future__ import annotations

from taskrl.registry import SWEEP_BACKENDS
from taskrl.sweeps.base import (
    SweepBackend,
    SweepProgress,
    Trial,
    TrialResult,
    TrialState,
    default_jobs,
    latest_metrics,
    run_trials,
    seed_trials,
)
from taskrl.sweeps.local import LocalBackend
from taskrl.sweeps.ray_backend import RayBackend  # imports Ray only when a sweep starts

SWEEP_BACKENDS.register(
    "local", LocalBackend, "child processes on this machine, --jobs at a time (the default)")
SWEEP_BACKENDS.register(
    "ray", RayBackend, "Ray actors on a Ray cluster (--address) or a local Ray; trials retried "
    "from their last checkpoint when a node dies (needs the [ray] extra)")

__all__ = [
    "LocalBackend", "RayBackend", "SweepBackend", "SweepProgress", "Trial", "TrialResult", "TrialState",
    "default_jobs", "latest_metrics", "run_trials", "seed_trials",
]

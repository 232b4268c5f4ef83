"""Shared by the sample-efficiency benchmarks: their runs are trials on a sweep backend
(:mod:`taskrl.sweeps`, the local process pool by default), the same one ``taskrl sweep`` uses."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from taskrl.registry import SWEEP_BACKENDS
from taskrl.sweeps import Trial, TrialState, run_trials


def train_command(preset: str, seed: int, overrides: Sequence[str], run_dir: Path) -> Trial:
    """A ``taskrl train PRESET seed=SEED OVERRIDES --run-dir RUN_DIR`` trial."""
    return Trial(run_dir=Path(run_dir), preset=preset, overrides=(f"seed={seed}", *overrides))


def resume_command(run_dir: Path, total_steps: int | None = None) -> Trial:
    """A ``taskrl resume RUN_DIR [total_steps=N]`` trial."""
    extra = () if total_steps is None else (f"total_steps={total_steps}",)
    return Trial(run_dir=Path(run_dir), resume=True, overrides=extra)


def check_same_settings(run_dir: Path, settings: Sequence[str], script: str, flag: str) -> None:
    """A run trained on to a larger budget must be the run that ``settings`` make from scratch
    (its preset and seed with ``settings`` applied, ``total_steps`` aside), so the extended run
    is the one the documented command trains; otherwise a one-line error from ``script`` naming
    the fields that differ and the ``flag`` that sets them."""
    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset
    from taskrl.run import load_config

    config = load_config(run_dir)
    wanted = apply_overrides(get_preset(config.preset), [
        f"seed={config.seed}", f"total_steps={config.total_steps}",
        *(kv for kv in settings if not kv.startswith("total_steps="))])
    differ = [f"{f.name}: {getattr(config, f.name)!r} in the run, {getattr(wanted, f.name)!r} "
              "asked" for f in fields(config) if getattr(config, f.name) != getattr(wanted, f.name)]
    if differ:
        raise SystemExit(f"{script}: {run_dir} was trained with other settings "
                         f"({'; '.join(differ)}); pass the same {flag} values to train it on, "
                         "or use another --root")


def needs_steps(run_dir: Path, steps: int) -> bool:
    """A started run (it has a checkpoint) whose metrics end before ``steps``."""
    from taskrl.run import read_metrics

    rows = read_metrics(run_dir) if (run_dir / "checkpoints").exists() else []
    return bool(rows) and rows[-1]["env_steps"] < steps


def run_queue(trials: Sequence[Trial], jobs: int, backend: str = "local") -> list[Any]:
    """Run ``trials`` ``jobs`` at a time; at the first failure stop the others and exit with a
    one-line error. Returns the finished trials' results (``wall_s``: each one's wall clock)."""
    if not trials:
        return []
    results = run_trials(SWEEP_BACKENDS.make(backend, jobs=jobs), trials, fail_fast=True)
    failed = [r for r in results if r.state is not TrialState.DONE]
    if failed:
        raise SystemExit(f"run failed: {failed[0].trial.name} ({failed[0].error})")
    return list(results)


__all__ = ["Trial", "needs_steps", "resume_command", "run_queue", "train_command"]

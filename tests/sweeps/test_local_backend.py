"""The local sweep backend: a tiny sweep of real taskrl runs, failures, cancellation, registry."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from taskrl.errors import TaskRLError
from taskrl.registry import SWEEP_BACKENDS
from taskrl.run import read_metrics
from taskrl.sweeps import (
    LocalBackend,
    SweepBackend,
    Trial,
    TrialState,
    run_trials,
    seed_trials,
)

TINY = ("total_steps=200", "warmup_steps=100", "hidden=16,16", "batch_size=32",
        "updates_per_loop=2", "n_candidates=5", "cache_size=10", "eval_every=100")


def _cmd(code: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code)


def test_registry_makes_the_local_backend() -> None:
    backend = SWEEP_BACKENDS.make("local", jobs=3)
    assert isinstance(backend, LocalBackend) and isinstance(backend, SweepBackend)
    assert backend.jobs == 3
    assert "local" in SWEEP_BACKENDS.names()
    with pytest.raises(TaskRLError, match="valid: .*local"):
        SWEEP_BACKENDS.make("nope")
    with pytest.raises(TaskRLError, match="at least 1"):
        LocalBackend(jobs=0)


def test_trial_command_lines(tmp_path: Path) -> None:
    t = Trial(tmp_path / "a", preset="quickstart", overrides=["seed=1", "total_steps=10"])
    assert t.argv("py") == ["py", "-m", "taskrl.cli", "train", "quickstart", "seed=1",
                            "total_steps=10", "--run-dir", str(tmp_path / "a"), "--no-progress"]
    assert Trial(tmp_path / "a", resume=True).argv("py") == [
        "py", "-m", "taskrl.cli", "resume", str(tmp_path / "a"), "--no-progress"]
    assert Trial(tmp_path / "a", resume=True, overrides=["total_steps=20"]).argv("py") == [
        "py", "-m", "taskrl.cli", "resume", str(tmp_path / "a"), "total_steps=20", "--no-progress"]
    assert Trial(tmp_path / "a", command=("echo", "x")).argv() == ["echo", "x"]
    with pytest.raises(TaskRLError, match="give a preset"):
        Trial(tmp_path / "a")
    backend = LocalBackend(jobs=1)
    backend.submit([t])
    with pytest.raises(TaskRLError, match="submitted twice"):
        backend.submit([t])
    backend.cancel()


@pytest.mark.slow
def test_quickstart_sweep_of_two_seeds(tmp_path: Path) -> None:
    """2 seeds of the quickstart preset through the backend: two ordinary run directories, the
    seeds in their configs, metrics up to total_steps with evaluations, results and progress."""
    trials = seed_trials("quickstart", TINY, range(2), tmp_path)
    backend = SWEEP_BACKENDS.make("local", jobs=2, poll_interval=0.2)
    lines: list[str] = []
    done: list[Path] = []
    results = run_trials(backend, trials, echo=lines.append,
                         on_done=lambda r: done.append(r.trial.run_dir))
    final = backend.poll()
    assert sorted(done) == [tmp_path / "seed0", tmp_path / "seed1"]  # once each, as they end
    assert (final.pending, final.running, final.done, final.failed) == (0, 0, 2, 0)
    assert sum(line.startswith("started seed ") for line in lines) == 2
    assert lines[-1].split("] ", 1)[1].startswith("2/2 done, 0 running, 0 failed, 0 pending")
    assert [r.state for r in results] == [TrialState.DONE, TrialState.DONE], [
        (r.error, r.trial.log.read_text()[-2000:] if r.trial.log else "") for r in results]
    for seed, r in enumerate(results):
        run_dir = tmp_path / f"seed{seed}"
        assert r.trial.run_dir == run_dir and r.returncode == 0 and r.wall_s > 0
        assert yaml.safe_load((run_dir / "config.yaml").read_text())["seed"] == seed
        rows = read_metrics(run_dir)
        assert rows[-1]["env_steps"] >= 200 and r.env_steps == rows[-1]["env_steps"]
        evals = [row["eval_return"] for row in rows if "eval_return" in row]
        assert len(evals) >= 2 and r.eval_return == evals[-1]
        assert (tmp_path / f"seed{seed}.log").exists()
    assert final.best_eval_return == max(r.eval_return for r in results)
    # different seeds train different runs
    assert read_metrics(tmp_path / "seed0") != read_metrics(tmp_path / "seed1")


def test_failures_are_reported_and_fail_fast_cancels(tmp_path: Path) -> None:
    trials = [
        Trial(tmp_path / "bad", command=_cmd("import sys; print('boom'); sys.exit(3)"),
              log=tmp_path / "bad.log", name="bad"),
        Trial(tmp_path / "slow", command=_cmd("import time; time.sleep(60)"), name="slow"),
        Trial(tmp_path / "later", command=_cmd("pass"), name="later"),
    ]
    progress_lines: list[str] = []
    backend = LocalBackend(jobs=2, poll_interval=0.1)
    with backend:
        backend.submit(trials)
        results = backend.wait(on_progress=lambda p: progress_lines.append(p.line()),
                               fail_fast=True)
    by = {r.trial.name: r for r in results}
    assert by["bad"].state is TrialState.FAILED and by["bad"].returncode == 3
    assert "exit code 3" in by["bad"].error and str(tmp_path / "bad.log") in by["bad"].error
    assert "boom" in (tmp_path / "bad.log").read_text()
    assert by["slow"].state is TrialState.FAILED and by["slow"].error.startswith("cancelled")
    assert by["slow"].wall_s < 30  # terminated, not waited for
    assert by["later"].state is TrialState.FAILED and "before it started" in by["later"].error
    assert progress_lines[-1].startswith("0/3 done, 0 running, 3 failed")


def test_without_fail_fast_every_trial_runs(tmp_path: Path) -> None:
    trials = [Trial(tmp_path / f"t{i}", command=_cmd(f"import sys; sys.exit({i % 2})"),
                    name=f"t{i}") for i in range(4)]
    results = run_trials(LocalBackend(jobs=2, poll_interval=0.1), trials, echo=None)
    assert [r.state for r in results] == [TrialState.DONE, TrialState.FAILED] * 2
    assert [r.trial.name for r in results] == ["t0", "t1", "t2", "t3"]


def test_cli_unknown_backend_is_a_one_line_error(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "taskrl.cli", "sweep", "quickstart", "--backend", "nope",
         "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "taskrl: error: unknown sweep backend 'nope'; valid: local, ray"]
    assert not (tmp_path / "s").exists()

"""Run layer: end to end, resume after SIGKILL, run-dir files, non-finite loss."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from taskrl.checkpoint import list_checkpoints, load_checkpoint
from taskrl.errors import TaskRLError
from taskrl.presets import get_preset
from taskrl.run import NonFiniteLossError, Run, read_metrics

TINY = [
    "total_steps=600", "warmup_steps=100", "hidden=16,16", "batch_size=32", "updates_per_loop=5",
    "n_candidates=10", "cache_size=20", "eval_every=100", "checkpoint_every=100", "eval_tasks=25",
]


def _tiny_config(**kw):
    from taskrl.config import apply_overrides

    return replace(apply_overrides(get_preset("quickstart"), TINY), **kw)


def _cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "taskrl.cli", *args], capture_output=True,
                          text=True, timeout=600, check=False)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr)
    return proc


def _comparable(rows: list[dict]) -> list[dict]:
    """Metrics rows without wall-clock fields (which differ between any two runs)."""
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]


@pytest.mark.slow
def test_quickstart_end_to_end(tmp_path: Path) -> None:
    run_dir = tmp_path / "qs"
    proc = _cli("train", "quickstart", *TINY, "--run-dir", str(run_dir), "--no-progress")
    assert f"run dir:      {run_dir}" in proc.stdout
    assert "curve:" in proc.stdout and "tensorboard" in proc.stdout
    assert (run_dir / "config.yaml").exists()
    assert (run_dir / "curve.png").stat().st_size > 1000
    rows = read_metrics(run_dir)
    assert rows[-1]["env_steps"] == 600
    evals = [r for r in rows if "eval_return" in r]
    assert [r["env_steps"] for r in evals] == [0, 100, 200, 300, 400, 500, 600]
    assert all(np.isfinite(r["eval_return"]) for r in evals)
    trained = [r for r in rows if "q_loss" in r]
    assert trained and trained[0]["env_steps"] >= 100  # no updates before warmup
    # Evaluations on the fixed eval tasks: one return per task, 25 as TINY asks (the preset
    # evaluates on 500, issue 15).
    assert get_preset("quickstart").eval_tasks == 500
    ev = [json.loads(x) for x in (run_dir / "eval" / "evals.jsonl").read_text().splitlines()]
    assert len(ev) == 7 and all(len(e["eval_returns"]) == 25 for e in ev)
    # Checkpoints: only the last `keep_checkpoints` remain, the final one at 600 steps.
    ckpts = list_checkpoints(run_dir / "checkpoints")
    assert [p.name for p in ckpts] == ["ckpt_0000000500.npz", "ckpt_0000000600.npz"]
    # Real TensorBoard event files with the eval scalar.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"))
    acc.Reload()
    assert "eval/eval_return" in acc.Tags()["scalars"]
    assert len(acc.Scalars("eval/eval_return")) == 7
    # `taskrl eval` scores the latest checkpoint and writes --out (default: taskrl-results/).
    out = _cli("eval", str(run_dir), "--out", str(tmp_path / "final.json"))
    final = json.loads((tmp_path / "final.json").read_text())
    assert final["env_steps"] == 600 and "eval return" in out.stdout
    assert final["eval_return"] == pytest.approx(evals[-1]["eval_return"], rel=1e-5)


@pytest.mark.slow
def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path: Path) -> None:
    full, killed = tmp_path / "full", tmp_path / "killed"
    _cli("train", "quickstart", *TINY, "--run-dir", str(full), "--no-progress")
    cmd = [sys.executable, "-m", "taskrl.cli", "train", "quickstart", *TINY,
           "--run-dir", str(killed), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not any(
        p.name >= "ckpt_0000000300.npz" for p in list_checkpoints(killed / "checkpoints")
    ):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    resumed_from = list_checkpoints(killed / "checkpoints")[-1]
    assert resumed_from.name < "ckpt_0000000600.npz", "the run finished before it was killed"
    _cli("resume", str(killed), "--no-progress")
    assert _comparable(read_metrics(killed)) == _comparable(read_metrics(full))
    a, _ = load_checkpoint(list_checkpoints(full / "checkpoints")[-1])
    b, _ = load_checkpoint(list_checkpoints(killed / "checkpoints")[-1])
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_resume_with_a_larger_budget_continues_as_the_longer_run(tmp_path: Path) -> None:
    long = Run.create(_tiny_config(total_steps=300), tmp_path / "long")
    long.train(progress=False)
    short = Run.create(_tiny_config(total_steps=200), tmp_path / "short")
    short.train(progress=False)
    with pytest.raises(TaskRLError, match="at env step 200; total_steps=100 would end before"):
        Run.resume(tmp_path / "short", total_steps=100)
    extended = Run.resume(tmp_path / "short", total_steps=300)
    assert extended.notes == ["total_steps set to 300 in config.yaml"]
    extended.train(progress=False)
    assert Run.resume(tmp_path / "short").config.total_steps == 300  # written to config.yaml
    # 200 is on the eval / checkpoint grid here, so the rows are the longer run's exactly
    assert _comparable(read_metrics(tmp_path / "short")) == _comparable(read_metrics(long.run_dir))
    a, _ = load_checkpoint(list_checkpoints(long.ckpt_dir)[-1])
    b, _ = load_checkpoint(list_checkpoints(tmp_path / "short" / "checkpoints")[-1])
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_checkpoint_holds_no_pickle_and_full_state(tmp_path: Path) -> None:
    run = Run.create(_tiny_config(total_steps=200), tmp_path / "r")
    run.train(progress=False)
    path = list_checkpoints(run.ckpt_dir)[-1]
    arrays, meta = load_checkpoint(path)  # np.load(allow_pickle=False) inside
    assert all(a.dtype != object for a in arrays.values())
    assert {"buffer/obs", "cache/obs", "agent/0000"} <= set(arrays)
    assert meta["trainer"]["env_steps"] == 200 and "rng" in meta["trainer"]
    assert not list(run.ckpt_dir.glob("*.tmp"))


def test_existing_run_dir_is_not_overwritten(tmp_path: Path) -> None:
    Run.create(_tiny_config(total_steps=100), tmp_path / "r")
    with pytest.raises(TaskRLError, match="already exists.*taskrl resume"):
        Run.create(_tiny_config(total_steps=100), tmp_path / "r")


def test_non_finite_loss_stops_and_keeps_last_good_checkpoint(tmp_path: Path) -> None:
    run = Run.create(_tiny_config(total_steps=400), tmp_path / "r")
    real_loop = run.trainer.train_loop

    def poisoned_loop() -> dict[str, float]:
        metrics = real_loop()
        if run.trainer.env_steps > 250:
            metrics["q_loss"] = float("nan")
        return metrics

    run.trainer.train_loop = poisoned_loop  # type: ignore[method-assign]
    with pytest.raises(NonFiniteLossError, match="non-finite q_loss.*ckpt_0000000200.npz"):
        run.train(progress=False)
    assert list_checkpoints(run.ckpt_dir)[-1].name == "ckpt_0000000200.npz"

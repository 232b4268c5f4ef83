"""Runs that stay safe on shared machines: one writer per run dir, a stop signal checkpoints,
files made with the umask, a full disk during a checkpoint, the budget a schedule trains."""

from __future__ import annotations

import errno
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from taskrl.atomic import write_atomic
from taskrl.checkpoint import list_checkpoints, load_checkpoint
from taskrl.config import (
    DIAYNConfig,
    HIROConfig,
    OptionCriticConfig,
    VMPOConfig,
    apply_overrides,
)
from taskrl.errors import TaskRLError
from taskrl.presets import get_preset
from taskrl.run import Run, budget_note, read_metrics
from taskrl.runlock import LOCK_NAME, RunInUseError, RunLock
from taskrl.stop import EXIT_STOPPED, RunStopped

TINY = ["total_steps=600", "warmup_steps=100", "hidden=16,16", "batch_size=32",
        "updates_per_loop=5", "n_candidates=10", "cache_size=20", "eval_every=100",
        "checkpoint_every=200", "eval_tasks=25"]


def _quickstart(**kw: Any):
    return replace(apply_overrides(get_preset("quickstart"), TINY), **kw).validate()


def _on_policy(name: str):
    cfg = get_preset(name)
    base = cfg.env.split(":")[0]
    env = base + (":max_episode_steps=30" if "Gather" in base else ":horizon=30")
    return replace(cfg, env=env, n_envs=2, rollout_length=16, n_epochs=2, n_minibatches=2,
                   total_steps=160, eval_every=64, checkpoint_every=64, eval_episodes=1
                   ).validate()


def _vmpo():
    return VMPOConfig(env="Ant-v5", core="mlp", d_model=16, n_envs=2, segment_length=5,
                      batch_size=2, t_target=5, lr=1e-3, replay_ratio=2.0, eval_episodes=1,
                      total_steps=50, eval_every=20, checkpoint_every=20).validate()


def _option_critic():
    return OptionCriticConfig(env="PointMass:horizon=10,reward=dense", n_options=4, n_envs=2,
                              rollout_length=8, hidden=(16,), total_steps=64, eval_every=32,
                              checkpoint_every=32, eval_episodes=1).validate()


def _hiro():
    return HIROConfig(env="PointMass:horizon=10,reward=dense,com_obs=true", goal_space="com",
                      goal_scale=0.5, high_period=5, n_envs=2, steps_per_loop=8,
                      updates_per_loop=10, batch_size=8, warmup_steps=16, hidden=(8,),
                      total_steps=64, eval_every=32, checkpoint_every=32,
                      eval_episodes=1).validate()


def _diayn():
    return DIAYNConfig(env="PointMass:horizon=10", n_skills=4, n_envs=2, rollout_length=16,
                       n_epochs=1, n_minibatches=2, disc_updates=2, disc_batch_size=8,
                       total_steps=128, eval_every=64, checkpoint_every=64,
                       eval_episodes=1).validate()


SLOW_FAMILIES = {"hippo", "option_critic", "hiro", "diayn"}
"""Their stop test compiles a trainer of its own (`-m 'not slow'` keeps hindsight, PPO, V-MPO)."""

FAMILIES = {
    "hindsight": (_quickstart, 7),  # 20 env steps a loop: stopped at 140
    "ppo": (lambda: _on_policy("ppo-hopperblock-quick"), 3),  # 32 a loop: at 96
    "hippo": (lambda: _on_policy("hippo-snakegather-quick"), 3),
    "vmpo": (_vmpo, 3),  # 10 a loop: at 30
    "option_critic": (_option_critic, 3),  # 16 a loop: at 48
    "hiro": (_hiro, 3),
    "diayn": (_diayn, 3),  # 32 a loop: at 96
}


def _comparable(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time/")}
            for r in read_metrics(run_dir)]


def _same_last_checkpoint(a: Path, b: Path) -> None:
    x, _ = load_checkpoint(list_checkpoints(a / "checkpoints")[-1])
    y, _ = load_checkpoint(list_checkpoints(b / "checkpoints")[-1])
    assert x.keys() == y.keys()
    for k in x:
        np.testing.assert_array_equal(x[k], y[k], err_msg=k)


# ---- one writer per run dir -------------------------------------------------------------
HOLD = """
import sys, time
from taskrl.runlock import RunLock
lock = RunLock(sys.argv[1]).acquire()
print("held", flush=True)
time.sleep(600)
"""


def _holder(run_dir: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_is_refused_naming_the_holder_and_a_dead_one_never_blocks(
        tmp_path: Path) -> None:
    run = Run.create(_quickstart(total_steps=200), tmp_path / "r")
    run.train(progress=False)
    assert not run.lock  # released at the end of train
    before = (tmp_path / "r" / "metrics.jsonl").read_bytes()
    proc = _holder(tmp_path / "r")
    try:
        with pytest.raises(RunInUseError, match=rf"pid {proc.pid} on host \S+ .*writing it.*"
                           rf"kill -TERM {proc.pid}"):
            Run.resume(tmp_path / "r", total_steps=400)
        assert (tmp_path / "r" / "metrics.jsonl").read_bytes() == before
        assert "total_steps: 200" in (tmp_path / "r" / "config.yaml").read_text()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # the holder died without releasing anything: its lock died with it
    resumed = Run.resume(tmp_path / "r", total_steps=400)
    resumed.train(progress=False)
    assert read_metrics(tmp_path / "r")[-1]["env_steps"] == 400


def test_one_process_cannot_open_a_run_twice(tmp_path: Path) -> None:
    run = Run.create(_quickstart(total_steps=100), tmp_path / "r")
    with pytest.raises(RunInUseError, match="is in use"):
        Run.resume(tmp_path / "r")
    run.close()
    Run.resume(tmp_path / "r").close()


@pytest.mark.slow
def test_two_cli_writers_of_one_run(tmp_path: Path) -> None:
    """`taskrl resume` and `taskrl train --run-dir` of a live run exit at once with one line;
    the live run's metrics stay one increasing series."""
    run_dir = tmp_path / "r"
    cli = [sys.executable, "-m", "taskrl.cli"]
    live = subprocess.Popen([*cli, "train", "quickstart", *TINY[1:], "total_steps=100000",
                             "--run-dir", str(run_dir), "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (run_dir / "metrics.jsonl").exists():
            time.sleep(0.1)
        for argv in (["resume", str(run_dir), "--no-progress"],
                     ["train", "quickstart", "--run-dir", str(run_dir), "--no-progress"]):
            t0 = time.time()
            p = subprocess.run([*cli, *argv], capture_output=True, text=True, timeout=120,
                               check=False)
            lines = p.stderr.strip().splitlines()
            assert p.returncode == 2 and len(lines) == 1, p.stderr
            if argv[0] == "resume":
                assert f"is in use: pid {live.pid} on host" in lines[0], lines
            else:
                assert "already exists" in lines[0] or "is in use" in lines[0], lines
            assert time.time() - t0 < 60
        assert live.poll() is None
    finally:
        live.send_signal(signal.SIGTERM)
        code = live.wait(timeout=120)
    assert code == EXIT_STOPPED, live.stderr.read()
    steps = [r["env_steps"] for r in read_metrics(run_dir)]
    assert steps == sorted(set(steps))


# ---- graceful stop ----------------------------------------------------------------------
@pytest.mark.parametrize("family", [
    pytest.param(f, marks=pytest.mark.slow) if f in SLOW_FAMILIES else f for f in sorted(FAMILIES)])
def test_stop_signal_checkpoints_and_the_resumed_run_is_the_uninterrupted_one(
        tmp_path: Path, family: str) -> None:
    """SIGTERM (a real signal, to this process) in the middle of a run: the loop it arrived in
    finishes, a checkpoint is written at that step (off the checkpoint grid), RunStopped is
    raised with the lock released; `Run.resume` then trains to the metrics and final state of a
    run that was never stopped."""
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    make, stop_after = FAMILIES[family]
    cfg = make()
    full = Run.create(cfg, tmp_path / "full")
    steps_per_loop, exact, _ = full.trainer.loop_size()
    full.train(progress=False)
    run = Run.create(cfg, tmp_path / "stopped")
    real_loop, calls = run.trainer.train_loop, []

    def loop() -> dict[str, float]:
        metrics = real_loop()
        calls.append(run.trainer.env_steps)
        if len(calls) == stop_after:
            os.kill(os.getpid(), signal.SIGTERM)
        return metrics

    run.trainer.train_loop = loop  # type: ignore[method-assign]
    with pytest.raises(RunStopped, match="stopped by SIGTERM at env step") as info:
        run.train(progress=False)
    at = calls[-1]
    assert len(calls) == stop_after and info.value.env_steps == at
    if exact:  # the schedule's loop size is what a loop takes
        assert calls == [steps_per_loop * (i + 1) for i in range(stop_after)]
    assert at % cfg.checkpoint_every != 0
    assert list_checkpoints(tmp_path / "stopped" / "checkpoints")[-1].name == f"ckpt_{at:010d}.npz"
    assert f"taskrl resume {tmp_path / 'stopped'}" in str(info.value)
    assert read_metrics(tmp_path / "stopped")[-1]["env_steps"] == at
    RunLock(tmp_path / "stopped").acquire().release()  # not held any more
    resumed = Run.resume(tmp_path / "stopped")
    assert resumed.trainer.env_steps == at
    resumed.train(progress=False)
    assert _comparable(tmp_path / "stopped") == _comparable(tmp_path / "full")
    _same_last_checkpoint(tmp_path / "full", tmp_path / "stopped")


@pytest.mark.slow
def test_sigterm_from_outside_exits_75_with_the_resume_command(tmp_path: Path) -> None:
    run_dir = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "taskrl.cli", "train", "quickstart", *TINY[1:],
                             "total_steps=100000", "--run-dir", str(run_dir), "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_metrics(run_dir) if run_dir.exists() else []) < 5:
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=120)
    err = proc.stderr.read().strip().splitlines()
    assert code == EXIT_STOPPED, err
    assert err[-1].startswith("taskrl: stopped by SIGTERM at env step ")
    assert err[-1].endswith(f"continue with `taskrl resume {run_dir}`")
    step = read_metrics(run_dir)[-1]["env_steps"]
    assert list_checkpoints(run_dir / "checkpoints")[-1].name == f"ckpt_{step:010d}.npz"


SECOND_SIGNAL = """
import os, signal, sys, time
import taskrl.stop as stop
stop.DUPLICATE_WINDOW_S = float(sys.argv[1])
with stop.StopRequest() as req:
    os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGINT)  # within the window: the same stop
    time.sleep(0.3)
    print("requested", req.signame, flush=True)
    time.sleep(float(sys.argv[1]))
    os.kill(os.getpid(), signal.SIGINT)  # a second stop: at once
    time.sleep(5)
    print("still alive", flush=True)
"""


def test_a_second_signal_exits_at_once() -> None:
    p = subprocess.run([sys.executable, "-c", SECOND_SIGNAL, "0.5"], capture_output=True,
                       text=True, timeout=60, check=False)
    assert p.stdout.splitlines() == ["requested SIGTERM"], p.stdout + p.stderr
    assert p.returncode == -signal.SIGINT


# ---- files, disks, budgets --------------------------------------------------------------
@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_files_get_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "f", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "f").stat().st_mode) == mode


def test_a_run_dir_is_readable_by_the_group(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        Run.create(_quickstart(total_steps=100), tmp_path / "r").train(progress=False)
    finally:
        os.umask(old)
    for p in [tmp_path / "r" / "config.yaml", *list_checkpoints(tmp_path / "r" / "checkpoints")]:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_full_disk_during_a_checkpoint_keeps_the_previous_one(tmp_path: Path,
                                                              monkeypatch) -> None:
    """ENOSPC in the middle of writing the second checkpoint: a one-line error naming the
    previous checkpoint, no temporary file left, and the run resumes from that checkpoint to
    the metrics of an uninterrupted run."""
    import taskrl.checkpoint as ckpt

    cfg = _quickstart(total_steps=600)
    Run.create(cfg, tmp_path / "full").train(progress=False)
    real_savez, writes = np.savez, []

    def savez(f, **arrays):
        writes.append(1)
        if len(writes) == 2:
            f.write(b"\0" * 1000)  # part of the file, then the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_savez(f, **arrays)

    monkeypatch.setattr(ckpt.np, "savez", savez)
    with pytest.raises(TaskRLError) as info:
        Run.create(cfg, tmp_path / "r").train(progress=False)
    msg = str(info.value)
    assert "\n" not in msg and "No space left on device" in msg
    assert "ckpt_0000000200.npz" in msg and "taskrl resume" in msg
    ckpts = list_checkpoints(tmp_path / "r" / "checkpoints")
    assert [p.name for p in ckpts] == ["ckpt_0000000200.npz"]
    assert not list((tmp_path / "r" / "checkpoints").glob("*.tmp"))
    monkeypatch.setattr(ckpt.np, "savez", real_savez)
    resumed = Run.resume(tmp_path / "r")
    assert resumed.trainer.env_steps == 200 and resumed.notes == []
    resumed.train(progress=False)
    assert _comparable(tmp_path / "r") == _comparable(tmp_path / "full")


class _Loops:
    def __init__(self, steps: int, exact: bool) -> None:
        self.size = (steps, exact, "n_envs 8 × rollout_length 256")

    def loop_size(self) -> tuple[int, bool, str]:
        return self.size


def test_budget_note() -> None:
    assert budget_note(_Loops(2048, True), 4096) is None
    note = budget_note(_Loops(2048, True), 1000)
    assert note == ("total_steps=1000 is not a multiple of the 2048 env steps a loop takes "
                    "(n_envs 8 × rollout_length 256): the run trains to 2048")
    assert "at least 20 env steps" in budget_note(_Loops(20, False), 1500)
    assert budget_note(object(), 1000) is None


@pytest.mark.slow
def test_the_cli_says_what_a_schedule_trains(tmp_path: Path) -> None:
    cfg = _on_policy("ppo-hopperblock-quick")  # 32 env steps a loop
    p = subprocess.run([sys.executable, "-m", "taskrl.cli", "train", "ppo-hopperblock-quick",
                        f"env={cfg.env}", "n_envs=2", "rollout_length=16", "n_epochs=1",
                        "n_minibatches=2", "total_steps=40", "eval_every=32",
                        "checkpoint_every=32", "eval_episodes=1", "--run-dir",
                        str(tmp_path / "r"), "--no-progress"],
                       capture_output=True, text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr
    notes = [ln for ln in p.stderr.splitlines() if "not a multiple" in ln]
    assert notes == [("taskrl: total_steps=40 is not a multiple of the 32 env steps a loop "
                      "takes (n_envs 2 × rollout_length 16): the run trains to 64")]
    assert read_metrics(tmp_path / "r")[-1]["env_steps"] == 64


def test_lock_file_is_not_run_content(tmp_path: Path) -> None:
    """A dir that holds only a lock (a start killed before its config was written) can still
    be a new run dir; the lock file names its last holder."""
    with RunLock(tmp_path / "r"):
        info = json.loads((tmp_path / "r" / LOCK_NAME).read_text())
        assert info["pid"] == os.getpid()
    Run.create(_quickstart(total_steps=100), tmp_path / "r").close()


def test_outputs_of_two_sweeps_seed0_never_collide(tmp_path: Path, monkeypatch) -> None:
    """`seed0` of two sweeps: eval and report write to two places (name + hash of the full
    path), and neither replaces an earlier output without --force."""
    from taskrl.cli import main

    monkeypatch.chdir(tmp_path)
    runs = []
    for sweep in ("a", "b"):
        run = Run.create(_quickstart(total_steps=100, seed=0), tmp_path / sweep / "seed0")
        run.train(progress=False)
        runs.append(tmp_path / sweep / "seed0")
    for r in runs:
        assert main(["eval", str(r)]) == 0
        assert main(["report", str(r)]) == 0
    finals = sorted(tmp_path.glob("taskrl-results/seed0-*/final.json"))
    reports = sorted(tmp_path.glob("taskrl-results/report/seed0-*/report.md"))
    assert len(finals) == 2 and len(reports) == 2
    assert main(["eval", str(runs[0])]) == 2
    assert main(["report", str(runs[0])]) == 2
    assert main(["report", str(runs[0]), "--force"]) == 0

"""The Ray backend against real Ray: a local Ray (results home, failures, a killed trial
process retried), and a two-node cluster on loopback that loses its worker node mid-sweep."""

from __future__ import annotations

import json
import os
import re
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sweep_helpers import TRIAL, comparable, scratch_processes, unshare_problem

from taskrl.sweeps import RayBackend, Trial, TrialResult, TrialState, run_trials

ray = pytest.importorskip("ray", reason="the Ray backend needs the [ray] extra "
                          "(pip install -e '.[ray]')")

SCENARIO = Path(__file__).with_name("ray_cluster_scenario.py")


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One small local Ray (2 CPUs, no dashboard) for this module's backends, which find it
    initialised and leave it running; its trial scratch dirs under the returned path."""
    scratch = tmp_path_factory.mktemp("ray-scratch")
    old = os.environ.get("TASKRL_RAY_SCRATCH")
    os.environ["TASKRL_RAY_SCRATCH"] = str(scratch)  # inherited by the workers
    # address="local": a new Ray even while another process's cluster runs (CI, xdist)
    ray.init(address="local", num_cpus=2, include_dashboard=False,
             object_store_memory=100 * 2**20, log_to_driver=False, logging_level="ERROR")
    try:
        yield scratch
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("TASKRL_RAY_SCRATCH", None)
        else:
            os.environ["TASKRL_RAY_SCRATCH"] = old


def _py(code: str, *args: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code, *args)


def _seed0(tmp_path: Path) -> Trial:
    """Seed 0 of the tiny trial into ``tmp_path/seed0``."""
    return Trial(tmp_path / "seed0", preset="quickstart", overrides=("seed=0", *TRIAL),
                 log=tmp_path / "seed0.log", name="seed0")


def _drive(backend: RayBackend, trial: Trial, meanwhile: Callable[[], None],
           interval: float = 0.2) -> TrialResult:
    """Run ``trial`` on ``backend``, calling ``meanwhile()`` between polls (to break it)."""
    with backend:
        backend.submit([trial])
        deadline = time.time() + 300
        while time.time() < deadline and not backend.poll().finished:
            meanwhile()
            time.sleep(interval)
        return backend.results()[0]


def test_results_come_home_and_failures_are_not_retried(tmp_path: Path, local_ray: Path) -> None:
    """A trial's run dir is written on the worker's scratch dir and synced into the sweep dir;
    a trial that exits with an error fails once (no retry), its output in its log."""
    write = ("import pathlib, sys; d = pathlib.Path(sys.argv[1]); (d / 'eval').mkdir(parents="
             "True); (d / 'eval' / 'x.txt').write_text('hello'); print('wrote', d)")
    trials = [
        Trial(tmp_path / "ok", command=_py(write, str(tmp_path / "ok")), log=tmp_path / "ok.log",
              name="ok"),
        Trial(tmp_path / "bad", command=_py("import sys; print('boom'); sys.exit(3)"),
              log=tmp_path / "bad.log", name="bad"),
    ]
    lines: list[str] = []
    results = run_trials(RayBackend(poll_interval=0.2), trials, echo=lines.append)
    by = {r.trial.name: r for r in results}
    assert by["ok"].state is TrialState.DONE and by["ok"].attempts == 1
    assert (tmp_path / "ok" / "eval" / "x.txt").read_text() == "hello"
    written = re.search(r"wrote (\S+)", (tmp_path / "ok.log").read_text())
    assert written and not written.group(1).startswith(str(tmp_path))  # ran elsewhere
    assert written.group(1).startswith(str(local_ray))
    assert by["bad"].state is TrialState.FAILED and by["bad"].attempts == 1
    assert by["bad"].returncode == 3 and "exit code 3" in by["bad"].error
    assert "boom" in (tmp_path / "bad.log").read_text()
    assert any(line.startswith("started ok on ") for line in lines)
    assert not list(local_ray.glob("taskrl-trial-*")), "scratch dirs are removed"


def test_without_address_a_new_local_ray_starts_whatever_ray_address_names(
        tmp_path: Path) -> None:
    """No --address means a new local Ray: RAY_ADDRESS (or another process's cluster, as in a
    CI run next to another) is not joined, and num_cpus is not refused as for a join."""
    code = ("from taskrl.sweeps import RayBackend; import ray; b = RayBackend(jobs=1); "
            "b.connect(); print('cpus', ray.cluster_resources()['CPU'])")
    env = {**os.environ, "RAY_ADDRESS": "127.0.0.1:9", "RAY_USAGE_STATS_ENABLED": "0"}
    p = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=120, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "cpus 1.0" in p.stdout


@pytest.mark.slow
def test_killed_trial_process_resumes_to_the_uninterrupted_metrics(
        tmp_path: Path, local_ray: Path, references: Path) -> None:
    """SIGKILL the run's process once a checkpoint is home: the trial is retried as `taskrl
    resume` from that checkpoint and ends with the same metrics as an uninterrupted run."""
    trial = _seed0(tmp_path)
    killed = []

    def kill_once_a_checkpoint_is_home() -> None:
        if not killed and list((tmp_path / "seed0" / "checkpoints").glob("ckpt_*.npz")):
            procs = [ln for ln in scratch_processes(str(local_ray)) if "taskrl.cli" in ln]
            if procs:
                os.kill(int(procs[0].split(":")[0]), signal.SIGKILL)
                killed.append(procs[0])

    result = _drive(RayBackend(jobs=1, poll_interval=0.3), trial, kill_once_a_checkpoint_is_home)
    assert killed
    assert result.state is TrialState.DONE, (result.error, trial.log.read_text()[-3000:])
    assert result.attempts == 2
    log = trial.log.read_text()
    assert "killed by signal 9" in log
    step = int(re.search(r"resuming \S+ at env step (\d+)", log).group(1))
    assert step >= 100  # from a checkpoint, not from scratch
    assert comparable(tmp_path / "seed0") == comparable(references / "seed0")


@pytest.mark.slow
def test_two_node_cluster_loses_its_worker_node(tmp_path: Path, references: Path) -> None:
    """ray_cluster_scenario.py in a loopback-only network namespace: a head and a worker node
    with token authentication; wrong / missing token are one-line errors; a 2-trial `taskrl
    sweep --backend ray --address` survives the worker node being killed mid-trial, and every
    trial ends with the metrics of an uninterrupted run of its seed."""
    why = unshare_problem()
    if why:
        pytest.skip(why)
    token = tmp_path / "token"
    token.write_text(secrets.token_hex(32))
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token)}
    env.pop("RAY_AUTH_MODE", None)  # token authentication: Ray 2.61's default
    proc = subprocess.run(
        ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$0" "$@"', sys.executable,
         str(SCENARIO), str(work), *TRIAL], env=env, capture_output=True, text=True,
        timeout=600, check=False)
    assert (work / "scenario.json").exists(), proc.stderr[-3000:]
    out = json.loads((work / "scenario.json").read_text())
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert out["nodes"] == ["127.0.0.1", "127.0.0.1"]
    for case in ("wrong_token", "no_token"):
        c = out[case]
        lines = c["stderr"].strip().splitlines()
        assert c["returncode"] == 2 and len(lines) == 1, c
        assert lines[0].startswith(f"taskrl: error: Ray cluster {out['address']} refused the "
                                   "connection: authentication token missing or wrong"), c
        assert not c["sweep_dir_exists"]
    assert out["killed"] is not None, out["sweep"]["output"][-3000:]
    assert out["sweep"]["returncode"] == 0, out["sweep"]["output"][-3000:]
    assert out["leftover_processes"] == [] and out["leftover_ray"] == []

    sweep = work / "sweep"
    manifest = json.loads((sweep / "sweep.json").read_text())
    by = {t["name"]: t for t in manifest["trials"]}
    assert sorted(by) == [f"seed{s}" for s in range(2)]
    assert all(t["state"] == "done" for t in by.values()), by
    victim = out["killed"]["trial"]
    assert by[victim]["attempts"] == 2
    log = (sweep / f"{victim}.log").read_text()
    assert "lost its Ray worker" in log
    step = int(re.search(r"resuming \S+ at env step (\d+)", log).group(1))
    assert step >= 100  # resumed from the checkpoint that had come home
    for s in range(2):
        run = sweep / f"seed{s}"
        for name in ("config.yaml", "metrics.jsonl", "eval/evals.jsonl", "curve.png"):
            assert (run / name).is_file(), (run, name)
        assert list((run / "tb").glob("events.out.tfevents.*"))
        assert [p.name for p in sorted((run / "checkpoints").glob("*.npz"))] == [
            "ckpt_0000001900.npz", "ckpt_0000002000.npz"]
        assert comparable(run) == comparable(references / f"seed{s}"), f"seed{s}"

    # 5: a hung worker whose run's process goes on: retried after the sync timeout, and only
    # the retry's files come home (one writer of the run dir)
    stall = out["stall"]
    assert stall["reference_returncode"] == 0
    assert stall["stopped"], stall["output"][-3000:]
    assert stall["returncode"] == 0, stall["output"][-3000:]
    assert out["leftover_after_stall"] == []
    run = work / "sweep_stall" / "seed0"
    manifest = json.loads((work / "sweep_stall" / "sweep.json").read_text())
    assert manifest["trials"][0]["state"] == "done" and manifest["trials"][0]["attempts"] == 2
    log = (work / "sweep_stall" / "seed0.log").read_text()
    assert "no answer for" in log and "sync_timeout 4 s" in log
    assert comparable(run) == comparable(work / "stall_reference")

    # 6: the retry runs while the first attempt's process still runs (a node that cannot be
    # told to stop): two live attempts, one writer of the run dir
    ov = out["overlap"]
    assert ov["cut_off"] == 1 and ov["both_ran"], ov
    assert ov["state"] == "done" and ov["attempts"] == 2, ov
    assert out["leftover_after_overlap"] == []
    assert comparable(work / "overlap" / "seed0") == comparable(references / "seed0")

@pytest.mark.slow
def test_a_stop_signal_reaches_a_ray_trial_and_its_checkpoint_comes_home(
        tmp_path: Path, local_ray: Path, references: Path) -> None:
    """`interrupt(SIGTERM)` once the trial has started training: its process (on the Ray
    worker) checkpoints at its loop's end and exits 75; the checkpoint comes home with the last
    sync; resumed through Ray, the trial ends with the uninterrupted run's metrics."""
    trial = _seed0(tmp_path)
    backend = RayBackend(jobs=1, poll_interval=0.3)
    interrupted = []

    def stop_once_it_trains() -> None:
        if not interrupted and (tmp_path / "seed0" / "metrics.jsonl").exists():
            backend.interrupt(signal.SIGTERM)
            interrupted.append(True)

    result = _drive(backend, trial, stop_once_it_trains)
    assert interrupted
    assert result.state is TrialState.STOPPED and result.returncode == 75, result.error
    log = trial.log.read_text()
    step = int(re.search(r"stopped by SIGTERM at env step (\d+)", log).group(1))
    assert (tmp_path / "seed0" / "checkpoints" / f"ckpt_{step:010d}.npz").is_file()
    again = Trial(tmp_path / "seed0", resume=True, log=tmp_path / "seed0.log", name="seed0")
    (done,) = run_trials(RayBackend(jobs=1, poll_interval=0.3), [again], echo=None)
    assert done.state is TrialState.DONE, done.error
    assert comparable(tmp_path / "seed0") == comparable(references / "seed0")


@pytest.mark.slow
def test_a_retry_while_the_first_attempt_still_runs_has_one_writer(
        tmp_path: Path, local_ray: Path, references: Path, monkeypatch) -> None:
    """A node that cannot be reached cannot be told to stop: the driver gives up on the first
    attempt (here: once a checkpoint is home) and the retry starts while the first attempt's
    process still runs and writes (its own scratch dir). Nothing of the first attempt comes
    home after that, so the trial ends with the uninterrupted run's metrics."""
    backend = RayBackend(jobs=1, poll_interval=0.3)
    kept: list = []
    monkeypatch.setattr(backend, "_end", lambda att, graceful=True: kept.append(att))
    overlap = []

    def cut_off_the_first_attempt() -> None:
        running = backend._running.get("seed0")
        if not kept and running is not None and running.started and list(
                (tmp_path / "seed0" / "checkpoints").glob("ckpt_*.npz")):
            backend._lost(running, "the test cut it off", graceful=False)
        if len([ln for ln in scratch_processes(str(local_ray)) if "taskrl.cli" in ln]) >= 2:
            overlap.append(True)

    result = _drive(backend, _seed0(tmp_path), cut_off_the_first_attempt, interval=0.1)
    for att in kept:  # the cut-off attempt's actor, still alive until now
        ray.kill(att.actor)
    assert kept and overlap, "the retry should have run beside the first attempt"
    assert result.state is TrialState.DONE and result.attempts == 2, result.error
    assert comparable(tmp_path / "seed0") == comparable(references / "seed0")

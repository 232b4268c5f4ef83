"""A two-node Ray cluster on 127.0.0.1, a 2-trial sweep, the worker node killed mid-sweep.

Run by tests/sweeps/test_ray_backend.py *inside a loopback-only network namespace*
(``unshare -n`` + ``ip link set lo up``: Ray then has no other interface to advertise), as
``python ray_cluster_scenario.py WORK_DIR TRIAL_ARGS...``. Token authentication stays on: the
cluster's token is the random one in the file ``RAY_AUTH_TOKEN_PATH`` names (set by the test).

Steps (each recorded in WORK_DIR/scenario.json for the test to check):

1. head node + worker node (``ray.cluster_utils.Cluster``), one CPU each, no dashboard;
2. ``taskrl sweep --backend ray --address`` with a wrong token, and with none: must fail;
3. ``taskrl sweep quickstart TRIAL_ARGS --seeds 2 --backend ray --address ADDR`` (the CLI is
   the driver; one trial per node); once the trial running on the worker node has a
   checkpoint at home, the worker node is killed (``remove_node``, not graceful) and a fresh
   node added;
4. wait for the sweep, list processes still running from the scratch dirs;
5. a hung worker: a 1-trial sweep whose trial's Ray worker is SIGSTOPped once a checkpoint is
   home (its syncs go unanswered while the run's process goes on): the driver retries it after a
   4-s sync timeout;
6. a driver in this process that gives up on a trial's first attempt but cannot stop it (a
   partitioned node): the retry runs while the first attempt's process still runs; then stop
   the cluster.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path


def _processes(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (a scratch dir, a port)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmd and int(pid) != os.getpid():
            found.append(f"{pid}: {cmd[:200]}")
    return found


def _manifest(sweep: Path) -> dict | None:
    try:
        return json.loads((sweep / "sweep.json").read_text())
    except (OSError, ValueError):
        return None


def _finish(proc: subprocess.Popen, deadline: float, log) -> None:
    """Wait for a sweep driver until ``deadline`` (kill it then), and close its log."""
    try:
        proc.wait(timeout=max(10.0, deadline - time.time()))
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    log.close()


def _trial_pids(scratch: Path) -> dict[int, int]:
    """{pid: parent pid} of the live taskrl trial processes under ``scratch``."""
    out = {}
    for line in _processes(str(scratch)):
        pid = int(line.split(":")[0])
        if "taskrl.cli" not in line:
            continue
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if stat.rsplit(")", 1)[1].split()[0] in ("Z", "X"):
            continue
        out[pid] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


STALL_STEPS = 12000
"""The stalled trial's budget: long enough that its first attempt still runs when the retry
starts (the stall is noticed after the sync timeout, the retry takes seconds to start)."""


def _stall(work: Path, cli: list[str], scratch: Path, trial_args: list[str]) -> dict:
    """5. A hung worker: once the trial has a checkpoint at home, its Ray worker (the actor
    process) is SIGSTOPped, so its syncs go unanswered while the run's process goes on. The
    driver gives up on the attempt after TASKRL_RAY_SYNC_TIMEOUT seconds and retries it; record
    both processes' lifetimes, and an uninterrupted local run of the same trial to compare
    with."""
    args = [a for a in trial_args if not a.startswith("total_steps=")]
    args.append(f"total_steps={STALL_STEPS}")
    ref = subprocess.run([sys.executable, "-m", "taskrl.cli", "train", "quickstart", "seed=0",
                          *args, "--run-dir", str(work / "stall_reference"), "--no-progress"],
                         capture_output=True, text=True, timeout=300, check=False)
    sweep = work / "sweep_stall"
    env = {**os.environ, "TASKRL_RAY_SYNC_TIMEOUT": "4"}
    log = open(work / "stall.out", "w")  # noqa: SIM115 - closed below
    sweep_cli = [a for a in cli if not a.startswith("total_steps=")]
    at = sweep_cli.index("--backend")  # overrides before the options
    sweep_cli[at:at] = [f"total_steps={STALL_STEPS}"]
    proc = subprocess.Popen([*sweep_cli, "--seeds", "1", "--out", str(sweep)], env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    res: dict = {"reference_returncode": ref.returncode, "stopped": [], "overlap_s": 0.0,
                 "first_alive_at_retry": None}
    deadline = time.time() + 400
    first = None
    seen: set[int] = set()
    while proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
        pids = _trial_pids(scratch)
        seen |= set(pids)
        if first is None:
            if list((sweep / "seed0" / "checkpoints").glob("ckpt_*.npz")) and len(pids) == 1:
                first, worker = next(iter(pids.items()))
                os.kill(worker, signal.SIGSTOP)
                res.update(stopped=[worker], first_attempt_pid=first)
            continue
        others = set(pids) - {first}
        if others and res["first_alive_at_retry"] is None:  # the retry's process is up
            res["first_alive_at_retry"] = first in pids
        if others and first in pids:
            res["overlap_s"] += 0.2
    _finish(proc, deadline, log)
    for pid in res["stopped"]:  # whatever is left of the stopped worker
        for sig in (signal.SIGCONT, signal.SIGKILL):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                break
    res.update(returncode=proc.returncode, output=(work / "stall.out").read_text()[-6000:],
               trial_processes_seen=len(seen))
    return res


def _overlap(work: Path, scratch: Path, address: str, trial_args: list[str]) -> dict:
    """6. A node that cannot be told to stop: a driver in this process gives up on the first
    attempt once a checkpoint is home but leaves its actor alone (so its run's process keeps
    running and writing its own scratch dir), as it would have to for a partitioned node; the
    retry then runs beside it. Records whether both ran at once; the test compares the run dir
    with an uninterrupted run."""
    import ray

    from taskrl.sweeps import RayBackend, Trial

    backend = RayBackend(jobs=1, address=address, poll_interval=0.3)
    kept: list = []
    backend._end = lambda att, graceful=True: kept.append(att)  # type: ignore[method-assign]
    run_dir = work / "overlap" / "seed0"
    trial = Trial(run_dir, preset="quickstart", overrides=("seed=0", *trial_args),
                  log=work / "overlap" / "seed0.log", name="seed0")
    res: dict = {"both_ran": False, "cut_off": 0}
    with backend:
        backend.submit([trial])
        deadline = time.time() + 300
        while time.time() < deadline and not backend.poll().finished:
            running = backend._running.get("seed0")
            if not res["cut_off"] and running is not None and running.started and list(
                    (run_dir / "checkpoints").glob("ckpt_*.npz")):
                backend._lost(running, "cut off by the scenario", graceful=False)
                res["cut_off"] += 1
            res["both_ran"] = res["both_ran"] or len(_trial_pids(scratch)) >= 2
            time.sleep(0.1)
        result = backend.results()[0]
        for att in kept:  # the cut-off attempt's actor (and the finished one's), left alone
            ray.kill(att.actor)
    res.update(state=result.state.value, attempts=result.attempts, error=result.error)
    return res


def main() -> None:
    work = Path(sys.argv[1])
    trial_args = sys.argv[2:]
    scratch = work / "scratch"
    os.environ["TASKRL_RAY_SCRATCH"] = str(scratch)
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    out: dict = {"steps": []}
    t0 = time.time()

    import ray
    from ray.cluster_utils import Cluster

    node_args = {"num_cpus": 1, "object_store_memory": 80 * 2**20}
    cluster = Cluster(initialize_head=True,
                      head_node_args={**node_args, "include_dashboard": False})
    try:
        worker = cluster.add_node(**node_args)
        cluster.wait_for_nodes()
        out["cluster_up_s"] = time.time() - t0
        out["address"] = cluster.address
        ray.init(address=cluster.address, log_to_driver=False, logging_level="ERROR")
        out["nodes"] = [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]]
        ray.shutdown()
        cli = [sys.executable, "-m", "taskrl.cli", "sweep", "quickstart", *trial_args,
               "--backend", "ray", "--address", cluster.address]

        # 2. wrong token, no token
        bad = work / "wrong_token"
        bad.write_text(secrets.token_hex(32))
        env_wrong = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(bad)}
        env_none = {k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN_PATH"}
        env_none["HOME"] = str(work / "empty_home")  # no ~/.ray/auth_token either
        for name, env in (("wrong_token", env_wrong), ("no_token", env_none)):
            p = subprocess.run([*cli, "--seeds", "1", "--out", str(work / f"{name}_sweep")],
                               env=env,
                               capture_output=True, text=True, timeout=180, check=False)
            out[name] = {"returncode": p.returncode, "stderr": p.stderr,
                         "sweep_dir_exists": (work / f"{name}_sweep").exists()}

        # 3. the sweep, and the worker node killed under it
        sweep = work / "sweep"
        log = open(work / "sweep.out", "w")  # noqa: SIM115 - closed below
        proc = subprocess.Popen([*cli, "--seeds", "2", "--cpus-per-trial", "1", "--out",
                                 str(sweep)], stdout=log, stderr=subprocess.STDOUT)
        worker_id = worker.node_id[:8]
        deadline = time.time() + 300
        killed = None
        while proc.poll() is None and time.time() < deadline and killed is None:
            time.sleep(0.3)
            m = _manifest(sweep)
            for t in (m or {}).get("trials", []):
                on_worker = t["state"] == "running" and (t.get("node") or "").endswith(
                    "/" + worker_id)
                ckpts = sorted((sweep / t["name"] / "checkpoints").glob("ckpt_*.npz"))
                if on_worker and ckpts:
                    killed = {"trial": t["name"], "home_checkpoints": [c.name for c in ckpts],
                              "at_s": time.time() - t0}
                    break
        if killed is not None:
            cluster.remove_node(worker, allow_graceful=False)
            killed["removed_at_s"] = time.time() - t0
            cluster.add_node(**node_args)  # a fresh node joins mid-sweep
        out["killed"] = killed
        _finish(proc, deadline, log)
        out["sweep"] = {"returncode": proc.returncode,
                        "output": (work / "sweep.out").read_text()[-6000:]}
        time.sleep(2.0)  # a killed trial's process gets its SIGKILL from its dead parent
        out["leftover_processes"] = _processes(str(scratch))
        out["stall"] = _stall(work, cli, scratch, trial_args)
        time.sleep(2.0)
        out["leftover_after_stall"] = _processes(str(scratch))
        out["overlap"] = _overlap(work, scratch, cluster.address, trial_args)
        time.sleep(2.0)
        out["leftover_after_overlap"] = _processes(str(scratch))
    finally:
        address = cluster.address
        cluster.shutdown()
        time.sleep(1.0)
        port = address.rsplit(":", 1)[-1]
        out["leftover_ray"] = _processes(f"={port}") + _processes(address)
        out["total_s"] = time.time() - t0
        (work / "scenario.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

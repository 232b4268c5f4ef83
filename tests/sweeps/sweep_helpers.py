"""Shared by the sweep tests: a tiny trial, what must equal between runs, environment probes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import yaml

from taskrl.run import read_metrics

TRIAL = ("total_steps=2000", "warmup_steps=100", "hidden=16,16", "batch_size=32",
         "updates_per_loop=2", "n_candidates=5", "cache_size=10", "eval_every=100",
         "checkpoint_every=100")
"""A quickstart trial of ~10 s with a checkpoint every 100 env steps (the latest two kept), so a
trial killed mid-run has a checkpoint to resume from. Its 1900 steps after the first checkpoint
take ≈ 2.5 s: the kill tests need the trial still running once the driver's once-a-second mirror
has brought a checkpoint home. (It used to be 400 steps, stretched by four 0.9-s evaluations on
500 tasks; the point families now evaluate as one array step, and a 400-step trial ended before
the two-node test could kill it: attempts 1, not 2.)"""


def comparable(run_dir: Path) -> dict[str, Any]:
    """What must equal between a run and an uninterrupted run of the same seed: its config,
    metrics rows (without the wall-clock ``time/*`` fields) and per-task eval results."""
    evals = (run_dir / "eval" / "evals.jsonl").read_text().splitlines()
    return {"config": yaml.safe_load((run_dir / "config.yaml").read_text()),
            "metrics": [{k: v for k, v in r.items() if not k.startswith("time/")}
                        for r in read_metrics(run_dir)],
            "evals": [json.loads(line) for line in evals if line.strip()]}


def unshare_problem() -> str | None:
    """Why a loopback-only network namespace cannot be made here (None: it can)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare (util-linux) and ip (iproute2)"
    p = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True,
                       text=True, timeout=30, check=False)
    if p.returncode != 0:
        return (f"`unshare -n` is not permitted here (uid {os.getuid()}: "
                f"{p.stderr.strip()[:120]}); these tests need root or user namespaces")
    return None


def scratch_processes(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (a scratch or sweep dir)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmd:
            found.append(f"{pid}: {cmd[:200]}")
    return found

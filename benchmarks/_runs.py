"""Shared by the sample-efficiency benchmarks: run ``taskrl train`` commands as local processes."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def train_command(preset: str, seed: int, overrides: list[str], run_dir: Path) -> list[str]:
    return [sys.executable, "-m", "taskrl.cli", "train", preset, f"seed={seed}", *overrides,
            "--run-dir", str(run_dir), "--no-progress"]


def run_queue(commands: list[list[str]], jobs: int) -> None:
    """Run commands ``jobs`` at a time; stop with a one-line error if any fails."""
    queue = list(commands)
    running: list[subprocess.Popen] = []
    while queue or running:
        while queue and len(running) < jobs:
            cmd = queue.pop(0)
            print("start:", " ".join(cmd[3:]), flush=True)
            running.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL))
        time.sleep(1)
        for proc in list(running):
            if proc.poll() is not None:
                running.remove(proc)
                if proc.returncode != 0:
                    raise SystemExit(f"run failed: {' '.join(proc.args[3:])}")

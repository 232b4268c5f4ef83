"""Weights & Biases tracking (taskrl.tracking) in W&B's offline mode: the metrics TensorBoard
gets reach the W&B run in the run dir, under one id that a resume continues.

W&B runs in ``taskrl`` child processes, so its service threads never live in a test worker
that goes on to run JAX code."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from taskrl.cli import main
from taskrl.run import read_metrics

if importlib.util.find_spec("wandb") is None:
    pytest.skip("the [wandb] extra is not installed", allow_module_level=True)


def _taskrl(*argv: str, env: dict[str, str]) -> None:
    done = subprocess.run([sys.executable, "-m", "taskrl.cli", *argv], capture_output=True, check=False,
                          text=True, timeout=600, env={**os.environ, **env})
    assert done.returncode == 0, done.stderr


_READ_HISTORY = r"""
import json, struct, sys
from wandb.proto import wandb_internal_pb2 as pb
data, pos, block, buf, chunks = open(sys.argv[1], "rb").read(), 7, 32768, b"", []
while pos + 7 <= len(data):  # LevelDB log records: crc (4), length (2), type (1), payload
    if block - pos % block < 7:
        pos += block - pos % block
        continue
    _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
    chunk = data[pos + 7:pos + 7 + length]
    pos += 7 + length
    if kind == 1:
        chunks.append(chunk)
    elif kind == 2:
        buf = chunk
    elif kind == 3:
        buf += chunk
    elif kind == 4:
        chunks.append(buf + chunk)
rows = []
for chunk in chunks:
    rec = pb.Record()
    rec.ParseFromString(chunk)
    if rec.WhichOneof("record_type") == "history":
        rows.append({(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                     for i in rec.history.item})
print(json.dumps(rows))
"""


def _history(run_file: Path) -> list[dict[str, float]]:
    """The history rows of a W&B ``.wandb`` file, read in a child process (W&B's protobufs)."""
    done = subprocess.run([sys.executable, "-c", _READ_HISTORY, str(run_file)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_train_and_resume_log_one_wandb_run_offline(tmp_path):
    env = {"WANDB_MODE": "offline", "TASKRL_WANDB_PROJECT": ""}
    run = tmp_path / "run"
    tiny = ["total_steps=200", "warmup_steps=100", "hidden=16,16", "batch_size=32",
            "updates_per_loop=5", "n_candidates=10", "cache_size=20", "eval_every=100",
            "checkpoint_every=100", "eval_tasks=3"]
    _taskrl("train", "quickstart", *tiny, "--run-dir", str(run), "--no-progress", "--wandb",
            "taskrl-test", env=env)
    _taskrl("resume", str(run), "total_steps=300", "--no-progress", "--wandb", "taskrl-test",
            env=env)
    runs = sorted((run / "wandb").glob("offline-run-*"))
    assert len({p.name.rsplit("-", 1)[-1] for p in runs}) == 1  # one W&B run id for both parts
    rows = [r for p in runs for f in p.glob("run-*.wandb") for r in _history(f)]
    evals = {int(r["_step"]): r["eval/eval_return"] for r in rows if "eval/eval_return" in r}
    ours = {r["env_steps"]: r["eval_return"] for r in read_metrics(run) if "eval_return" in r}
    assert set(ours) == {0, 100, 200, 300} and evals == pytest.approx(ours)
    cfg_rows = [r for r in rows if "train/loss" in r or any(k.startswith("train/") for k in r)]
    assert cfg_rows  # the training scalars go too


def test_without_a_project_nothing_is_logged_to_wandb(tmp_path, monkeypatch):
    monkeypatch.delenv("TASKRL_WANDB_PROJECT", raising=False)
    run = tmp_path / "run"
    assert main(["train", "quickstart", "total_steps=100", "warmup_steps=50", "hidden=8,8",
                 "batch_size=16", "updates_per_loop=2", "eval_every=100", "eval_tasks=2",
                 "--run-dir", str(run), "--no-progress"]) == 0
    assert not (run / "wandb").exists()

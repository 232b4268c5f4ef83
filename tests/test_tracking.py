"""Weights & Biases tracking (taskrl.tracking) in W&B's offline mode: the metrics TensorBoard
gets reach the W&B run in the run dir, under one id that a resume continues."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

from taskrl.cli import main
from taskrl.run import read_metrics

wandb = pytest.importorskip("wandb")


def _history(run_file: Path) -> list[dict[str, float]]:
    """The history rows of a W&B ``.wandb`` file (LevelDB log records of protobuf Records)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data, pos, block, out, buf = run_file.read_bytes(), 7, 32768, [], b""
    chunks: list[bytes] = []
    while pos + 7 <= len(data):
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
    for chunk in chunks:
        rec = pb.Record()
        rec.ParseFromString(chunk)
        if rec.WhichOneof("record_type") == "history":
            out.append({(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                        for i in rec.history.item})
    return out


def test_train_and_resume_log_one_wandb_run_offline(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("TASKRL_WANDB_PROJECT", raising=False)
    run = tmp_path / "run"
    tiny = ["total_steps=200", "warmup_steps=100", "hidden=16,16", "batch_size=32",
            "updates_per_loop=5", "n_candidates=10", "cache_size=20", "eval_every=100",
            "checkpoint_every=100", "eval_tasks=3"]
    assert main(["train", "quickstart", *tiny, "--run-dir", str(run), "--no-progress",
                 "--wandb", "taskrl-test"]) == 0
    assert main(["resume", str(run), "total_steps=300", "--no-progress", "--wandb",
                 "taskrl-test"]) == 0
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

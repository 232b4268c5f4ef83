"""``taskrl eval RUN --video``: MP4s of the deterministic policy through gymnasium's RecordVideo,
read-only like eval; envs that cannot render give one line.

The recording runs in a ``taskrl`` child process: pygame (SDL) is never loaded into the test
workers, which go on to run JAX code (two segfaults in JAX calls followed it in-process)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from taskrl.cli import main

if not (importlib.util.find_spec("moviepy") and importlib.util.find_spec("pygame")):
    pytest.skip("the [video] extra (moviepy, pygame) is not installed", allow_module_level=True)


def _taskrl(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "taskrl.cli", *argv], capture_output=True, check=False,
                          text=True, timeout=600)


def _train(run, preset: str, *overrides: str) -> None:
    assert main(["train", preset, *overrides, "--run-dir", str(run), "--no-progress"]) == 0


def test_eval_video_writes_an_mp4_per_episode(tmp_path, capsys):
    run = tmp_path / "run"
    _train(run, "ppo-cartpole", "total_steps=512", "eval_every=512", "checkpoint_every=512")
    before = sorted(p.name for p in run.rglob("*"))
    out = tmp_path / "video"
    done = _taskrl("eval", str(run), "--video", "--video-episodes", "2", "--out", str(out))
    assert done.returncode == 0, done.stderr
    files = sorted(out.glob("*.mp4"))
    assert len(files) == 2 and all(f.stat().st_size > 1000 for f in files)
    assert files[0].read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert sorted(p.name for p in run.rglob("*")) == before  # the run dir is untouched
    again = _taskrl("eval", str(run), "--video", "--out", str(out))  # no silent overwrite
    assert again.returncode == 2 and "already exists" in again.stderr


def test_a_task_family_renders_no_video_in_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    _train(run, "quickstart", "total_steps=100", "warmup_steps=50", "hidden=8,8", "batch_size=16",
           "updates_per_loop=2", "eval_every=100", "eval_tasks=2")
    capsys.readouterr()
    assert main(["eval", str(run), "--video", "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "renders no frames" in err[0]

"""``taskrl eval RUN --video``: MP4s of the deterministic policy through gymnasium's RecordVideo,
read-only like eval; envs that cannot render give one line."""

from __future__ import annotations

import pytest

from taskrl.cli import main

pytest.importorskip("moviepy")
pytest.importorskip("pygame")


def _train(run, preset: str, *overrides: str) -> None:
    assert main(["train", preset, *overrides, "--run-dir", str(run), "--no-progress"]) == 0


def test_eval_video_writes_an_mp4_per_episode(tmp_path, capsys):
    run = tmp_path / "run"
    _train(run, "ppo-cartpole", "total_steps=512", "eval_every=512", "checkpoint_every=512")
    before = sorted(p.name for p in run.rglob("*"))
    out = tmp_path / "video"
    assert main(["eval", str(run), "--video", "--video-episodes", "2", "--out", str(out)]) == 0
    files = sorted(out.glob("*.mp4"))
    assert len(files) == 2 and all(f.stat().st_size > 1000 for f in files)
    assert files[0].read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert sorted(p.name for p in run.rglob("*")) == before  # the run dir is untouched
    capsys.readouterr()
    assert main(["eval", str(run), "--video", "--out", str(out)]) == 2  # no silent overwrite
    assert "already exists" in capsys.readouterr().err


def test_a_task_family_renders_no_video_in_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    _train(run, "quickstart", "total_steps=100", "warmup_steps=50", "hidden=8,8", "batch_size=16",
           "updates_per_loop=2", "eval_every=100", "eval_tasks=2")
    capsys.readouterr()
    assert main(["eval", str(run), "--video", "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "renders no frames" in err[0]

"""Seeds of the hindsight trainer vectorised in one program (issue 15 item 1): each seed equals
its single run to float tolerance, the group resumes exactly, every seed's directory is an
ordinary run directory, the seed axis ``auto`` picks is kept for the group's resume, and bad
groups are one-line errors. (The tests name the seed axis, except where ``auto`` is the point:
``auto`` times both axes, so its choice can differ between two runs.)"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from taskrl.config import GHConfig
from taskrl.errors import TaskRLError
from taskrl.run import Run, read_metrics
from taskrl.trainers import hindsight_vectorized as hv
from taskrl.trainers.hindsight_vectorized import resume_vectorized, run_vectorized

TINY = GHConfig(env="PointReacher", hidden=(16, 16), n_candidates=8, cache_size=4,
                steps_per_loop=20, updates_per_loop=2, batch_size=16, replay_size=500,
                warmup_steps=20, total_steps=80, eval_every=40, checkpoint_every=40,
                eval_tasks=30, relabeler="air")
SEEDS = [0, 3]


def rows(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time/")}
            for r in read_metrics(run_dir)]


def evals(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval" / "evals.jsonl").read_text().splitlines()]


def assert_rows_close(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b) and len(a) > 0
    for ra, rb in zip(a, b, strict=True):
        assert set(ra) == set(rb)
        for key in ra:
            np.testing.assert_allclose(ra[key], rb[key], rtol=1e-4, atol=1e-5, err_msg=key)


@pytest.fixture(scope="module")
def group(tmp_path_factory) -> tuple[Path, list[Path]]:
    root = tmp_path_factory.mktemp("vec")
    return root, run_vectorized(TINY, SEEDS, root / "sweep", seed_axis="map")


@pytest.mark.parametrize("index", [0, 1])
def test_each_seed_matches_its_single_run(group, tmp_path, index) -> None:
    _, dirs = group
    seed = SEEDS[index]
    assert dirs[index].name == f"seed{seed}"
    single = Run.create(replace(TINY, seed=seed), tmp_path / "single")
    single.train(progress=False)
    got, want = rows(dirs[index]), rows(single.run_dir)
    assert_rows_close(got, want)
    assert any("q_loss" in r for r in got)
    for ea, eb in zip(evals(dirs[index]), evals(single.run_dir), strict=True):
        np.testing.assert_allclose(ea["eval_returns"], eb["eval_returns"], rtol=1e-4, atol=1e-5)
        assert len(ea["eval_returns"]) == TINY.eval_tasks
    # The seeds differ from each other (the stacked states are not one seed repeated).
    assert rows(dirs[0])[-1]["q_loss"] != rows(dirs[1])[-1]["q_loss"]


def test_td3_seed_matches_its_single_run_with_vmap(tmp_path) -> None:
    """The other seed axis (``jax.vmap``, the default on GPU; ``lax.map`` on CPU) and agent."""
    cfg = replace(TINY, agent="td3", relabeler="her", total_steps=60, eval_every=60,
                  checkpoint_every=60)
    dirs = run_vectorized(cfg, [1, 2], tmp_path / "sweep", seed_axis="vmap")
    single = Run.create(replace(cfg, seed=2), tmp_path / "single")
    single.train(progress=False)
    assert_rows_close(rows(dirs[1]), rows(single.run_dir))


def test_group_resume_is_exact(group, tmp_path) -> None:
    """Trained to the first checkpoint, given the full run's config and resumed: the same rows
    as the uninterrupted group. Seed 0 is first resumed alone (a group of one), so when the
    pair is resumed seed 0 is done and seed 3 goes on alone inside the two-seed program."""
    _, full = group
    part = run_vectorized(replace(TINY, total_steps=TINY.checkpoint_every), SEEDS,
                          tmp_path / "part", seed_axis="map")
    for d in part:
        (d / "config.yaml").write_text(yaml.safe_dump(
            replace(TINY, seed=int(d.name[4:])).to_dict(), sort_keys=False))
    resume_vectorized(part[:1])  # seed_axis auto: the "map" in vectorized.json, not timed
    assert rows(part[0]) == rows(full[0])
    resume_vectorized(part)
    for a, b in zip(part, full, strict=True):
        assert rows(a) == rows(b)


def test_auto_seed_axis_is_timed_once_and_kept_on_resume(tmp_path, monkeypatch) -> None:
    """``auto`` on CPU: the first update times map and vmap (here a stub timer says vmap is
    faster), the choice and timings land in every run dir, and a resumed group runs on the
    recorded axis without timing again, to the same rows as the uninterrupted group."""
    calls = []

    def timer(fns, states, batches, mask):
        calls.append(sorted(fns))
        return {"map": 2.0, "vmap": 1.0}

    monkeypatch.setattr(hv, "time_seed_axes", timer)
    full = run_vectorized(TINY, SEEDS, tmp_path / "full")
    assert calls == [["map", "vmap"]]
    for d in full:
        assert json.loads((d / hv.AXIS_FILE).read_text()) == {
            "seed_axis": "vmap", "timed_s": {"map": 2.0, "vmap": 1.0}}
    part = run_vectorized(replace(TINY, total_steps=TINY.checkpoint_every), SEEDS,
                          tmp_path / "part")
    for d in part:
        (d / "config.yaml").write_text(yaml.safe_dump(
            replace(TINY, seed=int(d.name[4:])).to_dict(), sort_keys=False))

    def no_timing(*args):
        raise AssertionError("a resumed group timed its seed axes again")

    monkeypatch.setattr(hv, "time_seed_axes", no_timing)
    resume_vectorized(part)
    for a, b in zip(part, full, strict=True):
        assert rows(a) == rows(b)
    with pytest.raises(TaskRLError, match="seed_axis must be one of auto, map, vmap"):
        resume_vectorized(part, seed_axis="pmap")


def test_each_seed_dir_is_an_ordinary_run(group, tmp_path) -> None:
    _, dirs = group
    d = tmp_path / "copy"
    shutil.copytree(dirs[1], d)
    opened = Run.open(d)  # what `taskrl eval` does
    last = read_metrics(d)[-1]["eval_return"]
    assert opened.trainer.evaluate()["eval_return"] == pytest.approx(last, rel=1e-5, abs=1e-6)
    (d / "config.yaml").write_text(yaml.safe_dump(
        replace(TINY, seed=SEEDS[1], total_steps=100).to_dict(), sort_keys=False))
    run = Run.resume(d)  # what `taskrl resume` does: the seed goes on as a single run
    run.train(progress=False)
    assert read_metrics(d)[-1]["env_steps"] == 100


def test_bad_groups_are_one_line_errors(group, tmp_path) -> None:
    root, _ = group
    with pytest.raises(TaskRLError, match="distinct seeds"):
        run_vectorized(TINY, [1, 1], tmp_path / "a")
    with pytest.raises(TaskRLError, match="hindsight presets only"):
        run_vectorized("ppo-snakegather-quick", [0], tmp_path / "b")
    with pytest.raises(TaskRLError, match="another config"):
        run_vectorized(TINY, SEEDS, root / "sweep", {"lr": 1e-4})
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_vectorized_evaluation_reports_the_familys_step_metrics(tmp_path) -> None:
    """AntDirection's ``direction_velocity`` from the group's one lockstep evaluation equals
    each seed's own trainer's (same initial policy per seed)."""
    cfg = replace(TINY, env="AntDirection:horizon=5", eval_tasks=2, relabeler="none",
                  total_steps=10, eval_every=10, checkpoint_every=10, steps_per_loop=5,
                  warmup_steps=5)
    runs = [Run.create(replace(cfg, seed=s).validate(), tmp_path / f"seed{s}") for s in SEEDS]
    group = hv.VectorizedHindsight(runs, seed_axis="map")
    try:
        res = group.evaluate(list(range(len(SEEDS))))
        for i, run in enumerate(runs):
            own = run.trainer.evaluate()
            assert res[i]["direction_velocity"] == pytest.approx(
                own["direction_velocity"], rel=1e-4, abs=1e-6)
            np.testing.assert_allclose(res[i]["eval_returns"], own["eval_returns"], rtol=1e-4)
    finally:
        for run in runs:
            run.close()

"""V-MPO on Meta-World instruction episodes (thesis 003 §4.2, §5.2; presets of Figs 5.3-5.6).

Episodes are shortened for speed: one trial (250 agent steps) and every 25th demonstration
frame; networks are tiny. The Meta-World benchmark objects are cached per process, so ML10 is
built once for the whole file (ML45 once, in its own test). Evaluations use as many episodes
as there are sampler envs, so acting compiles one batch shape.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.config import VMPOConfig
from taskrl.errors import TaskRLError
from taskrl.presets import PRESETS, get_preset
from taskrl.run import Run, read_metrics
from taskrl.tasks.registry import with_env_option
from taskrl.trainers.vmpo import VMPOTrainer

QUICK_ML10 = [n for n in PRESETS if n.startswith("ml10") and n.endswith("-quick")]
QUICK_ML45 = [n for n in PRESETS if n.startswith("ml45") and n.endswith("-quick")]


def tiny(cfg: VMPOConfig, **changes) -> VMPOConfig:
    """Shrink a preset: 1 trial, short demonstrations, a 1-layer GTrXL of width 16, 2 envs."""
    env = with_env_option(with_env_option(cfg.env, "n_trials", 1), "demo_every", 25)
    base = {"env": env, "d_model": 16, "core_layers": 1, "num_heads": 2, "memory_len": 8,
            "n_envs": 2, "bind_tasks": False, "segment_length": 16, "batch_size": 2, "t_target": 2,
            "eval_episodes": 2, "total_steps": 64, "eval_every": 64, "checkpoint_every": 64}
    return replace(cfg, **{**base, **changes}).validate()


@pytest.fixture(scope="module", autouse=True)
def _shared():
    """Warm ML10's per-process cache. (The trainers of this file each jit their own learner
    step, ≈ 10 s per GTrXL compile here; they share executables through the session's JAX
    compilation cache, tests/conftest.py.)"""
    from taskrl.tasks.metaworld.benchmark import load_benchmark

    load_benchmark("ML10")


def test_presets_are_complete() -> None:
    names = {n.removesuffix("-quick") for n in PRESETS if n.startswith(("ml10-", "ml45-"))}
    assert names == {"ml10-demo", "ml10-language", "ml10-rewards", "ml10-demo-no-popart",
                     "ml10-demo-episode-time", "ml10-demo-prev-action", "ml45-demo",
                     "ml45-language"}
    for name in names:
        full, quick = get_preset(name), get_preset(f"{name}-quick")
        assert (full.core_layers, full.d_model, full.num_heads, full.batch_size) == (6, 64, 4, 128)
        assert full.replay_ratio == 4.0 and full.lr == 1e-4 and full.t_target == 100
        assert full.segment_length == full.memory_len == (75 if "demo" in name else 64)
        assert full.total_steps == (1_500_000_000 if name.startswith("ml45") else 400_000_000)
        assert full.popart == ("no-popart" not in name) == quick.popart
        assert quick.env == full.env and quick.total_steps < full.total_steps


def _evals(run_dir) -> list[dict]:
    import json

    return [json.loads(x) for x in (run_dir / "eval" / "evals.jsonl").read_text().splitlines()]


def _check_evals(evals: list[dict], splits: tuple[str, ...]) -> None:
    for e in evals:
        for split in splits:
            assert 0.0 <= e[f"{split}/success"] <= 1.0
            assert 0.0 <= e[f"{split}/success/trial_0"] <= 1.0
            assert 1 <= e[f"{split}/steps_to_success/trial_0"] <= 250
            assert any(k.startswith(f"{split}/success/") and "trial" not in k for k in e)
        assert ("test/success" in e) == ("test" in splits)
        assert np.isfinite(e["eval_return"]) and e["eval_return"] == e["train/return"]
        assert e["eval_returns"] == e["train/returns"] and len(e["eval_returns"]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("preset", QUICK_ML10)
def test_ml10_quick_presets_run_end_to_end(tmp_path, preset: str) -> None:
    # One loop (32 env steps, one learner step), evaluated before and after it; the test
    # split is evaluated for two of the presets only (each evaluation plays whole episodes).
    test_split = preset in ("ml10-demo-quick", "ml10-rewards-quick")
    cfg = tiny(get_preset(preset), total_steps=32, eval_every=32, checkpoint_every=32,
               eval_test_split=test_split)
    run = Run.create(cfg, tmp_path / "r")
    result = run.train(progress=False)
    rows = read_metrics(result.run_dir)
    assert rows[-1]["env_steps"] == 32 and any("loss" in r for r in rows)
    evals = _evals(result.run_dir)
    assert [e["env_steps"] for e in evals] == [0, 32]
    _check_evals(evals, ("train", "test") if test_split else ("train",))
    tr = run.trainer
    seen = np.unique(tr.replay.data["task_ids"][tr.replay.chronological_indices()])
    mu, nu = np.asarray(tr.agent.state.popart.mu), np.asarray(tr.agent.state.popart.nu)
    if cfg.popart:  # per-task PopArt moved the statistics of the tasks it saw, only those
        assert tr.agent.net.num_tasks == 15
        assert np.all(mu[seen] != 0.0)
        assert np.all(mu[np.setdiff1d(np.arange(15), seen)] == 0.0)
    else:  # one shared output, statistics frozen at mu = 0, nu = 1; replay keeps true ids
        assert tr.agent.net.num_tasks == 1
        np.testing.assert_array_equal(mu, [0.0])
        np.testing.assert_array_equal(nu, [1.0])
        assert seen.max() > 0


@pytest.mark.slow
def test_ml45_quick_preset_runs_end_to_end(tmp_path) -> None:
    # ML45 takes ≈ 30 s to build, so one ML45 preset runs end to end; ml45-language-quick
    # differs from it only in the env mode, whose code path ml10-language-quick runs.
    assert set(QUICK_ML45) == {"ml45-demo-quick", "ml45-language-quick"}
    demo, lang = get_preset("ml45-demo-quick"), get_preset("ml45-language-quick")
    assert replace(lang, preset=demo.preset, env=demo.env) == demo
    assert lang.env == demo.env.replace("mode=demo", "mode=language")
    cfg = tiny(demo, total_steps=32, eval_every=32, checkpoint_every=32, eval_test_split=False)
    run = Run.create(cfg, tmp_path / "r")
    run.train(progress=False)
    assert run.trainer.num_tasks == 50 and run.trainer.agent.net.num_tasks == 50
    _check_evals(_evals(run.run_dir), ("train",))


@pytest.mark.slow
def test_task_ids_reach_replay_and_trial_success_is_logged() -> None:
    # capacity batch × t_target = 27 segments = all 9 loops × 3 envs
    tr = VMPOTrainer(tiny(get_preset("ml10-rewards-quick"), n_envs=3, segment_length=32,
                          batch_size=3, t_target=9))
    assert tr.num_tasks == 15 and tr.agent.net.num_tasks == 15
    rows = [tr.train_loop() for _ in range(9)]  # 288 steps per env: every env ends an episode
    data = tr.replay.data["task_ids"][tr.replay.chronological_indices()]  # (segments, n + 1)
    names = tr.envs[0].unwrapped.task_names
    train_ids = {names.index(c) for c in tr.envs[0].unwrapped.classes}
    assert set(np.unique(data)) <= train_ids
    # the last stored step of the newest segments is each env's current task
    np.testing.assert_array_equal(data[-3:, -1], [e.unwrapped.task_id for e in tr.envs])
    # one episode per env in this window, so the id changes at most once per env, at a reset
    resets = tr.replay.data["resets"][tr.replay.chronological_indices()]
    for env in range(3):
        ids = data[env::3, :-1].reshape(-1)
        rs = resets[env::3, :-1].reshape(-1)
        changes = np.flatnonzero(np.diff(ids)) + 1
        assert all(rs[c] for c in changes)
    ended = [r for r in rows if "trial_success" in r]
    assert ended and sum(r["episodes"] for r in ended) == 3
    assert all(0.0 <= r["trial_success/trial_0"] <= 1.0 for r in ended)


def test_bind_tasks_gives_each_env_one_class() -> None:
    cfg = tiny(get_preset("ml10-rewards-quick"), n_envs=10, bind_tasks=True)
    tr = VMPOTrainer(cfg)
    names = tr.envs[0].unwrapped.task_names
    np.testing.assert_array_equal(tr.task_ids, [names.index(c) for c in names[:10]])
    assert all(len(e.unwrapped.classes) == 1 for e in tr.envs)
    with pytest.raises(TaskRLError, match="multiple of the 10 train classes"):
        VMPOTrainer(replace(cfg, n_envs=3))


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["ml10-demo-quick", "ml10-rewards-quick"])
def test_ml10_resume_mid_episode_matches_uninterrupted_run(tmp_path, full_and_resumed,
                                                           resumed_metrics, preset: str) -> None:
    # 2 envs × 16 steps per loop; an episode is ≈ 255 steps per env, so the checkpoint at 64
    # env steps is mid-episode (in the first trial). Rewards mode has no instruction items.
    cfg = tiny(get_preset(preset), total_steps=128, eval_every=64,
               checkpoint_every=64, eval_test_split=False)
    full, resumed = full_and_resumed(cfg)
    assert resumed.trainer.env_steps == 64
    assert all(e.unwrapped.phase == "trial" for e in resumed.trainer.envs)
    resumed.train(progress=False)
    assert resumed_metrics(tmp_path / "part") == resumed_metrics(tmp_path / "full")
    assert _evals(tmp_path / "part") == _evals(tmp_path / "full")
    np.testing.assert_array_equal(resumed.trainer.obs, full.trainer.obs)
    np.testing.assert_array_equal(resumed.trainer.task_ids, full.trainer.task_ids)

"""V-MPO trainer: learning a trivial task, replay-ratio bookkeeping, π_old refresh, presets."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest

from taskrl.config import VMPOConfig
from taskrl.presets import get_preset
from taskrl.run import Run, read_metrics
from taskrl.trainers.vmpo import VMPOTrainer

TINY = VMPOConfig(env="CueRecall:1", core="mlp", d_model=32, n_envs=8, segment_length=4,
                  batch_size=8, t_target=5, lr=1e-3, replay_ratio=2.0, eval_episodes=10,
                  total_steps=10_000)


def test_vmpo_learns_a_one_step_task() -> None:
    # CueRecall:1: the cue is visible at the only step and the reward is cue * a, so a
    # memoryless policy can reach 1 (random policy: 0 in expectation).
    tr = VMPOTrainer(TINY.validate())
    before = tr.evaluate()["eval_return"]
    for _ in range(250):
        tr.train_loop()
    after = tr.evaluate()["eval_return"]
    assert after > 0.8, (before, after)
    assert after > before + 0.3


def test_replay_ratio_and_target_refresh() -> None:
    cfg = replace(TINY, replay_ratio=4.0, t_target=3).validate()
    tr = VMPOTrainer(cfg)
    for _ in range(12):
        tr.train_loop()
    # 12 loops × 8 segments = 96 added; ratio 4 → 384 sampled = 48 batches of 8.
    assert tr.replay.added == 96
    assert tr.replay.sampled == 384 and tr.learner_steps == 48
    assert tr.replay.replay_ratio == pytest.approx(4.0)
    # 48 learner steps, t_target 3 → π_old was just refreshed: it equals the online params.
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)),
                                  tr.agent.state.params, tr.agent.state.target_params)
    assert all(jax.tree_util.tree_leaves(same))
    tr.train_loop()  # one more step (49): π_old now lags
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)),
                                  tr.agent.state.params, tr.agent.state.target_params)
    assert not all(jax.tree_util.tree_leaves(same))


def test_recurrent_core_state_is_stored_per_segment() -> None:
    cfg = replace(TINY, env="CueRecall", core="gru", segment_length=4).validate()
    tr = VMPOTrainer(cfg)
    tr.train_loop()
    tr.train_loop()
    slots = tr.replay.chronological_indices()
    h0 = tr.replay.data["core/0"][slots]
    assert h0.shape == (16, 32)
    np.testing.assert_array_equal(h0[:8], 0.0)  # first segments start from the initial state
    assert np.abs(h0[8:]).sum() > 0  # later ones carry the GRU state at their start


@pytest.mark.parametrize("preset", [pytest.param("vmpo-cue-gtrxl", marks=pytest.mark.slow),
                                    "vmpo-ant-replay4"])
def test_presets_run_end_to_end(tmp_path, preset: str) -> None:
    cfg = replace(get_preset(preset), n_envs=2, segment_length=8, batch_size=2, total_steps=64,
                  eval_every=32, checkpoint_every=32, eval_episodes=1, d_model=16, memory_len=8)
    if cfg.core == "gtrxl":  # one layer: the preset's path, half the compiling
        cfg = replace(cfg, core_layers=1)
    if preset.startswith("vmpo-ant"):
        cfg = replace(cfg, total_steps=32, eval_every=32)
    result = Run.create(cfg.validate(), tmp_path / "r").train(progress=False)
    rows = read_metrics(result.run_dir)
    assert rows[-1]["env_steps"] == cfg.total_steps
    assert np.isfinite(result.final_eval_return)
    assert any("loss" in r for r in rows)


@pytest.mark.parametrize("env", [pytest.param("CueRecall", marks=pytest.mark.slow), "Ant-v5"])
def test_vmpo_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics,
                                               env: str) -> None:
    """Checkpoint mid-episode, rebuild the trainer from it, and continue: same metrics."""

    cfg = replace(TINY, env=env, core="gru" if env == "CueRecall" else "mlp", d_model=16,
                  n_envs=2, segment_length=5, batch_size=2, total_steps=60, eval_every=30,
                  checkpoint_every=30, eval_episodes=1).validate()
    if env == "Ant-v5":
        cfg = replace(cfg, total_steps=40, eval_every=20, checkpoint_every=20)
    full, resumed = full_and_resumed(cfg)
    assert resumed.trainer.env_steps == cfg.checkpoint_every
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


def test_concurrent_learner_is_deterministic_and_learns() -> None:
    cfg = replace(TINY, concurrent_learner=True).validate()
    a, b = VMPOTrainer(cfg), VMPOTrainer(cfg)
    rows_a = [a.train_loop() for _ in range(30)]
    rows_b = [b.train_loop() for _ in range(30)]
    assert rows_a == rows_b
    # One loop of lag: the batches of loop k are drawn before loop k's segments are added.
    assert a.replay.sampled == a.learner_steps * cfg.batch_size
    assert a.replay.added - a.replay.sampled / cfg.replay_ratio <= cfg.n_envs
    for _ in range(220):
        a.train_loop()
    assert a.evaluate()["eval_return"] > 0.8


@pytest.mark.slow
def test_vmpo_mlp_solves_inverted_pendulum() -> None:
    # Issue 9: with the observation LayerNorm on, one Adam at lr 1e-4 for the multipliers and a
    # PopArt step of β per batch, this stayed at ≈ 36 after 100k env steps. The preset (MLP
    # core, no LayerNorm, multiplier_lr 1e-2, β per return) reaches 1000 at ≈ 60k (seed 0).
    cfg = replace(get_preset("vmpo-invertedpendulum"), total_steps=80_000).validate()
    tr = VMPOTrainer(cfg)
    while tr.env_steps < cfg.total_steps:
        tr.train_loop()
    result = tr.evaluate()  # deterministic (mean) policy, 5 fixed-seed episodes
    assert result["eval_return"] >= 900, result["eval_returns"]


def test_a_checkpoint_of_the_other_gtrxl_layout_resumes_through_the_conversion(tmp_path) -> None:
    """A GTrXL checkpoint whose params (and Adam's moments and π_old) are in the scanned layout
    (``layers``, ``GTrXL(scan_layers=True)``) resumes in a trainer of the per-layer layout
    (``layer_0``, ``layer_1``, the default), and gets exactly the state that was saved."""
    from taskrl.agents.state import state_to_leaves
    from taskrl.checkpoint import (
        arrays_to_leaves,
        leaves_to_arrays,
        list_checkpoints,
        load_checkpoint,
        save_checkpoint,
    )
    from taskrl.nets.gtrxl import stack_layer_params

    cfg = replace(TINY, env="CueRecall", core="gtrxl", core_layers=2, d_model=16, num_heads=2,
                  memory_len=4, n_envs=2, segment_length=4, batch_size=2, total_steps=16,
                  eval_every=16, checkpoint_every=16, eval_episodes=1).validate()
    run = Run.create(cfg, tmp_path / "r")
    run.train(progress=False)
    other = stack_layer_params(run.trainer.agent.state, 2)
    run.close()
    (path,) = list_checkpoints(tmp_path / "r" / "checkpoints")
    arrays, meta = load_checkpoint(path)
    saved = arrays_to_leaves(arrays)
    written = {**{k: v for k, v in arrays.items() if not k.startswith("agent/")},
               **leaves_to_arrays(state_to_leaves(other))}
    assert len(arrays_to_leaves(written)) < len(saved)  # stacked leaves: fewer arrays
    save_checkpoint(path, written, meta)
    resumed = Run.resume(tmp_path / "r")
    try:
        got = resumed.trainer.agent.state_leaves()
        assert len(got) == len(saved)
        for a, b in zip(got, saved, strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        resumed.close()

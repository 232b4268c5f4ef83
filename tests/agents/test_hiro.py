"""HIRO (taskrl/trainers/hiro.py, thesis 001 §2.6's baseline, Fig 2.7): goal transition and
off-policy correction, the point-mass reaching toy task, exact resume, presets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.agents.hiro import goal_candidates, goal_transition, segment_log_likelihood
from taskrl.config import HIROConfig
from taskrl.presets import get_preset
from taskrl.presets.hippo_baselines import HIRO_GOAL_DIMS
from taskrl.run import Run
from taskrl.trainers.hiro import HIROTrainer

TOY = HIROConfig(env="PointMass:horizon=30,reward=dense,com_obs=true", goal_space="com",
                 goal_scale=0.5, high_period=5, n_envs=4, steps_per_loop=25,
                 updates_per_loop=100, batch_size=64, replay_size=20_000, warmup_steps=1000,
                 hidden=(64, 64), gamma=0.95, high_reward_scale=1.0, eval_episodes=4,
                 total_steps=6000, seed=0)


def test_goal_transition_keeps_the_target_point() -> None:
    rng = np.random.default_rng(0)
    s, g, s2 = rng.normal(size=(3, 5, 2))
    np.testing.assert_allclose(s + g, s2 + goal_transition(s, g, s2))


def test_correction_recovers_the_goal_that_generated_the_actions() -> None:
    """A lower level whose mean action is its goal input: the actions of a segment name the
    goal that produced them, and the correction picks it among the candidates."""
    rng = np.random.default_rng(1)
    m, c, g_dim = 32, 5, 2
    true_goal = rng.uniform(-1, 1, (m, g_dim))
    states = np.zeros((m, c + 1, g_dim))
    actions = np.zeros((m, c, g_dim))
    goal = true_goal.copy()
    for i in range(c):  # the state moves by a third of the action; the goal follows h
        actions[:, i] = goal
        states[:, i + 1] = states[:, i] + actions[:, i] / 3
        goal = goal_transition(states[:, i], goal, states[:, i + 1])
    stored = rng.uniform(-1, 1, (m, g_dim))  # a stale goal (an older higher level's)
    cands = goal_candidates(stored, states[:, 0], states[:, c], 1.0, 10, rng)
    cands[:, 5] = true_goal  # the generating goal is one of the draws
    ll = segment_log_likelihood(cands, states[:, :c], states[:, :c], actions,
                                np.full(m, c), lambda x: x[:, -g_dim:])
    assert (np.argmax(ll, axis=1) == 5).all()
    np.testing.assert_allclose(ll[:, 5], 0.0, atol=1e-9)
    # a shorter segment only counts its own steps
    ll_short = segment_log_likelihood(cands, states[:, :c], states[:, :c], actions,
                                      np.full(m, 2), lambda x: x[:, -g_dim:])
    assert (ll_short >= ll - 1e-12).all()


@pytest.fixture(scope="module")
def toy():
    trainer = HIROTrainer(TOY.validate())
    untrained = trainer.evaluate()["eval_return"]
    rows = [trainer.train_loop() for _ in range(TOY.total_steps // (25 * 4))]
    return trainer, untrained, rows


def test_point_mass_reaching_is_learned(toy) -> None:
    """Goal (1, 1) from the origin, −distance per step for 30 steps: standing still ≈ −42,
    the straight line ≈ −7; HIRO with the ground-truth position gets well under way."""
    trainer, untrained, rows = toy
    assert untrained < -35
    assert trainer.evaluate()["eval_return"] > -25
    assert 0.0 < rows[-1]["high/relabelled_share"] <= 1.0
    assert np.isfinite(rows[-1]["low/q_loss"])


@pytest.mark.slow
def test_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics) -> None:
    cfg = replace(TOY, env="PointMass:horizon=10,reward=dense,com_obs=true", n_envs=2,
                  steps_per_loop=8, updates_per_loop=10, batch_size=8, warmup_steps=16,
                  total_steps=64, eval_every=32, checkpoint_every=32, eval_episodes=1,
                  hidden=(8,)).validate()
    full, resumed = full_and_resumed(cfg)
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


@pytest.mark.slow
def test_fig2_7_presets_and_a_mujoco_smoke_run(tmp_path) -> None:
    for key, env in (("snakegather", "SnakeGather"), ("antgather", "AntGather"),
                     ("hopperblock", "HopperBlock"), ("halfcheetahblock", "HalfCheetahBlock")):
        for suffix in ("", "-quick"):
            xy, noxy = get_preset(f"hiro-{key}{suffix}"), get_preset(f"hiro-noxy-{key}{suffix}")
            assert xy.goal_space == "com" and "com_obs=true" in xy.env
            assert noxy.goal_space == "robot" and "com_obs" not in noxy.env
            assert noxy.goal_dim == HIRO_GOAL_DIMS[env]
    base = get_preset("hiro-noxy-antgather-quick")
    cfg = replace(base, env="AntGather:max_episode_steps=20", steps_per_loop=16,
                  updates_per_loop=10, batch_size=8, warmup_steps=16, total_steps=32,
                  eval_every=32, checkpoint_every=32, eval_episodes=1, hidden=(16,)).validate()
    result = Run.create(cfg, tmp_path / "r").train(progress=False)
    assert np.isfinite(result.final_eval_return)
    trainer = HIROTrainer(cfg)
    assert trainer.goal_idx.tolist() == list(range(13))

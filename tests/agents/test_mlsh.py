"""MLSH as a HiPPO trainer schedule (thesis 001 §2.6: a new env configuration every 60
iterations, 20 manager-only warm-up iterations, 40 joint), here with a period of 4 and a
warm-up of 2."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest

from taskrl.config import HiPPOConfig
from taskrl.errors import TaskRLError
from taskrl.presets import get_preset
from taskrl.trainers.hippo import HiPPOTrainer

CFG = HiPPOConfig(env="HopperBlock:horizon=30", n_envs=2, rollout_length=16, n_epochs=2,
                  n_minibatches=2, total_steps=6 * 32, eval_every=64, checkpoint_every=64,
                  eval_episodes=1, schedule="mlsh", mlsh_period=4, mlsh_warmup=2)


def _leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(b), strict=True))


def _heights(trainer: HiPPOTrainer) -> np.ndarray:
    return np.stack([e.unwrapped.wall_heights for e in trainer.sampler.envs])


@pytest.mark.slow
def test_schedule_phases_layouts_and_manager_resets() -> None:
    tr = HiPPOTrainer(CFG.validate())
    history = []
    for _ in range(7):
        skills, manager = tr.agent.state.skills, tr.agent.state.manager
        m = tr.train_loop()
        history.append((m["mlsh_joint"], m["mlsh_task"], _same(skills, tr.agent.state.skills),
                        _same(manager, tr.agent.state.manager), _heights(tr)))
    # phases: warm-up (skills fixed) 0, 1; joint 2, 3; next task: warm-up 4, 5; joint 6
    assert [h[0] for h in history] == [0, 0, 1, 1, 0, 0, 1]
    assert [h[1] for h in history] == [0, 0, 0, 0, 1, 1, 1]
    assert [h[2] for h in history] == [True, True, False, False, True, True, False]
    assert not any(h[3] for h in history)  # the manager learns in every phase
    # one fixed configuration per task, shared by the envs; a new one at the next task
    for _, _, _, _, heights in history:
        np.testing.assert_array_equal(heights[0], heights[1])
    for k in (1, 2, 3):
        np.testing.assert_array_equal(history[k][4], history[0][4])
    assert not np.array_equal(history[4][4], history[3][4])


def test_new_task_reinitialises_the_manager() -> None:
    tr = HiPPOTrainer(CFG.validate())
    for _ in range(4):
        tr.train_loop()
    trained = tr.agent.state.manager
    tr._mlsh_new_task()
    fresh = tr.agent.state.manager
    assert not _same(trained, fresh)
    # a fresh init: the same as another agent's manager initialised from the same seed
    tr.agent.reset_manager(123)
    a = tr.agent.state.manager
    tr.agent.reset_manager(123)
    assert _same(a, tr.agent.state.manager)
    adam = tr.agent.state.opt_state[0]
    assert all(not np.asarray(x).any() for x in jax.tree_util.tree_leaves(adam.mu[0]))
    assert any(np.asarray(x).any() for x in jax.tree_util.tree_leaves(adam.mu[1]))


def test_resume_across_a_task_boundary(full_and_resumed, resumed_metrics) -> None:
    full, resumed = full_and_resumed(CFG.validate())  # checkpoint at iteration 2 of 6
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


def test_default_schedule_is_unchanged_and_validation() -> None:
    assert get_preset("hippo-antgather").schedule == "hippo"
    mlsh = get_preset("mlsh-antgather")
    assert (mlsh.mlsh_period, mlsh.mlsh_warmup) == (60, 20)
    with pytest.raises(TaskRLError, match="mlsh_warmup < mlsh_period"):
        replace(CFG, mlsh_warmup=4).validate()
    with pytest.raises(TaskRLError, match="schedule="):
        replace(CFG, schedule="options").validate()

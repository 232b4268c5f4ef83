"""The Python API (taskrl.train / taskrl.load / Policy): a trained policy in a plain gymnasium
loop plays exactly what the run's evaluation played."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import taskrl
from taskrl.config import GHConfig, VMPOConfig, apply_overrides
from taskrl.errors import TaskRLError
from taskrl.presets import get_preset
from taskrl.rollout.episodes import EVAL_SEED
from taskrl.run import read_metrics


def _last_eval(run_dir) -> float:
    return [r["eval_return"] for r in read_metrics(run_dir) if "eval_return" in r][-1]


def _play(policy, env, seed: int, rng=None, task=None, options=None) -> float:
    """One episode in a plain gymnasium loop."""
    obs, _ = env.reset(seed=seed, options=options)
    policy.reset()
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs, task=task, rng=rng))
        total += float(reward)
        done = terminated or truncated
    return total


def _vmpo_gru() -> VMPOConfig:
    return VMPOConfig(env="InvertedPendulum-v5", core="gru", d_model=16, n_envs=2,
                      segment_length=8, batch_size=2, t_target=5, lr=1e-3, eval_episodes=1,
                      total_steps=48, eval_every=48, checkpoint_every=48).validate()


def _on_policy(name: str):
    cfg = get_preset(name)
    base = cfg.env.split(":")[0]
    env = base + (":max_episode_steps=30" if "Gather" in base else ":horizon=30")
    return replace(cfg, env=env, n_envs=2, rollout_length=16, n_epochs=2, n_minibatches=2,
                   total_steps=64, eval_every=64, checkpoint_every=64, eval_episodes=1).validate()


@pytest.mark.parametrize("make, rng, rows_alike", [
    pytest.param(_vmpo_gru, None, True, id="vmpo-gru"),
    pytest.param(lambda: _on_policy("ppo-hopperblock-quick"), None, True, id="ppo"),
    # HiPPO's rows draw their own skill periods, so two equal observations may act apart
    pytest.param(lambda: _on_policy("hippo-snakegather-quick"), EVAL_SEED, False, id="hippo",
                 marks=pytest.mark.slow),
])
def test_loaded_policy_replays_the_evaluation_in_a_gymnasium_loop(tmp_path, make, rng,
                                                                  rows_alike):
    """The evaluation's first episode (reset seed EVAL_SEED, the deterministic policy; HiPPO's
    periods from a Generator seeded as the evaluation seeds it) replayed step by step through
    ``Policy.act`` on one observation at a time gives the logged eval return."""
    run = taskrl.train(make(), run_dir=tmp_path / "run")
    assert run.result.env_steps >= run.config.total_steps
    with taskrl.load(run.run_dir) as policy:
        assert policy.env_steps == run.result.env_steps
        env = policy.make_env()
        gen = None if rng is None else np.random.default_rng(rng)
        ret = _play(policy, env, EVAL_SEED, rng=gen)
        assert ret == pytest.approx(_last_eval(run.run_dir), rel=1e-5, abs=1e-5)
        # A batch of two observations gives two actions of the env's shape.
        obs, _ = env.reset(seed=1)
        acts = policy.act(np.stack([obs, obs]))
        assert acts.shape == (2, *env.action_space.shape)
        if rows_alike:
            np.testing.assert_array_equal(acts[0], acts[1])
        with pytest.raises(TaskRLError, match="not task-conditioned"):
            policy.act(obs, task=np.zeros(3))
        env.close()


def test_memory_is_carried_between_calls_and_cleared_by_reset(tmp_path):
    run = taskrl.train(_vmpo_gru(), run_dir=tmp_path / "run")
    with taskrl.load(run.run_dir) as policy:
        obs = np.full(policy.make_env().observation_space.shape, 0.1, np.float32)
        first = policy.act(obs)
        second = policy.act(obs)  # the GRU's state moved: the same input, another action
        assert not np.allclose(first, second)
        policy.reset()
        np.testing.assert_array_equal(policy.act(obs), first)


def test_task_family_policy_needs_its_task_and_replays_an_eval_task(tmp_path):
    tiny = ["total_steps=200", "warmup_steps=100", "hidden=16,16", "batch_size=32",
            "updates_per_loop=5", "n_candidates=10", "cache_size=20", "eval_every=200",
            "checkpoint_every=200", "eval_tasks=3"]
    cfg: GHConfig = apply_overrides(get_preset("quickstart"), tiny)
    run = taskrl.train(cfg, run_dir=tmp_path / "run")
    evals = [r for r in read_metrics(run.run_dir) if "eval_returns" in r]
    with taskrl.load(run.run_dir) as policy:
        env = policy.make_env()
        with pytest.raises(TaskRLError, match="pass task="):
            policy.act(np.zeros(env.observation_space.shape, np.float32))
        with pytest.raises(TaskRLError, match="expects a task vector of shape"):
            policy.act(np.zeros(env.observation_space.shape, np.float32), task=np.zeros(2))
        z = policy.trainer.eval_tasks[1]
        ret = _play(policy, env, EVAL_SEED + 1, task=z, options={"task": z})
        if evals:
            assert ret == pytest.approx(evals[-1]["eval_returns"][1], rel=1e-4, abs=1e-4)
        else:
            assert ret == pytest.approx(policy.trainer.evaluate()["eval_returns"][1], rel=1e-4,
                                        abs=1e-4)


def test_train_refuses_bad_overrides_before_any_run_dir(tmp_path):
    with pytest.raises(TaskRLError, match="unknown config key 'totl_steps'"):
        taskrl.train("quickstart", run_dir=tmp_path / "a", totl_steps=10)
    with pytest.raises(TaskRLError, match="unknown preset"):
        taskrl.train("quickstrat", run_dir=tmp_path / "b")
    with pytest.raises(TaskRLError, match="total_steps"):
        taskrl.train("quickstart", run_dir=tmp_path / "c", total_steps="many")
    with pytest.raises(TaskRLError, match="preset name or a config"):
        taskrl.train(42, run_dir=tmp_path / "d")
    assert not any(tmp_path.iterdir())


def test_load_of_a_dir_without_checkpoint_is_one_line(tmp_path):
    with pytest.raises(TaskRLError):
        taskrl.load(tmp_path / "nothing")

"""Option-Critic for continuous actions (taskrl/agents/option_critic, thesis 001 §2.6's
baseline): the point-mass reaching toy task, option semantics, exact resume, presets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.config import OptionCriticConfig
from taskrl.presets import get_preset
from taskrl.run import Run
from taskrl.trainers.option_critic import OptionCriticTrainer

TOY = OptionCriticConfig(env="PointMass:horizon=30,reward=dense", n_options=4, n_envs=8,
                         rollout_length=15, hidden=(32, 32), gamma=0.95, lr=3e-3,
                         total_steps=300 * 120, eval_episodes=4, seed=0)


@pytest.fixture(scope="module")
def toy():
    trainer = OptionCriticTrainer(TOY.validate())
    untrained = trainer.evaluate()["eval_return"]
    rows = [trainer.train_loop() for _ in range(300)]
    return trainer, untrained, rows


def test_point_mass_reaching_is_solved(toy) -> None:
    """Start at the origin, goal (1, 1), reward −distance per step for 30 steps: standing still
    returns ≈ −42, the straight line ≈ −7."""
    trainer, untrained, rows = toy
    assert untrained < -35
    final = trainer.evaluate()["eval_return"]
    assert final > -15
    assert all(np.isfinite(r["loss"]) for r in rows)


def test_options_change_only_at_terminations(toy) -> None:
    trainer = toy[0]
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
    prev = rng.integers(4, size=64).astype(np.int32)
    first = np.zeros(64, bool)
    first[:8] = True
    option, action, term = trainer.agent.act(obs, prev, first, rng)
    assert term[:8].all()  # an episode starts with a choice
    assert (option[~term] == prev[~term]).all()
    assert action.shape == (64, 2) and option.min() >= 0 and option.max() < 4
    # deterministic: the same option and action for the same inputs
    a1 = trainer.agent.act(obs, prev, first, np.random.default_rng(1), deterministic=True)
    a2 = trainer.agent.act(obs, prev, first, np.random.default_rng(2), deterministic=True)
    for x, y in zip(a1, a2, strict=True):
        np.testing.assert_array_equal(x, y)


def test_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics) -> None:
    cfg = replace(TOY, env="PointMass:horizon=10,reward=dense", n_envs=2, rollout_length=8,
                  total_steps=64, eval_every=32, checkpoint_every=32, eval_episodes=1).validate()
    full, resumed = full_and_resumed(cfg)
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


@pytest.mark.parametrize("key", ["snakegather", "hopperblock"])
def test_presets_run_on_the_hippo_envs(tmp_path, key: str) -> None:
    for suffix in ("", "-quick"):
        cfg = get_preset(f"oc-{key}{suffix}")
        assert isinstance(cfg, OptionCriticConfig) and cfg.n_options == 6
    for k in ("antgather", "halfcheetahblock"):
        get_preset(f"oc-{k}").validate()
    base = get_preset(f"oc-{key}-quick")
    env = base.env.split(":")[0] + (":max_episode_steps=20" if "Gather" in base.env
                                    else ":horizon=20")
    cfg = replace(base, env=env, n_envs=2, rollout_length=8, total_steps=32, eval_every=32,
                  checkpoint_every=32, eval_episodes=1).validate()
    result = Run.create(cfg, tmp_path / "r").train(progress=False)
    assert np.isfinite(result.final_eval_return)

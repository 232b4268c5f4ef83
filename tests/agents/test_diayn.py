"""DIAYN skill pre-training (taskrl/trainers/diayn.py) and loading its skills into HiPPO
(``skills_from``; thesis 001 §2.6, Fig 2.6)."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest

from taskrl.config import DIAYNConfig, HiPPOConfig
from taskrl.errors import TaskRLError
from taskrl.presets import PRESETS, get_preset
from taskrl.run import Run, read_metrics
from taskrl.trainers.diayn import DIAYNTrainer
from taskrl.trainers.hippo import HiPPOTrainer

TOY = DIAYNConfig(env="PointMass:horizon=30", n_skills=4, n_envs=8, rollout_length=60,
                  n_epochs=4, n_minibatches=4, gamma=0.99, disc_updates=16,
                  disc_batch_size=128, total_steps=30 * 480, eval_every=30 * 480,
                  checkpoint_every=30 * 480, eval_episodes=1, seed=0)


def _leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """A DIAYN run of 30 iterations on the point mass in runs/diayn-toy/seed0-<stamp>."""
    root = tmp_path_factory.mktemp("diayn") / "runs" / "diayn-toy"
    cfg = replace(TOY, preset="diayn-toy").validate()
    untrained = DIAYNTrainer(cfg).evaluate()
    result = Run.create(cfg, root / "seed0-20260101-000000").train(progress=False)
    return root, result, untrained


def test_point_mass_skills_become_distinguishable(toy_run) -> None:
    """Chance is 1/4: the untrained skills sit near it, the trained ones are told apart."""
    _, result, untrained = toy_run
    assert untrained["eval_disc_accuracy"] < 0.5
    trained = Run.resume(result.run_dir).trainer.evaluate()
    assert trained["eval_disc_accuracy"] > 0.8
    # intrinsic return per 30-step episode: log q + log 4 ≤ log 4 ≈ 1.39 per step
    assert trained["eval_return"] > 0.5 * 30 * np.log(4)
    rows = read_metrics(result.run_dir)
    assert rows[-1]["disc_rollout_accuracy"] > 0.6


def test_hippo_loads_diayn_skills_and_their_normaliser(toy_run) -> None:
    root, result, _ = toy_run
    source = Run.resume(result.run_dir).trainer
    target_cfg = HiPPOConfig(env="PointMass:horizon=30,reward=dense", n_skills=4, n_envs=2,
                             rollout_length=16, n_minibatches=2, n_epochs=1, seed=0,
                             skills_from=str(root)).validate()  # the preset folder resolves
    target = HiPPOTrainer(target_cfg)
    for a, b in zip(_leaves(source.agent.state.skills), _leaves(target.agent.state.skills),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    r = target.agent.robot_obs_dim
    np.testing.assert_array_equal(np.asarray(target.agent.state.obs_norm.mean[:r]),
                                  np.asarray(source.agent.state.obs_norm.mean[:r]))
    assert float(target.agent.state.obs_norm.count) == 0.0
    # the manager is the new run's own (not the DIAYN run's unused one)
    fresh = HiPPOTrainer(replace(target_cfg, skills_from=""))
    for a, b in zip(_leaves(fresh.agent.state.manager), _leaves(target.agent.state.manager),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    # fixed skills stay the DIAYN ones through manager-only training
    frozen = HiPPOTrainer(replace(target_cfg, train_skills=False))
    frozen.train_loop()
    for a, b in zip(_leaves(source.agent.state.skills), _leaves(frozen.agent.state.skills),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(TaskRLError, match="holds none; train one first"):
        HiPPOTrainer(replace(target_cfg, skills_from=str(root.parent / "diayn-nothing")))


@pytest.mark.slow
def test_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics) -> None:
    cfg = replace(TOY, n_envs=2, rollout_length=16, n_epochs=1, n_minibatches=2,
                  total_steps=128, eval_every=64, checkpoint_every=64, disc_updates=2,
                  disc_batch_size=8, env="PointMass:horizon=10").validate()
    full, resumed = full_and_resumed(cfg)
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


def test_fig2_6_presets() -> None:
    for key in ("snakegather", "antgather", "hopperblock", "halfcheetahblock"):
        for suffix in ("", "-quick"):
            diayn = get_preset(f"diayn-{key}{suffix}")
            assert isinstance(diayn, DIAYNConfig) and diayn.n_skills == 6
            assert "walls=false" in diayn.env
            fine = get_preset(f"hippo-finetune-{key}{suffix}")
            fixed = get_preset(f"hippo-fixedskills-{key}{suffix}")
            source = "snn" if "gather" in key else "diayn"
            assert fine.skills_from == fixed.skills_from == f"runs/{source}-{key}{suffix}"
            if source == "snn":
                snn = get_preset(f"snn-{key}{suffix}")
                assert (snn.mi_bonus, snn.disc_input) == ("grid", "com")
                assert "com_obs=true" in snn.env and "walls=false" in snn.env
            assert "com_velocity_penalty=" in fine.env and fine.env == fixed.env
            assert fine.train_skills and not fixed.train_skills
            assert get_preset(f"mlsh-{key}{suffix}").schedule == "mlsh"
            assert get_preset(f"mlsh-finetune-{key}{suffix}").skills_from == fine.skills_from
    assert "diayn-hopperblock-quick" in PRESETS


@pytest.mark.slow
def test_diayn_preset_runs_on_a_mujoco_robot(tmp_path) -> None:
    cfg = replace(get_preset("diayn-hopperblock-quick"), env="HopperBlock:walls=false,horizon=20",
                  n_envs=2, rollout_length=16, n_epochs=1, n_minibatches=2, total_steps=32,
                  eval_every=32, checkpoint_every=32, eval_episodes=1, n_skills=2).validate()
    result = Run.create(cfg, tmp_path / "r").train(progress=False)
    assert np.isfinite(result.final_eval_return)
    row = read_metrics(result.run_dir)[-1]
    assert 0.0 <= row["eval/eval_disc_accuracy"] <= 1.0
    with pytest.raises(TaskRLError, match="disc_input"):
        replace(cfg, disc_input="xyz").validate()


def test_snn_grid_bonus_counts_skills_per_cell() -> None:
    from taskrl.trainers.diayn import grid_bonus

    feats = np.array([[0.1, 0.1], [0.2, 0.3], [0.4, 0.1], [1.5, 1.5]])
    z = np.array([0, 0, 1, 1])
    bonus, correct = grid_bonus(feats, z, n_skills=2, cell=1.0)
    # cell (0, 0) holds skills 0, 0, 1: p(0|c) = 2/3, p(1|c) = 1/3; cell (1, 1) only skill 1
    np.testing.assert_allclose(bonus, np.log([2 / 3, 2 / 3, 1 / 3, 1.0]) + np.log(2))
    assert correct.tolist() == [True, True, False, True]


def _end_positions(trainer: DIAYNTrainer) -> np.ndarray:
    """Where each skill's mean policy ends a 30-step episode from the start."""
    ends = []
    for k in range(trainer.config.n_skills):
        env = trainer.eval_env
        obs, _ = env.reset(seed=k)
        for _ in range(30):
            step = trainer.commitment.step()
            _, a, *_ = trainer.agent.act(obs[None].astype(np.float32), step.time_remaining[:1],
                                         np.zeros(1, bool), np.array([k], np.int32),
                                         np.random.default_rng(0), deterministic=True)
            obs, *_ = env.step(a[0])
        ends.append(obs[:2])
    ends = np.array(ends)
    return np.linalg.norm(ends[:, None] - ends[None], axis=-1)[np.triu_indices(len(ends), 1)]


@pytest.mark.slow
def test_snn_skills_spread_over_the_position_grid() -> None:
    """SNN4HRL on the point mass (grid MI bonus + the proxy speed reward), 3 seeds: after 30
    iterations every seed's skills are told apart by their grid cells, and the skills' end
    points lie farther apart than the untrained ones' (pooled over seeds). Not claimed: that
    every pair separates at this budget (measured, seeds 0-3: one seed of four has two skills
    ending 0.19 apart, the others' closest pairs 0.5-1.0, and which seed depends on XLA's code
    generation; mean distance 1.6-2.9x the untrained one per seed)."""
    untrained, trained = [], []
    for seed in range(3):
        cfg = replace(TOY, env="PointMass:horizon=30,com_obs=true", disc_input="com",
                      mi_bonus="grid", grid_cell=0.25, speed_reward_coef=1.0,
                      seed=seed).validate()
        trainer = DIAYNTrainer(cfg)
        untrained.append(_end_positions(trainer).mean())
        rows = [trainer.train_loop() for _ in range(30)]
        trained.append(_end_positions(trainer).mean())
        assert "disc_loss" not in rows[-1]  # no discriminator is trained
        assert rows[-1]["disc_rollout_accuracy"] > 0.8, seed
    assert np.mean(trained) > 1.5 * np.mean(untrained)

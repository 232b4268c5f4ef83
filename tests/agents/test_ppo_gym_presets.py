"""The ``ppo-<gym-env>`` presets (taskrl.presets.ppo_gym): standard MuJoCo PPO settings, and
each builds and trains a tiny budget on its gymnasium env (50-step time limit, so episodes are
truncated inside the run)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.agents.ppo.losses import value_loss
from taskrl.presets import PRESETS, get_preset
from taskrl.presets.hippo_fig2_3 import QUICK_LR
from taskrl.presets.ppo_gym import GYM_ENVS
from taskrl.run import Run, read_metrics

pytest.importorskip("mujoco")

NAMES = [f"ppo-{key}" for key in GYM_ENVS]


def test_gym_presets_registered_with_the_standard_settings() -> None:
    assert {"ppo-invertedpendulum", "ppo-hopper", "ppo-halfcheetah", "ppo-walker2d",
            "ppo-ant"} <= set(PRESETS)
    for name in NAMES:
        c = get_preset(name).validate()
        assert c.env.endswith("-v5") and c.preset == name
        assert (c.gamma, c.gae_lambda, c.lr, c.clip_eps) == (0.99, 0.95, 3e-4, 0.2)
        assert c.policy_hidden == c.value_hidden == (64, 64)
        assert (c.n_envs * c.rollout_length, c.minibatch_size, c.n_epochs) == (2048, 64, 10)
        assert c.scale_advantages and c.minibatch_advantage_norm
        assert c.normalize_obs and c.ortho_init
        assert (c.entropy_coef, c.max_grad_norm) == (0.0, 0.5)
        # SB3's value term is vf_coef 0.5 × E[(V − R)²]; taskrl's value_loss is ½ E[(V − R)²]
        v, r = np.array([0.0, 1.0, -2.0]), np.array([1.0, 3.0, 0.0])
        assert float(c.value_coef * value_loss(v, v, r)) == pytest.approx(
            0.5 * np.mean((v - r) ** 2))
    # the thesis settings stay on the HiPPO-chapter presets; the -quick ones (2048-step
    # batches, not the thesis' 5e4) take only a smaller learning rate
    thesis = get_preset("ppo-hopperblock")
    assert (thesis.gamma, thesis.gae_lambda, thesis.lr, thesis.clip_eps) == (0.999, 1.0, 3e-3, 0.1)
    assert thesis.minibatch_size is None and not thesis.ortho_init
    quick = get_preset("ppo-hopperblock-quick")
    assert (quick.gamma, quick.gae_lambda, quick.lr, quick.clip_eps) == (0.999, 1.0, QUICK_LR, 0.1)
    for name in ("hippo-hopperblock", "diayn-antgather", "mlsh-snakegather"):
        assert get_preset(name).lr == 3e-3 and get_preset(name + "-quick").lr == QUICK_LR


@pytest.mark.parametrize("name", [  # two in the inner loop, the others with the slow tests
    n if n in ("ppo-invertedpendulum", "ppo-hopper") else pytest.param(n, marks=pytest.mark.slow)
    for n in NAMES])
def test_gym_preset_trains_a_tiny_budget(tmp_path, name: str) -> None:
    cfg = get_preset(name)
    cfg = replace(cfg, env=cfg.env + ":max_episode_steps=50", rollout_length=64,
                  minibatch_size=16, n_epochs=2, total_steps=128, eval_every=128,
                  checkpoint_every=128, eval_episodes=1).validate()
    run = Run.create(cfg, tmp_path / "r")
    result = run.train(progress=False)
    rows = read_metrics(result.run_dir)
    assert rows[-1]["env_steps"] == 128
    assert np.isfinite(result.final_eval_return)
    # 64 samples in minibatches of 16: 4 per epoch, 2 epochs, 2 updates
    assert int(run.trainer.agent.state.updates) == 2 * 2 * 4

"""HiPPO trainer: presets run end to end; manager acts only at decisions; exact resume;
frozen / pretrained skills."""

from __future__ import annotations

import itertools
from dataclasses import replace

import jax
import numpy as np
import pytest

from taskrl.config import HiPPOConfig
from taskrl.errors import TaskRLError
from taskrl.presets import PRESETS, get_preset, hippo_fig2_3
from taskrl.run import Run, read_metrics
from taskrl.trainers.hippo import HiPPOTrainer

HIPPO_QUICK = [n for n, (c, _) in hippo_fig2_3.presets().items()
               if isinstance(c, HiPPOConfig) and n.endswith("-quick")]
# Every variant (code path) on Snake Gather and the default variant on every env: the
# remaining combinations differ from these only in data (≈ 6 s of compiling each).
SMOKE = [n for n in HIPPO_QUICK if n.endswith("-snakegather-quick") or n.startswith("hippo-")
         and n.count("-") == 2]


def _tiny(cfg: HiPPOConfig, **kw) -> HiPPOConfig:
    base = cfg.env.split(":")[0]
    env = base + (":max_episode_steps=30" if "Gather" in base else ":horizon=30")
    return replace(cfg, env=env, n_envs=2, rollout_length=16, n_epochs=2, n_minibatches=2,
                   total_steps=64, eval_every=32, checkpoint_every=32, eval_episodes=1,
                   **kw).validate()


def test_every_variant_on_every_env_has_a_preset() -> None:
    for key in ("snakegather", "antgather", "hopperblock", "halfcheetahblock"):
        for prefix in ("hippo", "hippo-p10", "hippo-p1", "hippo-nolatent", "hiervpg"):
            assert {f"{prefix}-{key}", f"{prefix}-{key}-quick"} <= set(PRESETS)
    full = get_preset("hippo-antgather")
    assert (full.n_envs * full.rollout_length, full.n_skills, full.p_min, full.p_max) == (
        100_000, 6, 5, 15)
    assert get_preset("hippo-p1-hopperblock").p_max == 1
    assert get_preset("hiervpg-snakegather").objective == "hiervpg"
    assert not get_preset("hippo-nolatent-antgather").latent_baseline
    for name in PRESETS:
        get_preset(name).validate()


def test_smoke_list_covers_every_variant_and_env() -> None:
    assert len(SMOKE) == 8 and {n.split("-")[-2] for n in SMOKE} == {
        "snakegather", "antgather", "hopperblock", "halfcheetahblock"}


@pytest.mark.parametrize("name", [  # the MuJoCo robots' runs: slow (≈ 11-17 s each)
    n if "snakegather" in n else pytest.param(n, marks=pytest.mark.slow) for n in SMOKE])
def test_quick_preset_runs_end_to_end(tmp_path, name: str) -> None:
    cfg = _tiny(get_preset(name))
    result = Run.create(cfg, tmp_path / "r").train(progress=False)
    rows = read_metrics(result.run_dir)
    assert rows[-1]["env_steps"] == cfg.total_steps
    assert np.isfinite(result.final_eval_return)
    assert all(np.isfinite(r["loss"]) for r in rows[1:])


def _rollout(cfg: HiPPOConfig) -> dict[str, np.ndarray]:
    """One iteration's rollout as the trainer collects it (patching the update to capture)."""
    trainer = HiPPOTrainer(cfg)
    seen = {}
    update = trainer.agent.update
    trainer.agent.update = lambda r: seen.update(r) or update(r)
    trainer.train_loop()
    return seen


@pytest.mark.parametrize(("p_min", "p_max"), [(3, 6), (1, 1), (4, 4)])
def test_manager_acts_only_at_decision_steps(p_min: int, p_max: int) -> None:
    cfg = replace(_tiny(get_preset("hippo-snakegather-quick")), rollout_length=120,
                  p_min=p_min, p_max=p_max)
    r = _rollout(cfg)
    dec, z, lp_h = r["decision"], r["z"], r["manager_log_probs"]
    assert dec[0].all()  # the first step of the run is a decision
    # The skill changes only at decision steps; manager log-probs exist only there.
    changed = np.zeros_like(dec)
    changed[1:] = z[1:] != z[:-1]
    assert not (changed & ~dec).any()
    assert (lp_h[~dec] == 0).all() and (lp_h[dec] < 0).all()
    # Commitment lengths between decisions (within an episode) lie in [p_min, p_max], and
    # time_remaining counts down (p − count)/P_max.
    for n in range(cfg.n_envs):
        ends = np.flatnonzero(r["dones"][:, n])
        starts = np.flatnonzero(dec[:, n])
        for a, b in itertools.pairwise(starts):
            if not any(a <= e < b for e in ends):  # no episode end cut this commitment
                assert p_min <= b - a <= p_max
                np.testing.assert_allclose(r["time_remaining"][a:b, n] * p_max,
                                           np.arange(b - a, 0, -1), rtol=1e-6)


def test_resume_mid_episode_matches_uninterrupted_run(full_and_resumed,
                                                     resumed_metrics) -> None:
    full, resumed = full_and_resumed(_tiny(get_preset("hippo-snakegather-quick")))
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


def _leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_frozen_skills_stay_fixed_and_manager_learns() -> None:
    cfg = replace(_tiny(get_preset("hippo-hopperblock-quick")), train_skills=False)
    trainer = HiPPOTrainer(cfg)
    skills0, manager0 = _leaves(trainer.agent.state.skills), _leaves(trainer.agent.state.manager)
    trainer.train_loop()
    for a, b in zip(skills0, _leaves(trainer.agent.state.skills), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in
               zip(manager0, _leaves(trainer.agent.state.manager), strict=True))


def test_pretrained_skills_are_loaded(tmp_path) -> None:
    source = _tiny(get_preset("hippo-hopperblock-quick"), seed=3)
    Run.create(source, tmp_path / "src").train(progress=False)
    src_skills = _leaves(Run.resume(tmp_path / "src").trainer.agent.state.skills)
    target = HiPPOTrainer(replace(source, seed=0, skills_from=str(tmp_path / "src")))
    for a, b in zip(src_skills, _leaves(target.agent.state.skills), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(TaskRLError, match="skill network shapes differ"):
        HiPPOTrainer(replace(source, skill_hidden=(8,), skills_from=str(tmp_path / "src")))
    with pytest.raises(TaskRLError, match="no checkpoint"):
        (tmp_path / "empty").mkdir()
        (tmp_path / "empty" / "config.yaml").write_text(
            (tmp_path / "src" / "config.yaml").read_text())
        HiPPOTrainer(replace(source, skills_from=str(tmp_path / "empty")))


@pytest.mark.slow
def test_skills_cli_on_a_trained_run(tmp_path, capsys, monkeypatch) -> None:
    from taskrl.cli import main

    monkeypatch.chdir(tmp_path)
    cfg = _tiny(get_preset("hippo-hopperblock-quick"))
    Run.create(cfg, tmp_path / "r").train(progress=False)
    assert main(["skills", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "Cosine Sim." in out
    import json

    from taskrl.outputs import default_out

    row = json.loads((tmp_path / default_out([tmp_path / "r"]) / "skill_diversity.json"
                      ).read_text())[0]
    assert -1.0 <= row["cos_traj_mean"] <= 1.0 + 1e-6
    assert 0.0 <= row["pi_z_share_mean"] <= 1.0 and row["n_subtraj"] > 0
    # a flat PPO run has no skills: one-line error
    ppo = replace(get_preset("ppo-hopperblock-quick"), env="HopperBlock:horizon=30", n_envs=2,
                  rollout_length=16, n_epochs=1, n_minibatches=1, total_steps=32,
                  eval_every=32, checkpoint_every=32, eval_episodes=1)
    Run.create(ppo, tmp_path / "p").train(progress=False)
    assert main(["skills", str(tmp_path / "p")]) == 2
    assert "needs a hippo run" in capsys.readouterr().err


def test_worker_processes_give_the_same_run() -> None:
    cfg = _tiny(get_preset("hippo-snakegather-quick"))
    with HiPPOTrainer(cfg) as local, HiPPOTrainer(replace(cfg, sampler_workers=2)) as workers:
        assert workers.sampler.n_workers == 2
        for _ in range(2):
            assert local.train_loop() == workers.train_loop()
        np.testing.assert_array_equal(local.obs, workers.obs)

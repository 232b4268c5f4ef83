"""Meta-World ML1 in the instruction-episode machinery: one class, one task id, disjoint train and
test goals, the env's split choosing the goals, one-line errors, presets that run."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.errors import TaskRLError
from taskrl.tasks.metaworld.benchmark import load_benchmark, task_rand_vec
from taskrl.tasks.metaworld.evaluation import bound_env_names, eval_reset_options
from taskrl.tasks.registry import check_env_name, make_env


def _goals(tasks) -> set[tuple[float, ...]]:
    return {tuple(np.round(task_rand_vec(t), 6)) for t in tasks}


def test_ml1_is_one_class_with_disjoint_train_and_test_goals():
    bench = load_benchmark("ML1", 0, "reach-v3")
    assert bench.task_names == ["reach-v3"] and bench.num_tasks == 1
    assert bench.split_classes("train") == bench.split_classes("test") == ["reach-v3"]
    train, test = (_goals(bench.tasks[s]["reach-v3"]) for s in ("train", "test"))
    assert len(train) == len(test) == 50 and not train & test
    bench.close()


@pytest.mark.parametrize("split", ["train", "test"])
def test_the_env_plays_its_own_splits_goals(split):
    env = make_env(f"ML1:task=reach-v3,mode=rewards,split={split}").unwrapped
    env.reset(seed=3)
    assert env.task_name == "reach-v3" and env.task_id == 0
    assert tuple(np.round(task_rand_vec(env._task), 6)) in _goals(
        env.bench.tasks[split]["reach-v3"])
    # the fixed evaluation set walks the split's goals of the one class
    opts = eval_reset_options(env, 3)
    assert [o["task_index"] for o in opts] == [0, 1, 2]
    assert {o["task_name"] for o in opts} == {"reach-v3"}
    env.close()


@pytest.mark.parametrize("split", ["train", "test"])
def test_the_demonstration_shows_the_trials_own_goal(split):
    """ML1's one class is in both splits with different goals: the demonstration must be
    played on the goal the trials play (it had shown the train goal of the same index on the
    test split). With the goal entries kept in the shown frames, every frame carries the goal
    of the trials that follow."""
    env = make_env(f"ML1:task=reach-v3,mode=demo,split={split},demo_show_goal=true")
    inner = env.unwrapped
    goal = inner.obs_slices["env"].start + 36
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        shown = []
        while info["phase"] == "instruction":
            shown.append(obs[goal:goal + 3])
            obs, _, _, _, info = env.step(np.zeros(4, np.float32))
        assert len(shown) > 1
        np.testing.assert_allclose(np.array(shown), np.tile(inner.goal, (len(shown), 1)),
                                   atol=1e-6)
    env.close()


def test_sampler_binding_keeps_the_class():
    assert bound_env_names("ML1:task=reach-v3,mode=demo", 3) == ["ML1:task=reach-v3,mode=demo"] * 3


@pytest.mark.parametrize("name", ["ML1", "ML1:task=reech-v3", "ML1:task=0"])
def test_ml1_without_a_class_is_a_one_line_error(name):
    with pytest.raises(TaskRLError, match=r"ML1 needs task=CLASS.*e\.g\. ML1:task=reach-v3") as e:
        check_env_name(name)
        make_env(name)
    assert "\n" not in str(e.value)


def test_ml1_presets_cover_every_mode_and_a_gru_variant():
    from taskrl.presets import PRESETS

    for mode in ("demo", "language", "rewards"):
        cfg = PRESETS[f"ml1-reach-{mode}"][0]
        assert cfg.env == f"ML1:task=reach-v3,mode={mode},n_trials=3" and cfg.core == "gtrxl"
        assert PRESETS[f"ml1-reach-{mode}-gru"][0].core == "gru"
        cfg.validate()


def test_obsnorm_presets_change_only_the_observation_scaling():
    from taskrl.presets import PRESETS

    for base in ("ml1-reach-demo", "ml1-reach-language", "ml1-reach-rewards",
                 "ml1-push-goal-visible"):
        plain, norm = PRESETS[base][0].to_dict(), PRESETS[f"{base}-obsnorm"][0].to_dict()
        changed = {k for k in plain if plain[k] != norm[k]}
        assert changed == {"preset", "normalize_obs", "input_layer_norm"}, changed
        assert norm["normalize_obs"] and not norm["input_layer_norm"]


def test_ml1_presets_keep_the_thesis_bounds_and_offer_the_gym_learner():
    from taskrl.presets import PRESETS
    from taskrl.presets.instructions_fig5_3 import QUICK

    hopper = PRESETS["vmpo-hopper"][0]
    for mode in ("demo", "language", "rewards"):
        thesis = PRESETS[f"ml1-reach-{mode}"][0]
        cfg = PRESETS[f"ml1-reach-{mode}-gym-learner"][0]
        assert thesis.env == cfg.env and thesis.core == cfg.core == "gtrxl"
        for field in ("multiplier_lr", "state_dependent_std", "max_grad_norm", "per_dim_kl",
                      "eps_eta", "eps_alpha_mu", "eps_alpha_sigma", "eta_init",
                      "alpha_mu_init", "alpha_sigma_init"):
            assert getattr(cfg, field) == getattr(hopper, field), field
            assert getattr(thesis, field) == getattr(QUICK, field), field
        assert (cfg.eps_alpha_sigma, cfg.alpha_sigma_init) == (5e-4, 500.0)
        assert (thesis.eps_alpha_sigma, thesis.multiplier_lr) == (1e-5, None)
        cfg.validate()


@pytest.mark.slow
def test_ml1_demo_preset_trains_and_evaluates_on_test_goals(tmp_path):
    import taskrl

    run = taskrl.train("ml1-reach-demo-gru", run_dir=tmp_path / "run", total_steps=640,
                       eval_every=640, eval_episodes=1, n_envs=2)
    from taskrl.run import read_metrics

    last = read_metrics(run.run_dir)[-1]
    assert "eval/test/success" in last and "eval/train/success" in last

    # the goal probe reads the same run: one row per trial start, every R² a number ≤ 1
    from taskrl.analysis.goal_probe import write_goal_probe

    out = write_goal_probe(run.run_dir, tmp_path / "probe", episodes=10)
    rows = out.result["trials"]
    assert [r["trial"] for r in rows] == [0, 1, 2] and out.result["mode"] == "demo"
    assert all(np.isfinite(r[k]) and r[k] <= 1 for r in rows
               for k in ("r2", "r2_untrained", "r2_shuffled_goals"))
    assert out.json_path.exists() and "| 0 |" in out.md_path.read_text()
    assert min(out.result["goal_std"]) > 0  # the test goals differ

    # `taskrl paths` plays the same run: one row per trial; a path recorded at every trial
    # observation (250 agent steps, the last action's result unobserved)
    import json

    from taskrl.cli import main

    assert main(["paths", str(run.run_dir), "--episodes", "3", "--out",
                 str(tmp_path / "paths")]) == 0
    paths = json.loads((tmp_path / "paths" / "goal_paths.json").read_text())
    assert [r["trial"] for r in paths["trials"]] == [0, 1, 2] and paths["policy"] == "sampled"
    assert paths["steps_per_trial_recorded"] == 250
    assert all(0 <= r[k] <= 1 for r in paths["trials"] for k in ("success", "hit_own",
                                                                  "hit_other"))
    assert all(r["path_length"] > 0 for r in paths["trials"])

    # `taskrl eval --stochastic` replays the run's own last evaluation (its RNG is seeded from
    # the env step) and writes its success metrics; --deterministic plays the mean instead
    import json

    from taskrl.cli import main

    for flag in ("--stochastic", "--deterministic"):
        path = tmp_path / f"eval{flag}.json"
        assert main(["eval", str(run.run_dir), flag, "--out", str(path)]) == 0
        out_eval = json.loads(path.read_text())
        assert out_eval["eval_deterministic"] is (flag == "--deterministic")
        assert set(out_eval["metrics"]) >= {"test/success", "train/success"}
    stochastic = json.loads((tmp_path / "eval--stochastic.json").read_text())
    assert stochastic["metrics"]["test/success"] == last["eval/test/success"]
    assert stochastic["eval_return"] == pytest.approx(last["eval_return"])


@pytest.mark.parametrize("mode", ["demo", "language", "rewards", "rewards,trial_show_goal=true"])
def test_ml1_envs_pass_gymnasiums_env_checker(mode):
    import warnings

    from gymnasium.utils.env_checker import check_env

    env = make_env(f"ML1:task=reach-v3,mode={mode},n_trials=1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_trial_show_goal_keeps_the_goal_in_the_trial_observation():
    hidden = make_env("ML1:task=reach-v3,mode=rewards").unwrapped
    shown = make_env("ML1:task=reach-v3,mode=rewards,trial_show_goal=true").unwrapped
    goal_slice = slice(36, 39)  # Meta-World v3: the goal position's entries
    for env in (hidden, shown):
        env.reset(seed=5, options={"task_name": "reach-v3", "task_index": 7})
    obs_h, obs_s = hidden._observation(), shown._observation()
    assert np.all(obs_h[goal_slice] == 0.0)
    np.testing.assert_allclose(obs_s[goal_slice], shown._goal, atol=1e-6)
    # everything else is the same task, step for step
    keep = np.ones(obs_h.shape, bool)
    keep[goal_slice] = False
    np.testing.assert_allclose(obs_h[keep], obs_s[keep], atol=1e-6)
    a = np.full(4, 0.3, np.float32)
    (oh, rh, *_), (os_, rs, *_) = hidden.step(a), shown.step(a)
    assert rh == pytest.approx(rs) and np.allclose(oh[keep], os_[keep], atol=1e-6)
    np.testing.assert_allclose(os_[goal_slice], shown._goal, atol=1e-6)
    hidden.close()
    shown.close()


def test_the_goal_visible_preset_is_rewards_only_with_the_goal_shown():
    from taskrl.presets import PRESETS

    cfg = PRESETS["ml1-reach-goal-visible"][0]
    base = PRESETS["ml1-reach-rewards"][0]
    assert cfg.env == "ML1:task=reach-v3,mode=rewards,n_trials=3,trial_show_goal=true"
    assert {f: v for f, v in cfg.to_dict().items() if f not in ("env", "preset")} == {
        f: v for f, v in base.to_dict().items() if f not in ("env", "preset")}

"""One env-name syntax for every env (taskrl.tasks.registry): typed options, one-line errors,
gymnasium ids, task families as conditioned envs for PPO / V-MPO, and as one-task families."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.errors import TaskRLError
from taskrl.registry import TASK_FAMILIES
from taskrl.tasks import PointReacher
from taskrl.tasks.base import task_structure
from taskrl.tasks.conditioned import OneTaskFamily, TaskConditionedEnv
from taskrl.tasks.registry import (
    check_env_name,
    make_env,
    make_family,
    parse_options,
    with_env_option,
)


def test_options_are_typed_by_the_constructor() -> None:
    from taskrl.tasks.gather import SnakeGather

    opts = parse_options("SnakeGather", "max_episode_steps=500,catch_radius=1.5", SnakeGather)
    assert opts == {"max_episode_steps": 500, "catch_radius": 1.5}
    assert isinstance(opts["max_episode_steps"], int)
    from taskrl.tasks.metaworld.instruction import InstructionEpisodeEnv

    opts = parse_options("ML10", "prev_action=true,task=3,demo_max_steps=none,mode=language",
                         InstructionEpisodeEnv)
    assert opts == {"prev_action": True, "task": 3, "demo_max_steps": None, "mode": "language"}
    assert parse_options("ML10", "task=reach-v3", InstructionEpisodeEnv) == {"task": "reach-v3"}


@pytest.mark.parametrize(("name", "message"), [
    ("SnakeGather:speed=2", "SnakeGather has no option 'speed'; valid: frame_skip"),
    ("SnakeGather:max_episode_steps=1.5", "is not a valid int"),
    ("ML10:time_feature=hour", "valid values are trial, episode"),
    ("ML10:prev_action=maybe", "is not a valid bool"),
    ("ML10:benchmark=ML45", "fixes option 'benchmark'"),
    ("Nope-v9", "env='Nope-v9' is unknown"),
])
def test_bad_names_are_one_line_errors(name: str, message: str) -> None:
    with pytest.raises(TaskRLError, match=message) as info:
        check_env_name(name)
        make_env(name)
    assert "\n" not in str(info.value)


def test_bare_value_sets_the_first_option_and_gym_ids_take_keywords() -> None:
    assert make_env("CueRecall:4").length == 4
    env = make_env("InvertedPendulum-v5:max_episode_steps=7")
    assert env.spec.max_episode_steps == 7
    assert with_env_option("ML10:mode=demo,split=train", "split", "test") == (
        "ML10:mode=demo,split=test")


def test_every_registered_family_is_listed_with_a_description() -> None:
    assert {"PointTrajectory", "PointReacher", "SnakeGather", "ML10"} <= set(TASK_FAMILIES)
    assert all(e.description for e in TASK_FAMILIES.entries())
    relabelable = {e.name for e in TASK_FAMILIES.entries() if e.trait("relabelable")}
    assert relabelable == {"PointTrajectory", "PointReacher", "HalfCheetahMultiObjective",
                           "AntDirection", "Fetch", "FetchReachGoal"}


def test_a_family_for_ppo_draws_a_task_per_episode_and_shows_it() -> None:
    env = make_env("PointReacher")
    assert isinstance(env, TaskConditionedEnv)
    fam = env.unwrapped
    assert env.observation_space.shape == (fam.observation_space.shape[0] + fam.task_dim,)
    obs1, _ = env.reset(seed=3)
    z1 = fam.task
    np.testing.assert_array_equal(obs1[-fam.task_dim:], z1)
    env.reset()
    assert not np.array_equal(fam.task, z1)  # a new task for the next episode
    env.reset(seed=3)
    np.testing.assert_array_equal(fam.task, z1)  # seeded: the same task again
    z = fam.sample_tasks(np.random.default_rng(0), 1)[0]
    obs, _ = env.reset(options={"task": z})
    np.testing.assert_array_equal(obs[-fam.task_dim:], z)
    # The stepped reward is the family's reward under the episode's task.
    a = np.array([0.5, -0.2], np.float32)
    nxt, r, *_ = env.step(a)
    expect = PointReacher().reward(obs[:-fam.task_dim], a, nxt[:-fam.task_dim], z)
    assert r == pytest.approx(float(expect))
    assert task_structure(env).num_tasks == 1


def test_gym_id_as_a_one_task_family() -> None:
    fam = make_family("Hopper-v5")
    assert isinstance(fam, OneTaskFamily)
    assert fam.task_dim == 0 and fam.horizon == 1000 and not fam.has_reward
    assert fam.eval_tasks().shape == (5, 0)
    assert np.all(fam.action_space.low == -1) and np.all(fam.action_space.high == 1)
    with pytest.raises(TaskRLError, match="no batched task reward"):
        make_family("SnakeGather")


def test_point_family_trains_under_ppo(tmp_path) -> None:
    """A relabelable family runs under the on-policy trainers too (the task in the obs)."""
    from taskrl.presets import get_preset
    from taskrl.run import Run

    cfg = replace(get_preset("ppo-snakegather-quick"), env="PointReacher", n_envs=2,
                  rollout_length=20, total_steps=80, eval_every=40, checkpoint_every=40,
                  policy_hidden=(8,), value_hidden=(8,)).validate()
    result = Run.create(cfg, tmp_path / "ppo").train(progress=False)
    assert result.env_steps == 80 and np.isfinite(result.final_eval_return)


# ---- a user's own package (gymnasium's module:EnvId), gymnasium-robotics ids, close names ----
def test_module_form_imports_the_users_package_and_takes_options(tmp_path, monkeypatch) -> None:
    """`my_envs_pkg:Pendulum2-v0:max_episode_steps=7`: the module is imported (it registers
    the id), the options after the second colon reach gymnasium.make."""
    import gymnasium as gym

    from taskrl.tasks.registry import check_env_name, make_env, split_env_name

    pkg = tmp_path / "my_envs_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import gymnasium as gym\n"
        "if 'Pendulum2-v0' not in gym.registry:\n"
        "    gym.register('Pendulum2-v0', entry_point="
        "'gymnasium.envs.classic_control:PendulumEnv', max_episode_steps=200)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "my_envs_pkg:Pendulum2-v0:max_episode_steps=7"
    assert split_env_name(name) == ("my_envs_pkg:Pendulum2-v0", "max_episode_steps=7")
    assert split_env_name("CueRecall:10") == ("CueRecall", "10")  # a family's bare option
    check_env_name(name)
    env = make_env(name)
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        if any(env.step(env.action_space.sample())[2:4]):
            break
    assert steps == 7 and "Pendulum2-v0" in gym.registry
    with pytest.raises(TaskRLError, match="cannot import 'no_such_pkg_x.envs'"):
        check_env_name("no_such_pkg_x.envs:Foo-v0")


def test_unknown_ids_name_the_closest_ones() -> None:
    from taskrl.tasks.registry import check_env_name

    with pytest.raises(TaskRLError, match=r"env='Hoper-v5' is unknown; did you mean Hopper-v5"):
        check_env_name("Hoper-v5")
    with pytest.raises(TaskRLError, match="did you mean PointReacher"):
        check_env_name("PointReacer")


def test_gymnasium_robotics_ids_run_under_every_trainer() -> None:
    """FetchReach-v4: the hindsight trainer gets taskrl's FetchReachGoal (the same MDP, its
    goal the task, so HER / AIR apply); PPO / V-MPO get the env with its Dict observation
    flattened."""
    pytest.importorskip("gymnasium_robotics")
    from dataclasses import replace

    from taskrl.config import GHConfig
    from taskrl.tasks.fetch import FetchReachGoal
    from taskrl.tasks.registry import make_env, make_family

    fam = make_family("FetchReach-v4:horizon=20")
    assert isinstance(fam, FetchReachGoal) and fam.horizon == 20
    replace(GHConfig(), env="FetchReach-v4", relabeler="her").validate()
    env = make_env("FetchReach-v4")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (16,)  # achieved goal 3 + desired goal 3 + observation 10
    fam.close()
    env.close()

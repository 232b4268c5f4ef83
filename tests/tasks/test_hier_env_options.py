"""Gather / Block options of the thesis 001 §2.6 comparisons: the centre-of-mass velocity
penalty (Fig 2.6), wall-free variants (skill pre-training), the ground-truth position in the
observation (HIRO, Fig 2.7) and the fixed layout per MLSH period (reset option)."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.rollout.env_state import get_env_state, set_env_state
from taskrl.tasks.block import HalfCheetahBlock, HopperBlock
from taskrl.tasks.gather import AntGather, SnakeGather

ALL = [SnakeGather, AntGather, HopperBlock, HalfCheetahBlock]


def _rollout(env, seed: int, n: int = 15):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        _, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append((r, info["com_speed"]))
        if term or trunc:
            break
    return np.array(out)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_velocity_penalty_subtracts_c_times_com_speed(cls) -> None:
    plain, penalised = cls(), cls(com_velocity_penalty=0.5)
    a, b = _rollout(plain, 3), _rollout(penalised, 3)
    np.testing.assert_array_equal(a[:, 1], b[:, 1])  # same dynamics
    assert (a[:, 1] > 0).any()
    np.testing.assert_allclose(b[:, 0], a[:, 0] - 0.5 * a[:, 1], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="com_velocity_penalty"):
        cls(com_velocity_penalty=-1.0)


def test_com_speed_is_the_centre_of_mass_speed() -> None:
    env = SnakeGather()
    env.reset(seed=0)
    before = env.robot_xy
    _, _, _, _, info = env.step(np.ones(4))
    assert info["com_speed"] == pytest.approx(np.hypot(*(env.robot_xy - before)) / env.dt)


@pytest.mark.parametrize("cls", [SnakeGather, AntGather])
def test_gather_without_walls_or_objects(cls) -> None:
    walled, free = cls(), cls(walls=False, n_apples=0, n_bombs=0, max_episode_steps=20)
    assert walled.model.geom("wall_e") is not None
    with pytest.raises(KeyError):
        free.model.geom("wall_e")
    assert walled.observation_space.shape == free.observation_space.shape
    obs, _ = free.reset(seed=0)
    # no objects: the lidars read nothing and the episode runs to the time limit
    assert not obs[free.robot_obs_dim:].any()
    ends = [free.step(np.zeros(free.action_space.shape))[2:4] for _ in range(20)]
    assert not any(t for t, _ in ends) or cls is AntGather  # (the Ant may still fall)
    if cls is SnakeGather:
        assert ends[-1] == (False, True)


def test_block_without_walls_sinks_them_and_pays_nothing() -> None:
    env = HopperBlock(walls=False)
    env.reset(seed=0)
    assert (env.wall_heights == 0).all()
    tops = env.model.geom_pos[env._wall_geom_ids, 2] + env.model.geom_size[env._wall_geom_ids, 2]
    assert (tops < 0).all()
    qpos = env.data.qpos.copy()
    qpos[0] = 5.0  # beyond two walls
    env.set_state(qpos, np.zeros_like(env.data.qvel))
    _, r, *_ = env.step(np.zeros(3))
    assert r == 0.0 and env.walls_cleared == 0
    walled = HopperBlock()
    walled.reset(seed=0)
    walled.set_state(qpos, np.zeros_like(walled.data.qvel))
    assert walled.step(np.zeros(3))[1] == 2.0


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_com_obs_appends_the_ground_truth_position(cls) -> None:
    plain, env = cls(), cls(com_obs=True)
    assert env.observation_space.shape[0] == plain.observation_space.shape[0] + 2
    o_plain, _ = plain.reset(seed=1)
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[:-2], o_plain)
    obs = env.step(np.zeros(env.action_space.shape))[0]
    truth = env.robot_xy if cls in (SnakeGather, AntGather) else env.com_xz
    np.testing.assert_array_equal(obs[-2:], truth)


def _layout(env) -> np.ndarray:
    if isinstance(env, (SnakeGather, AntGather)):
        return np.concatenate([env.apples, env.bombs]).ravel()
    return env.wall_heights.copy()


@pytest.mark.parametrize("cls", [SnakeGather, HopperBlock], ids=lambda c: c.__name__)
def test_layout_seed_fixes_the_configuration_until_cleared(cls) -> None:
    env = cls()
    env.reset(seed=0, options={"layout_seed": 7})
    first = _layout(env)
    env.reset(seed=1)  # a plain (auto-)reset keeps the fixed layout
    np.testing.assert_array_equal(_layout(env), first)
    env.reset(seed=2, options={"layout_seed": 8})
    assert not np.array_equal(_layout(env), first)
    # the fixed seed survives a checkpoint of the env
    arr, meta = get_env_state(env)
    other = cls()
    set_env_state(other, arr, meta)
    other.reset(seed=5)
    env.reset(seed=5)
    np.testing.assert_array_equal(_layout(other), _layout(env))
    env.reset(seed=3, options={"layout_seed": None})
    a = _layout(env)
    env.reset(seed=4)
    assert not np.array_equal(a, _layout(env))

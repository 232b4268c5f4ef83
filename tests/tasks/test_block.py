"""Hopper Block and HalfCheetah Block (thesis 001, §2.6; docs/originals.md "HiPPO").

Defaults used below (taskrl/tasks/block.py): walls at x = spacing · (1, 2, …, n_walls),
length 0.2 (far face at x + 0.1), heights U[0.1, 0.4]; Hopper spacing 2 m / 25 walls,
HalfCheetah spacing 4 m / 50 walls. Wall features per wall: (dx = wall_x − torso_x, h, len, x),
next wall first, then previous wall.
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from taskrl.tasks.block import WALL_OBS_DIM, HalfCheetahBlock, HopperBlock

ENVS = [HopperBlock, HalfCheetahBlock]
ROBOT_DIM = {HopperBlock: 11, HalfCheetahBlock: 17}


def _teleport(env, x):
    """Put the torso at x (keeping the reset posture, zero velocity)."""
    qpos = env.data.qpos.copy()
    qpos[0] = x
    env.set_state(qpos, np.zeros_like(env.data.qvel))


@pytest.fixture(params=ENVS, ids=lambda c: c.__name__)
def env(request):
    e = request.param()
    e.reset(seed=123)
    yield e
    e.close()


def test_wall_reward_exactly_once(env):
    s = env.wall_spacing
    env.set_wall_heights(np.full(env.n_walls, 0.1))
    zero = np.zeros(env.action_space.shape)
    # Before the first wall: nothing.
    _teleport(env, 0.5 * s)
    assert env.step(zero)[1] == 0.0
    # Past wall 0's far face: +1, and only once.
    _teleport(env, s + 0.5 * s)
    _, r, *_, info = env.step(zero)
    assert r == 1.0 and info["walls_cleared"] == 1 and info["new_walls_cleared"] == 1
    assert env.step(zero)[1] == 0.0
    # Back and forth across it: nothing more.
    for x in (0.5 * s, 1.5 * s, 0.5 * s, 1.5 * s):
        _teleport(env, x)
        assert env.step(zero)[1] == 0.0
    # Over the wall but not past its far face (x + length/2): not yet cleared.
    _teleport(env, 2 * s)  # wall 1 centre
    assert env.step(zero)[1] == 0.0
    # Past walls 1 and 2 at once: +2; and the episode total is the number of walls passed.
    _teleport(env, 3 * s + 0.5 * s)
    assert env.step(zero)[1] == 2.0
    assert env.walls_cleared == 3
    # A new episode rewards the walls again.
    env.reset(seed=1)
    env.set_wall_heights(np.full(env.n_walls, 0.1))
    _teleport(env, 1.5 * s)
    assert env.step(zero)[1] == 1.0


def test_layout_changes_between_episodes_and_is_seeded(env):
    env.reset(seed=7)
    h1 = env.wall_heights.copy()
    env.reset()
    h2 = env.wall_heights.copy()
    assert not np.allclose(h1, h2)
    env.reset(seed=7)
    np.testing.assert_array_equal(env.wall_heights, h1)
    # Geometry follows the sampled layout: centre x at regular intervals, top at the height.
    ids = env._wall_geom_ids
    np.testing.assert_allclose(
        env.data.geom_xpos[ids, 0], env.wall_spacing * np.arange(1, env.n_walls + 1)
    )
    top = env.data.geom_xpos[ids, 2] + env.model.geom_size[ids, 2]
    np.testing.assert_allclose(top, h1, atol=1e-12)
    np.testing.assert_allclose(2 * env.model.geom_size[ids, 0], env.wall_length)


@pytest.mark.parametrize("cls", ENVS, ids=lambda c: c.__name__)
def test_heights_follow_configured_distribution(cls):
    lo, hi = 0.25, 0.35
    e = cls(n_walls=10, wall_spacing=3.0, wall_height_range=(lo, hi))
    np.testing.assert_allclose(e.wall_x, 3.0 * np.arange(1, 11))
    e.reset(seed=0)
    hs = []
    for _ in range(100):
        e.reset()
        hs.append(e.wall_heights.copy())
    hs = np.concatenate(hs)  # 1000 draws
    assert hs.min() >= lo and hs.max() <= hi
    assert hs.min() < lo + 0.005 and hs.max() > hi - 0.005
    assert abs(hs.mean() - (lo + hi) / 2) < 0.003  # U: sd of the mean ≈ 0.0009
    assert abs(hs.std() - (hi - lo) / np.sqrt(12)) < 0.002
    # heights within one layout are i.i.d., not one shared value
    assert np.ptp(e.wall_heights) > 0
    e.close()


def test_wall_observation_at_hand_set_positions():
    e = HopperBlock()  # walls at 2, 4, …, 50; length 0.2
    e.reset(seed=0)
    h = np.linspace(0.1, 0.4, e.n_walls)
    e.set_wall_heights(h)

    def wall_obs_at(x):
        _teleport(e, x)
        obs = e._get_obs()
        np.testing.assert_array_equal(obs[e.robot_obs_dim :], e.wall_obs())
        return obs[e.robot_obs_dim :]

    # Between wall 0 (x=2) and wall 1 (x=4).
    np.testing.assert_allclose(wall_obs_at(3.0), [1.0, h[1], 0.2, 4.0, -1.0, h[0], 0.2, 2.0])
    # Before the first wall: the previous wall is a phantom (height, length 0) at x = 0.
    np.testing.assert_allclose(wall_obs_at(0.5), [1.5, h[0], 0.2, 2.0, -0.5, 0.0, 0.0, 0.0])
    # On top of wall 0, not past its far face (2.1): it is still the next wall.
    np.testing.assert_allclose(wall_obs_at(2.05), [-0.05, h[0], 0.2, 2.0, -2.05, 0.0, 0.0, 0.0])
    # Just past the far face: it becomes the previous wall.
    np.testing.assert_allclose(wall_obs_at(2.15), [1.85, h[1], 0.2, 4.0, -0.15, h[0], 0.2, 2.0])
    # Past the last wall (x=50): the next wall is a phantom at 52.
    np.testing.assert_allclose(wall_obs_at(51.0), [1.0, 0.0, 0.0, 52.0, -1.0, h[-1], 0.2, 50.0])
    # The observation returned by step carries the same features for the post-step state.
    _teleport(e, 3.0)
    obs = e.step(np.zeros(3))[0]
    np.testing.assert_allclose(obs[e.robot_obs_dim :], e.wall_obs())
    e.close()


@pytest.mark.parametrize("cls", ENVS, ids=lambda c: c.__name__)
def test_observation_layout_robot_part_first(cls):
    e = cls()
    obs, _ = e.reset(seed=3)
    d = ROBOT_DIM[cls]
    assert e.robot_obs_dim == d
    assert obs.shape == e.observation_space.shape == (d + 2 * WALL_OBS_DIM,)
    qpos, qvel = e.data.qpos, e.data.qvel
    if cls is HopperBlock:
        qvel = np.clip(qvel, -10, 10)
    np.testing.assert_allclose(obs[:d], np.concatenate([qpos[1:], qvel]))
    np.testing.assert_allclose(obs[d:], e.wall_obs())
    assert e.action_space.shape == ((3,) if cls is HopperBlock else (6,))
    e.close()


@pytest.mark.parametrize("cls", ENVS, ids=lambda c: c.__name__)
def test_check_env(cls):
    e = cls()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(e, skip_render_check=True)
    # gymnasium's own MuJoCo envs share the unbounded-Box warnings; anything else fails.
    other = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert other == []
    e.close()


def test_horizon_truncates_and_falling_terminates():
    e = HalfCheetahBlock(horizon=5)
    e.reset(seed=0)
    flags = [e.step(e.action_space.sample())[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    assert HopperBlock().horizon == 1000 and HalfCheetahBlock().horizon == 1000

    h = HopperBlock()
    h.reset(seed=0)
    assert h.step(np.zeros(3))[2] is False
    qpos = h.data.qpos.copy()
    qpos[1] = 0.5  # torso below Hopper's healthy z (0.7)
    h.set_state(qpos, h.data.qvel)
    assert h.step(np.zeros(3))[2] is True


def test_walls_are_solid():
    """A tall wall stops a Hopper sliding into it (contacts with the wall geoms)."""
    e = HopperBlock()
    e.reset(seed=0)
    e.set_wall_heights(np.full(e.n_walls, 0.4))
    qpos, qvel = e.data.qpos.copy(), e.data.qvel.copy()
    qpos[0], qvel[0] = 1.6, 3.0
    e.set_state(qpos, qvel)
    walls = set(e._wall_geom_ids.tolist())
    hit = False
    for _ in range(30):
        e.step(np.zeros(3))
        hit |= any({c.geom1, c.geom2} & walls for c in e.data.contact[: e.data.ncon])
    assert hit


def test_pickle_and_bad_config():
    e = HopperBlock(n_walls=3, wall_spacing=1.5)
    e2 = pickle.loads(pickle.dumps(e))
    assert e2.n_walls == 3 and e2.wall_spacing == 1.5
    for kw in (
        {"wall_height_range": (0.0, 0.3)},
        {"wall_height_range": (0.4, 0.3)},
        {"n_walls": 0},
        {"wall_length": 3.0},
        {"horizon": 0},
    ):
        with pytest.raises(ValueError):
            HopperBlock(**kw)

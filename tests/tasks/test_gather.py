"""Snake Gather / Ant Gather against docs/originals.md ("HiPPO") and thesis 001 §2.6.

Lidar layout (rllab GatherEnv): the angle of an object relative to the robot heading,
wrapped to [−π, π), goes to bin int((angle + span/2) / (span/n)); with span 2π and 10 bins,
bin k is centred on the relative angle −π + (k + ½)·36°. Reading = 1 − dist/range of the
closest object in the bin.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from taskrl.tasks.gather import AntGather, SnakeGather, lidar

BIN = 2 * np.pi / 10


def centre(k: int) -> float:
    """Relative angle of the centre of bin k (10 bins over 2π)."""
    return -np.pi + (k + 0.5) * BIN


def at(robot_xy, yaw, rel_angle, dist):
    a = yaw + rel_angle
    return [robot_xy[0] + dist * np.cos(a), robot_xy[1] + dist * np.sin(a)]


# ----------------------------------------------------------------------------- lidar
def test_lidar_hand_placed_scene_rotated_robot():
    xy, yaw = np.array([1.0, -2.0]), 2.0
    objs = [
        at(xy, yaw, centre(7), 3.0),  # bin 7, 1 - 3/6 = 0.5
        at(xy, yaw, centre(7) + 0.1, 4.5),  # same bin, farther: loses
        at(xy, yaw, centre(0), 1.2),  # bin 0 (behind), 0.8
        at(xy, yaw, centre(2), 6.5),  # out of range: 0
        at(xy, yaw, centre(5), 5.4),  # bin 5, 0.1
    ]
    r = lidar(xy, yaw, objs)
    expected = np.zeros(10)
    expected[7], expected[0], expected[5] = 0.5, 0.8, 0.1
    assert r.shape == (10,)
    np.testing.assert_allclose(r, expected, atol=1e-12)
    # order of objects does not matter (closest wins regardless)
    np.testing.assert_allclose(lidar(xy, yaw, objs[::-1]), expected, atol=1e-12)


def test_lidar_is_ego_centric():
    xy = np.zeros(2)
    obj = [[3.0, 0.0]]  # world angle 0, distance 3
    # heading 0: relative angle 0 is the boundary of bins 4|5; use headings at bin centres
    for k in range(10):
        yaw = -centre(k)  # then the object's relative angle is centre(k)
        r = lidar(xy, yaw, obj)
        assert np.argmax(r) == k and r[k] == pytest.approx(0.5)
        assert np.count_nonzero(r) == 1


def test_lidar_range_span_and_empty():
    xy, yaw = np.array([0.5, 0.5]), -1.0
    assert np.all(lidar(xy, yaw, np.zeros((0, 2))) == 0)
    assert np.all(lidar(xy, yaw, [at(xy, yaw, 0.3, 6.01)]) == 0)
    # span π: an object behind is not seen; one ahead-left is, with 10 bins of 18°
    assert np.all(lidar(xy, yaw, [at(xy, yaw, np.pi - 0.2, 2.0)], span=np.pi) == 0)
    r = lidar(xy, yaw, [at(xy, yaw, 0.5 * np.pi / 10 * 3, 3.0)], span=np.pi)  # 27° → bin 6
    assert np.argmax(r) == 6 and r[6] == pytest.approx(0.5)
    r = lidar(xy, yaw, [at(xy, yaw, 1.0, 2.0)], n_bins=4, sensor_range=4.0)
    assert r.shape == (4,) and r[2] == pytest.approx(0.5)  # (1 + π) / (π/2) = 2.6


# ----------------------------------------------------------------------------- envs
@pytest.fixture(scope="module")
def snake():
    env = SnakeGather()
    yield env
    env.close()


@pytest.fixture(scope="module")
def ant():
    env = AntGather()
    yield env
    env.close()


def place(env, target_xy, z=None, yaw=None, upside_down=False):
    """Put the robot's xy (centre of mass) at target_xy, at rest."""
    qpos, qvel = env.init_qpos.copy(), np.zeros(env.model.nv)
    if isinstance(env, AntGather):
        if z is not None:
            qpos[2] = z
        if upside_down:
            qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # rotated by π about x: legs up
        if yaw is not None:
            qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    elif yaw is not None:
        qpos[2] = yaw
    env.set_state(qpos, qvel)
    qpos[:2] += np.asarray(target_xy) - env.robot_xy
    env.set_state(qpos, qvel)
    np.testing.assert_allclose(env.robot_xy, target_xy, atol=1e-9)


@pytest.mark.parametrize("cls", [SnakeGather, AntGather])
def test_object_placement(cls, request):
    env = request.getfixturevalue("snake" if cls is SnakeGather else "ant")
    grid = {-6, -4, -2, 0, 2, 4}
    configs = []
    for seed in range(20):
        _, info = env.reset(seed=seed)
        assert info["apples_left"] == 8 and info["bombs_left"] == 8
        assert env.apples.shape == (8, 2) and env.bombs.shape == (8, 2)
        objs = np.concatenate([env.apples, env.bombs])
        assert all(int(v) == v and v in grid for v in objs.ravel())
        assert np.all(np.sum(objs**2, axis=1) >= 4.0)
        assert len({tuple(o) for o in objs}) == 16
        configs.append(objs.copy())
    assert len({c.tobytes() for c in configs}) == 20  # new configuration per seed
    env.reset(seed=3)
    np.testing.assert_array_equal(np.concatenate([env.apples, env.bombs]), configs[3])
    env.reset()  # unseeded reset continues the rng: a new configuration
    assert not np.array_equal(np.concatenate([env.apples, env.bombs]), configs[3])


@pytest.mark.parametrize("cls", [SnakeGather, AntGather])
def test_observation_layout(cls, request):
    env = request.getfixturevalue("snake" if cls is SnakeGather else "ant")
    robot_dim = 12 if cls is SnakeGather else 27
    env.reset(seed=0)
    assert env.robot_obs_dim == robot_dim
    assert env.observation_space.shape == (robot_dim + 20,)
    place(env, [0.0, 0.0], yaw=0.7)
    yaw = env.robot_yaw
    assert yaw == pytest.approx(0.7)
    env.apples = np.array([at([0, 0], yaw, centre(8), 2.4)])
    env.bombs = np.array([at([0, 0], yaw, centre(1), 4.8)])
    obs = env._get_obs()
    d = env.robot_obs_dim
    np.testing.assert_allclose(obs[:d], np.concatenate([env.data.qpos[2:], env.data.qvel]))
    apple, bomb = np.zeros(10), np.zeros(10)
    apple[8], bomb[1] = 0.6, 0.2
    np.testing.assert_allclose(obs[d : d + 10], apple, atol=1e-9)
    np.testing.assert_allclose(obs[d + 10 :], bomb, atol=1e-9)


def test_snake_catch_radius_and_removal(snake):
    env = snake
    env.reset(seed=1)
    env.apples = np.array([[2.0, 2.0], [-4.0, 4.0]])
    env.bombs = np.array([[-4.0, -4.0]])
    place(env, [2.0, 2.0 - 1.05])  # just outside the catch radius
    _, r, term, _, info = env.step(np.zeros(4))
    assert r == 0.0 and not term and info["apples_left"] == 2
    place(env, [2.0, 2.0 - 0.95])  # just inside
    _, r, term, _, info = env.step(np.zeros(4))
    assert r == 1.0 and not term and info["apples_caught"] == 1 and info["apples_left"] == 1
    _, r, _, _, _ = env.step(np.zeros(4))
    assert r == 0.0  # caught once
    np.testing.assert_array_equal(env.apples, [[-4.0, 4.0]])


def test_ant_catch_apple_bomb_and_end_when_empty(ant):
    env = ant
    env.reset(seed=2)
    env.apples = np.array([[2.0, 2.0], [-4.0, 4.0]])
    env.bombs = np.array([[-4.0, -4.0]])
    place(env, [2.0, 2.0])
    _, r, term, trunc, info = env.step(np.zeros(8))
    assert r == 1.0 and not term and not trunc
    assert info["apples_left"] == 1 and info["bombs_left"] == 1
    _, r, *_ = env.step(np.zeros(8))
    assert r == 0.0
    place(env, [-4.0, 4.0])
    _, r, term, *_ = env.step(np.zeros(8))
    assert r == 1.0 and not term  # a bomb is still left
    place(env, [-4.0, -4.0])
    _, r, term, _, info = env.step(np.zeros(8))
    assert r == -1.0 and term and info["apples_left"] == 0 and info["bombs_left"] == 0


@pytest.mark.parametrize(("z", "upside_down"), [(0.26, True), (1.5, False)])
def test_ant_falling_gives_minus_ten_and_terminates(ant, z, upside_down):
    env = ant
    env.reset(seed=4)
    env.apples = np.array([[2.0, 2.0]])  # sitting on an apple does not count when fallen
    place(env, [2.0, 2.0], z=z, upside_down=upside_down)  # torso on the floor: z ≈ 0.25
    _, r, term, trunc, info = env.step(np.zeros(8))
    assert r == -10.0 and term and not trunc and info["fell"]


def test_ant_healthy_height_does_not_terminate(ant):
    ant.reset(seed=5)
    _, r, term, _, info = ant.step(np.zeros(8))
    assert not term and not info["fell"] and r == 0.0


def test_max_episode_steps_truncates():
    env = SnakeGather(max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4))[3] for _ in range(3)]
    assert flags == [False, False, True]
    env.reset(seed=0)
    assert not env.step(np.zeros(4))[3]  # counter restarts
    env.close()


@pytest.mark.parametrize("cls", [SnakeGather, AntGather])
def test_walls_stop_the_robot_at_7(cls):
    """Launched towards +x from x = 5, the robot stops at the wall (inner face at 6.5);
    with the walls moved away (activity_range 30) the same launch goes past 7."""
    reached = []
    for activity_range in (6.0, 30.0):
        env = cls(activity_range=activity_range)
        env.reset(seed=0)
        qpos, qvel = env.init_qpos.copy(), np.zeros(env.model.nv)
        qpos[0], qvel[0] = 5.0, (30.0 if cls is SnakeGather else 10.0)
        env.set_state(qpos, qvel)
        x_max = 0.0
        for _ in range(100):
            env.step(np.zeros(env.action_space.shape))
            x_max = max(x_max, float(env.data.xpos[1:, 0].max()))
        reached.append(x_max)
        env.close()
    assert reached[0] < 6.5
    assert reached[1] > 7.0


@pytest.mark.parametrize("cls", [SnakeGather, AntGather])
def test_check_env(cls):
    env = cls()
    with warnings.catch_warnings():  # unbounded Box / snake's ±50 actions: only warnings
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_random_rollout_is_finite_and_seeded():
    def roll(seed):
        env = AntGather(max_episode_steps=50)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        out = []
        for _ in range(50):
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            out.append(obs)
            if term or trunc:
                break
        env.close()
        return np.array(out)

    a, b = roll(7), roll(7)
    assert np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)


def test_normalized_actions_map_onto_the_ctrl_range_and_snake_starts_centred() -> None:
    env = SnakeGather(max_episode_steps=5)
    assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0, 0.5, 0.0]))
    np.testing.assert_allclose(env.data.ctrl, [50.0, -50.0, 25.0, 0.0])
    env.step(np.array([3.0, -3.0, 0.0, 0.0]))  # out-of-range actions are clipped
    np.testing.assert_allclose(env.data.ctrl[:2], [50.0, -50.0])
    raw = SnakeGather(max_episode_steps=5, normalized_actions=False)
    assert raw.action_space.high[0] == 50
    raw.reset(seed=0)
    raw.step(np.array([7.0, 0.0, 0.0, 0.0]))
    assert raw.data.ctrl[0] == 7.0
    # The straight snake's centre of mass (the robot's xy) starts at the origin (± reset noise)
    # so no object lies within the catch radius at reset.
    env.reset(seed=1)
    assert np.linalg.norm(env.robot_xy) < 0.3

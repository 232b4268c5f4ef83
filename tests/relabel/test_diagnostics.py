"""``diagnostics()`` of every relabeler (plan interface 1, issue 15 item 3): own-task share,
chosen-task statistics, AIR's percentile of the chosen task — on cases with a known answer."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from taskrl.data import Trajectory, TrajectoryCache
from taskrl.relabel import RELABELERS, RelabelContext, make_relabeler
from taskrl.relabel.strategies import (
    AdvantageRelabel,
    AIRRelabel,
    HERRelabel,
    MaxRewardRelabel,
    NoRelabel,
    RandomRelabel,
)
from taskrl.tasks import PointReacher
from taskrl.tasks.base import TaskFamily

GAMMA, H = 0.9, 4
S = sum(GAMMA**t for t in range(H))


class Toy(TaskFamily):
    """r = z · s[:2]; ``sample_tasks`` cycles through a fixed list (as in test_relabelers)."""

    task_dim, horizon = 2, H

    def __init__(self, fixed):
        self.fixed = np.asarray(fixed, np.float32)
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (3,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        super().__init__()

    def sample_tasks(self, rng, n):
        return self.fixed[np.arange(n) % len(self.fixed)].copy()

    @staticmethod
    def reward(obs, action, next_obs, z, xp=np):
        return xp.sum(obs[..., :2] * z, axis=-1)

    def _reset_state(self):
        return np.zeros(3, np.float32)

    def _step_state(self, action):
        return np.zeros(3, np.float32)


def traj_at(f, z=(0.0, -1.0)):
    obs = np.zeros((H, 3), np.float32)
    obs[:, :2] = f
    obs[0, 2] = 1.0
    return Trajectory(obs, np.zeros((H, 1), np.float32), obs.copy(), np.zeros(H, bool),
                      np.asarray(z, np.float32))


E1, E2, DIAG, BIG = (1.0, 0.0), (0.0, 1.0), (math.sqrt(0.5), math.sqrt(0.5)), (3.0, 0.0)
K = 5


def ctx_for(value_fn=None, cached=((1.0, 0.0), (0.0, 1.0)), fixed=(E1, E2, DIAG, BIG)):
    cache = TrajectoryCache(8, H, 3, 1)
    for f in cached:
        cache.add(traj_at(f))
    return RelabelContext(Toy(fixed), GAMMA, np.random.default_rng(0), cache=cache,
                          value_fn=value_fn)


@pytest.mark.parametrize("name", RELABELERS)
def test_every_relabeler_has_diagnostics_empty_before_select(name):
    r = make_relabeler(name, k=5, m=1)
    assert r.diagnostics() == {}


def test_none_reports_nothing():
    r = NoRelabel()
    r.select([traj_at((0.6, 0.6))], ctx_for())
    assert r.diagnostics() == {}


def test_air_diagnostics_known_case():
    # τ at (0.6, 0.6) vs cache {(1,0), (0,1)}: percentiles own 1/2, E1 1/2, E2 1/2, DIAG 1,
    # BIG 1/2 (test_relabelers) → DIAG chosen with P̂ = 1, alone at the top.
    air = AIRRelabel(k=K, m=1)
    out = air.select([traj_at((0.6, 0.6))], ctx_for())
    np.testing.assert_allclose(out[0][0], DIAG, rtol=1e-6)
    d = air.diagnostics()
    assert d["air_chosen_percentile"] == 1.0
    assert d["air_own_percentile"] == 0.5
    assert d["air_top_ties"] == 1.0
    assert d["air_cache_size"] == 2.0
    assert d["own_task_share"] == 0.0 and d["n_relabeled"] == 1.0
    assert d["chosen_z_mean_0"] == pytest.approx(math.sqrt(0.5))
    assert d["chosen_z_std_0"] == 0.0
    assert d["chosen_return_mean"] == pytest.approx(1.2 * math.sqrt(0.5) * S, rel=1e-5)
    assert d["own_return_mean"] == pytest.approx(-0.6 * S, rel=1e-5)
    assert "chosen_advantage_mean" not in d  # no value function given
    assert all(isinstance(v, float) for v in d.values())


def test_air_diagnostics_own_task_chosen_and_averaged_over_trajectories():
    # Empty cache: all P̂ = 1 (5 tied), raw-return tie-break. τ1 at (0, −0.9) with own z
    # (0, −1): own return 0.9 S is the largest → own z chosen. τ2 at (0.6, 0.6) → BIG.
    air = AIRRelabel(k=K, m=1)
    out = air.select([traj_at((0.0, -0.9)), traj_at((0.6, 0.6))], ctx_for(cached=()))
    np.testing.assert_allclose(out[0][0], (0.0, -1.0))
    np.testing.assert_allclose(out[1][0], BIG)
    d = air.diagnostics()
    assert d["own_task_share"] == 0.5 and d["n_relabeled"] == 2.0
    assert d["air_top_ties"] == 5.0 and d["air_chosen_percentile"] == 1.0
    assert d["chosen_z_mean_0"] == pytest.approx(1.5) and d["chosen_z_std_0"] == pytest.approx(1.5)
    assert d["chosen_z_mean_1"] == pytest.approx(-0.5)
    # The diagnostics describe the last call only.
    air.select([traj_at((0.6, 0.6))], ctx_for(cached=()))
    assert air.diagnostics()["own_task_share"] == 0.0
    assert air.diagnostics()["n_relabeled"] == 1.0


def test_advantage_diagnostics_known_case():
    # V = 10 z0 s[2]: Â own −0.6 S, E1 0.6 S − 10, E2 0.6 S, DIAG 0.849 S − 7.07, BIG 1.8 S − 30.
    r = AdvantageRelabel(k=K, m=1)
    r.select([traj_at((0.6, 0.6))], ctx_for(value_fn=lambda s, z: 10.0 * z[:, 0] * s[:, 2]))
    d = r.diagnostics()
    assert d["chosen_advantage_mean"] == pytest.approx(0.6 * S, rel=1e-5)
    assert d["chosen_value_mean"] == pytest.approx(0.0, abs=1e-6)
    assert d["own_advantage_mean"] == pytest.approx(-0.6 * S, rel=1e-5)
    assert d["chosen_z_mean_1"] == 1.0 and d["own_task_share"] == 0.0


def test_max_reward_diagnostics_known_case():
    r = MaxRewardRelabel(k=K, m=2)
    r.select([traj_at((0.6, 0.6))], ctx_for())  # → BIG (1.8 S), DIAG (0.849 S)
    d = r.diagnostics()
    assert d["n_relabeled"] == 2.0
    assert d["chosen_return_mean"] == pytest.approx((1.8 + 1.2 * math.sqrt(0.5)) / 2 * S,
                                                    rel=1e-5)
    assert d["chosen_z_mean_0"] == pytest.approx((3.0 + math.sqrt(0.5)) / 2, rel=1e-6)


def test_random_diagnostics_match_returned_tasks():
    env = PointReacher()
    trajs = [traj_at((0.0, 0.0), z=env.sample_tasks(np.random.default_rng(i), 1)[0])
             for i in range(3)]
    r = RandomRelabel(m=4)
    out = r.select(trajs, RelabelContext(env, 0.97, np.random.default_rng(1)))
    allz = np.stack([z for o in out for z in o]).astype(np.float64)
    d = r.diagnostics()
    assert d["n_relabeled"] == 12.0 and d["own_task_share"] == 0.0
    for i in range(6):
        assert d[f"chosen_z_mean_{i}"] == pytest.approx(allz[:, i].mean())
        assert d[f"chosen_z_std_{i}"] == pytest.approx(allz[:, i].std())


def test_her_diagnostics_per_step_sets():
    # Per-step sets count each step; the non-goal parts keep the own z, so their chosen mean
    # is the own z's value and their std 0; the goal part moves, so no set equals the own z.
    env = PointReacher()
    rng = np.random.default_rng(2)
    z = env.sample_tasks(rng, 1)[0]
    T = env.horizon
    obs = np.zeros((T, 5), np.float32)
    obs[:, 0] = np.linspace(0.1, 0.5, T)
    traj = Trajectory(obs, np.zeros((T, 2), np.float32), obs.copy(), np.zeros(T, bool), z)
    r = HERRelabel(m=2)
    r.select([traj], RelabelContext(env, 0.97, np.random.default_rng(3)))
    d = r.diagnostics()
    assert d["n_relabeled"] == 2.0 and d["own_task_share"] == 0.0
    for i in (0, 1, 4, 5):
        assert d[f"chosen_z_mean_{i}"] == pytest.approx(float(z[i]), rel=1e-6)
        assert d[f"chosen_z_std_{i}"] == pytest.approx(0.0, abs=1e-6)
    assert d["chosen_z_std_3"] > 0.0  # goal radius varies along the trajectory


def test_air_diagnostics_with_value_fn_tie_break():
    r = AIRRelabel(k=K, m=1)
    r.select([traj_at((0.6, 0.6))], ctx_for(value_fn=lambda s, z: 10.0 * z[:, 0] * s[:, 2]))
    d = r.diagnostics()
    assert d["air_chosen_percentile"] == 1.0  # DIAG still wins on percentile
    assert d["chosen_advantage_mean"] == pytest.approx(1.2 * math.sqrt(0.5) * S
                                                       - 10 * math.sqrt(0.5), rel=1e-5)
    assert d["own_advantage_mean"] == pytest.approx(-0.6 * S, rel=1e-5)

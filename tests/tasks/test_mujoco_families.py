"""The MuJoCo task families of thesis 001 §3.6: HalfCheetahMultiObjective, AntDirection, Fetch
(energy + safety) and FetchReachGoal (issue 12 item 1).

Rewards: the pure batched reward equals what ``step`` paid, under the episode's task and under
other tasks, in numpy and jax; shapes broadcast; the linear fast path equals the reward. Tasks:
wrong sizes are one-line errors, the distributions have their support, evaluation tasks are fixed
(Ant's evenly spaced). Every relabeler runs a tiny train loop on every family with SAC and TD3
(the jitted agent functions are shared across trainers of the same shapes).
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.config import GHConfig
from taskrl.errors import TaskRLError
from taskrl.presets import PRESETS
from taskrl.registry import RELABELERS
from taskrl.tasks import make_family
from taskrl.tasks.ant_direction import AntDirection
from taskrl.tasks.fetch import FetchEnergySafety, FetchReachGoal
from taskrl.tasks.halfcheetah_mo import HalfCheetahMultiObjective

FAMILIES = ("HalfCheetahMultiObjective", "AntDirection", "Fetch", "FetchReachGoal")
SHORT = {name: f"{name}:horizon=12" for name in FAMILIES}


@pytest.fixture(scope="module")
def rollouts() -> dict[str, dict[str, np.ndarray]]:
    """Per family: 12 random steps from reset(seed=1) under the family's first eval task."""
    out = {}
    for name in FAMILIES:
        env = make_family(SHORT[name])
        rng = np.random.default_rng(0)
        z = env.eval_tasks()[0]
        obs, _ = env.reset(seed=1, options={"task": z})
        rows: dict[str, list] = {"obs": [], "actions": [], "next_obs": [], "rewards": [],
                                 "terminated": [], "truncated": []}
        for _ in range(env.horizon):
            a = rng.uniform(-1.5, 1.5, env.action_space.shape).astype(np.float32)  # step clips
            nxt, r, term, trunc, _ = env.step(a)
            for k, v in zip(rows, (obs, np.clip(a, -1, 1), nxt, r, term, trunc), strict=True):
                rows[k].append(v)
            obs = nxt
            if term or trunc:
                break
        out[name] = {k: np.asarray(v) for k, v in rows.items()} | {"z": z}
    return out


@pytest.mark.parametrize("name", FAMILIES)
def test_batched_reward_equals_stepped_reward(rollouts, name: str) -> None:
    ro = rollouts[name]
    fam = make_family(name)
    T = len(ro["rewards"])
    z = np.broadcast_to(ro["z"], (T, len(ro["z"])))
    np.testing.assert_allclose(fam.reward(ro["obs"], ro["actions"], ro["next_obs"], z),
                               ro["rewards"], rtol=1e-5, atol=1e-6)
    got = fam.reward(jnp.asarray(ro["obs"]), jnp.asarray(ro["actions"]),
                     jnp.asarray(ro["next_obs"]), jnp.asarray(z), xp=jnp)
    np.testing.assert_allclose(np.asarray(got), ro["rewards"], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", FAMILIES)
def test_reward_under_another_task_equals_stepping_that_task(rollouts, name: str) -> None:
    ro = rollouts[name]
    env = make_family(SHORT[name])
    # FetchReachGoal's sparse reward is -1 almost everywhere: use a goal the rollout reaches
    z2 = ro["next_obs"][5, :3] if name == "FetchReachGoal" else env.eval_tasks()[1]
    env.reset(seed=1, options={"task": z2})
    stepped = [env.step(a)[1] for a in ro["actions"]]
    batched = env.reward(ro["obs"], ro["actions"], ro["next_obs"], z2[None])
    np.testing.assert_allclose(batched, stepped, rtol=1e-5, atol=1e-6)
    assert not np.allclose(stepped, ro["rewards"])  # the task changes the reward


@pytest.mark.parametrize("name", FAMILIES)
def test_reward_broadcasts_over_tasks_and_trajectories(rollouts, name: str) -> None:
    ro = rollouts[name]
    env = make_family(SHORT[name])
    tasks = env.sample_tasks(np.random.default_rng(3), 5)
    r = env.reward(ro["obs"][None, None], ro["actions"][None, None],
                   ro["next_obs"][None, None], tasks[:, None, None, :])
    assert r.shape == (5, 1, len(ro["rewards"]))
    for k in range(5):
        np.testing.assert_allclose(r[k, 0], env.reward(ro["obs"], ro["actions"],
                                                       ro["next_obs"], tasks[k]))


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax"])
def test_compact_reward_inputs_give_the_reward(rollouts, name: str, xp) -> None:
    ro = rollouts[name]
    fam = make_family(name)
    tasks = xp.asarray(make_family(name).sample_tasks(np.random.default_rng(4), 6))
    obs, act, nxt = (xp.asarray(ro[k])[None] for k in ("obs", "actions", "next_obs"))
    inputs = fam.reward_inputs(obs, act, nxt, xp)
    assert inputs.shape[:-1] == (1, len(ro["rewards"]))
    np.testing.assert_allclose(np.asarray(fam.reward_from_inputs(inputs, tasks[:, None], xp)),
                               np.asarray(fam.reward(obs, act, nxt, tasks[:, None], xp)),
                               rtol=1e-5, atol=1e-6)


def test_halfcheetah_reward_is_linear_in_z(rollouts) -> None:
    ro = rollouts["HalfCheetahMultiObjective"]
    f = HalfCheetahMultiObjective
    phi = f.reward_features(ro["obs"], ro["actions"], ro["next_obs"])
    assert phi.shape == (len(ro["rewards"]), 4)
    tasks = make_family("HalfCheetahMultiObjective").sample_tasks(np.random.default_rng(0), 7)
    np.testing.assert_allclose(phi @ tasks.T,
                               f.reward(ro["obs"][:, None], ro["actions"][:, None],
                                        ro["next_obs"][:, None], f.reward_weights(tasks)),
                               rtol=1e-5, atol=1e-6)
    # the features are what the module docstring says: v_x, ctrl, height, angular velocity
    nxt = ro["next_obs"]
    np.testing.assert_allclose(phi[:, 0], nxt[:, 8])
    np.testing.assert_allclose(phi[:, 1], -0.1 * (ro["actions"] ** 2).sum(-1), rtol=1e-6)
    np.testing.assert_allclose(phi[:, 2], nxt[:, 0])
    np.testing.assert_allclose(phi[:, 3], nxt[:, 10])


def test_ant_reward_pays_speed_only_within_15_degrees() -> None:
    obs = np.zeros((4, 105), np.float32)
    obs[:, 0] = 0.5  # healthy height
    speed_dir = [0.0, 10.0, 20.0, 180.0]  # degrees off θ = 0
    for i, deg in enumerate(speed_dir):
        obs[i, 13:15] = 2.0 * np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
    a = np.zeros((4, 8), np.float32)
    ant = AntDirection()
    r = ant.reward(obs, a, obs, np.zeros((4, 1), np.float32))
    np.testing.assert_allclose(r, [3.0, 3.0, 1.0, 1.0], rtol=1e-6)  # 2 m/s + alive bonus 1
    a[:] = 1.0
    obs[:, 27:] = 5.0  # contact forces are clipped to 1: cost 0.5e-3 * 78
    r2 = ant.reward(obs, a, obs, np.zeros((4, 1), np.float32))
    np.testing.assert_allclose(r - r2, 0.5 * 8 + 0.5e-3 * 78, rtol=1e-5)
    # the thesis' formula: the direction term alone, whatever the action and the contacts
    thesis = make_family("AntDirection:alive_bonus=0,ctrl_cost=0,contact_cost=0")
    np.testing.assert_allclose(thesis.reward(obs, a, obs, np.zeros((4, 1), np.float32)),
                               [2.0, 2.0, 0.0, 0.0], rtol=1e-6)
    half = make_family("AntDirection:alive_bonus=0.5,ctrl_cost=0.25")
    np.testing.assert_allclose(half.reward(obs, a, obs, np.zeros((4, 1), np.float32)),
                               np.array([2.0, 2.0, 0.0, 0.0]) + 0.5 - 0.25 * 8 - 0.5e-3 * 78,
                               rtol=1e-5)
    # the relabelers' caches are keyed by the reward: different weights, different keys
    assert len({ant.reward_identity(), thesis.reward_identity(), half.reward_identity()}) == 3


@pytest.mark.parametrize("option", ["alive_bonus=-1", "ctrl_cost=nan", "contact_cost=-0.1"])
def test_an_ant_reward_weight_below_zero_is_a_one_line_error(option: str) -> None:
    with pytest.raises(TaskRLError, match=f"AntDirection option {option.split('=')[0]}=.* must be "
                                          "a number >= 0; AntDirection options: horizon"):
        make_family(f"AntDirection:{option}")


def test_ant_terminates_outside_the_height_range_and_truncates_at_the_horizon() -> None:
    obs = np.zeros((4, 105), np.float32)
    obs[:, 0] = [0.1, 0.5, 1.0, 1.2]
    np.testing.assert_array_equal(AntDirection.terminal(obs), [True, False, False, True])
    env = make_family("HalfCheetahMultiObjective:horizon=3")
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_fetch_reward_terms() -> None:
    env = make_family("Fetch")
    p0 = env.initial_gripper_xpos
    obs = np.zeros((1, 10), np.float32)
    obs[0, :3] = p0
    # weights (1, 0, 0) (u = 0, v = 0.5, φ = π/2): the goal term alone, 1 at the goal
    z = np.concatenate([[0.0, 0.5], p0, p0 + 0.1]).astype(np.float32)[None]
    a = np.ones((1, 4), np.float32)
    np.testing.assert_allclose(FetchEnergySafety.reward(obs, a, obs, z), [1.0], atol=1e-6)
    obs_far = obs.copy()
    obs_far[0, 0] += 0.08  # exp(-d^2 / 0.08^2) = exp(-1) one scale away
    np.testing.assert_allclose(FetchEnergySafety.reward(obs, a, obs_far, z), [math.exp(-1)],
                               atol=1e-5)
    # u = 0.25, v = 0.5: the energy term alone, −‖a[:3]‖ (the gripper action is not charged)
    z[0, :2] = [0.25, 0.5]
    np.testing.assert_allclose(FetchEnergySafety.reward(obs, a, obs, z), [-math.sqrt(3)],
                               atol=1e-5)
    # v = 1 (φ = 0): the safety term alone, log10(‖p − o‖ + 0.01) / 5
    z[0, :2] = [0.1, 1.0]
    expected = math.log10(math.sqrt(3) * 0.1 + 0.01) / 5
    np.testing.assert_allclose(FetchEnergySafety.reward(obs, a, obs, z), [expected], atol=1e-5)
    zg = p0[None].astype(np.float32)
    assert FetchReachGoal.reward(obs, a, obs, zg)[0] == 0.0
    assert FetchReachGoal.reward(obs, a, obs, zg + 0.1)[0] == -1.0


def test_fetch_reach_goal_matches_gymnasium_robotics_fetch_reach() -> None:
    ref = gym.make("FetchReach-v4")
    fam = make_family("FetchReachGoal")
    ref_obs, _ = ref.reset(seed=5)
    goal = ref_obs["desired_goal"].astype(np.float32)
    obs, _ = fam.reset(seed=5, options={"task": goal})
    np.testing.assert_allclose(obs, ref_obs["observation"], atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        ro, rr, *_ = ref.step(a)
        o, r, *_ = fam.step(a)
        np.testing.assert_allclose(o, ro["observation"], atol=1e-6)
        assert r == rr
    np.testing.assert_allclose(fam.achieved_goal(o), ro["achieved_goal"], atol=1e-6)


@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_task_sizes_are_one_line_errors(name: str) -> None:
    env = make_family(SHORT[name])
    bad = np.zeros(env.task_dim + 1, np.float32)
    with pytest.raises(TaskRLError, match=f"shape \\({env.task_dim},\\)"):
        env.set_task(bad)
    with pytest.raises(TaskRLError, match="shape"):
        env.reset(seed=0, options={"task": bad[:-2]})
    with pytest.raises(TaskRLError, match="non-finite"):
        env.set_task(np.full(env.task_dim, np.nan, np.float32))


@pytest.mark.parametrize("name", FAMILIES)
def test_eval_tasks_are_fixed(name: str) -> None:
    a, b = make_family(name), make_family(name)
    ta = a.eval_tasks()
    assert ta.shape == (25, a.task_dim) and ta.dtype == np.float32
    np.testing.assert_array_equal(ta, b.eval_tasks())
    np.testing.assert_array_equal(ta, a.eval_tasks())
    assert len(np.unique(ta, axis=0)) == 25


def test_ant_eval_tasks_are_evenly_spaced() -> None:
    theta = make_family("AntDirection").eval_tasks()[:, 0]
    np.testing.assert_allclose(np.diff(theta), 2 * math.pi / 25, rtol=1e-5)
    assert theta[0] == pytest.approx(-math.pi) and theta[-1] < math.pi


def test_task_distributions() -> None:
    rng = np.random.default_rng(0)
    z = make_family("HalfCheetahMultiObjective").sample_tasks(rng, 2000)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)
    assert (z[:, 1:3] >= 0).all() and (z[:, 0] < 0).any() and (z[:, 3] < 0).any()
    theta = make_family("AntDirection").sample_tasks(rng, 2000)[:, 0]
    assert theta.min() >= -math.pi and theta.max() <= math.pi and np.ptp(theta) > 6.0
    fetch = make_family("Fetch")
    zf = fetch.sample_tasks(rng, 2000)
    p0 = fetch.initial_gripper_xpos
    for part in (zf[:, 2:5], zf[:, 5:8]):
        assert (np.abs(part - p0) <= 0.15 + 1e-6).all()
    assert (zf[:, 0] >= 0).all() and (zf[:, 0] <= 0.25).all()
    assert (zf[:, 1] >= 0.5).all() and (zf[:, 1] <= 1.0).all()


def test_fetch_goal_part_is_declared_for_her(rollouts) -> None:
    for name, goal in (("Fetch", slice(2, 5)), ("FetchReachGoal", slice(0, 3))):
        env = make_family(name)
        assert env.goal_slice == goal
        nxt = rollouts[name]["next_obs"]
        np.testing.assert_array_equal(env.achieved_goal(nxt), nxt[:, :3])
    with pytest.raises(TaskRLError, match="no goal part"):
        make_family("AntDirection").achieved_goal(np.zeros((1, 105)))


def test_presets_for_fig_3_4() -> None:
    for key, labels, env in (
        ("fetch", ("none", "random", "her", "advantage", "air"), "Fetch"),
        ("halfcheetahmultiobjective", ("none", "random", "advantage", "air"),
         "HalfCheetahMultiObjective"),
        ("antdirection", ("none", "random", "advantage", "air"), "AntDirection"),
    ):
        for label in labels:
            cfg, quick = PRESETS[f"gh-{key}-{label}"][0], PRESETS[f"gh-{key}-{label}-quick"][0]
            for c in (cfg, quick):
                c.validate()
                assert (c.env, c.relabeler, c.hidden, c.batch_size) == (env, label, (256, 256),
                                                                          256)
                assert (c.n_candidates, c.cache_size, c.updates_per_loop) == (100, 500, 100)
            expected = (0.98, 250, 250_000) if key == "fetch" else (0.99, 1000, 1_000_000)
            assert (cfg.gamma, cfg.steps_per_loop, cfg.replay_size) == expected
            assert quick.total_steps < cfg.total_steps


# ---- every relabeler x both agents x every family: one tiny train loop ---------------------
def _relabelers(name: str) -> list[str]:
    goal = make_family(name).goal_slice is not None
    return [e.name for e in RELABELERS.entries() if goal or not e.trait("needs_goal")]


def _case(name: str, agent: str, relabeler: str) -> object:
    # compiling the agent for each family's shapes dominates: TD3 on HalfCheetah runs by
    # default, TD3 on the other two families with the slow tests
    slow = agent == "td3" and name != "HalfCheetahMultiObjective"
    return pytest.param(name, agent, relabeler, marks=[pytest.mark.slow] if slow else [])


CASES = [_case(n, agent, r) for n in ("HalfCheetahMultiObjective", "AntDirection", "Fetch")
         for agent in ("sac", "td3") for r in _relabelers(n)]


@pytest.mark.parametrize(("name", "agent", "relabeler"), CASES)
def test_every_relabeler_trains_on_every_family(name: str, agent: str, relabeler: str) -> None:
    from taskrl.trainers.hindsight import HindsightTrainer

    cfg = GHConfig(env=f"{name}:horizon=8", agent=agent, relabeler=relabeler, hidden=(16, 16),
                   batch_size=8, steps_per_loop=16, updates_per_loop=2, replay_size=200,
                   warmup_steps=16, n_candidates=6, cache_size=3, n_relabels=1,
                   total_steps=48).validate()
    tr = HindsightTrainer(cfg)
    m = {}
    for _ in range(2):
        m = tr.train_loop()
    stored = 2 if relabeler != "none" else 1  # original + one relabeled copy per trajectory
    assert tr.buffer.size == stored * tr.env_steps
    assert np.isfinite(m["train_return"]) and "time/update_s" in m
    assert any(k.endswith("loss") or "loss" in k for k in m), m  # the agent did update


def test_ant_direction_velocity_is_the_speed_along_the_commanded_direction() -> None:
    """``step_metrics``: v_xy · (cos θ, sin θ) and whether the reward's 15° cone pays; an ant
    running at 2 m/s along θ = 0 (and 10°, 20°, 180° off it) against θ = 0 and θ = π."""
    obs = np.zeros((4, 105), np.float32)
    for i, deg in enumerate([0.0, 10.0, 20.0, 180.0]):
        obs[i, 13:15] = 2.0 * np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
    a = np.zeros((4, 8), np.float32)
    m = AntDirection.step_metrics(obs, a, obs, np.zeros((4, 1), np.float32))
    np.testing.assert_allclose(m["direction_velocity"],
                               2 * np.cos(np.radians([0.0, 10.0, 20.0, 180.0])), rtol=1e-5)
    np.testing.assert_array_equal(m["on_direction"], [1.0, 1.0, 0.0, 0.0])
    back = AntDirection.step_metrics(obs, a, obs, np.full((4, 1), math.pi, np.float32))
    np.testing.assert_allclose(back["direction_velocity"], -m["direction_velocity"], atol=1e-5)


def test_the_hindsight_evaluation_reports_the_familys_step_metrics() -> None:
    """AntDirection's evaluation reports ``direction_velocity`` (``eval/direction_velocity``) (mean over tasks of each
    episode's mean), equal to the metric recomputed from the same deterministic episodes;
    families without step metrics log none."""
    from taskrl.rollout import run_episodes
    from taskrl.trainers.hindsight import HindsightTrainer

    cfg = GHConfig(env="AntDirection:horizon=6", hidden=(16, 16), batch_size=8,
                   steps_per_loop=6, updates_per_loop=1, replay_size=100, warmup_steps=6,
                   eval_tasks=3, total_steps=12).validate()
    tr = HindsightTrainer(cfg)
    res = tr.evaluate()
    assert len(res["direction_velocity_per_task"]) == 3
    tr.reset_eval_envs()
    tasks = np.asarray(tr.eval_tasks, np.float32)
    ep = run_episodes(tr._eval_envs, lambda o, f: tr.agent.act(o, tasks, None, True),
                      options=[{"task": z} for z in tasks], keep_transitions=True)
    by_hand = [float(np.mean(AntDirection.step_metrics(t["obs"], t["actions"], t["next_obs"],
                                                       np.broadcast_to(z, (len(t["obs"]), 1)))
                             ["direction_velocity"])) for t, z in zip(ep.transitions, tasks,
                                                                      strict=True)]
    assert res["direction_velocity"] == pytest.approx(np.mean(by_hand), rel=1e-5)
    np.testing.assert_allclose(ep.returns, res["eval_returns"], rtol=1e-5)
    plain = HindsightTrainer(replace(cfg, env="HalfCheetahMultiObjective:horizon=6").validate())
    assert set(plain.evaluate()) == {"eval_return", "eval_returns"}

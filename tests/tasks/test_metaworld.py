"""Instruction episodes over Meta-World (thesis 003, §4.2 / Figure 4.1, §4.4, §5.2).

Most tests shorten the trial env's ``max_path_length`` (an instance attribute read by
Meta-World's ``step``) so an episode costs a few hundred env steps.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

pytest.importorskip("metaworld")

from taskrl.tasks.metaworld.benchmark import (
    GOAL_SLICE,
    goal_observable_task,
    load_benchmark,
    task_rand_vec,
)
from taskrl.tasks.metaworld.demos import (
    Demo,
    check_scripted_policies,
    policy_class_name,
    run_demo,
    scripted_policy,
)
from taskrl.tasks.metaworld.evaluation import (
    EpisodeRecord,
    MetaLearningAdapter,
    run_episodes,
    summarize,
)
from taskrl.tasks.metaworld.instruction import InstructionEpisodeEnv

REACH = "reach-v3"


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("ML10", seed=0)


def short_bench(max_path_length: int, names=(REACH,)):
    """A fresh benchmark object (own envs; Meta-World's goals are cached) with short trials."""
    b = load_benchmark("ML10", seed=0)
    for name in names:
        b.trial_env(name).max_path_length = max_path_length
    return b


class FakeEncoder:
    dim = 8

    def encode(self, words):
        return np.asarray([[len(w)] * self.dim for w in words], np.float32)


def scripted_act(env: InstructionEpisodeEnv, policy):
    """Act like the scripted policy, giving it the (hidden) goal: a trial that succeeds."""

    def act(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs[:39], np.float64).copy()
        o[GOAL_SLICE] = env._goal
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return policy.get_action(o)

    return act


# ---------------------------------------------------------------- benchmark


def test_splits_task_ids_and_goals(bench):
    assert len(bench.classes["train"]) == 10 and len(bench.classes["test"]) == 5
    assert bench.num_tasks == 15
    assert all(len(bench.tasks["train"][n]) == 50 for n in bench.classes["train"])
    ids = [bench.task_id(n) for n in bench.task_names]
    assert ids == list(range(15))
    again = load_benchmark("ML10", seed=0)
    assert again.task_names == bench.task_names  # stable ids
    assert np.array_equal(
        task_rand_vec(again.tasks["test"]["lever-pull-v3"][7]),
        task_rand_vec(bench.tasks["test"]["lever-pull-v3"][7]),
    )


@pytest.mark.slow
def test_task_lists_on_disk_are_the_ones_metaworld_builds(tmp_path, monkeypatch):
    """A cache miss (the shipped lists hidden) builds with Meta-World and writes the file; the
    build is, byte for byte, the shipped list; a hit reads it without calling Meta-World and
    gives the same classes and tasks; a damaged file is a miss."""
    import metaworld

    from taskrl.tasks.metaworld import benchmark as mwb

    shipped = mwb._read_tasks(mwb.shipped_tasks_path("ML10", 0))
    assert shipped is not None
    monkeypatch.setenv("TASKRL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(mwb, "SHIPPED_TASKS_DIR", tmp_path / "not-shipped")
    mwb._metaworld_benchmark.cache_clear()
    built = load_benchmark("ML10", seed=0)
    path = mwb.tasks_cache_path("ML10", 0)
    assert path.is_relative_to(tmp_path) and path.exists()
    for split in ("train", "test"):  # what ships is what the installed Meta-World builds
        assert [(t.env_name, t.data) for t in shipped[split]] == [
            (t.env_name, t.data) for ts in built.tasks[split].values() for t in ts]

    def no_build(*args, **kwargs):
        raise AssertionError("Meta-World was asked to build a cached benchmark")

    mwb._metaworld_benchmark.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(metaworld, "ML10", no_build)
        read = load_benchmark("ML10", seed=0)
    assert read.classes == built.classes and read.task_names == built.task_names
    assert read.env_classes == built.env_classes
    for split in ("train", "test"):
        for name, tasks in built.tasks[split].items():
            assert [(t.env_name, t.data) for t in read.tasks[split][name]] == [
                (t.env_name, t.data) for t in tasks]
    assert read.trial_env(REACH if REACH in read.classes["train"] else read.classes["train"][0])

    # a damaged or foreign file reads as a miss (then the benchmark is built and written again,
    # the path taken above)
    assert json.loads(path.read_text())["train"][0]["env_name"] == built.classes["train"][0]
    for damaged in ("{not json", '{"train": [{"env_name": "reach-v3"}]}', "[]"):
        path.write_text(damaged)
        assert mwb._read_tasks(path) is None
    mwb._metaworld_benchmark.cache_clear()


def test_a_new_machine_reads_the_shipped_task_lists(tmp_path, monkeypatch):
    """With an empty cache dir, ML10 / ML45 of seed 0 come from the lists in the package:
    Meta-World is never asked to build them (≈ 50 s for both on the project machine)."""
    import metaworld

    from taskrl.tasks.metaworld import benchmark as mwb

    def no_build(*args, **kwargs):
        raise AssertionError("Meta-World was asked to build a shipped benchmark")

    monkeypatch.setenv("TASKRL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(metaworld, "ML10", no_build)
    monkeypatch.setattr(metaworld, "ML45", no_build)
    mwb._metaworld_benchmark.cache_clear()
    try:
        for name, n_train in (("ML10", 10), ("ML45", 45)):
            assert mwb.shipped_tasks_path(name, 0).exists()
            bench = load_benchmark(name, seed=0)
            assert len(bench.classes["train"]) == n_train
            assert all(len(ts) == 50 for ts in bench.tasks["train"].values())
        assert not mwb.shipped_tasks_path("ML10", 3).exists()  # other seeds are built
    finally:
        mwb._metaworld_benchmark.cache_clear()


def test_goal_observable_copy_has_the_same_goal(bench):
    task = bench.tasks["train"]["push-v3"][11]
    trial, demo = bench.trial_env("push-v3"), bench.demo_env("push-v3")
    trial.set_task(task)
    demo.set_task(goal_observable_task(task))
    o_hidden, _ = trial.reset()
    o_obs, _ = demo.reset()
    assert np.array_equal(trial._last_rand_vec, demo._last_rand_vec)
    assert np.all(o_hidden[GOAL_SLICE] == 0.0)
    assert np.allclose(o_obs[GOAL_SLICE], trial._target_pos)
    assert np.allclose(o_obs[GOAL_SLICE][:2], task_rand_vec(task)[-3:-1])  # push sets its own z
    assert np.array_equal(o_obs[:36], o_hidden[:36])  # same object start


def test_every_task_has_a_scripted_policy():
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    assert policy_class_name("peg-insert-side-v3") == "SawyerPegInsertionSideV3Policy"
    for name in ALL_V3_ENVIRONMENTS:
        scripted_policy(name)


# ---------------------------------------------------------------- demonstrations


def test_demo_keeps_every_kth_frame_and_hides_goal(bench):
    task = bench.tasks["train"][REACH][0]
    env, pol = bench.demo_env(REACH), scripted_policy(REACH)
    full = run_demo(env, task, pol, every=1, show_goal=True)
    five = run_demo(env, task, pol, every=5)
    assert full.success and five.success and full.steps == five.steps
    assert full.frames.shape == (full.steps + 1, 39)
    keep = list(range(0, full.steps + 1, 5))
    if keep[-1] != full.steps:
        keep.append(full.steps)
    expected = full.frames[keep].copy()
    expected[:, GOAL_SLICE] = 0.0
    assert np.array_equal(five.frames, expected)
    assert np.any(full.frames[:, GOAL_SLICE] != 0)
    again = run_demo(env, task, pol, every=5)
    assert np.array_equal(again.frames, five.frames)  # deterministic → cached per goal


def test_check_scripted_policies_reports(bench):
    report = check_scripted_policies(bench, n_episodes=1, seed=0, splits=("test",))
    assert set(report.per_task) == set(bench.classes["test"])
    assert all(s.episodes == 1 for s in report.per_task.values())
    assert set(report.failing_tasks) <= set(report.per_task)
    assert "failing" in report.summary()


def test_failed_demo_is_retried_with_another_goal(bench, monkeypatch):
    env = InstructionEpisodeEnv(bench, task=REACH, seed=0)
    real = env._demo
    calls = []

    def flaky(name, index):
        calls.append(index)
        demo = real(name, index)
        if len(calls) == 1:
            return Demo(demo.frames, False, demo.steps, None)
        return demo

    monkeypatch.setattr(env, "_demo", flaky)
    with pytest.warns(RuntimeWarning, match="scripted policy failed"):
        _, info = env.reset(seed=3)
    assert info["demo_retries"] == 1 and env.demo_failures == {REACH: 1}
    assert calls[0] != calls[1] and env._task_index == calls[1]  # another goal was drawn


# ---------------------------------------------------------------- episodes


@pytest.fixture(scope="module")
def short_env():
    """Reach-bound demo env with 150-step trials (75 agent steps)."""
    return InstructionEpisodeEnv(short_bench(150), task=REACH, seed=0, prev_action=True)


def test_phase_sequence_fail_then_succeed(short_env):
    env = short_env
    obs, info = env.reset(seed=0, options={"task_index": 2})
    s = env.obs_slices
    assert info["phase"] == "instruction" and obs[s["phase"]][0] == 1.0
    demo = env._demo(REACH, 2)
    act_success = scripted_act(env, scripted_policy(REACH))
    phases, ends, rewards = [info["phase"]], [], []
    shown = [obs[s["env"]].copy()]
    trial_steps = 0
    path_before = None
    terminated = False
    while not terminated:
        in_trial = info["phase"] == "trial"
        failing = len(ends) == 0  # first trial: zero actions → fail
        if in_trial:
            action = np.zeros(4) if failing else act_success(obs)
        else:
            action = np.random.default_rng(len(phases)).uniform(-1, 1, 4)  # ignored
            path_before = env._trial_env.curr_path_length
        obs, r, terminated, truncated, info = env.step(action)
        assert not truncated
        if not in_trial:
            assert r == 0.0 and env._trial_env.curr_path_length in (path_before, 0)
        else:
            trial_steps += 1
            rewards.append(r)
        phases.append(info["phase"])
        if info["phase"] == "instruction" and not ends and not info.get("trial_end"):
            shown.append(obs[s["env"]].copy())
        if info.get("trial_end"):
            ends.append(info)
            assert obs[s["prev_action"]].tolist() == [0.0] * 4 or terminated
    assert np.array_equal(np.array(shown), demo.frames)
    assert [e["trial_success"] for e in ends] == [False, True, True]
    assert [e["finished_trial"] for e in ends] == [0, 1, 2]
    assert ends[0]["trial_steps_to_success"] == env.trial_length == 75
    assert 0 < ends[1]["trial_steps_to_success"] < 75
    assert ends[-1]["episode_successes"].tolist() == [False, True, True]
    # Figure 4.1: instruction, failed trial, instruction, trial, (success) trial
    runs = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert runs == ["instruction", "trial", "instruction", "trial"]
    assert trial_steps == 3 * 75
    assert len(phases) == 2 * len(demo.frames) + 3 * 75 + 1


def test_obs_flags_time_and_prev_action(short_env):
    env = short_env
    s = env.obs_slices
    obs, _ = env.reset(seed=0, options={"task_index": 2})
    while env.phase == "instruction":
        assert obs[s["phase"]][0] == 1 and obs[s["time"]][0] == 0 and obs[s["success"]][0] == 0
        assert not obs[s["prev_action"]].any()
        obs, *_ = env.step(np.ones(4))
    act = scripted_act(env, scripted_policy(REACH))
    assert obs[s["phase"]][0] == 0 and obs[s["time"]][0] == 0
    assert np.all(obs[s["env"]][GOAL_SLICE] == 0)
    seen_success = False
    for k in range(1, 75):
        a = np.clip(act(obs) * 3.0, -5, 5)  # out-of-range actions are clipped
        obs, _, _, _, info = env.step(a)
        assert obs[s["time"]][0] == pytest.approx(k / 75)
        assert np.array_equal(obs[s["prev_action"]], np.clip(a, -1, 1).astype(np.float32))
        seen_success = seen_success or info["success"]
        assert obs[s["success"]][0] == float(seen_success)
    assert seen_success


def test_time_in_episode_and_rewards_only_layout():
    b = short_bench(20)
    env = InstructionEpisodeEnv(b, mode="rewards", task=REACH, n_trials=2, time_feature="episode")
    assert env.obs_dim == 42 and "prev_reward" in env.obs_slices and "success" not in env.obs_slices
    s = env.obs_slices
    obs, info = env.reset(seed=1)
    assert info["phase"] == "trial" and obs[s["prev_reward"]][0] == 0.0
    n, terminated = 0, False
    while not terminated:
        obs, r, terminated, _, info = env.step(env.action_space.sample())
        n += 1
        assert info["phase"] == "trial" and obs[s["phase"]][0] == 0.0
        assert obs[s["prev_reward"]][0] == np.float32(r)
        if not terminated:
            assert obs[s["time"]][0] == pytest.approx(n / 20)
    assert n == 2 * 10  # no instruction phase; 20 env steps / action repeat 2 per trial
    assert len(info["episode_successes"]) == 2


def test_language_mode_with_fake_encoder():
    from taskrl.tasks.metaworld.language import encode_instruction

    b = short_bench(20)
    env = InstructionEpisodeEnv(b, mode="language", task=REACH, encoder=FakeEncoder(), n_trials=1)
    s = env.obs_slices
    assert env.obs_dim == 39 + 8 + 3 and s["instruction"] == slice(39, 47)
    obs, _ = env.reset(seed=5)
    rows = [obs[s["instruction"]].copy()]
    while env.phase == "instruction":
        assert not obs[s["env"]].any()
        obs, r, *_ = env.step(np.ones(4))
        assert r == 0.0
        if env.phase == "instruction":
            rows.append(obs[s["instruction"]].copy())
    assert not obs[s["instruction"]].any()  # zeros in the trial
    rows = np.array(rows)
    goal_rows = np.flatnonzero(np.all(rows[:, 3:] == 0, axis=1) & np.any(rows[:, :3] != 0, axis=1))
    assert len(goal_rows) >= 1  # every reach sentence contains goal_pos
    assert np.allclose(rows[goal_rows[0], :3], env._goal)
    assert encode_instruction(["reach"], env._goal, FakeEncoder()).shape == (1, 8)


def test_check_env():
    from gymnasium.utils.env_checker import check_env

    env = InstructionEpisodeEnv(short_bench(20), task=REACH, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)


def test_state_round_trip_is_bit_exact():
    from taskrl.rollout.env_state import get_env_state, set_env_state

    def make():
        return InstructionEpisodeEnv(short_bench(100), task=REACH, prev_action=True)

    env = make()
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(15):  # into the first trial
        env.step(rng.uniform(-1, 1, 4))
    for _stop in range(2):  # mid-trial, then mid-instruction (after the failed trial)
        array, meta = get_env_state(env)
        actions = rng.uniform(-1, 1, (25, 4))
        ref = [env.step(a) for a in actions]
        other = make()
        set_env_state(other, array, meta)
        again = [other.step(a) for a in actions]
        for (o1, r1, t1, _, i1), (o2, r2, t2, _, i2) in zip(ref, again, strict=True):
            assert np.array_equal(o1, o2) and r1 == r2 and t1 == t2
            assert i1["phase"] == i2["phase"] and i1["success"] == i2["success"]
        while env.phase != "instruction":
            env.step(np.zeros(4))


def test_registry_names():
    from taskrl.tasks.registry import make_env

    env = make_env("ML10:mode=rewards,split=test,n_trials=2,prev_action=1")
    assert isinstance(env, InstructionEpisodeEnv)
    assert env.split == "test" and env.n_trials == 2 and env.use_prev_action
    assert env.num_tasks == 15 and env.obs_dim == 39 + 3 + 4


# ---------------------------------------------------------------- evaluation


def test_summarize_metrics():
    recs = [
        EpisodeRecord("a", 0, (True, False, True), (10, 250, 30)),
        EpisodeRecord("b", 1, (False, False, True), (250, 250, 50)),
    ]
    m = summarize(recs, prefix="test/")
    assert m["test/success"] == pytest.approx(0.5)
    assert m["test/success/trial_0"] == 0.5 and m["test/success/trial_2"] == 1.0
    assert m["test/steps_to_success/trial_2"] == 40.0
    assert m["test/success/a"] == pytest.approx(2 / 3)


def test_run_episodes_records():
    env = InstructionEpisodeEnv(short_bench(20), task=REACH, n_trials=2)
    recs = run_episodes(env, lambda o: np.zeros((1, 4)), goals_per_task=2)
    assert len(recs) == 2 and all(len(r.successes) == 2 for r in recs)
    assert all(r.task_name == REACH for r in recs)


def test_metalearning_adapter_runs_metaworld_protocol(bench):
    import metaworld
    from metaworld.evaluation import metalearning_evaluation

    from taskrl.tasks.metaworld.benchmark import _metaworld_benchmark

    envs = metaworld._make_ml_envs_inner(
        _metaworld_benchmark("ML10", 0), meta_batch_size=5, split="test", seed=0,
        max_episode_steps=10, terminate_on_success=True, task_select="pseudorandom",
    )

    class Agent:
        def __init__(self):
            self.instruction_rows = 0
            self.resets = 0

        def reset(self, mask):
            self.resets += 1

        def act(self, obs, active):
            assert obs.shape == (5, template.obs_dim)
            self.instruction_rows += int((obs[active, template.obs_slices["phase"]] == 1).sum())
            return np.zeros((5, 4))

    template = InstructionEpisodeEnv(bench, split="test")
    agent = Agent()
    adapter = MetaLearningAdapter(agent, envs, template)
    success, _, per_task = metalearning_evaluation(
        adapter, envs, num_evals=1, adaptation_episodes=1, evaluation_episodes=1
    )
    assert set(per_task) == set(bench.classes["test"]) and 0.0 <= success <= 1.0
    assert agent.instruction_rows > 0  # demonstrations were shown before the trials
    envs.close()

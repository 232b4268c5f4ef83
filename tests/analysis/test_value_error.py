"""`taskrl value-error`: the critic's error on the tasks a relabeler chooses. On the Tradeoff
family (tests/analysis/tradeoff.py) the optimal value is known in closed form, so the Monte-Carlo
value, the bias and the winner's curse of advantage relabeling are checked against hand-computed
numbers; then the command on a trained run (files, read-only)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from tradeoff import GAMMA, H, Tradeoff, exact_value, scripted_policy, tree

from taskrl.analysis.fidelity import candidate_rng, rollout_tasks
from taskrl.analysis.value_error import OWN, mc_values, value_error, value_error_markdown
from taskrl.cli import main
from taskrl.errors import TaskRLError
from taskrl.outputs import default_out
from taskrl.relabel import RelabelContext
from taskrl.relabel.base import candidate_tasks

N, K, SEED = 120, 40, 11


def optimal_act(obs, z, deterministic):
    return scripted_policy(obs, z)


def noisy_value(s, z):
    """V* plus an error that depends on the task alone (|ε| ≤ 0.3): what a critic that has
    not converged looks like to the argmax over candidates."""
    return exact_value(s, z) + 0.3 * np.sin(37.0 * z[:, 0].astype(np.float64))


@pytest.fixture(scope="module")
def trajectories():
    fam = Tradeoff()
    tasks = fam.sample_tasks(np.random.default_rng(SEED), N)
    return fam, rollout_tasks(Tradeoff, scripted_policy, tasks, seed=SEED, n_envs=32)


def test_mc_value_of_the_optimal_policy_is_the_closed_form_value():
    z = np.array([[0.6], [1.0], [1.4]], np.float32)
    v, se, starts = mc_values(Tradeoff, optimal_act, z, [1, 2, 3], GAMMA, n_rollouts=3)
    np.testing.assert_allclose(v, exact_value(np.zeros((3, 1)), z), rtol=1e-5)
    np.testing.assert_allclose(se, 0.0, atol=1e-9)  # a deterministic policy: no spread
    assert starts.shape == (3, 3, 1) and np.all(starts == 0)


def test_mc_value_takes_the_deterministic_action_first_only():
    # π_det = a*, the stochastic policy acts 0 (reward 0): the return is the first step's.
    def act(obs, z, deterministic):
        return scripted_policy(obs, z) if deterministic else np.zeros((len(obs), 1), np.float32)

    z = np.array([[0.7], [1.2]], np.float32)
    v, _, _ = mc_values(Tradeoff, act, z, [5, 6], GAMMA, n_rollouts=2)
    th = z[:, 0].astype(np.float64)
    np.testing.assert_allclose(v, np.cos(th) ** 2 / (4 * np.sin(th)), rtol=1e-5)


def test_mc_value_adds_the_soft_bonus_from_the_second_step():
    z = np.array([[0.8], [1.3]], np.float32)
    v, _, _ = mc_values(Tradeoff, optimal_act, z, [1, 2], GAMMA, n_rollouts=2,
                        bonus=lambda o, t, a: np.full(len(o), 0.5))
    soft = 0.5 * sum(GAMMA**t for t in range(1, H))
    np.testing.assert_allclose(v, exact_value(np.zeros((2, 1)), z) + soft, rtol=1e-5)


def test_an_exact_critic_has_no_bias_on_any_row(trajectories):
    fam, trajs = trajectories
    res = value_error(fam, trajs, [SEED + j for j in range(N)], GAMMA, exact_value,
                      optimal_act, Tradeoff, k=K, n_rollouts=1, seed=SEED)
    assert list(res["strategies"]) == ["advantage", "random", OWN]
    assert res["s0_max_abs_diff"] == 0.0
    for row in res["strategies"].values():
        assert abs(row["bias_mean"]) < 1e-5
        assert row["advantage_hat_mean"] == pytest.approx(row["advantage_mc_mean"], abs=1e-5)
    # The trajectory is optimal for its own z: advantage 0 there, < 0 for other tasks.
    assert abs(res["strategies"][OWN]["advantage_mc_mean"]) < 1e-5
    assert res["strategies"]["random"]["advantage_mc_mean"] < -0.01


def test_a_noisy_critic_shows_the_winners_curse_on_advantage_only(trajectories):
    fam, trajs = trajectories
    res = value_error(fam, trajs, [SEED + j for j in range(N)], GAMMA, noisy_value,
                      optimal_act, Tradeoff, k=K, n_rollouts=1, seed=SEED)
    # By hand: advantage keeps argmax_v R(τ|v) − V*(v) − ε(v); its bias is ε of that v.
    eps_chosen, eps_random = [], []
    for j, t in enumerate(trajs):
        ctx = RelabelContext(fam, GAMMA, candidate_rng(SEED, j), own_candidate=False)
        th = candidate_tasks(t, ctx, K)[:, 0].astype(np.float64)
        x = 0.5 / math.tan(float(t.z[0]))
        s = sum(GAMMA**k for k in range(H))
        score = s * (np.cos(th) * x - np.sin(th) * x * x) - noisy_value(
            np.zeros((K, 1)), th[:, None])
        eps_chosen.append(0.3 * math.sin(37.0 * th[int(np.argmax(score))]))
        eps_random.append(0.3 * math.sin(37.0 * th[0]))  # random (m = 1) keeps the first draw
    st = res["strategies"]
    assert st["advantage"]["bias_mean"] == pytest.approx(np.mean(eps_chosen), abs=1e-4)
    assert st["random"]["bias_mean"] == pytest.approx(np.mean(eps_random), abs=1e-4)
    # Selecting on R − V̂ picks underestimated values: a clearly negative bias, and an
    # estimated advantage above the Monte-Carlo one by as much; the random pick is unbiased.
    assert st["advantage"]["bias_mean"] < -0.15
    assert abs(st["random"]["bias_mean"]) < 3 * st["random"]["bias_se"] + 0.02
    assert st["advantage"]["advantage_hat_mean"] - st["advantage"]["advantage_mc_mean"] == \
        pytest.approx(-st["advantage"]["bias_mean"], abs=1e-6)
    md = value_error_markdown(res)
    assert "| advantage |" in md and "| own |" in md


def test_bad_inputs_are_one_line_errors(trajectories):
    fam, trajs = trajectories
    with pytest.raises(TaskRLError, match="one reset seed per trajectory"):
        value_error(fam, trajs, [1], GAMMA, exact_value, optimal_act, Tradeoff, k=K)
    with pytest.raises(TaskRLError, match="n_rollouts >= 1"):
        value_error(fam, trajs, list(range(N)), GAMMA, exact_value, optimal_act, Tradeoff,
                    k=K, n_rollouts=0)
    with pytest.raises(TaskRLError, match="choose one task"):
        value_error(fam, trajs, list(range(N)), GAMMA, exact_value, optimal_act, Tradeoff,
                    strategies=("none",), k=K)


def test_cli_on_a_trained_run_writes_outside_it(gh_run, tmp_path, monkeypatch, capsys):
    before = tree(gh_run)
    monkeypatch.chdir(tmp_path)
    assert main(["value-error", str(gh_run), "--tasks", "6", "--candidates", "5",
                 "--rollouts", "2"]) == 0
    out = tmp_path / default_out([gh_run])
    data = json.loads((out / "value_error.json").read_text())
    assert data["n"] == 6 and data["k"] == 5 and data["n_rollouts"] == 2
    assert data["env"] == "PointReacher" and data["s0_max_abs_diff"] == 0.0
    assert data["soft"] is True  # SAC: V_MC holds its entropy bonus
    assert data["continuation"] == "stochastic"
    assert set(data["strategies"]) == {"advantage", "random", OWN}
    for row in data["strategies"].values():
        assert math.isfinite(row["bias_mean"]) and row["bias_se"] >= 0
    assert "critic's error" in capsys.readouterr().out
    assert tree(gh_run) == before  # read-only
    assert main(["value-error", str(gh_run), "--tasks", "1", "--out", str(tmp_path / "o")]) == 2
    assert ">= 2" in capsys.readouterr().err
    assert main(["value-error", str(gh_run), "--out", str(gh_run / "eval")]) == 2
    assert "never writes there" in capsys.readouterr().err


def test_a_td3_run_is_checked_against_its_deterministic_policy(tmp_path) -> None:
    # TD3's critic is the value of μ (no exploration noise) and has no entropy term.
    from taskrl.analysis.value_error import value_error_of_run
    from taskrl.config import GHConfig
    from taskrl.run import Run

    cfg = GHConfig(env="PointReacher", agent="td3", relabeler="advantage", hidden=(16,),
                   batch_size=16, updates_per_loop=2, warmup_steps=40, total_steps=60,
                   eval_every=60, checkpoint_every=60, n_candidates=8, replay_size=500)
    Run.create(cfg.validate(), tmp_path / "td3").train(progress=False)
    res = value_error_of_run(tmp_path / "td3", n_tasks=4, k=5, n_rollouts=2)
    assert res["agent"] == "td3" and res["continuation"] == "deterministic"
    assert res["soft"] is False and res["s0_max_abs_diff"] == 0.0
    assert all(math.isfinite(r["bias_mean"]) for r in res["strategies"].values())

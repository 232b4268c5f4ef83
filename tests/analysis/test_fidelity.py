"""`taskrl fidelity` (thesis 001 Fig 3.7): a scripted optimal policy on a family where each
strategy's choice is known in closed form, then the command on a trained run (files, read-only).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from tradeoff import GAMMA, H, Tradeoff, exact_value, scripted_policy, tree

from taskrl.analysis.fidelity import (
    NEAREST,
    candidate_rng,
    fidelity_markdown,
    fidelity_png,
    relabel_fidelity,
    reward_terms,
    rollout_tasks,
)
from taskrl.cli import main
from taskrl.errors import TaskRLError
from taskrl.outputs import default_out
from taskrl.relabel import RelabelContext
from taskrl.relabel.base import candidate_tasks

S = sum(GAMMA**k for k in range(H))
N_TASKS, N_CACHE, K, SEED = 200, 10, 60, 5


@pytest.fixture(scope="module")
def result():
    fam = Tradeoff()
    tasks = fam.sample_tasks(np.random.default_rng(SEED), N_CACHE + N_TASKS)
    trajs = rollout_tasks(Tradeoff, scripted_policy, tasks, seed=SEED, n_envs=32)
    res = relabel_fidelity(fam, trajs, GAMMA, value_fn=exact_value, k=K, n_cache=N_CACHE,
                           seed=SEED)
    return fam, trajs, res


def candidates(fam, traj, j):
    ctx = RelabelContext(fam, GAMMA, candidate_rng(SEED, j), own_candidate=False)
    return candidate_tasks(traj, ctx, K)


def test_rollouts_are_the_scripted_optimal_trajectories(result):
    _, trajs, _ = result
    assert len(trajs) == N_CACHE + N_TASKS
    for t in trajs[:20]:
        assert len(t) == H
        np.testing.assert_allclose(t.actions[:, 0], 0.5 / math.tan(float(t.z[0])), rtol=1e-5)
        # Stepped reward = the optimal cos²θ / (4 sin θ) per step.
        th = float(t.z[0])
        np.testing.assert_allclose(t.rewards, math.cos(th) ** 2 / (4 * math.sin(th)), rtol=1e-4)


def test_advantage_with_the_exact_value_picks_the_closed_form_optimum(result):
    # Â(v) = R(τ_z|v) − V*(s0, v) = −S sin θ_v (x − cot θ_v / 2)² ≤ 0 with x = cot θ_z / 2:
    # zero at v = z.
    fam, trajs, res = result
    chosen = np.asarray(res["strategies"]["advantage"]["chosen_z"])[:, 0]
    for j, traj in enumerate(trajs[N_CACHE:]):
        th = candidates(fam, traj, j)[:, 0].astype(np.float64)
        x = 0.5 / math.tan(float(traj.z[0]))
        adv = -S * np.sin(th) * (x - 0.5 / np.tan(th)) ** 2
        assert chosen[j] == pytest.approx(th[np.argmax(adv)], abs=1e-6)
    assert res["strategies"]["advantage"]["terms"]["energy"]["corr"] > 0.97
    assert res["strategies"]["advantage"]["terms"]["progress"]["corr"] > 0.97


def test_max_reward_always_picks_the_largest_progress_weight(result):
    # R(τ_z|v) = S (cos θ_v x − sin θ_v x²) decreases in θ_v for x = cot θ_z / 2 > 0: reward
    # relabeling picks the smallest θ among the candidates whatever z was (Fig 3.7's failure).
    fam, trajs, res = result
    chosen = np.asarray(res["strategies"]["max_reward"]["chosen_z"])[:, 0]
    for j, traj in enumerate(trajs[N_CACHE:]):
        assert chosen[j] == pytest.approx(candidates(fam, traj, j)[:, 0].min(), abs=1e-6)
    corr = res["strategies"]["max_reward"]["terms"]["energy"]["corr"]
    assert corr is None or abs(corr) < 0.3


def test_air_recovers_the_task_and_random_does_not(result):
    _, _, res = result
    st = res["strategies"]
    for term in ("progress", "energy"):
        assert st["air"]["terms"][term]["corr"] > 0.9
        assert abs(st["random"]["terms"][term]["corr"]) < 0.3
    # The nearest candidate is the floor of the distance in term space, trajectory by
    # trajectory, so of its mean too.
    gen = np.asarray(res["generating"]["terms"])

    def dist(s):
        return np.linalg.norm(np.asarray(st[s]["chosen_terms"]) - gen, axis=1)

    for s in ("air", "advantage", "max_reward", "random"):
        assert np.all(dist(NEAREST) <= dist(s) + 1e-9)
    # The scripted trajectory is the best possible for its own θ: a candidate near θ beats
    # all N cached ones, so AIR's pick sits at (or next to) the top percentile.
    assert st["air"]["diagnostics"]["air_chosen_percentile"] > 0.95
    assert st["air"]["diagnostics"]["air_cache_size"] == N_CACHE
    # The own z is never a candidate (its stream is not the one that drew the tasks).
    for s in ("air", "advantage", "max_reward", "random"):
        assert st[s]["diagnostics"]["own_task_share"] == 0.0


def test_same_candidates_for_every_strategy_and_nearest_is_nearest(result):
    fam, trajs, res = result
    near = np.asarray(res["strategies"][NEAREST]["chosen_z"])[:, 0]
    for j in (0, 7, 199):
        th = candidates(fam, trajs[N_CACHE + j], j)[:, 0]
        for s in ("air", "advantage", "max_reward"):
            assert np.any(np.isclose(th, res["strategies"][s]["chosen_z"][j][0], atol=1e-7))
        w, w0 = np.stack([np.cos(th), np.sin(th)], 1), np.cos(trajs[N_CACHE + j].z[0])
        d = np.linalg.norm(w - [w0, np.sin(trajs[N_CACHE + j].z[0])], axis=1)
        assert near[j] == pytest.approx(th[np.argmin(d)], abs=1e-7)


def test_markdown_png_and_terms(result, tmp_path):
    fam, _, res = result
    names, fn = reward_terms(fam)
    assert names == ["progress", "energy"]
    np.testing.assert_allclose(fn(np.array([[0.5]])), [[math.cos(0.5), math.sin(0.5)]])
    md = fidelity_markdown(res)
    assert "| air |" in md and "| strategy | progress | energy |" in md
    png = fidelity_png(res, tmp_path / "f.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_are_one_line_errors(result):
    fam, trajs, _ = result
    with pytest.raises(TaskRLError, match="choose one task"):
        relabel_fidelity(fam, trajs, GAMMA, strategies=("her",), k=5)
    with pytest.raises(TaskRLError, match="none to measure"):
        relabel_fidelity(fam, trajs[:3], GAMMA, k=5, n_cache=3)
    with pytest.raises(TaskRLError, match="value function"):
        relabel_fidelity(fam, trajs, GAMMA, strategies=("advantage",), k=5)


# ---------------------------------------------------------------------------------------
# the command on a trained run (the gh_run fixture: tests/analysis/conftest.py)
# ---------------------------------------------------------------------------------------
def test_cli_writes_results_outside_the_run_dir(gh_run, tmp_path, monkeypatch, capsys):
    before = tree(gh_run)
    monkeypatch.chdir(tmp_path)
    assert main(["fidelity", str(gh_run), "--tasks", "12", "--candidates", "9", "--cache",
                 "3"]) == 0
    out = tmp_path / default_out([gh_run])
    data = json.loads((out / "fidelity.json").read_text())
    assert data["n"] == 12 and data["k"] == 9 and data["n_cache"] == 3
    assert data["terms"] == ["goal", "energy", "safety"]  # PointReacher.reward_term_names
    assert set(data["strategies"]) == {"air", "advantage", "max_reward", "random", NEAREST}
    assert (out / "fidelity.png").is_file() and (out / "fidelity.md").is_file()
    assert "Relabeling fidelity" in capsys.readouterr().out
    assert tree(gh_run) == before  # read-only


def test_cli_errors(gh_run, tmp_path, capsys):
    assert main(["fidelity", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    assert main(["fidelity", str(gh_run), "--out", str(gh_run / "eval")]) == 2
    assert "never writes there" in capsys.readouterr().err
    assert main(["fidelity", str(gh_run), "--strategies", "her", "--tasks", "3",
                 "--out", str(tmp_path / "o")]) == 2
    assert "choose one task" in capsys.readouterr().err

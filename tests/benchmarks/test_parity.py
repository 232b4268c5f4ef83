"""benchmarks/parity.py without training: the SB3 settings mapping and the run plan."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import parity


def test_sb3_ppo_gets_the_presets_settings() -> None:
    from taskrl.presets import PRESETS

    if "ppo-hopper" not in PRESETS:
        pytest.skip("preset ppo-hopper not there yet")
    cfg = parity.taskrl_config("ppo-hopper", [])
    kw, wrap, _ = parity.sb3_settings("ppo", cfg)
    assert kw["n_steps"] == cfg.rollout_length and wrap["n_envs"] == cfg.n_envs
    assert kw["gamma"] == cfg.gamma and kw["gae_lambda"] == cfg.gae_lambda
    assert kw["clip_range"] == cfg.clip_eps and kw["learning_rate"] == cfg.lr
    assert kw["n_epochs"] == cfg.n_epochs
    assert kw["batch_size"] == (cfg.minibatch_size or cfg.n_envs * cfg.rollout_length
                                // cfg.n_minibatches)
    assert kw["policy_kwargs"]["net_arch"] == {"pi": list(cfg.policy_hidden),
                                               "vf": list(cfg.value_hidden)}
    assert wrap["normalize_obs"] == cfg.normalize_obs
    # SB3's vf_coef weighs E[(V − R)²], taskrl's value_coef ½ E[(V − R)²]; the preset is SB3's
    # default vf_coef 0.5 in taskrl's form
    assert kw["vf_coef"] == cfg.value_coef / 2 == 0.5


def test_plan_shares_the_ppo_run_of_two_pairs(tmp_path: Path) -> None:
    pairs = [parity.PAIRS["ppo-hopper"], parity.PAIRS["vmpo-hopper"]]
    runs, per_pair = parity.plan_runs(pairs, {"ppo-hopper": 1000, "vmpo-hopper": 1000},
                                      [0, 1], tmp_path)
    # ppo-hopper and sb3 per seed, plus vmpo-hopper per seed; the PPO peer run is shared
    assert len(runs) == 6
    assert per_pair["vmpo-hopper"][0][1] == per_pair["ppo-hopper"][0][0]
    assert [runs[a].seed for a, _ in per_pair["ppo-hopper"]] == [0, 1]
    # a different budget is a different run
    runs, _ = parity.plan_runs(pairs, {"ppo-hopper": 1000, "vmpo-hopper": 2000}, [0], tmp_path)
    assert len(runs) == 4


def _finish(spec: parity.RunSpec, final: float, wall: float,
            learner_rows: tuple[dict[str, float], ...] = ()) -> None:
    spec.run_dir.mkdir(parents=True)
    rows = [{"env_steps": 0, "eval_return": 0.0}, *learner_rows,
            {"env_steps": spec.steps, "eval_return": final}]
    (spec.run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (spec.run_dir / "wall.json").write_text(json.dumps({"wall_s": wall}))


def test_runs_of_the_results_file_stand_in_for_missing_dirs_with_their_partner(
        tmp_path: Path) -> None:
    """A 3-seed comparison spread over machines: seed 0's finished runs, summarised in the
    results file, stand in for their missing dirs; a kept run whose partner has to be trained
    is trained again with it; a file of other evaluation settings is not used."""
    pair = parity.PAIRS["vmpo-invertedpendulum"]
    budgets = {pair.name: 1000}
    old_runs, old_pairs = parity.plan_runs([pair], budgets, [0], tmp_path / "old")
    for key, spec in old_runs.items():
        _finish(spec, 500.0 if "vmpo" in key else 900.0, 10.0)
    previous = {"evals": 10, "eval_episodes": 5,
                "meta": {"date": "2026-12-16", "git_commit": "abc1234", "machine": {"cpu": "X"}},
                "pairs": {pair.name: {
                    "runs": [parity.run_summary(old_runs[a]) for a, _ in old_pairs[pair.name]],
                    "peer_runs": [parity.run_summary(old_runs[b])
                                  for _, b in old_pairs[pair.name]]}}}
    kept = parity.kept_runs(previous, 10, 5)
    assert set(kept) == set(old_runs) and kept[next(iter(kept))]["kept_from"]["cpu"] == "X"
    assert parity.kept_runs(previous, 10, 3) == {}  # other evaluation episodes
    # a row the file carried from an older file: its runs were trained there
    older = {"date": "2026-12-10", "git_commit": "0ld0000", "cpu": "Y"}
    carried = {**previous, "pairs": {pair.name: {**previous["pairs"][pair.name],
                                                 "carried_from": older}}}
    assert all(r["kept_from"] == older for r in parity.kept_runs(carried, 10, 5).values())
    runs, per_pair = parity.plan_runs([pair], budgets, [0, 1], tmp_path / "new")
    use = parity.usable_kept(runs, per_pair, kept)
    assert set(use) == set(old_runs)  # seed 0 kept; seed 1 has nothing to keep
    trials, _ = parity.make_trials(runs, 10, 5, 1, use)
    assert sorted(t.name for t in trials) == sorted(k for k in runs if k.endswith("seed1"))
    # seed 0's PPO run is kept but its V-MPO partner's summary is gone: both train again
    ppo0 = next(k for k in old_runs if "vmpo" not in k)
    assert parity.usable_kept(runs, per_pair, {ppo0: kept[ppo0]}) == {}
    for key in runs:
        if key.endswith("seed1"):
            _finish(runs[key], 700.0 if "vmpo" in key else 1000.0, 20.0)
    rows = parity.summarise([pair], runs, per_pair, 1, {}, use)[pair.name]
    assert rows["final_eval_return_mean"] == pytest.approx(600.0)  # (500 kept + 700 new) / 2
    assert rows["peer_final_eval_return_mean"] == pytest.approx(950.0)
    assert rows["runs"][0]["kept_from"]["date"] == "2026-12-16"
    assert "kept_from" not in rows["runs"][1]
    res = {"seeds": [0, 1], "eval_episodes": 5, "jobs": 1, "backend": "local",
           "pairs": {pair.name: rows}}
    assert "2026-12-16 (commit abc1234, X)" in parity.markdown(res)


def test_a_run_of_other_settings_is_not_kept(tmp_path: Path) -> None:
    """Kept runs (in the results file or finished here) must have been trained with the settings
    the run would get now: a changed preset (here a different eval schedule) trains again."""
    pair = parity.PAIRS["vmpo-invertedpendulum"]
    budgets = {pair.name: 1000}
    runs, per_pair = parity.plan_runs([pair], budgets, [0], tmp_path / "runs")
    now = parity.attach_digests(runs, 10, 5)
    other = parity.attach_digests(runs, 4, 5)
    key = next(iter(runs))
    assert now[key].digest and now[key].digest != other[key].digest
    assert now[key].digest == parity.attach_digests(runs, 10, 5)[key].digest  # deterministic
    for spec in other.values():
        _finish(spec, 100.0, 1.0)
        (spec.run_dir / parity.DIGEST_FILE).write_text(spec.digest)
    assert all(parity.finished(s) for s in other.values())
    assert not any(parity.finished(s) for s in now.values())  # finished with other settings
    summaries = {k: parity.run_summary(s) for k, s in other.items()}
    for spec in other.values():
        (spec.run_dir / "wall.json").unlink()  # not finished here: only the summaries remain
    assert parity.usable_kept(now, per_pair, summaries) == {}
    assert set(parity.usable_kept(other, per_pair, summaries)) == set(runs)
    legacy = {k: {key: v for key, v in s.items() if key != "config_digest"}
              for k, s in summaries.items()}
    assert parity.usable_kept(other, per_pair, legacy) == {}  # no digest: not checkable


def test_pairs_not_run_keep_their_rows(tmp_path: Path) -> None:
    previous = {"meta": {"date": "2026-12-16", "git_commit": "abc", "machine": {"cpu": "X"}},
                "pairs": {"sac-halfcheetah": {"runs": [], "peer_runs": []},
                          "ppo-hopper": {"runs": [], "peer_runs": []},
                          "gone-pair": {"runs": [], "peer_runs": []}}}
    out = parity.carried_over(previous, ["ppo-hopper"], parity.PAIRS)
    assert set(out) == {"sac-halfcheetah"}
    assert out["sac-halfcheetah"]["carried_from"]["date"] == "2026-12-16"
    again = parity.carried_over({"meta": {"date": "2026-12-22"}, "pairs": out}, [], parity.PAIRS)
    assert again["sac-halfcheetah"]["carried_from"]["date"] == "2026-12-16"
    assert parity.carried_over(None, [], parity.PAIRS) == {}


def test_a_vmpo_row_reports_its_kl_bounds_after_the_first_tenth(tmp_path: Path) -> None:
    """``kl_sigma_over_eps``: each V-MPO run's mean KL_Σ / ε_Σ over its learner rows after 10 %
    of the budget (the row at 5 % is skipped), then the mean over seeds; ≤ 2 counts as held."""
    pair = parity.PAIRS["vmpo-hopper"]
    eps_sigma = parity.taskrl_config("vmpo-hopper", []).eps_alpha_sigma
    eps_mu = parity.taskrl_config("vmpo-hopper", []).eps_alpha_mu
    runs, per_pair = parity.plan_runs([pair], {pair.name: 1000}, [0, 1], tmp_path)
    for key, spec in runs.items():
        learner = ({"env_steps": 50, "kl_cov": 100 * eps_sigma, "kl_mean": eps_mu},
                   {"env_steps": 500, "kl_cov": (1 + spec.seed) * eps_sigma,
                    "kl_mean": 0.5 * eps_mu},
                   {"env_steps": 900, "kl_cov": (2 + spec.seed) * eps_sigma,
                    "kl_mean": 0.5 * eps_mu}) if "vmpo" in key else ()
        _finish(spec, 300.0, 1.0, learner)
    row = parity.summarise([pair], runs, per_pair, 1, {})[pair.name]
    assert [r["kl_sigma_over_eps"] for r in row["runs"]] == pytest.approx([1.5, 2.5])
    assert row["kl_sigma_over_eps"] == pytest.approx(2.0)
    assert row["kl_mu_over_eps"] == pytest.approx(0.5)
    assert row["goal_kl_sigma_over_eps<=2"] is True
    assert row["goal_return_ratio>=0.8"] is True  # equal returns: ratio 1
    assert "kl_sigma_over_eps" not in row["peer_runs"][0]  # PPO has no such bound
    assert "| 2.00 |" in parity.markdown({"seeds": [0, 1], "eval_episodes": 1, "jobs": 1,
                                          "backend": "local", "pairs": {pair.name: row}})

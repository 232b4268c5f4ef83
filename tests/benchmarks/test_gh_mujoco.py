"""``benchmarks/gh_mujoco.py``: every setting in the overrides and the margin in standard errors
by hand (AntDirection's direction metric is tested with the family and both hindsight
trainers: tests/tasks/test_mujoco_families.py, tests/trainers/test_hindsight_vectorized.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import gh_mujoco

from taskrl.report.stats import margin_in_se


def test_the_overrides_write_every_setting_that_differs_from_the_preset():
    assert gh_mujoco.overrides("AntDirection", 450_000, False, quick=False) == [
        "total_steps=450000", "eval_every=45000", "checkpoint_every=150000",
        "replay_size=900000", "own_candidate=false"]
    # the earlier 150k run's settings
    assert gh_mujoco.overrides("AntDirection", 150_000, True, quick=False) == [
        "total_steps=150000", "eval_every=15000", "checkpoint_every=50000",
        "replay_size=300000", "own_candidate=true"]
    # --set comes last, so it wins over the script's own settings
    assert gh_mujoco.overrides("AntDirection", 150_000, False, quick=False,
                               extra=["updates_per_loop=1000", "eval_every=5000"])[-2:] == [
        "updates_per_loop=1000", "eval_every=5000"]


def test_a_set_without_an_equals_sign_is_a_one_line_error(tmp_path: Path):
    with pytest.raises(SystemExit, match="--set takes KEY=VALUE"):
        gh_mujoco.main(["--set", "updates_per_loop", "--root", str(tmp_path), "--out-dir",
                        str(tmp_path)])
    assert not list(tmp_path.iterdir())


def test_margin_in_standard_errors_by_hand():
    # means 3 and 1; sample variances 2 and 2 over 2 and 2: se = √(2/2 + 2/2) = √2
    assert margin_in_se([2.0, 4.0], [0.0, 2.0]) == (2.0, pytest.approx(2.0 / 2.0**0.5))
    assert margin_in_se([2.0], [0.0, 2.0]) == (1.0, None)


@pytest.mark.parametrize("strategies", ["advantage,air", "none,hindsight"])
def test_a_strategy_subset_without_none_or_with_an_unknown_name_is_a_one_line_error(
        strategies: str, tmp_path: Path):
    with pytest.raises(SystemExit, match="--strategies must include none"):
        gh_mujoco.main(["--strategies", strategies, "--root", str(tmp_path), "--out-dir",
                        str(tmp_path)])
    assert not list(tmp_path.iterdir())  # nothing trained, nothing written


def test_her_outside_the_goal_families_is_a_one_line_error(tmp_path: Path):
    with pytest.raises(SystemExit, match="--strategies her needs --families within"):
        gh_mujoco.main(["--families", "Fetch,AntDirection", "--strategies", "none,her",
                        "--root", str(tmp_path), "--out-dir", str(tmp_path)])
    assert not list(tmp_path.iterdir())


def _fake_run(d: Path, strategy: str, seed: int, returns: list[float],
              velocity: list[float] | None = None) -> None:
    import json

    import yaml
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump(
        {"env": "HalfCheetahMultiObjective", "relabeler": strategy, "seed": seed,
         "total_steps": 100 * (len(returns) - 1)}))
    rows = [{"env_steps": 100 * i, "eval_return": r} for i, r in enumerate(returns)]
    for row, v in zip(rows, velocity or [], strict=False):
        row["eval/direction_velocity"] = v
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_summary_mean_over_the_run_and_its_margin_by_hand(tmp_path: Path):
    env = tmp_path / "HalfCheetahMultiObjective"
    none_velocity = ([0.0, 0.1, 0.0], [0.0, 0.3, 0.1])  # peaks 0.1, 0.3; finals 0.0, 0.1
    for seed, curve in enumerate(([0.0, 1.0, 3.0], [0.0, 3.0, 5.0])):  # over the run: 2, 4
        _fake_run(env / "none" / f"seed{seed}", "none", seed, curve,
                  velocity=none_velocity[seed])
    for seed, curve in enumerate(([0.0, 4.0, 4.0], [0.0, 6.0, 6.0])):  # over the run: 4, 6
        _fake_run(env / "air" / f"seed{seed}", "air", seed, curve,
                  velocity=[0.0, 0.5 + seed, 0.1])
    _fake_run(env / "air" / "seed2", "air", 2, [0.0, 0.0, 0.0])  # beyond --seeds 2: left out
    res = gh_mujoco.summarise(tmp_path, ["HalfCheetahMultiObjective"], ["none", "air"], 2,
                              wall_s=1.0, quick=False, settings={})
    air = res["envs"]["HalfCheetahMultiObjective"]["air"]
    assert air["mean_over_run_returns"] == [4.0, 6.0] and air["mean_over_run_mean"] == 5.0
    assert air["direction_velocity_by_eval"] == [[0.0, 0.5, 0.1], [0.0, 1.5, 0.1]]
    assert air["peak_direction_velocity"] == [0.5, 1.5]
    assert air["final_direction_velocity"] == [0.1, 0.1]
    # velocity margins over None: peaks 1.0 against 0.2 (sample variances 0.5 and 0.02, se
    # √0.26); finals 0.1 against 0.05 (variances 0 and 0.005, se 0.05)
    assert air["peak_direction_velocity_margin_vs_none_in_se"] == pytest.approx(0.8 / 0.26**0.5)
    assert air["final_direction_velocity_margin_vs_none_in_se"] == pytest.approx(1.0)
    assert "peak_direction_velocity_margin_vs_none_in_se" not in \
        res["envs"]["HalfCheetahMultiObjective"]["none"]
    # means 5 and 3, sample variances 2 and 2 over 2 seeds each: se √2, margin 2/√2
    assert air["mean_over_run_margin_vs_none_in_se"] == pytest.approx(2.0 / 2.0**0.5)
    # the finals: 5 against 4, the same standard error
    assert air["final_returns"] == [4.0, 6.0]
    assert air["margin_vs_none_in_se"] == pytest.approx(1.0 / 2.0**0.5)
    assert "| air | 5.0 ± 1.0 | +0.7 | 5.0 (+1.4) |" in gh_mujoco.markdown(res)


def test_finished_runs_are_summarised_anew_with_the_earlier_wall_clock(tmp_path: Path):
    import json
    root, out = tmp_path / "runs", tmp_path / "results"
    for s in ("none", "air"):
        for seed in (0, 1):
            _fake_run(root / "HalfCheetahMultiObjective" / s / f"seed{seed}", s, seed,
                      [0.0, 1.0 + seed, 2.0 + seed])
    out.mkdir()
    (out / "x.json").write_text(json.dumps({"wall_clock_s": 123.0, "meta": {
        "command": "python benchmarks/gh_mujoco.py --name x", "date": "d", "git_commit": "c"}}))
    gh_mujoco.main(["--families", "HalfCheetahMultiObjective", "--strategies", "none,air",
                    "--seeds", "2", "--steps", "200", "--root", str(root), "--out-dir", str(out),
                    "--name", "x"])
    res = json.loads((out / "x.json").read_text())
    assert res["wall_clock_s"] == 123.0  # nothing trained: the earlier invocation's
    assert res["summary_of_runs_made_by"] == {
        "command": "python benchmarks/gh_mujoco.py --name x", "date": "d", "git_commit": "c"}
    assert res["envs"]["HalfCheetahMultiObjective"]["air"]["mean_over_run_returns"] == [1.5, 2.5]


def test_a_summary_that_trained_nothing_and_has_no_earlier_file_is_not_timed(tmp_path: Path):
    import json
    root, out = tmp_path / "runs", tmp_path / "results"
    for s in ("none", "air"):
        _fake_run(root / "HalfCheetahMultiObjective" / s / "seed0", s, 0, [0.0, 1.0, 2.0])
    gh_mujoco.main(["--families", "HalfCheetahMultiObjective", "--strategies", "none,air",
                    "--seeds", "1", "--steps", "200", "--root", str(root), "--out-dir", str(out),
                    "--name", "y"])
    res = json.loads((out / "y.json").read_text())
    assert res["wall_clock_s"] is None and res["runs_trained_elsewhere"]
    assert "wall-clock not measured" in (out / "y.md").read_text()


def _real_run_config(d: Path, overrides: list[str]) -> None:
    """A run dir holding only the ``config.yaml`` that ``taskrl train`` would write."""
    import yaml

    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset
    d.mkdir(parents=True)
    config = apply_overrides(get_preset("gh-antdirection-none"), overrides)
    (d / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))


def test_a_shorter_run_with_the_same_settings_is_trained_on_to_the_new_budget(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    short = gh_mujoco.overrides("AntDirection", 150_000, False, quick=False,
                                extra=["updates_per_loop=1000"])
    _real_run_config(tmp_path / "AntDirection" / "none" / "seed0", short)
    queued: list = []
    monkeypatch.setattr(gh_mujoco, "run_queue", lambda trials, jobs: queued.extend(trials))
    # the 450k command with the 150k run's schedule and replay written out: the same run
    same = gh_mujoco.overrides("AntDirection", 450_000, False, quick=False, extra=[
        "updates_per_loop=1000", "eval_every=15000", "checkpoint_every=50000",
        "replay_size=300000"])
    assert gh_mujoco.run_all(tmp_path, ["AntDirection"], ["none"], 1, 1,
                             {"AntDirection": same}) == 1
    assert queued[0].resume and queued[0].overrides == ("total_steps=450000",)
    # the bare 450k command would store 900k transitions and evaluate every 45k: another run
    with pytest.raises(SystemExit, match=r"trained with other settings \(eval_every: 15000 in "
                       r"the run, 45000 asked; checkpoint_every: .*replay_size: 300000"):
        gh_mujoco.run_all(tmp_path, ["AntDirection"], ["none"], 1, 1, {
            "AntDirection": gh_mujoco.overrides("AntDirection", 450_000, False, quick=False,
                                                extra=["updates_per_loop=1000"])})

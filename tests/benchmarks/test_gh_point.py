"""benchmarks/gh_point.py without training: a group's training time and seed axis come from its
run dirs' kept rows and vectorized.json, so a resumed invocation reports them whole; variant
groups (an ablation beside the figure) parse, order and report as their own rows."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import gh_point


def _group(root: Path, rows: dict[str, list[dict]], axis: str | None) -> Path:
    for seed, seed_rows in rows.items():
        d = root / seed
        d.mkdir(parents=True)
        (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in seed_rows))
        if axis:
            (d / "vectorized.json").write_text(json.dumps({"seed_axis": axis, "timed_s": {}}))
    return root


def test_group_time_counts_the_shared_loop_once_and_every_seeds_relabeling(tmp_path) -> None:
    loop = {"time/collect_s": 0.5, "time/update_s": 2.0}
    rows = {"seed0": [{"env_steps": 0}, {"env_steps": 20, **loop, "time/relabel_s": 0.1},
                      {"env_steps": 40, **loop, "time/relabel_s": 0.2}],
            "seed1": [{"env_steps": 0}, {"env_steps": 20, **loop, "time/relabel_s": 0.3},
                      {"env_steps": 40, **loop, "time/relabel_s": 0.4}]}
    group = _group(tmp_path / "air", rows, "vmap")
    assert np.isclose(gh_point.group_train_s(group), 2 * 2.5 + 0.1 + 0.2 + 0.3 + 0.4)
    assert gh_point.seed_axis(group) == "vmap"
    assert gh_point.group_train_s(tmp_path / "missing") == 0.0


def test_a_group_without_the_record_has_no_seed_axis(tmp_path) -> None:
    group = _group(tmp_path / "none", {"seed0": [{"env_steps": 0}]}, None)
    assert gh_point.seed_axis(group) is None
    assert gh_point.group_train_s(group) == 0.0


def test_variant_parsing_and_group_order() -> None:
    name, variant = gh_point.parse_variant("advantage-k10=advantage:n_candidates=10,m=1")
    assert (name, variant) == ("advantage-k10", ("advantage", ["n_candidates=10", "m=1"]))
    groups = gh_point.groups_of("PointReacher", {name: variant, "her-x": ("her", [])})
    assert list(groups) == [*gh_point.STRATEGIES["PointReacher"], "advantage-k10", "her-x"]
    # A variant of a strategy the env lacks (HER on PointTrajectory) is not its group.
    assert "her-x" not in gh_point.groups_of("PointTrajectory", {"her-x": ("her", [])})
    for bad in ("advantage", "x=nope:k=1", "x=air:novalue", "air=air:k=1"):
        with pytest.raises(SystemExit, match="--variant"):
            gh_point.parse_variant(bad)


def _run(d: Path, relabeler: str, seed: int, returns: list[float], **cfg) -> None:
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump(
        {"env": "PointReacher", "relabeler": relabeler, "seed": seed, **cfg}))
    rows = [{"env_steps": 100 * i, "eval_return": r} for i, r in enumerate(returns)]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_a_variant_is_its_own_row_read_from_its_own_dir(tmp_path) -> None:
    env = tmp_path / "PointReacher"
    for seed in (0, 1):
        _run(env / "none" / f"seed{seed}", "none", seed, [-3.0, -2.0, -1.0])
        _run(env / "advantage" / f"seed{seed}", "advantage", seed, [-3.0, -2.5, -2.0 + seed])
        _run(env / "advantage-k10" / f"seed{seed}", "advantage", seed, [-3.0, -1.0, -0.5],
             n_candidates=10)
    groups = {"none": ("none", []), "advantage": ("advantage", []),
              "advantage-k10": ("advantage", ["n_candidates=10"])}
    entry = gh_point.summarise_env(tmp_path, "PointReacher", 2, 1.0, False, None, "cmd", groups)
    rows = entry["strategies"]
    assert list(rows) == ["none", "advantage", "advantage-k10"]
    assert entry["groups_not_trained"] == []
    partial = gh_point.summarise_env(tmp_path, "PointReacher", 2, 1.0, False, None, "cmd",
                                     {**groups, "air": ("air", [])})
    assert list(partial["strategies"]) == list(rows)  # a group without a dir: no row ...
    assert partial["groups_not_trained"] == ["air"]  # ... and named as missing
    assert "Not trained yet: air" in gh_point.markdown({"envs": {"PointReacher": partial}})
    for seed in (0, 1):  # a group that has only its first evaluation: in progress, no row
        _run(env / "air" / f"seed{seed}", "air", seed, [-3.0])
    started = gh_point.summarise_env(tmp_path, "PointReacher", 2, 1.0, False, None, "cmd",
                                     {**groups, "air": ("air", [])})
    assert list(started["strategies"]) == list(rows) and started["groups_not_trained"] == []
    assert started["groups_in_progress"] == {"air": 0}
    assert "air at 0 env steps" in gh_point.markdown({"envs": {"PointReacher": started}})
    assert rows["advantage"]["final_return_mean"] == pytest.approx(-1.5)
    assert rows["advantage-k10"]["final_return_mean"] == pytest.approx(-0.5)
    assert rows["advantage-k10"]["steps_to_reach_none_final"] == 100.0  # −1.0 ≥ None's −1.0
    assert rows["advantage-k10"]["overrides"] == ["n_candidates=10"]
    assert rows["advantage"]["last5_eval_mean"] == pytest.approx(np.mean([-3.0, -2.5, -1.5]))
    assert "overrides" not in rows["advantage"]


def test_groups_whose_dirs_are_gone_keep_their_rows_from_the_results_file(tmp_path) -> None:
    """A new machine has no run dirs: None's row from the results file is kept (marked with its
    date) and is the reference a newly trained group is measured against; a previous entry at
    other settings is not kept."""
    env = tmp_path / "PointReacher"
    for seed in (0, 1):
        _run(env / "air" / f"seed{seed}", "air", seed, [-3.0, -1.5, -0.5])
    groups = {"none": ("none", []), "air": ("air", []), "her": ("her", [])}
    none_row = {"final_return_mean": -1.0, "final_return_ci95": None, "final_return_std": 0.1,
                "final_returns": [-1.1, -0.9], "final_env_steps": 200,
                "steps_to_reach_none_final": 200.0, "steps_fraction_to_none_final": 1.0,
                "curve_steps": [0.0, 100.0, 200.0], "curve_mean": [-3.0, -2.0, -1.0],
                "curve_std": [0.0, 0.1, 0.1], "group_train_s": 60.0}
    settings = ["gh-pointreacher", "rlkit_init=true"]
    previous = {"seeds": 2, "settings": settings, "date": "2026-12-20",
                "strategies": {"none": none_row}}
    kept = gh_point.kept_rows(previous, 2, settings)
    assert kept["none"]["kept_from"] == "2026-12-20"
    assert gh_point.kept_rows(previous, 5, settings) == {}  # other seed count
    assert gh_point.kept_rows(previous, 2, [*settings, "total_steps=300"]) == {}
    entry = gh_point.summarise_env(tmp_path, "PointReacher", 2, 1.0, False, None, "cmd",
                                   groups, kept)
    rows = entry["strategies"]
    assert list(rows) == ["none", "air"] and entry["groups_not_trained"] == ["her"]
    assert rows["none"]["final_return_mean"] == -1.0 and rows["none"]["kept_from"]
    assert "kept_from" not in rows["air"]
    assert rows["air"]["steps_to_reach_none_final"] == 200.0  # −1.5 < −1.0 ≤ −0.5
    table = gh_point.markdown({"envs": {"PointReacher": entry}})
    assert "| none * |" in table and "2026-12-20" in table
    png = gh_point.plot_env("PointReacher", entry, tmp_path / "out" / "PointReacher.png")
    assert png.stat().st_size > 0
    alone = gh_point.summarise_env(tmp_path, "PointReacher", 2, 1.0, False, None, "cmd", groups)
    assert alone["strategies"]["air"]["steps_fraction_to_none_final"] is None
    assert "no None group" in gh_point.markdown({"envs": {"PointReacher": alone}})

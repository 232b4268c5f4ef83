"""Report: mean ± std over seeds, one line per relabeler, markdown table; sweep end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from taskrl.report import aggregate, find_run_dirs, load_curves, write_report


def _fake_run(d: Path, relabeler: str, seed: int, returns: list[float], **cfg) -> None:
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump(
        {"env": "PointReacher", "relabeler": relabeler, "seed": seed, **cfg}))
    rows = [{"env_steps": 100 * i, "loop": i, "eval_return": r} for i, r in enumerate(returns)]
    rows.insert(1, {"env_steps": 50, "loop": 1, "q_loss": 1.0})  # a row without evaluation
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_mean_and_std_over_seeds(tmp_path: Path) -> None:
    _fake_run(tmp_path / "air0", "air", 0, [0.0, 1.0, 2.0])
    _fake_run(tmp_path / "air1", "air", 1, [0.0, 3.0, 4.0])
    _fake_run(tmp_path / "none0", "none", 0, [0.0, 0.5, 1.0])
    curves = load_curves(find_run_dirs([tmp_path]))
    air = [c for c in curves if c.label == "air"]
    steps, mean, std = aggregate(air)
    np.testing.assert_allclose(steps, [0, 100, 200])
    np.testing.assert_allclose(mean, [0.0, 2.0, 3.0])
    np.testing.assert_allclose(std, [0.0, 1.0, 1.0])
    pngs, md = write_report([tmp_path], tmp_path / "out")
    assert [p.name for p in pngs] == ["PointReacher.png"] and pngs[0].stat().st_size > 1000
    table = md.read_text()
    assert "| PointReacher | air | 2 | 200 | 3.000 ± 1.000 |" in table
    assert "| PointReacher | none | 1 | 200 | 1.000 ± 0.000 |" in table


def test_variants_of_a_relabeler_are_separate_lines(tmp_path: Path) -> None:
    # A grid axis or an ablation (K = 10 vs 100): never averaged together; the seed and the
    # env's options do not make a variant, and other relabelers keep their bare name.
    for seed in (0, 1):
        _fake_run(tmp_path / f"k10_{seed}", "advantage", seed, [0.0, 1.0], n_candidates=10)
        _fake_run(tmp_path / f"k100_{seed}", "advantage", seed, [0.0, 3.0], n_candidates=100)
        _fake_run(tmp_path / f"air{seed}", "air", seed, [0.0, 2.0], n_candidates=100)
    _fake_run(tmp_path / "other_env", "advantage", 0, [0.0, 5.0], n_candidates=10,
              env="PointTrajectory")
    curves = load_curves(find_run_dirs([tmp_path]))
    by = {}
    for c in curves:
        by.setdefault((c.env, c.label), []).append(c)
    assert sorted(by) == [("PointReacher", "advantage n_candidates=10"),
                          ("PointReacher", "advantage n_candidates=100"),
                          ("PointReacher", "air"), ("PointTrajectory", "advantage")]
    assert all(len(v) == 2 for k, v in by.items() if k[0] == "PointReacher")
    _, md = write_report([tmp_path], tmp_path / "out")
    table = md.read_text()
    assert "| PointReacher | advantage n_candidates=10 | 2 | 100 | 1.000 ± 0.000 |" in table
    assert "| PointReacher | advantage n_candidates=100 | 2 | 100 | 3.000 ± 0.000 |" in table


def test_per_seed_skill_sources_are_one_variant(tmp_path: Path) -> None:
    # hippo_compare fine-tunes each seed's own pretrained skills: one line, not one per seed;
    # skills from another source are still a variant
    def run(name: str, seed: int, source: str) -> None:
        d = tmp_path / name
        d.mkdir()
        (d / "config.yaml").write_text(yaml.safe_dump(
            {"algo": "hippo", "env": "HopperBlock", "preset": "hippo-ft", "seed": seed,
             "skills_from": source}))
        (d / "metrics.jsonl").write_text(json.dumps({"env_steps": 0, "eval_return": 0.0}) + "\n")

    run("ft0", 0, "/runs/diayn/seed0")
    run("ft1", 1, "/runs/diayn/seed1")
    run("ft_snn", 0, "/runs/snn/seed0")
    labels = sorted(c.label for c in load_curves(find_run_dirs([tmp_path])))
    assert labels == ["hippo-ft skills_from=/runs/diayn/seed*",
                      "hippo-ft skills_from=/runs/diayn/seed*",
                      "hippo-ft skills_from=/runs/snn/seed*"]  # another source: a variant
    (tmp_path / "ft_snn" / "config.yaml").unlink()
    (tmp_path / "ft_snn" / "metrics.jsonl").unlink()
    (tmp_path / "ft_snn").rmdir()
    assert {c.label for c in load_curves(find_run_dirs([tmp_path]))} == {"hippo-ft"}


def test_aggregate_stops_at_the_shortest_run(tmp_path: Path) -> None:
    _fake_run(tmp_path / "a", "air", 0, [0.0, 1.0, 2.0, 3.0])
    _fake_run(tmp_path / "b", "air", 1, [0.0, 1.0])
    steps, mean, _ = aggregate(load_curves(find_run_dirs([tmp_path])))
    np.testing.assert_allclose(steps, [0, 100])
    np.testing.assert_allclose(mean, [0.0, 1.0])


@pytest.mark.slow
@pytest.mark.parametrize("n_seeds", [2])
def test_sweep_then_report(tmp_path: Path, n_seeds: int) -> None:
    out = tmp_path / "sweep"
    tiny = ["total_steps=200", "warmup_steps=100", "hidden=16,16", "batch_size=32",
            "updates_per_loop=2", "n_candidates=5", "cache_size=10", "eval_every=100",
            "eval_tasks=25"]
    proc = subprocess.run(
        [sys.executable, "-m", "taskrl.cli", "sweep", "gh-pointreacher-air", *tiny,
         "--seeds", str(n_seeds), "--jobs", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=False,
    )
    assert proc.returncode == 0, proc.stderr + proc.stdout
    runs = find_run_dirs([out])
    assert sorted(r.name for r in runs) == [f"seed{i}" for i in range(n_seeds)]
    seeds = {yaml.safe_load((r / "config.yaml").read_text())["seed"] for r in runs}
    assert seeds == set(range(n_seeds))
    rep = subprocess.run([sys.executable, "-m", "taskrl.cli", "report", str(out), "--out",
                          str(out / "report")],
                         capture_output=True, text=True, timeout=300, check=False)
    assert rep.returncode == 0, rep.stderr
    assert f"| PointReacher | air | {n_seeds} | 200 |" in rep.stdout
    assert (out / "report" / "PointReacher.png").exists()
    # the same sweep as one self-contained page (tests/report/test_html.py checks the page)
    from test_html import row, tables

    page = subprocess.run([sys.executable, "-m", "taskrl.cli", "report", str(out), "--html",
                           "--out", str(tmp_path / "pages")],
                          capture_output=True, text=True, timeout=300, check=False)
    assert page.returncode == 0, page.stderr
    html = tmp_path / "pages" / "sweep.html"
    assert page.stdout.strip() == f"page: {html}"
    (final,) = tables(html, "final", "PointReacher")
    air = row(final, "gh-pointreacher-air")
    assert (air["seeds"], air["env steps"]) == (str(n_seeds), "200")
    (trials,) = tables(html, "trials")  # the sweep's own manifest, sweep.json
    assert [r[1] for r in trials[1:]] == ["done"] * n_seeds


def test_repeated_seeds_count_once_and_are_flagged(tmp_path: Path) -> None:
    """Three runs of seed 0 and one of seed 1: two seeds, seed 0's repeats averaged into one
    curve (its final 2.0 from 1, 2, 3), the std over the two seeds, the repeat named."""
    for i, final in enumerate([1.0, 2.0, 3.0]):
        _fake_run(tmp_path / f"a{i}" / "seed0", "air", 0, [0.0, final])
    _fake_run(tmp_path / "b" / "seed1", "air", 1, [0.0, 4.0])
    _, md = write_report([tmp_path], tmp_path / "out")
    table = md.read_text()
    assert ("| PointReacher | air | 2 (seed 0 ×3: repeats averaged) | 100 | 3.000 ± 1.000 |"
            in table), table
    assert "Repeated seeds" in table and "PointReacher air: seed 0 ×3" in table
    from taskrl.report.html import group_families

    (group,) = group_families(load_curves(find_run_dirs([tmp_path])))["PointReacher"]
    assert len(group.curves) == 2 and group.repeats == {0: 3}
    np.testing.assert_allclose(sorted(group.finals), [2.0, 4.0])
    assert group.seeds_cell == "2 (seed 0 ×3: repeats averaged)"


def test_report_never_replaces_an_earlier_one_without_force(tmp_path: Path) -> None:
    _fake_run(tmp_path / "runs" / "seed0", "air", 0, [0.0, 1.0])
    write_report([tmp_path / "runs"], tmp_path / "out")
    with pytest.raises(Exception, match="already exists.*--force"):
        write_report([tmp_path / "runs"], tmp_path / "out")
    write_report([tmp_path / "runs"], tmp_path / "out", force=True)


def test_runs_behind_a_symbolic_link_are_found(tmp_path: Path) -> None:
    # a results root that links in runs made elsewhere, and a link cycle that must not loop
    _fake_run(tmp_path / "elsewhere" / "air0", "air", 0, [0.0, 1.0])
    root = tmp_path / "root"
    root.mkdir()
    (root / "linked").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    (root / "loop").symlink_to(root, target_is_directory=True)
    assert find_run_dirs([root]) == [root / "linked" / "air0"]

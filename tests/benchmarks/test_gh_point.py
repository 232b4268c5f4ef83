"""benchmarks/gh_point.py without training: a group's training time and seed axis come from its
run dirs' kept rows and vectorized.json, so a resumed invocation reports them whole."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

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

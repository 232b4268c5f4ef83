"""``benchmarks/investigations/gh_relabel_choices.py``: the (own, relabeled) task pairs read from
a replay buffer's blocks, and the numbers on a hand-made case."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks" / "investigations"))

import gh_relabel_choices as g


def test_pairs_are_the_first_task_of_alternate_blocks_and_the_numbers_by_hand():
    own = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    rel = np.array([[0.6, 0.8], [0.0, -1.0]], np.float32)
    tasks = np.repeat(np.stack([own[0], rel[0], own[1], rel[1]]), 3, axis=0)  # blocks of 3
    got_own, got_rel = g.pairs_of(tasks, 3)
    np.testing.assert_array_equal(got_own, own)
    np.testing.assert_array_equal(got_rel, rel)
    res = g.choices(got_own, got_rel, np.random.default_rng(0))
    assert res["cos_own_relabeled_mean"] == pytest.approx((0.6 - 1.0) / 2)
    assert res["share_cos_above_0_9"] == 0.0
    np.testing.assert_allclose(res["relabeled_abs_mean"], [0.3, 0.9])
    np.testing.assert_allclose(res["relabeled_largest_share"], [0.0, 1.0])


def test_a_block_with_two_tasks_is_a_one_line_error():
    tasks = np.zeros((6, 2), np.float32)
    tasks[1] = 1.0
    with pytest.raises(SystemExit, match="holds more than one task"):
        g.pairs_of(tasks, 3)

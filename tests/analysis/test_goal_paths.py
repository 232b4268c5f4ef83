"""The path scores of taskrl.analysis.goal_paths on hand-made paths."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.analysis.goal_paths import path_scores
from taskrl.errors import TaskRLError

GOALS = np.array([[0.0, 0.6, 0.2], [0.2, 0.8, 0.2], [-0.2, 0.7, 0.3]])


def test_a_path_that_goes_to_its_own_goal_hits_only_it():
    """Each path moves straight from the start to its own goal and stays: hit own 1, other 0,
    final distance 0 to its own goal and the mean pairwise goal distance to the others."""
    start = np.array([0.0, 0.4, 0.2])
    t = np.linspace(0.0, 1.0, 11)[:, None]
    paths = np.stack([start + t * (g - start) for g in GOALS])
    s = path_scores(paths, GOALS)
    assert s["hit_own"] == 1.0 and s["hit_other"] == 0.0
    assert s["final_dist_own"] == pytest.approx(0.0)
    pair = [np.linalg.norm(a - b) for i, a in enumerate(GOALS) for j, b in enumerate(GOALS)
            if i != j]
    assert s["final_dist_other"] == pytest.approx(np.mean(pair))
    assert s["path_length"] == pytest.approx(np.mean([np.linalg.norm(g - start) for g in GOALS]))


def test_a_sweep_through_every_goal_hits_own_and_other_alike():
    """One path that visits every goal, whatever its episode's goal: own and other hit rates
    are equal (1.0): its successes say nothing about knowing the goal."""
    sweep = np.repeat(GOALS, 3, axis=0)
    s = path_scores(np.stack([sweep] * len(GOALS)), GOALS)
    assert s["hit_own"] == s["hit_other"] == 1.0
    assert s["min_dist_own"] == s["min_dist_other"] == 0.0


def test_the_radius_decides_a_hit():
    paths = np.stack([np.full((4, 3), g + [0.04, 0.0, 0.0]) for g in GOALS])
    assert path_scores(paths, GOALS, radius=0.05)["hit_own"] == 1.0
    assert path_scores(paths, GOALS, radius=0.03)["hit_own"] == 0.0


def test_one_path_per_goal_is_required():
    with pytest.raises(TaskRLError, match="one path per goal"):
        path_scores(np.zeros((2, 5, 3)), GOALS)

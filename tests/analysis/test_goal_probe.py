"""The goal probe's regression (taskrl.analysis.goal_probe): held-out R² on known cases."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.analysis.goal_probe import probe_r2, r2_score
from taskrl.errors import TaskRLError


def test_r2_by_hand():
    y = np.array([[0.0, 1.0], [2.0, 3.0]])
    assert r2_score(y, y) == 1.0
    assert r2_score(y, np.full_like(y, y.mean(0))) == 0.0
    # errors of 1 everywhere against Σ (y − ȳ)² = 4 · 1: R² = 1 − 4 / 4 = 0
    assert r2_score(y, y + 1) == pytest.approx(0.0)


def test_a_linear_code_of_the_goal_is_decoded_and_noise_is_not():
    """Features that hold the goal linearly (plus noise and distractors) give R² near 1 on
    held-out episodes; the same features with the goals shuffled, and pure noise, give ≈ 0
    or below: the probe does not fit what it has not seen."""
    rng = np.random.default_rng(0)
    n, d = 60, 32
    goals = rng.uniform(-0.3, 0.3, size=(n, 3))
    mix = rng.normal(size=(3, d))
    feats = goals @ mix + 0.02 * rng.normal(size=(n, d))
    assert probe_r2(feats, goals) > 0.95
    assert probe_r2(feats, goals[rng.permutation(n)]) < 0.2
    assert probe_r2(rng.normal(size=(n, d)), goals) < 0.2


def test_too_few_episodes_is_a_one_line_error():
    with pytest.raises(TaskRLError, match="at least 10 episodes"):
        probe_r2(np.zeros((6, 4)), np.zeros((6, 3)))

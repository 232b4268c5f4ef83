"""The report's statistics against hand-computed cases: IQM (Agarwal et al. 2021), its
stratified bootstrap interval, and the pointwise bootstrap band of a mean over seeds."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.report.stats import iqm, iqm_ci, mean_band, mean_ci, ratio_ci


def test_iqm_by_hand() -> None:
    # 8 runs: drop 2 at each end, mean of 3, 4, 5, 6
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # 5 runs: drop floor(5/4) = 1 at each end, mean of 2, 3, 4 (the outlier 100 is gone)
    assert iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)
    # runs x tasks: all 8 entries together (not per task), mean of 2, 3, 4, 5
    assert iqm(np.array([[0, 1, 2, 3], [4, 5, 6, 7]])) == pytest.approx(3.5)
    # 10 runs with two outliers: drop 2 at each end, mean of 2..7
    assert iqm([-50, 1, 2, 3, 4, 5, 6, 7, 8, 90]) == pytest.approx(4.5)


def test_iqm_interval_of_two_runs_by_hand() -> None:
    """Runs (0, 1): a resample is {0,0}, {0,1} or {1,1} with probabilities 1/4, 1/2, 1/4 and
    IQM (nothing trimmed from 2 entries) 0, 0.5, 1, so the 2.5 / 97.5 percentiles are 0 and 1."""
    point, low, high = iqm_ci([0.0, 1.0], n_resamples=4000)
    assert (point, low, high) == (pytest.approx(0.5), pytest.approx(0.0), pytest.approx(1.0))


def test_iqm_interval_is_stratified_by_task() -> None:
    """Task A scores 0 in every run, task B 1: resampling runs within each task keeps five 0s
    and five 1s in every resample (IQM 0.5 always, a zero-width interval); resampling the ten
    scores as one task (not stratified) does not."""
    scores = np.stack([np.zeros(5), np.ones(5)], axis=1)  # (runs, tasks)
    assert iqm_ci(scores) == (pytest.approx(0.5), pytest.approx(0.5), pytest.approx(0.5))
    point, low, high = iqm_ci(scores.T.reshape(-1))  # one task of ten runs
    assert point == pytest.approx(0.5) and low < 0.5 < high


def test_iqm_interval_is_seeded_and_holds_the_point() -> None:
    x = np.random.default_rng(3).normal(size=(10, 3))
    first = iqm_ci(x, seed=1)
    assert first == iqm_ci(x, seed=1)
    assert first[1] < first[0] < first[2]
    assert iqm_ci(x, seed=2) != first  # another seed, other resamples


def test_mean_band_by_hand() -> None:
    """Two seeds (0, 1) at step 0: bootstrap means 0, 0.5, 1 (p 1/4, 1/2, 1/4) -> band [0, 1];
    both seeds 2 at step 1 -> the band is the value."""
    mean, low, high = mean_band(np.array([[0.0, 2.0], [1.0, 2.0]]))
    np.testing.assert_allclose(mean, [0.5, 2.0])
    np.testing.assert_allclose(low, [0.0, 2.0])
    np.testing.assert_allclose(high, [1.0, 2.0])


def test_mean_band_single_seed_is_the_curve() -> None:
    mean, low, high = mean_band(np.array([[1.0, 2.0, 3.0]]))
    np.testing.assert_allclose(mean, [1, 2, 3])
    np.testing.assert_allclose(low, mean)
    np.testing.assert_allclose(high, mean)


def test_mean_ci_narrows_with_more_seeds() -> None:
    """The same spread (half 0s, half 1s) over 10 and over 1000 seeds: the interval shrinks like
    1/sqrt(n), i.e. to about a tenth."""
    _, lo10, hi10 = mean_ci(np.tile([0.0, 1.0], 5))
    m, lo, hi = mean_ci(np.tile([0.0, 1.0], 500))
    assert m == pytest.approx(0.5) and lo < m < hi
    assert 0.05 < (hi - lo) / (hi10 - lo10) < 0.2


def test_ratio_ci_by_hand():
    # mean of a resampled [1, 3] is 1, 2 or 3 (prob. 1/4, 1/2, 1/4); the baseline is always 2,
    # so the resampled ratio is 0.5, 1 or 1.5 and the 95 % percentile interval is [0.5, 1.5]
    assert ratio_ci([1.0, 3.0], [2.0, 2.0]) == pytest.approx((1.0, 0.5, 1.5))
    # the offset shifts both means: (2 - 1) / (3 - 1)
    point, low, high = ratio_ci([1.0, 3.0], [3.0, 3.0], offset=1.0)
    assert point == pytest.approx(0.5) and low == pytest.approx(0.0) and high == pytest.approx(1.0)
    assert ratio_ci([2.0], [4.0]) == (0.5, 0.5, 0.5)

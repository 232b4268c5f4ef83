"""Aggregate statistics over seeds: bootstrap confidence bands and the interquartile mean.

The interquartile mean (IQM) and its stratified-bootstrap confidence interval follow
Agarwal et al. 2021, "Deep Reinforcement Learning at the Edge of the Statistical Precipice"
(rliable's ``aggregate_iqm`` and ``get_interval_estimates``): the IQM of a score matrix
(runs × tasks) is the mean of the middle 50 % of all its entries
(``scipy.stats.trim_mean(scores, 0.25, axis=None)``, which drops ⌊0.25 n⌋ entries at each
end); its interval is a percentile bootstrap that resamples the runs of each task on its own
(stratified), so every resample keeps every task. rliable itself is not used: rliable 1.2.0
imports only with pandas < 3 (its ``arch`` dependency), so the same is computed here with
:func:`scipy.stats.bootstrap` (one sample per task, resampled independently).

Everything is seeded (``seed``), so a report is the same on every call.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
BAND_RESAMPLES = 2000
IQM_RESAMPLES = 10_000
MIN_IQM_SEEDS = 5
"""Fewest runs per task for which the report shows the IQM (fewer: the middle 50 % is one or
two runs, and its interval says little)."""


def _quiet_bootstrap(*args: Any, **kwargs: Any) -> Any:
    """:func:`scipy.stats.bootstrap` without the warning it gives on constant data (then every
    resample is the same and the interval is the value itself, which is what we want)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        return stats.bootstrap(*args, **kwargs)


def _interval(point: float, res: Any) -> tuple[float, float, float]:
    """``(point, low, high)`` from a percentile bootstrap's result, a non-finite bound (constant
    data) replaced by the point itself."""
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return point, (low if np.isfinite(low) else point), (high if np.isfinite(high) else point)


def mean_band(ys: np.ndarray, confidence: float = CONFIDENCE, n_resamples: int = BAND_RESAMPLES,
              seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and its percentile-bootstrap confidence band, pointwise.

    ``ys``: (n_seeds, n_steps), one interpolated learning curve per seed. Returns
    ``(mean, low, high)``, each (n_steps,); with a single seed the band is the curve itself.
    """
    ys = np.asarray(ys, dtype=np.float64)
    if ys.ndim != 2 or ys.shape[0] == 0:
        raise ValueError(f"ys must be (n_seeds, n_steps) with n_seeds >= 1, got {ys.shape}")
    mean = ys.mean(axis=0)
    if ys.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    res = _quiet_bootstrap((ys,), np.mean, axis=0, vectorized=True, n_resamples=n_resamples,
                           confidence_level=confidence, method="percentile",
                           rng=np.random.default_rng(seed))
    low = np.asarray(res.confidence_interval.low, dtype=np.float64)
    high = np.asarray(res.confidence_interval.high, dtype=np.float64)
    # a constant column gives nan from scipy's percentile of identical values on some paths
    return mean, np.where(np.isfinite(low), low, mean), np.where(np.isfinite(high), high, mean)


def mean_ci(values: Sequence[float], confidence: float = CONFIDENCE,
            n_resamples: int = IQM_RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of ``values`` and its percentile-bootstrap interval
    (the value itself for one value)."""
    mean, low, high = mean_band(np.asarray(values, dtype=np.float64)[:, None], confidence,
                                n_resamples, seed)
    return float(mean[0]), float(low[0]), float(high[0])


def iqm(scores: np.ndarray | Sequence[float]) -> float:
    """Interquartile mean of all entries of ``scores`` (runs × tasks, or a flat list of runs):
    the mean after dropping ⌊n/4⌋ of the n entries at each end (Agarwal et al. 2021)."""
    x = np.asarray(scores, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("iqm of no scores")
    return float(stats.trim_mean(x, 0.25, axis=None))


def _iqm_of_tasks(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def iqm_ci(scores: np.ndarray | Sequence[float], confidence: float = CONFIDENCE,
           n_resamples: int = IQM_RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """``(iqm, low, high)``: the IQM of ``scores`` and its stratified percentile-bootstrap
    interval (rliable's ``get_interval_estimates`` with ``aggregate_iqm``).

    ``scores``: (n_runs, n_tasks), or (n_runs,) for one task. Each task's column is resampled
    on its own (runs with replacement), the IQM is taken over the resampled matrix, and the
    interval is the (1 − confidence)/2 and (1 + confidence)/2 percentiles of those IQMs."""
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be (n_runs,) or (n_runs, n_tasks), got {x.shape}")
    point = iqm(x)
    if x.shape[0] < 2:
        return point, point, point
    samples = tuple(x[:, j] for j in range(x.shape[1]))
    res = _quiet_bootstrap(samples, _iqm_of_tasks, vectorized=True, paired=False,
                           n_resamples=n_resamples, confidence_level=confidence,
                           method="percentile", rng=np.random.default_rng(seed))
    return _interval(point, res)


def margin_in_se(values: Sequence[float], baseline: Sequence[float]) -> tuple[float, float | None]:
    """``mean(values) − mean(baseline)`` and that margin in standard errors of the difference,
    ``√(s²_v / n_v + s²_b / n_b)`` (sample variances; None with fewer than two of either or a
    zero spread). The "+2 s.e." of the Generalized Hindsight benchmarks."""
    v, b = np.asarray(values, float), np.asarray(baseline, float)
    margin = float(v.mean() - b.mean())
    if len(v) < 2 or len(b) < 2:
        return margin, None
    se = float(np.sqrt(v.var(ddof=1) / len(v) + b.var(ddof=1) / len(b)))
    return margin, (margin / se if se > 0 else None)


def ratio_ci(values: Sequence[float], baseline: Sequence[float], offset: float = 0.0,
             confidence: float = CONFIDENCE, n_resamples: int = IQM_RESAMPLES,
             seed: int = 0) -> tuple[float, float, float]:
    """``(ratio, low, high)``: ``(mean(values) − offset) / (mean(baseline) − offset)`` and its
    percentile-bootstrap interval, the seeds of each side resampled on their own (two
    independent samples). ``offset``: the random policy's return of the parity ratio."""
    v, b = np.asarray(values, float), np.asarray(baseline, float)

    def ratio(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return (np.mean(x, axis=axis) - offset) / (np.mean(y, axis=axis) - offset)

    point = float(ratio(v, b))
    if len(v) < 2 and len(b) < 2:
        return point, point, point
    res = _quiet_bootstrap((v, b), ratio, vectorized=True, paired=False, n_resamples=n_resamples,
                           confidence_level=confidence, method="percentile",
                           rng=np.random.default_rng(seed))
    return _interval(point, res)

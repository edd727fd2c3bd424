"""Statistics over a cell's seeds: the interquartile mean and seeded bootstrap intervals.

``rsbench results`` and ``paper/table_aggregate.py`` both take their intervals from here, so
the two tables give a cell the same interval. The bootstrap is the percentile one with
``BOOTSTRAP`` resamples, drawn all at once from a generator seeded per call: the same values
give the same interval whatever else the table holds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

BOOTSTRAP = 2000
"""Resamples per interval."""
CONFIDENCE = 0.95

Statistic = Callable[..., "np.ndarray | float"]
"""A statistic of an array along ``axis`` (``np.mean``, ``iqm``)."""


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean along ``axis``: the mean with the lowest and highest 25% of values
    cut (``int(n / 4)`` each side, as scipy's ``trim_mean``); a float for 1-D input."""
    ordered = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = ordered.shape[axis]
    cut = int(0.25 * n)
    middle = np.take(ordered, np.arange(cut, n - cut), axis=axis).mean(axis=axis)
    return float(middle) if np.ndim(middle) == 0 else middle


def bootstrap_ci(groups: Sequence[np.ndarray], statistics: Sequence[Statistic],
                 seed: int = 0, reps: int = BOOTSTRAP) -> list[tuple[float, float]]:
    """Returns the ``CONFIDENCE`` interval of each statistic of the pooled groups, from the
    same ``reps`` resamples; each group is resampled within itself (stratified: one group
    per task when tasks are pooled, so each resample keeps every task's share). Where no
    group has two values there is nothing to resample, and every interval is (NaN, NaN)."""
    if max(len(g) for g in groups) < 2:
        return [(float("nan"), float("nan"))] * len(statistics)
    rng = np.random.default_rng(seed)
    samples = np.concatenate(
        [np.asarray(g, dtype=float)[rng.integers(0, len(g), (reps, len(g)))] for g in groups],
        axis=1)
    return [_interval(statistic(samples, axis=1)) for statistic in statistics]


def _interval(resampled: np.ndarray | float) -> tuple[float, float]:
    """The percentile interval (``CONFIDENCE``) of a statistic's resampled values."""
    tail = 100 * (1 - CONFIDENCE) / 2
    return float(np.percentile(resampled, tail)), float(np.percentile(resampled, 100 - tail))


def mean_ci(values: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """The bootstrap interval of the mean of one cell's values (NaN, NaN for one value)."""
    return bootstrap_ci([np.asarray(values, dtype=float)], [np.mean], seed)[0]


def difference_ci(a: np.ndarray, b: np.ndarray, seed: int = 0,
                  reps: int = BOOTSTRAP) -> tuple[float, float]:
    """The bootstrap interval of ``mean(a) - mean(b)``: each side's seeds resampled within
    themselves (two methods' runs are independent, so the resamples are not paired), from one
    generator seeded with ``seed``. (NaN, NaN) unless both sides have two values: resampling
    one side alone would give an interval that ignores the other's spread."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if min(len(a), len(b)) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    return _interval(a[rng.integers(0, len(a), (reps, len(a)))].mean(axis=1)
                     - b[rng.integers(0, len(b), (reps, len(b)))].mean(axis=1))

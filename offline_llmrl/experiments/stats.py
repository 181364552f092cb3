"""Interval estimates for a grid's cells, from rliable (Agarwal et al., "Deep RL at the Edge of
the Statistical Precipice", 2021): point estimates with 95 % stratified bootstrap intervals.

- ``iqm_and_mean``: the interquartile mean and the mean of per-run scores (one score per seed,
  e.g. the run's mean evaluation return), resampling the runs.
- ``rate``: the mean of a runs x episodes matrix (e.g. 0/1 crashes), resampling the episodes
  and, within each episode, the runs (rliable's task bootstrap): with one run it is still an
  interval over the episodes.
- ``probability_of_improvement``: P(a run of X scores higher than a run of Y) (Mann-Whitney),
  X's and Y's runs resampled independently.

Every estimate uses ``REPS`` bootstrap samples drawn from a fixed ``SEED``, so a report
rebuilt from the same runs prints the same intervals.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
REPS = 2000
SEED = 0


@dataclass(frozen=True)
class Interval:
    """A point estimate and its interval; ``n`` samples behind it along the resampled axis."""

    value: float
    low: float
    high: float
    n: int

    def contains(self, x: float, tol: float = 1e-9) -> bool:
        return self.low - tol <= x <= self.high + tol

    @property
    def width(self) -> float:
        return self.high - self.low


def format_interval(iv: Interval | None, digits: int = 3) -> str:
    """``value [low, high]``; one sample gives the value alone (nothing to resample), none ``–``."""
    if iv is None:
        return "–"
    if iv.n < 2:
        return f"{iv.value:.{digits}f}"
    return f"{iv.value:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}]"


@contextmanager
def _seeded() -> Iterator[None]:
    """rliable's stratified bootstrap draws its indices from NumPy's global generator: seed it
    for the estimate and give the caller's state back afterwards."""
    state = np.random.get_state()
    np.random.seed(SEED)
    try:
        yield
    finally:
        np.random.set_state(state)


def _estimate(scores: np.ndarray | list[np.ndarray], func: Callable[..., np.ndarray],
              task_bootstrap: bool = False) -> tuple[np.ndarray, np.ndarray]:
    from rliable import library

    with _seeded():
        point, ci = library.get_interval_estimates(
            {"x": scores}, func, reps=REPS, confidence_interval_size=CONFIDENCE,
            task_bootstrap=task_bootstrap)
    return np.atleast_1d(point["x"]), np.asarray(ci["x"]).reshape(2, -1)


def _runs(values: Sequence[float]) -> np.ndarray:
    """Per-run scores as rliable's ``num_runs x num_tasks`` matrix with one task."""
    return np.asarray(list(values), dtype=float).reshape(-1, 1)


def _interval(point: np.ndarray, ci: np.ndarray, i: int, n: int) -> Interval:
    return Interval(float(point[i]), float(ci[0, i]), float(ci[1, i]), n)


def iqm_and_mean(values: Sequence[float]) -> tuple[Interval, Interval] | None:
    """IQM and mean of per-run scores, each with its stratified bootstrap interval over runs."""
    from rliable import metrics

    x = _runs(values)
    if not x.size:
        return None
    point, ci = _estimate(x, lambda s: np.array([metrics.aggregate_iqm(s),
                                                 metrics.aggregate_mean(s)]))
    return _interval(point, ci, 0, len(x)), _interval(point, ci, 1, len(x))


def mean(values: Sequence[float]) -> Interval | None:
    """The mean of per-run scores with its stratified bootstrap interval over runs."""
    from rliable import metrics

    x = _runs(values)
    if not x.size:
        return None
    point, ci = _estimate(x, lambda s: np.array([metrics.aggregate_mean(s)]))
    return _interval(point, ci, 0, len(x))


def rate(matrix: Sequence[Sequence[float]]) -> Interval | None:
    """The mean of a runs x episodes matrix (a collision rate over all episodes of all runs),
    with an interval that resamples episodes and, within each, runs. Runs with more episodes
    than the shortest are cut to its length (the same first seeds)."""
    from rliable import metrics

    rows = [list(r) for r in matrix if len(r)]
    if not rows:
        return None
    width = min(len(r) for r in rows)
    x = np.asarray([r[:width] for r in rows], dtype=float)
    point, ci = _estimate(x, lambda s: np.array([metrics.aggregate_mean(s)]), task_bootstrap=True)
    return _interval(point, ci, 0, x.size)


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> Interval | None:
    """P(X > Y) over per-run scores (ties count half), X's and Y's runs resampled independently;
    0.5 for X against itself."""
    from rliable import metrics

    xs, ys = _runs(x), _runs(y)
    if not xs.size or not ys.size:
        return None
    point, ci = _estimate([xs, ys], lambda a, b: np.array(
        [metrics.probability_of_improvement(a, b)]))
    return _interval(point, ci, 0, min(len(xs), len(ys)))

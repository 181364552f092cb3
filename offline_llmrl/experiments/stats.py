"""Interval estimates for a grid's cells, and verdicts from the difference between two cells.

Point estimates with 95 % percentile bootstrap intervals, stratified by cell (each cell's runs
are resampled on their own), as in rliable (Agarwal et al., "Deep RL at the Edge of the
Statistical Precipice", 2021):

- ``iqm_and_mean``: the interquartile mean and the mean of per-run scores (one score per seed,
  e.g. the run's mean evaluation return), resampling the runs (rliable). A quarter of fewer
  than 4 runs is no run: there the IQM trims nothing and is the mean (``iqm_trims``).
- ``rate``: the mean of a runs x episodes matrix (e.g. 0/1 crashes, lane changes), with a
  two-level bootstrap: draw runs, then episodes within each drawn run. The seeds' spread is in
  the interval: three runs that crash in 100 %, 0 % and 50 % of their episodes get about
  [0, 1]. With one run it is an interval over its episodes. Runs of unequal episode counts are
  refused (``StatsError``), never cut to the shortest.
- ``probability_of_improvement``: P(a run of X scores higher than a run of Y) (Mann-Whitney,
  ties half), X's and Y's runs resampled independently. With 3 runs against 3 it takes few
  values and its interval can have no width: a verdict never rests on it alone.
- ``compare_scores`` / ``compare_rates``: the interval of the difference X - Y between two
  cells (the IQM of per-run scores, or the rate over runs x episodes, each cell resampled on
  its own), P(improvement) beside it, and the ``Comparison.verdict``: *reproduced* only where
  that interval excludes zero on the side the claim names.
- ``check_protocol``: refuses a cell whose runs were evaluated differently (episodes, first
  seed, episode records), naming the runs.

Every estimate uses ``REPS`` bootstrap samples (or ``reps``) drawn from a fixed ``SEED``, so a
report rebuilt from the same runs prints the same intervals. ``INTERVALS`` is the rule in one
sentence; every table that prints these intervals quotes it.

Degenerate data is flagged, not printed as certainty: ``degenerate`` names the runs of a cell
that are byte-identical or share a training seed; a 0/1 rate with no event (or only events)
gets the exact Clopper-Pearson bound over its distinct episodes (``exact_bounds``) instead of a
bootstrap interval of no width; a verdict needs ``MIN_RUNS`` runs a cell.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from offline_llmrl.errors import OfflineLLMRLError

CONFIDENCE = 0.95
REPS = 2000
SEED = 0
EXPAND = True  # the interval of a difference: the expanded percentile (``expanded_tail``)
SIDES = ("higher", "lower")  # what a claim says of X against Y
MIN_RUNS = 5  # runs a cell needs before a difference gets a verdict
# the one rule every table follows, quoted by each
INTERVALS = ("95 % percentile bootstrap intervals, 2000 resamples from a fixed seed, each cell "
             "resampled on its own: a return IQM or mean resamples runs only (each run's mean "
             "return is one score, rliable's stratified bootstrap); a rate over episodes "
             "(collisions, lane changes, headway, speed) resamples runs, then episodes within "
             "each drawn run. A cell's interval is the plain percentile interval; the interval "
             "of a difference between two cells is the expanded percentile interval "
             "(Hesterberg: wider at few runs, at 10 runs the 0.9th and 99.1st percentiles). A "
             "rate with no event, or only events, gets the exact Clopper-Pearson interval over "
             "its distinct episodes instead.")


class StatsError(OfflineLLMRLError):
    """Runs that cannot be pooled into one estimate: mixed protocols or episode counts."""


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


def iqm_trims(runs: int) -> int:
    """How many runs the IQM drops at each end: a quarter, rounded down (0 below 4 runs)."""
    return int(0.25 * runs)


def iqm_note(runs: Sequence[int]) -> str:
    """One sentence on what the IQM of cells with these run counts is."""
    few = sorted({n for n in runs if iqm_trims(n) == 0})
    many = sorted({n for n in runs if iqm_trims(n) > 0})
    parts = []
    if few:
        parts.append(f"with {'/'.join(map(str, few))} run(s) a cell's IQM trims nothing and is "
                     "the mean of its runs (a quarter of fewer than 4 runs is no run)")
    if many:
        parts.append("with " + ", ".join(f"{n} runs it drops the {iqm_trims(n)} lowest and "
                                         f"{iqm_trims(n)} highest" for n in many))
    return "; ".join(parts)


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


def _reps(reps: int | None) -> int:
    return int(REPS if reps is None else reps)


def _estimate(scores: np.ndarray | list[np.ndarray], func: Callable[..., np.ndarray],
              reps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    from rliable import library

    with _seeded():
        point, ci = library.get_interval_estimates(
            {"x": scores}, func, reps=_reps(reps), confidence_interval_size=CONFIDENCE)
    return np.atleast_1d(point["x"]), np.asarray(ci["x"]).reshape(2, -1)


def _runs(values: Sequence[float]) -> np.ndarray:
    """Per-run scores as rliable's ``num_runs x num_tasks`` matrix with one task."""
    return np.asarray(list(values), dtype=float).reshape(-1, 1)


def _interval(point: np.ndarray, ci: np.ndarray, i: int, n: int) -> Interval:
    return Interval(float(point[i]), float(ci[0, i]), float(ci[1, i]), n)


def expanded_tail(runs: int, confidence: float = CONFIDENCE) -> float:
    """The tail share each end of the expanded percentile interval (Hesterberg 2015): the
    percentile bootstrap of a mean of ``runs`` samples is too narrow by about
    sqrt((runs - 1) / runs) and by t against normal quantiles, so take the percentiles at
    Phi(-sqrt(runs / (runs - 1)) t_{runs-1}) instead of (1 - CONFIDENCE) / 2. 2.5 % for many
    runs, 0.9 % at 10, 0.00001 % (the whole bootstrap range) at 3."""
    from scipy import stats as sp

    alpha = (1 - confidence) / 2
    if runs < 2:
        return alpha
    t = sp.t.ppf(1 - alpha, runs - 1)
    return float(sp.norm.cdf(-np.sqrt(runs / (runs - 1)) * t))


def _percentile_interval(value: float, samples: np.ndarray, n: int,
                         expand: bool = False, confidence: float = CONFIDENCE) -> Interval:
    tail = expanded_tail(n, confidence) if expand else (1 - confidence) / 2
    lo, hi = np.percentile(samples, [100 * tail, 100 * (1 - tail)])
    return Interval(float(value), float(lo), float(hi), n)


def iqm_and_mean(values: Sequence[float], reps: int | None = None
                 ) -> tuple[Interval, Interval] | None:
    """IQM and mean of per-run scores, each with its stratified bootstrap interval over runs."""
    from rliable import metrics

    x = _runs(values)
    if not x.size:
        return None
    point, ci = _estimate(x, lambda s: np.array([metrics.aggregate_iqm(s),
                                                 metrics.aggregate_mean(s)]), reps)
    return _interval(point, ci, 0, len(x)), _interval(point, ci, 1, len(x))


def mean(values: Sequence[float], reps: int | None = None) -> Interval | None:
    """The mean of per-run scores with its stratified bootstrap interval over runs."""
    from rliable import metrics

    x = _runs(values)
    if not x.size:
        return None
    point, ci = _estimate(x, lambda s: np.array([metrics.aggregate_mean(s)]), reps)
    return _interval(point, ci, 0, len(x))


def _matrix(matrix: Sequence[Sequence[float]], names: Sequence[str] | None = None
            ) -> np.ndarray | None:
    """Runs x episodes as an array; runs of unequal episode counts are a ``StatsError``."""
    rows = [list(r) for r in matrix]
    if not rows or not any(rows):
        return None
    lengths = [len(r) for r in rows]
    if len(set(lengths)) > 1:
        who = list(names) if names is not None and len(names) == len(rows) \
            else [f"run {i}" for i in range(len(rows))]
        by = "; ".join(f"{w}: {k} episodes" for w, k in zip(who, lengths, strict=True))
        raise StatsError(f"runs of unequal episode counts cannot be pooled ({by}); evaluate "
                         "every run with the same --episodes and --seed")
    return np.asarray(rows, dtype=float)


def _two_level(x: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``reps`` resampled means of a runs x episodes matrix: draw runs with replacement, then
    episodes with replacement within each drawn run."""
    runs, eps = x.shape
    who = rng.integers(0, runs, size=(reps, runs))
    which = rng.integers(0, eps, size=(reps, runs, eps))
    return x[who[..., None], which].mean(axis=(1, 2))


def rate(matrix: Sequence[Sequence[float]], reps: int | None = None,
         names: Sequence[str] | None = None, distinct: int | None = None) -> Interval | None:
    """The mean of a runs x episodes matrix (a collision rate over all episodes of all runs)
    with a two-level bootstrap interval: runs drawn, then episodes within each drawn run.
    ``names``: the runs, for the error when their episode counts differ; ``distinct``: how many
    of the runs are distinct (``distinct_runs``; default all), for the exact bound of a rate
    with no event."""
    x = _matrix(matrix, names)
    if x is None:
        return None
    exact = exact_bounds(x, distinct=distinct)
    if exact is not None:
        return exact
    samples = _two_level(x, _reps(reps), np.random.default_rng(SEED))
    return _percentile_interval(x.mean(), samples, x.size)


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a proportion, ``k`` events in ``n`` trials."""
    from scipy import stats as sp

    alpha = 1 - confidence
    lo = 0.0 if k == 0 else float(sp.beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(sp.beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p of ``b`` against ``c`` discordant pairs (binomial, p = 1/2):
    paired 0/1 outcomes of two methods on the same items, e.g. two adapters on the same
    held-out states."""
    n = b + c
    if not n:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def exact_bounds(x: np.ndarray, confidence: float = CONFIDENCE,
                 distinct: int | None = None) -> Interval | None:
    """A 0/1 runs x episodes matrix with no event (or only events): the Clopper-Pearson interval
    over its distinct episodes (``distinct`` of its runs, byte-identical runs counted once),
    where the bootstrap has no width to show. None for any other matrix."""
    if not np.isin(x, (0.0, 1.0)).all() or 0 < x.mean() < 1:
        return None
    n = min(len(x), distinct or len(x)) * x.shape[1]
    k = 0 if x.mean() == 0 else n
    lo, hi = clopper_pearson(k, n, confidence)
    return Interval(float(x.mean()), lo, hi, int(x.size))


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) over the last axis of each (ties half): Mann-Whitney's U / (n_x n_y)."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def probability_of_improvement(x: Sequence[float], y: Sequence[float],
                               reps: int | None = None) -> Interval | None:
    """P(X > Y) over per-run scores (ties count half), X's and Y's runs resampled
    independently."""
    xs, ys = np.asarray(list(x), dtype=float), np.asarray(list(y), dtype=float)
    if not xs.size or not ys.size:
        return None
    rng, k = np.random.default_rng(SEED), _reps(reps)
    bx = xs[rng.integers(0, xs.size, size=(k, xs.size))]
    by = ys[rng.integers(0, ys.size, size=(k, ys.size))]
    return _percentile_interval(float(_improvement(xs, ys)), _improvement(bx, by),
                                min(xs.size, ys.size))


def _iqm(s: np.ndarray) -> np.ndarray:
    """The interquartile mean along the last axis (scipy's trim_mean, as rliable's)."""
    from scipy import stats as sp

    return np.asarray(sp.trim_mean(s, 0.25, axis=-1))


@dataclass(frozen=True)
class Comparison:
    """X against Y: the interval of the difference X - Y, P(improvement) beside it, and the
    verdict on a claim that X is ``side`` ("higher" or "lower") than Y."""

    what: str  # the estimate compared: "IQM" or "rate"
    difference: Interval
    improvement: Interval | None  # P(a run of X is on the claim's side of a run of Y)
    side: str
    runs: tuple[int, int]
    # two-sided bootstrap p of "no difference": twice the share of resampled differences on the
    # far side of 0 (at least 1 / (reps + 1)); the input of ``holm``
    p: float = 1.0

    @property
    def verdict(self) -> str:
        """*reproduced* where the interval of the difference excludes zero on the claim's side,
        *reversed* where it excludes zero on the other side, else *not reproduced*."""
        d = self.difference
        if self.runs[0] < MIN_RUNS or self.runs[1] < MIN_RUNS:
            return (f"not judged ({self.runs[0]} and {self.runs[1]} runs; a verdict needs "
                    f"{MIN_RUNS} runs a cell)")
        above, below = d.low > 0, d.high < 0
        if (above and self.side == "higher") or (below and self.side == "lower"):
            return "reproduced"
        if above or below:
            return "reversed"
        return "not reproduced (the interval of the difference covers 0)"

    @property
    def reproduced(self) -> bool:
        return self.verdict == "reproduced"

    def figure(self, digits: int = 3) -> str:
        sign = ">" if self.side == "higher" else "<"
        p = "–" if self.improvement is None else format_interval(self.improvement)
        return (f"difference of the {self.what} {format_interval(self.difference, digits)}; "
                f"P(X {sign} Y) = {p}")


def bootstrap_p(samples: np.ndarray) -> float:
    """Two-sided bootstrap p of a zero difference: twice the smaller share of resampled
    differences at or beyond 0 on either side, never under 1 / (reps + 1), never above 1."""
    k = len(samples)
    below, above = float((samples <= 0).sum()), float((samples >= 0).sum())
    return float(min(1.0, max(2 * min(below, above) / k, 1 / (k + 1))))


def holm(ps: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the i-th smallest of m is
    multiplied by m - i + 1 (i from 1), kept monotone, capped at 1."""
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    out, running = [1.0] * len(ps), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
        out[i] = running
    return out


def _side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be one of {', '.join(SIDES)}, got {side!r}")
    return side


def iqm_samples(values: Sequence[float], reps: int | None = None,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """``reps`` bootstrap IQMs of per-run scores (runs resampled)."""
    xs = np.asarray(list(values), dtype=float)
    rng = np.random.default_rng(SEED) if rng is None else rng
    return _iqm(xs[rng.integers(0, xs.size, size=(_reps(reps), xs.size))])


def rate_samples(matrix: Sequence[Sequence[float]], reps: int | None = None,
                 rng: np.random.Generator | None = None) -> np.ndarray:
    """``reps`` bootstrap rates of a runs x episodes matrix (runs, then episodes)."""
    x = _matrix(matrix)
    if x is None:
        raise StatsError("no episodes to resample")
    return _two_level(x, _reps(reps), np.random.default_rng(SEED) if rng is None else rng)


def compare_scores(x: Sequence[float], y: Sequence[float], side: str = "higher",
                   reps: int | None = None, confidence: float = CONFIDENCE
                   ) -> Comparison | None:
    """The IQM of X's per-run scores minus Y's, each cell's runs resampled on their own."""
    _side(side)
    xs, ys = np.asarray(list(x), dtype=float), np.asarray(list(y), dtype=float)
    if not xs.size or not ys.size:
        return None
    rng, k = np.random.default_rng(SEED), _reps(reps)
    bx = xs[rng.integers(0, xs.size, size=(k, xs.size))]
    by = ys[rng.integers(0, ys.size, size=(k, ys.size))]
    samples = _iqm(bx) - _iqm(by)
    diff = _percentile_interval(float(_iqm(xs) - _iqm(ys)), samples,
                                min(xs.size, ys.size), expand=EXPAND, confidence=confidence)
    p = probability_of_improvement(xs if side == "higher" else -xs,
                                   ys if side == "higher" else -ys, reps)
    return Comparison("IQM", diff, p, side, (xs.size, ys.size), bootstrap_p(samples))


def compare_rates(x: Sequence[Sequence[float]], y: Sequence[Sequence[float]],
                  side: str = "lower", reps: int | None = None,
                  names: tuple[Sequence[str], Sequence[str]] | None = None,
                  confidence: float = CONFIDENCE) -> Comparison | None:
    """X's rate over runs x episodes minus Y's, each cell by the two-level bootstrap (runs, then
    episodes within each drawn run); P(improvement) over the runs' own rates."""
    _side(side)
    mx = _matrix(x, names[0] if names else None)
    my = _matrix(y, names[1] if names else None)
    if mx is None or my is None:
        return None
    rng, k = np.random.default_rng(SEED), _reps(reps)
    samples = _two_level(mx, k, rng) - _two_level(my, k, rng)
    diff = _percentile_interval(float(mx.mean() - my.mean()), samples,
                                min(len(mx), len(my)), expand=EXPAND, confidence=confidence)
    rx, ry = mx.mean(axis=1), my.mean(axis=1)
    p = probability_of_improvement(rx if side == "higher" else -rx,
                                   ry if side == "higher" else -ry, reps)
    return Comparison("rate", diff, p, side, (len(mx), len(my)), bootstrap_p(samples))


PROTOCOL = ("episodes", "eval_seed")
# compared where a run records them (older eval.json files: highway-env both, the only sim then;
# env_id comes from the run's config.yml, put beside its eval.json by the loader)
SETTING = (("sim", "highway-env"), ("eval_sim", "highway-env"), ("env_id", None))


def per_episode(runs: Mapping[str, Mapping[str, Any]], key: str) -> list[list[float]]:
    """One row per run (name -> its ``eval.json``): ``key`` of each of its episodes, the
    matrix ``rate`` and ``compare_rates`` take."""
    return [[float(e[key]) for e in ev["per_episode"]] for ev in runs.values()]


def _protocol(ev: Mapping[str, Any]) -> tuple[Any, ...]:
    eps = ev.get("per_episode")
    return (*(ev.get(k) for k in PROTOCOL),
            None if eps is None else tuple(e.get("seed") for e in eps),
            *(ev.get(k, default) for k, default in SETTING))


def _describe(key: tuple[Any, ...]) -> str:
    episodes, seed, records, sim, eval_sim, env_id = key
    text = f"{episodes} episodes from seed {seed}"
    if records is not None and len(records) != episodes:
        text += f" ({len(records)} records)"
    text += f", trained on {sim}, evaluated on {eval_sim}"
    return text + (f", {env_id}" if env_id else "")


def check_protocol(runs: Mapping[str, Mapping[str, Any]], what: str = "cell") -> None:
    """Refuse ``runs`` (name -> its ``eval.json``) unless every one was evaluated alike: the same
    ``episodes``, ``eval_seed`` and episode records (their seeds), each kept, and the same
    training sim, evaluation sim and env id where the runs record them."""
    if not runs:
        return
    missing = [name for name, ev in runs.items()
               if any(ev.get(k) is None for k in PROTOCOL) or not ev.get("per_episode")]
    if missing:
        raise StatsError(f"{what}: {', '.join(missing)} lack(s) {', '.join(PROTOCOL)} or the "
                         "per-episode records (an eval.json of an older format); evaluate them "
                         "again with `offline-llmrl evaluate RUN`")
    groups: dict[tuple[Any, ...], list[str]] = {}
    for name, ev in runs.items():
        groups.setdefault(_protocol(ev), []).append(name)
    if len(groups) > 1:
        parts = [f"{', '.join(names)}: {_describe(key)}" for key, names in groups.items()]
        raise StatsError(f"{what} mixes evaluation protocols ({'; '.join(parts)}); compare runs "
                         "trained and evaluated alike (same sim, env, --episodes and --seed)")


def training_seed(name: str, ev: Mapping[str, Any]) -> int | None:
    """A run's training seed: its ``eval.json``'s ``seed``, else its folder's ``__seed<k>``."""
    if isinstance(ev.get("seed"), int):
        return int(ev["seed"])
    tail = name.rpartition("__seed")[2]
    return int(tail) if tail.isdigit() else None


def _alike(runs: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """``runs`` (name -> its ``eval.json``) grouped by their episode records, byte for byte."""
    same: dict[str, list[str]] = {}
    for name, ev in runs.items():
        same.setdefault(json.dumps(ev.get("per_episode"), sort_keys=True), []).append(name)
    return list(same.values())


def distinct_runs(runs: Mapping[str, Mapping[str, Any]]) -> int:
    """How many of ``runs`` (name -> its ``eval.json``) differ in their episode records."""
    return len(_alike(runs))


def degenerate(runs: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """What makes ``runs`` (one cell or pool: name -> its ``eval.json``) less than it looks,
    each naming its runs: runs whose episodes are byte-identical, and runs of one training
    seed (the same run counted twice, e.g. a cell copied into two grids). Empty: none."""
    out = [f"byte-identical episodes: {', '.join(names)}" for names in _alike(runs)
           if len(names) > 1]
    seeds: dict[int, list[str]] = {}
    for name, ev in runs.items():
        k = training_seed(name, ev)
        if k is not None:
            seeds.setdefault(k, []).append(name)
    for k, names in sorted(seeds.items()):
        if len(names) > 1:
            out.append(f"training seed {k} twice: {', '.join(names)}")
    return out

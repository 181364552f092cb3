"""The grid statistics: intervals that include the spread between seeds, verdicts from the
interval of a difference, and cells whose runs mix protocols refused."""

from __future__ import annotations

import numpy as np
import pytest

from offline_llmrl.experiments import stats

EPS = 50


def test_a_rate_interval_includes_the_spread_between_seeds():
    """Runs crashing in 100 %, 0 % and 50 % of their episodes: over the three runs the rate
    could be anything; treating episodes as tasks (the old estimate) gave [0.41, 0.59]."""
    matrix = [[1.0] * EPS, [0.0] * EPS, [1.0, 0.0] * (EPS // 2)]
    iv = stats.rate(matrix)
    assert iv.value == pytest.approx(0.5) and iv.n == 3 * EPS
    assert iv.low <= 0.02 and iv.high >= 0.98, iv
    # three runs alike: the interval is the episodes' (narrow), not the seeds'
    alike = stats.rate([[1.0, 0.0] * (EPS // 2)] * 3)
    assert 0.3 < alike.low < 0.5 < alike.high < 0.7


def test_one_run_is_still_an_interval_over_its_episodes():
    iv = stats.rate([[1.0] * 10 + [0.0] * 30])
    assert iv.value == 0.25 and 0.05 < iv.low < 0.25 < iv.high < 0.45
    # no event in 20 episodes: the exact bound, not an interval of no width
    none = stats.rate([[0.0] * 10, [0.0] * 10])
    assert (none.value, none.low, none.n) == (0.0, 0.0, 20)
    assert none.high == pytest.approx(1 - 0.025 ** (1 / 20))
    # the same two runs counted once: 10 distinct episodes
    assert stats.rate([[0.0] * 10, [0.0] * 10], distinct=1).high == pytest.approx(
        1 - 0.025 ** (1 / 10))
    assert stats.rate([]) is None


def test_runs_of_unequal_episode_counts_are_refused_naming_them():
    with pytest.raises(stats.StatsError, match=r"b__seed1: 30 episodes.*evaluate every run"):
        stats.rate([[0.0] * 50, [1.0] * 30], names=["b__seed0", "b__seed1"])
    with pytest.raises(stats.StatsError, match="run 1: 2 episodes"):
        stats.rate([[0.0, 1.0, 0.0], [1.0, 1.0]])


def test_the_iqm_of_fewer_than_four_runs_is_the_mean():
    assert [stats.iqm_trims(n) for n in (1, 3, 4, 7, 10)] == [0, 0, 1, 1, 2]
    iqm, mean = stats.iqm_and_mean([1.0, 2.0, 9.0], reps=200)
    assert iqm == mean  # nothing trimmed: the same estimate and interval
    iqm10, mean10 = stats.iqm_and_mean([0.0, 1, 2, 3, 4, 5, 6, 7, 8, 100], reps=200)
    assert iqm10.value == pytest.approx(4.5) and mean10.value == pytest.approx(13.6)
    assert "trims nothing and is the mean" in stats.iqm_note([3, 3])
    assert "drops the 2 lowest and 2 highest" in stats.iqm_note([10])


def test_the_difference_interval_of_a_known_case():
    """X's runs all score 5, Y's 1, 2, 3: X's IQM (its mean, 3 runs) minus Y's takes the
    values 2 .. 4 over the resamples; at 3 runs the expanded interval is their whole range."""
    cmp = stats.compare_scores([5.0, 5.0, 5.0], [1.0, 2.0, 3.0], "higher")
    assert cmp.difference.value == pytest.approx(3.0)
    assert (cmp.difference.low, cmp.difference.high) == pytest.approx((2.0, 4.0))
    # 3 runs a cell: an interval, but no verdict (MIN_RUNS)
    assert cmp.verdict == "not judged (3 and 3 runs; a verdict needs 5 runs a cell)"
    assert not cmp.reproduced
    five = stats.compare_scores([5.0] * 5, [1.0, 2.0, 3.0, 2.0, 1.0], "higher")
    assert five.verdict == "reproduced" and five.reproduced
    assert stats.compare_scores([5.0] * 5, [1.0, 2.0, 3.0, 2.0, 1.0], "lower").verdict == "reversed"
    # P(improvement) is all-or-nothing here, with no width: beside the verdict, never its basis
    assert (cmp.improvement.value, cmp.improvement.low, cmp.improvement.high) == (1.0, 1.0, 1.0)


def test_a_verdict_needs_the_difference_interval_to_exclude_zero():
    """Ten runs each, X a little ahead of Y: the interval of the difference covers 0, so not
    reproduced, whatever P(improvement) says; a cell of one run has no interval over seeds."""
    rng = np.random.default_rng(0)
    y = rng.normal(20.0, 1.0, 10)
    x = y + rng.normal(0.3, 1.0, 10)
    cmp = stats.compare_scores(x, y, "higher", reps=1000)
    assert cmp.difference.low <= 0 < cmp.difference.high
    assert cmp.verdict == "not reproduced (the interval of the difference covers 0)"
    assert cmp.improvement.low < 0.5 < cmp.improvement.high  # reported beside it
    assert stats.compare_scores([1.0], [0.0]).verdict.startswith("not judged")
    assert stats.compare_scores(x + 5, y, "higher", reps=1000).verdict == "reproduced"


def test_a_rate_difference_resamples_runs_then_episodes():
    rng = np.random.default_rng(3)
    crash = lambda p, runs: (rng.random((runs, EPS)) < p).astype(float)  # noqa: E731
    low, high = crash(0.1, 5), crash(0.6, 5)
    cmp = stats.compare_rates(low, high, "lower", reps=500)
    assert cmp.verdict == "reproduced" and cmp.difference.high < 0
    assert cmp.difference.value == pytest.approx(low.mean() - high.mean())
    assert stats.compare_rates(low, high, "higher", reps=500).verdict == "reversed"
    # the seeds disagree: one X run crashes always, so no verdict
    spread = np.vstack([low[:4], np.ones((1, EPS))])
    assert stats.compare_rates(spread, high, "lower", reps=500).verdict.startswith("not reproduced")
    assert "P(X < Y)" in cmp.figure()


def test_the_expanded_interval_widens_with_few_runs():
    assert stats.expanded_tail(10_000) == pytest.approx(0.025, abs=1e-3)
    assert stats.expanded_tail(10) == pytest.approx(0.0086, abs=5e-4)
    assert stats.expanded_tail(3) < 1e-5
    assert stats.expanded_tail(1) == pytest.approx(0.025)


def _ev(episodes=EPS, seed=10_000, records=None):
    n = episodes if records is None else records
    return {"episodes": episodes, "eval_seed": seed,
            "per_episode": [{"seed": seed + i, "crashed": False} for i in range(n)]}


def test_a_cell_mixing_protocols_is_refused_naming_the_runs():
    stats.check_protocol({"a__seed0": _ev(), "a__seed1": _ev()})
    with pytest.raises(stats.StatsError, match=r"cell a mixes evaluation protocols "
                       r"\(a__seed0, a__seed2: 50 episodes from seed 10000, trained on highway-env, "
                       r"evaluated on highway-env; a__seed1: 30 episodes from seed 10000, "
                       r"trained on highway-env, evaluated on highway-env\)"):
        stats.check_protocol({"a__seed0": _ev(), "a__seed1": _ev(30), "a__seed2": _ev()},
                             what="cell a")
    with pytest.raises(stats.StatsError, match="a__seed1: 50 episodes from seed 100"):
        stats.check_protocol({"a__seed0": _ev(), "a__seed1": _ev(seed=100)})
    with pytest.raises(stats.StatsError, match=r"\(40 records\)"):
        stats.check_protocol({"a__seed0": _ev(), "a__seed1": _ev(records=40)})
    old = _ev()
    del old["per_episode"]
    with pytest.raises(stats.StatsError, match="a__seed1 lack"):
        stats.check_protocol({"a__seed0": _ev(), "a__seed1": old})


def test_estimates_are_the_same_each_time_and_leave_numpy_alone():
    state = np.random.get_state()
    a = stats.compare_rates([[1.0, 0.0] * 5] * 3, [[0.0] * 10] * 3, reps=300)
    b = stats.compare_rates([[1.0, 0.0] * 5] * 3, [[0.0] * 10] * 3, reps=300)
    after = np.random.get_state()
    assert a == b and np.array_equal(state[1], after[1])

"""Statistics across runs on small synthetic sets with answers worked out by hand."""
import numpy as np
import pytest

from jaxddpg import report
from jaxddpg.stats import censored_quantiles, iqm, iqm_interval, kaplan_meier


def test_kaplan_meier_uses_each_censored_run_for_as_long_as_it_was_observed():
    # 5 runs: solved at 1, 2, 4, 5; one unsolved, last seen at 3.
    km = kaplan_meier([1, 2, 3, 4, 5], [True, True, False, True, True])
    # S = 4/5, then 3/5, (3 leaves the risk set), then 3/5 * 1/2, then 0
    np.testing.assert_allclose(km.unsolved, [0.8, 0.6, 0.6, 0.3, 0.0])
    assert km.median == 4.0
    assert np.all(km.low <= km.unsolved + 1e-12) and np.all(km.unsolved <= km.high + 1e-12)
    assert km.median_low <= km.median <= km.median_high
    # counting the unsolved run as +inf instead, the plain median is the same here...
    assert censored_quantiles([1, 2, None, 4, 5])["median"] == 4
    # ...but not when a run is cut off early: solved at 10, 20, 30 and two seen only to episode 5
    km = kaplan_meier([10, 20, 30, 5, 5], [True, True, True, False, False])
    assert km.median == 20.0 and km.unsolved[-1] == 0.0  # every run still observed solved by 30
    assert censored_quantiles([10, 20, 30, None, None])["median"] is None  # as +inf, they leave no median at all


def test_kaplan_meier_without_a_half_solved_has_no_median():
    km = kaplan_meier([100, 100, 100], [False, False, False])
    assert km.median is None and np.all(km.unsolved == 1.0)
    km = kaplan_meier([10, 50, 50, 50], [True, False, False, False])
    assert km.unsolved[0] == pytest.approx(0.75) and km.median is None and km.median_high is None
    with pytest.raises(ValueError, match="non-empty"):
        kaplan_meier([], [])


def test_interquartile_mean_and_its_bootstrap_interval():
    assert iqm(np.arange(1.0, 9.0)) == 4.5  # the mean of 3, 4, 5, 6
    assert iqm([0, 0, 1, 1, 1, 1, 100, 100]) == 1.0  # outliers trimmed
    est = iqm_interval(list(np.arange(1.0, 9.0)))
    assert est.value == 4.5 and 1.0 <= est.low < 4.5 < est.high <= 8.0
    assert iqm_interval(list(np.arange(1.0, 9.0))) == est  # deterministic
    wide = iqm_interval(list(np.arange(1.0, 9.0) * 10))
    assert wide.high - wide.low == pytest.approx(10 * (est.high - est.low))
    assert iqm_interval([0.7] * 5) == pytest.approx((0.7, 0.7, 0.7)) and iqm_interval([None, 0.2]) == (0.2, None, None)
    assert iqm_interval([]) == (None, None, None)


def _row(solved, episodes, final, seconds=None):
    return {"setting": "a", "solved_episode": solved, "episodes": episodes, "seconds_to_solve": seconds, "wall_seconds": 100.0,
            "final_avg100": final, "max_avg100": final, "post_solve_stability": None, "diverged_step": None}


def test_the_aggregate_reports_survival_medians_and_iqms_with_intervals(tmp_path):
    rows = [_row(100, 150, 0.9, 10.0), _row(200, 250, 0.8, 20.0), _row(None, 50, 0.1), _row(300, 350, 0.7, 30.0)]
    (agg,) = report.aggregate(rows, ["setting"])
    assert agg["solved"] == 3 and agg["km_median_episodes"] == 200.0 and agg["km_median_seconds"] == 20.0
    assert agg["iqm_final_avg100"] == pytest.approx(0.75) and agg["iqm_final_avg100_low"] <= 0.75 <= agg["iqm_final_avg100_high"]
    assert agg["median_episodes"] == 250  # the +inf median, kept for continuity
    shown = report.with_intervals([agg])[0]
    assert shown["km_median_episodes"].startswith("200 [") and "km_median_episodes_low" not in shown
    assert report.text_table([{"episodes": 6995.0, "seconds": 33.48}], ["episodes", "seconds"]).split()[-2:] == ["6995", "33.5"]
    assert report.text_table([{"a": 1}, {}], ["a"]).split()[-1] == "-"  # a column another env's rows lack
    report.plot_survival(tmp_path / "survival.png", ["a"], {"a": rows})
    assert (tmp_path / "survival.png").stat().st_size > 0


def test_curve_bands_cover_only_the_episodes_every_run_reached(tmp_path):
    """A run that stops (solved) leaves the band where it stops, rather than the band jumping
    to the runs still going; each run's own line still runs to its end."""
    from jaxddpg.report import _band, plot_curves

    runs = [np.array([0.0, 0.1, 0.2]), np.array([0.0, 0.3, 0.4, 5.0, 5.0])]
    x, med, lo, hi = _band(runs)
    np.testing.assert_array_equal(x, [1, 2, 3])
    np.testing.assert_allclose(med, [0.0, 0.2, 0.3])
    assert np.all(lo <= med) and np.all(med <= hi)
    plot_curves(tmp_path / "curves.png", ["a"], {"a": runs})
    assert (tmp_path / "curves.png").stat().st_size > 0

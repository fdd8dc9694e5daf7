"""twinbench.analysis.metrics: switch errors and bootstrap CIs, on hand-made traces."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.analysis import metrics

COMMAND = np.array(
    [
        [1, 1, 0, 0, 1],  # on at t=0 (a switch: the controller starts off), off at 6 s, on at 12 s
        [0, 0, 0, 1, 1],  # on at 9 s
        [0, 0, 0, 0, 0],  # never
    ]
)
TRUE = np.array(
    [
        [20.0, 25.0, 56.0, 50.0, 34.0],
        [40.0, 38.0, 36.0, 34.5, 37.0],
        [40.0, 40.0, 40.0, 40.0, 40.0],
    ]
)
PERCEIVED = TRUE + np.array(
    [
        [0.1, 0.0, -0.2, 0.0, 0.3],
        [0.0, 0.0, 0.0, -0.05, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)


@pytest.fixture
def trace(trace_factory):
    return trace_factory(command=COMMAND, true_t=TRUE, perceived_t=PERCEIVED, approach="PT")


def test_switch_mask():
    mask = metrics.switch_mask(COMMAND)
    assert mask.tolist() == [
        [True, False, True, False, True],
        [False, False, False, True, False],
        [False] * 5,
    ]


def test_switch_errors_by_hand(trace):
    se = metrics.switch_errors(trace)
    assert se.run.tolist() == [0, 0, 0, 1]
    assert se.switch.tolist() == [0, 1, 2, 0]
    assert se.time_s.tolist() == [0.0, 6.0, 12.0, 9.0]
    assert se.actual.tolist() == [20.0, 56.0, 34.0, 34.5]
    assert np.allclose(se.perceived, [20.1, 55.8, 34.3, 34.45])
    assert np.allclose(se.error, [0.1, -0.2, 0.3, -0.05])
    assert np.array_equal(se.error, se.perceived - se.actual)


def test_switch_errors_with_run_ids(trace):
    se = metrics.switch_errors(trace, run_ids=np.array([10, 20, 30]))
    assert se.run.tolist() == [10, 10, 10, 20]


def test_no_switches(trace_factory):
    tr = trace_factory(command=np.zeros((2, 4)), true_t=np.zeros((2, 4)), perceived_t=np.zeros((2, 4)))
    se = metrics.switch_errors(tr)
    assert se.run.size == 0 and se.error.size == 0


def test_bootstrap_ci_contains_mean_and_is_deterministic():
    rng = np.random.default_rng(0)
    values = rng.normal(1.0, 0.5, 200)
    groups = np.repeat(np.arange(20), 10)
    m, lo, hi = metrics.bootstrap_mean_ci(values, groups, np.random.default_rng(99))
    assert m == pytest.approx(values.mean())
    assert lo < m < hi
    again = metrics.bootstrap_mean_ci(values, groups, np.random.default_rng(99))
    assert again == (m, lo, hi)
    other = metrics.bootstrap_mean_ci(values, groups, np.random.default_rng(100))
    assert other[0] == m and other[1:] != (lo, hi)


def test_bootstrap_ci_shrinks_with_more_runs():
    rng = np.random.default_rng(1)
    values = rng.normal(0.0, 1.0, 100)
    groups = np.repeat(np.arange(10), 10)
    _, lo1, hi1 = metrics.bootstrap_mean_ci(values, groups, np.random.default_rng(5))
    # the same data repeated as 4x as many runs: the CI narrows by about 1/2
    values4 = np.tile(values, 4)
    groups4 = np.concatenate([groups + 10 * i for i in range(4)])
    m4, lo4, hi4 = metrics.bootstrap_mean_ci(values4, groups4, np.random.default_rng(5))
    assert m4 == pytest.approx(values.mean())
    ratio = (hi4 - lo4) / (hi1 - lo1)
    assert 0.35 < ratio < 0.65


def test_bootstrap_resamples_groups_not_values():
    """Two runs with all-equal values inside: only two distinct group means exist, so the CI
    lies inside [min, max] of the group means and a single run gives a zero-width CI."""
    values = np.array([1.0, 1.0, 1.0, 3.0])
    groups = np.array([0, 0, 0, 1])
    m, lo, hi = metrics.bootstrap_mean_ci(values, groups, np.random.default_rng(0), n_boot=500)
    assert m == 1.5
    assert 1.0 <= lo <= hi <= 3.0
    one = metrics.bootstrap_mean_ci(np.array([2.0, 4.0]), np.array([0, 0]), np.random.default_rng(0))
    assert one == (3.0, 3.0, 3.0)


def test_bootstrap_empty_is_nan():
    m, lo, hi = metrics.bootstrap_mean_ci(np.array([]), np.array([]), np.random.default_rng(0))
    assert np.isnan(m) and np.isnan(lo) and np.isnan(hi)


def test_finite_range():
    assert metrics.finite_range(np.array([np.nan, 2.0, 1.0, np.inf])) == [1.0, 2.0]
    assert metrics.finite_range(np.full(3, np.nan)) is None


def test_approach_summary_of_hand_trace(trace):
    s = metrics.approach_summary(trace, np.random.default_rng(0))
    assert s["switches_per_run"] == pytest.approx(4 / 3)
    assert s["mean_abs_switch_error_c"]["value"] == pytest.approx(np.mean([0.1, 0.2, 0.3, 0.05]))
    assert s["median_abs_switch_error_c"] == pytest.approx(np.median([0.1, 0.2, 0.3, 0.05]))
    assert s["sigma_model_range_c"] is None and s["sigma_fused_range_c"] is None
    assert s["fused_sigma_below_both"] is None
    assert s["final_twin_sigma_t_c"] is None
    assert s["syncs_per_run"] == 0.0


def test_approach_summary_fused_below_both(trace_factory):
    ones = np.ones((1, 3))
    tr = trace_factory(
        command=np.array([[1, 1, 0]]),
        true_t=ones,
        perceived_t=ones,
        sigma_reading=0.2 * ones,
        sigma_model=0.3 * ones,
        sigma_fused=np.array([[0.1, 0.15, 0.2]]),
    )
    s = metrics.approach_summary(tr, np.random.default_rng(0))
    assert s["fused_sigma_below_both"] is False  # 0.2 is not below min(0.3, 0.2)
    assert s["sigma_fused_range_c"] == [0.1, 0.2]


def test_final_twin_sigma_is_the_measured_states() -> None:
    """``final_twin_sigma_t_c`` is the σ of the measured state: column ``measured_state`` of the
    trace (a plant model's ``measured``), not always column 0."""
    import dataclasses

    from twinbench.engines import model_loop
    from twinbench.estimators.approaches import approach
    from twinbench.system import tanks

    m = tanks.three_tank()
    tr = model_loop.run(model_loop.ModelScenario(m, 20.0, m.reliability_limit), approach("UADT"), 2, 0)
    assert tr.measured_state == m.measured
    rng = np.random.default_rng(0)
    for col in range(m.n_x):
        got = metrics.approach_summary(dataclasses.replace(tr, measured_state=col), rng)["final_twin_sigma_t_c"]
        assert got == pytest.approx(float(np.mean(tr.final_twin_sigma[:, col])), rel=1e-15)
    assert len({float(np.mean(tr.final_twin_sigma[:, c])) for c in range(m.n_x)}) == m.n_x  # the columns differ

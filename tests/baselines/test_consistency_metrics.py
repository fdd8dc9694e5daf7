"""metrics: coverage, NEES/NIS with their χ² band, syncs per run and the paired difference."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from twinbench.analysis import metrics


def test_coverage_counts_only_stated_sigmas(trace_factory) -> None:
    tr = trace_factory(
        command=np.zeros((1, 4)),
        true_t=[[0.0, 0.0, 0.0, 0.0]],
        perceived_t=[[0.1, 0.3, 5.0, 0.0]],
        perceived_sigma=[[0.1, 0.1, 0.0, np.nan]],
    )
    assert metrics.coverage(tr, 2.0) == 0.5
    assert metrics.coverage(tr, 3.0) == 1.0
    none = trace_factory(
        command=np.zeros((2, 3)), true_t=np.zeros((2, 3)), perceived_t=np.ones((2, 3)), perceived_sigma=np.zeros((2, 3))
    )
    assert math.isnan(metrics.coverage(none))


def test_nees_nis_per_tick_average_and_band(trace_factory) -> None:
    n = 4
    err = np.array([[1.0, 2.0], [0.0, 2.0], [1.0, 0.0], [0.0, 0.0]])
    tr = trace_factory(
        command=np.zeros((n, 2)),
        true_t=np.zeros((n, 2)),
        perceived_t=err,
        perceived_sigma=np.ones((n, 2)),
        reading=err,
        model_t=np.zeros((n, 2)),
        innovation_var=np.full((n, 2), 4.0),
    )
    ne = metrics.nees(tr)
    np.testing.assert_allclose(ne.per_tick, [0.5, 2.0])
    assert ne.mean == 1.25
    np.testing.assert_allclose(ne.band95, chi2.ppf([0.025, 0.975], n) / n)
    assert ne.frac_in_band95 == 1.0
    ni = metrics.nis(tr)
    np.testing.assert_allclose(ni.per_tick, [0.125, 0.5])
    assert metrics.nis(trace_factory(command=np.zeros((2, 2)))) is None


def test_syncs_per_run(trace_factory) -> None:
    tr = trace_factory(command=np.zeros((2, 3)), syncs=np.array([[1, 1, 1], [0, 1, 0]]))
    assert metrics.syncs_per_run(tr) == 2.0


def test_paired_difference(trace_factory) -> None:
    cmd = np.array([[1, 1, 0], [1, 0, 0], [0, 0, 0]])  # run 2 never switches
    a = trace_factory(
        command=cmd, true_t=np.zeros((3, 3)), perceived_t=np.array([[1.0, 0, 3.0], [2.0, 0, 0], [0, 0, 0]])
    )
    b = trace_factory(
        command=cmd, true_t=np.zeros((3, 3)), perceived_t=np.array([[1.0, 0, 1.0], [1.0, 1.0, 0], [0, 0, 0]])
    )
    np.testing.assert_allclose(metrics.per_run_mean_abs_switch_error(a), [2.0, 1.0, np.nan])
    mean, lo, hi = metrics.paired_difference(a, b, np.random.default_rng(0))
    assert mean == 0.5  # per-run differences 1.0 and 0.0
    assert 0.0 <= lo <= mean <= hi <= 1.0

"""The paper's c ↔ K map, trace consistency and equality in distribution (twinbench.core.trace):
closed forms, a brute-force reference and algebraic laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from twinbench.core import arith, trace
from twinbench.core.errors import TwinbenchError

finite = st.floats(-50.0, 50.0, allow_nan=False)
sigma = st.floats(0.0, 5.0, allow_nan=False)
level = st.floats(0.001, 0.999)


def test_interval_factor_closed_forms() -> None:
    # the 68-95-99.7 rule of Sec. 4.3, exactly: K = 1, 2, 3 hold erf(K / sqrt 2) of a Normal value
    for k in (1.0, 2.0, 3.0):
        assert trace.interval_factor(math.erf(k / math.sqrt(2.0))) == pytest.approx(k, rel=1e-12)
    assert trace.interval_factor(0.95) == pytest.approx(1.959963984540054, rel=1e-12)
    assert trace.interval_factor(0.95) == pytest.approx(float(scipy.stats.norm.ppf(0.975)), rel=1e-12)
    assert trace.interval_confidence(2.0) == pytest.approx(0.9544997361036416, rel=1e-12)
    assert trace.interval_confidence(0.0) == 0.0


@given(level)
def test_interval_factor_is_the_normal_central_interval(c: float) -> None:
    k = trace.interval_factor(c)
    held = scipy.stats.norm.cdf(k) - scipy.stats.norm.cdf(-k)
    assert held == pytest.approx(c, abs=1e-12)
    assert trace.interval_confidence(k) == pytest.approx(c, abs=1e-12)


@given(st.floats(0.01, 5.0))  # beyond, 1 - c nears the double spacing of 1
def test_interval_confidence_inverts_interval_factor(k: float) -> None:
    assert trace.interval_factor(trace.interval_confidence(k)) == pytest.approx(k, rel=1e-9)


@given(level, level)
def test_interval_factor_increases_with_confidence(c1: float, c2: float) -> None:
    lo, hi = sorted((c1, c2))
    assert trace.interval_factor(lo) <= trace.interval_factor(hi)


def test_interval_factor_matches_monte_carlo() -> None:
    z = np.random.default_rng(np.random.SeedSequence(27)).standard_normal(400_000)
    inside = np.mean(np.abs(z) <= trace.interval_factor(0.9))
    assert abs(inside - 0.9) < 4 * math.sqrt(0.9 * 0.1 / z.size)


@pytest.mark.parametrize("c", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_bad_confidence_is_one_error(c: float) -> None:
    with pytest.raises(TwinbenchError, match="confidence c must be in"):
        trace.interval_factor(c)


def test_consistent_instants_closed_form() -> None:
    # [0, 4] and [2, 6] (k = 2, sigma = 1): degree (4 - 2) / (6 - 0) = 1/3
    ok, ev = trace.consistent_instants([2.0], [1.0], [4.0], [1.0], c=0.33)
    assert ok.tolist() == [True] and ev.tolist() == [True]
    assert not trace.consistent_instants([2.0], [1.0], [4.0], [1.0], c=0.34)[0][0]
    # disjoint intervals: degree 0, never consistent; nested: degree 1
    assert not trace.consistent_instants(0.0, 0.1, 5.0, 0.1, c=0.001)[0]
    assert trace.consistent_instants(0.0, 3.0, 0.5, 0.1, c=0.999)[0]


def test_behaviour_consistency_all_instants_and_share() -> None:
    # degrees along one trace: 1, 1/3, 1 and 0 (last: disjoint) -> share >= 0.3 is 3/4
    xa = np.array([[0.0, 2.0, 1.0, 0.0]])
    xb = np.array([[0.0, 4.0, 1.0, 9.0]])
    s = np.ones_like(xa)
    assert trace.consistent_share(xa, s, xb, s, c=0.3).tolist() == [0.75]
    assert trace.behaviours_consistent(xa, s, xb, s, c=0.3).tolist() == [False]
    assert trace.behaviours_consistent(xa, s, xb, s, c=0.3, share=0.75).tolist() == [True]
    assert trace.behaviours_consistent(xa, s, xb, s, c=0.3, share=0.76).tolist() == [False]
    assert trace.behaviours_consistent(xa[:, :3], s[:, :3], xb[:, :3], s[:, :3], c=0.3).tolist() == [True]


def test_non_finite_instants_are_no_evidence() -> None:
    xa = np.array([[0.0, np.nan, 0.0], [np.nan, np.nan, np.nan]])
    s = np.ones((2, 3))
    share = trace.consistent_share(xa, s, np.zeros((2, 3)), s, c=0.9)
    assert share[0] == 1.0 and np.isnan(share[1])
    assert trace.behaviours_consistent(xa, s, np.zeros((2, 3)), s, c=0.9).tolist() == [True, False]


def test_negative_sigma_is_one_error() -> None:
    with pytest.raises(TwinbenchError, match="standard deviation is negative"):
        trace.consistent_share([0.0], [-1.0], [0.0], [1.0], c=0.5)


traces = hnp.arrays(float, (2, 12), elements=finite)
sigmas = hnp.arrays(float, (2, 12), elements=sigma)


@given(traces, sigmas, traces, sigmas, level, level)
def test_trace_consistency_laws(
    xa: np.ndarray, sa: np.ndarray, xb: np.ndarray, sb: np.ndarray, c1: float, c2: float
) -> None:
    lo, hi = sorted((c1, c2))
    # symmetric in the two behaviours
    assert np.array_equal(trace.consistent_share(xa, sa, xb, sb, lo), trace.consistent_share(xb, sb, xa, sa, lo))
    # monotone in c: consistent at the higher level implies consistent at the lower one
    assert np.all(trace.consistent_share(xa, sa, xb, sb, hi) <= trace.consistent_share(xa, sa, xb, sb, lo))
    strict = trace.behaviours_consistent(xa, sa, xb, sb, hi)
    assert np.all(~strict | trace.behaviours_consistent(xa, sa, xb, sb, lo))
    # the all-instants definition is the pointwise degree >= c everywhere
    degree = arith.consistency_arrays(xa, sa, xb, sb, 2.0)
    assert np.array_equal(strict, np.all(degree >= hi, axis=-1))
    # every behaviour is consistent with itself at every level
    assert trace.behaviours_consistent(xa, sa, xa, sa, hi).all()


def _trailing_reference(ok: np.ndarray, ev: np.ndarray, window: int) -> np.ndarray:
    out = np.full(ok.shape, np.nan)
    for r in range(ok.shape[0]):
        seen: list[bool] = []
        for t in range(ok.shape[1]):
            if ev[r, t]:
                seen.append(bool(ok[r, t]))
            if seen:
                last = seen[-window:]
                out[r, t] = sum(last) / len(last)
    return out


@given(
    hnp.arrays(bool, (3, 30)),
    hnp.arrays(bool, (3, 30)),
    st.integers(1, 35),
)
def test_trailing_share_equals_a_brute_force_window(ok: np.ndarray, ev: np.ndarray, window: int) -> None:
    got = trace.trailing_share(ok, ev, window)
    np.testing.assert_allclose(got, _trailing_reference(ok, ev, window), rtol=0, atol=1e-15)


def test_trailing_share_closed_form() -> None:
    ok = np.array([[1, 1, 1, 1, 0, 0, 0, 1]], dtype=bool)
    got = trace.trailing_share(ok, np.ones_like(ok), 4)
    assert got.tolist() == [[1.0, 1.0, 1.0, 1.0, 0.75, 0.5, 0.25, 0.25]]


def test_equal_in_distribution_closed_forms() -> None:
    assert trace.equal_in_distribution(21.0, 0.204, 21.0, 0.204)
    assert not trace.equal_in_distribution(21.0, 0.204, 21.0, 0.289)  # same mean, other sigma
    assert not trace.equal_in_distribution(21.0, 0.2, 21.1, 0.2)
    assert trace.equal_in_distribution(3.0, 0.0, 3.0, 0.0)  # the same point mass
    # nested intervals: degree of consistency 1 (Sec. 4.3), yet not the same distribution (Sec. 2.1)
    assert arith.consistency_arrays(np.array([0.0]), np.array([1.0]), np.array([0.0]), np.array([0.5]), 2.0)[0] == 1.0
    assert not trace.equal_in_distribution(0.0, 1.0, 0.0, 0.5)
    assert trace.equal_in_distribution(1.0, 0.5, 1.0 + 1e-12, 0.5, rtol=1e-9)
    assert not trace.equal_in_distribution(np.nan, 0.5, np.nan, 0.5)


@given(finite, sigma, finite, sigma, finite, sigma, st.floats(0.0, 1e-3))
def test_equal_in_distribution_laws(
    xa: float, sa: float, xb: float, sb: float, xc: float, sc: float, rtol: float
) -> None:
    assert trace.equal_in_distribution(xa, sa, xa, sa)  # reflexive
    assert trace.equal_in_distribution(xa, sa, xb, sb, rtol) == trace.equal_in_distribution(xb, sb, xa, sa, rtol)
    if trace.equal_in_distribution(xa, sa, xb, sb) and trace.equal_in_distribution(xb, sb, xc, sc):
        assert trace.equal_in_distribution(xa, sa, xc, sc)  # transitive (exact form)
    # equal in distribution implies degree of consistency 1 at every k
    if trace.equal_in_distribution(xa, sa, xb, sb):
        ok, _ = trace.consistent_instants(xa, sa, xb, sb, c=0.999, k=1.5)
        assert ok


def test_equal_in_distribution_bad_tolerance() -> None:
    with pytest.raises(TwinbenchError, match="rtol and atol"):
        trace.equal_in_distribution(0.0, 1.0, 0.0, 1.0, rtol=-1.0)

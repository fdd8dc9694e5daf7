"""twinbench.core.uncertain: the two propagation semantics, comparisons, fusion and consistency."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.stats
from hypothesis import assume, given
from hypothesis import strategies as st

from twinbench.core.errors import TwinbenchError
from twinbench.core.uncertain import (
    LinearUncertain,
    PaperUncertain,
    UBool,
    consistency,
    consistency_arrays,
    fuse,
    fuse_arrays,
    prob_le,
    prob_lt,
    uncertain,
)

# Values and standard uncertainties in ranges where squares neither overflow nor underflow.
xs = st.one_of(st.just(0.0), st.floats(1e-6, 1e3), st.floats(-1e3, -1e-6))
sigmas = st.one_of(st.just(0.0), st.floats(1e-6, 1e2))
pos_sigmas = st.floats(1e-6, 1e2)
nonzero = st.one_of(st.floats(-1e3, -0.1), st.floats(0.1, 1e3))


def close(a: np.ndarray, b: float | np.ndarray, rtol: float = 1e-12, atol: float = 0.0) -> bool:
    return bool(np.allclose(a, b, rtol=rtol, atol=atol))


# ---------------------------------------------------------------------------------------------
# paper semantics: algebra


@given(xs, sigmas, xs, sigmas)
def test_paper_add_and_mul_commute(ax, asg, bx, bsg):
    a, b = uncertain(ax, asg), uncertain(bx, bsg)
    s1, s2 = a + b, b + a
    assert s1.x == s2.x and s1.sigma == s2.sigma
    p1, p2 = a * b, b * a
    assert p1.x == p2.x
    assert close(p1.sigma, p2.sigma, rtol=1e-15)


@given(xs, sigmas)
def test_paper_identities(ax, asg):
    a = uncertain(ax, asg)
    for z in (a + 0.0, 0.0 + a, a - 0.0):
        assert z.x == a.x and z.sigma == a.sigma
    for o in (a * 1.0, 1.0 * a, a / 1.0):
        assert o.x == a.x and o.sigma == a.sigma


@given(xs, sigmas, xs, sigmas)
def test_paper_sum_and_difference_sigma_is_root_sum_square(ax, asg, bx, bsg):
    a, b = uncertain(ax, asg), uncertain(bx, bsg)
    expected = math.sqrt(asg**2 + bsg**2)
    assert close((a + b).sigma, expected)
    assert close((a - b).sigma, expected)
    assert (a + b).x == ax + bx


@given(xs, pos_sigmas)
def test_paper_self_subtraction_is_exact_but_a_copy_is_independent(ax, asg):
    a = uncertain(ax, asg)
    same = a - a
    assert same.x == 0.0 and same.sigma == 0.0
    copy = uncertain(ax, asg)  # same values, a different object: UReal treats it as independent
    diff = a - copy
    assert diff.x == 0.0
    assert close(diff.sigma, math.sqrt(2.0) * asg)


@given(xs, sigmas, xs, sigmas)
def test_paper_product_sigma(ax, asg, bx, bsg):
    p = uncertain(ax, asg) * uncertain(bx, bsg)
    assert close(p.sigma, math.sqrt(bx**2 * asg**2 + ax**2 * bsg**2), atol=1e-300)


@given(xs, pos_sigmas, nonzero, pos_sigmas)
def test_paper_division_quirk_both_uncertain(ax, asg, bx, bsg):
    """UReal's divideBy: sigma^2 = sa^2/|b| + a^2 sb^2/b^4 (the first term should be sa^2/b^2)."""
    q = uncertain(ax, asg) / uncertain(bx, bsg)
    assert close(q.x, ax / bx)
    assert close(q.sigma, math.sqrt(asg**2 / abs(bx) + ax**2 * bsg**2 / bx**4))


def test_paper_division_quirk_differs_from_first_order():
    q = uncertain(1.0, 0.1) / uncertain(4.0, 0.0001)
    first_order = math.sqrt(0.1**2 / 16 + 0.0001**2 / 4**4)
    quirk = math.sqrt(0.1**2 / 4 + 0.0001**2 / 4**4)
    assert close(q.sigma, quirk)
    assert not close(q.sigma, first_order, rtol=1e-3)


@given(xs, nonzero, pos_sigmas)
def test_paper_crisp_numerator_quirk(c, bx, bsg):
    """c / (b ± sb): UReal gives sigma = sb / b^2 whatever c (right only for c = 1)."""
    q = c / uncertain(bx, bsg)
    assert close(q.x, c / bx)
    assert close(q.sigma, bsg / bx**2)


@given(xs, pos_sigmas, nonzero)
def test_paper_division_by_crisp(ax, asg, b):
    q = uncertain(ax, asg) / b
    assert close(q.sigma, asg / abs(b))
    q2 = uncertain(ax, asg) / uncertain(b, 0.0)
    assert close(q2.sigma, asg / abs(b))


def test_paper_self_division_is_one_exactly():
    a = uncertain(3.0, 0.4)
    q = a / a
    assert q.x == 1.0 and q.sigma == 0.0
    q2 = a / uncertain(3.0, 0.4)
    assert q2.x == 1.0 and q2.sigma > 0.0


def test_division_by_zero_mean_raises():
    with pytest.raises(ZeroDivisionError):
        uncertain(1.0, 0.1) / uncertain(0.0, 0.1)
    with pytest.raises(ZeroDivisionError):
        uncertain(1.0, 0.1, "linear") / 0.0
    with pytest.raises(ZeroDivisionError):
        1.0 / uncertain(0.0, 0.1, "linear")


def test_paper_works_elementwise_on_arrays():
    a = uncertain(np.array([1.0, 2.0, 3.0]), 0.5)
    b = uncertain(np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.5, 1.0]))
    s = a + b
    assert s.x.shape == (3,)
    assert close(s.sigma, np.sqrt(0.25 + np.array([0.0, 0.25, 1.0])))
    assert close(s[1].sigma, math.sqrt(0.5))
    n = -a
    assert np.array_equal(n.x, -a.x) and np.array_equal(n.sigma, a.sigma)


# ---------------------------------------------------------------------------------------------
# linear semantics: correlations tracked


@given(xs, pos_sigmas)
def test_linear_self_difference_is_exactly_zero(ax, asg):
    x = uncertain(ax, asg, "linear")
    d = x - x
    assert d.x == 0.0 and d.sigma == 0.0
    # ... while two independent values with the same numbers do not cancel
    assert close((x - uncertain(ax, asg, "linear")).sigma, math.sqrt(2.0) * asg)


@given(xs, pos_sigmas, xs, pos_sigmas)
def test_linear_sum_minus_parts_has_zero_sigma(ax, asg, bx, bsg):
    x, y = uncertain(ax, asg, "linear"), uncertain(bx, bsg, "linear")
    r = (x + y) - y - x
    assert r.sigma == 0.0
    assert close(r.x, 0.0, atol=1e-12)


@given(xs, sigmas, xs, sigmas)
def test_linear_product_of_independent_matches_first_order(ax, asg, bx, bsg):
    p = uncertain(ax, asg, "linear") * uncertain(bx, bsg, "linear")
    assert p.x == ax * bx
    assert close(p.sigma, math.sqrt(bx**2 * asg**2 + ax**2 * bsg**2), atol=1e-300)


@given(xs, sigmas, nonzero, sigmas)
def test_linear_quotient_of_independent_matches_first_order(ax, asg, bx, bsg):
    q = uncertain(ax, asg, "linear") / uncertain(bx, bsg, "linear")
    assert close(q.x, ax / bx)
    assert close(q.sigma, math.sqrt(asg**2 / bx**2 + ax**2 * bsg**2 / bx**4), atol=1e-300)


@given(xs, pos_sigmas)
def test_linear_square_is_fully_correlated(ax, asg):
    x = uncertain(ax, asg, "linear")
    assert close((x * x).sigma, 2.0 * abs(ax) * asg, atol=1e-300)
    # the paper semantics treats the two factors as independent: sqrt(2) |x| sigma
    p = uncertain(ax, asg)
    assert close((p * p).sigma, math.sqrt(2.0) * abs(ax) * asg, atol=1e-300)


@given(xs, pos_sigmas, nonzero)
def test_linear_crisp_operations(ax, asg, c):
    x = uncertain(ax, asg, "linear")
    assert close((c - x).sigma, asg) and close((c - x).x, c - ax)
    assert close((x * c).sigma, abs(c) * asg)
    assert close((x / c).sigma, asg / abs(c))
    assume(abs(ax) >= 0.1)
    r = c / x
    assert close(r.x, c / ax)
    assert close(r.sigma, abs(c) * asg / ax**2)  # the correct first-order rule (no paper quirk)


def test_linear_indexing_keeps_correlation():
    x = uncertain(np.array([1.0, 2.0]), np.array([0.1, 0.2]), "linear")
    first = x[0]
    assert first.x == 1.0 and close(first.sigma, 0.1)
    assert (x[1] - x[1]).sigma == 0.0


def test_mixing_semantics_raises_type_error():
    p, lin = uncertain(1.0, 0.1, "paper"), uncertain(1.0, 0.1, "linear")
    for op in (
        lambda: p + lin,
        lambda: lin + p,
        lambda: p - lin,
        lambda: lin - p,
        lambda: p * lin,
        lambda: lin * p,
        lambda: p / lin,
        lambda: lin / p,
        lambda: p < lin,
        lambda: fuse(p, lin),
    ):
        with pytest.raises(TypeError):
            op()


# ---------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("semantics", ["paper", "linear"])
@pytest.mark.parametrize(
    "x, sigma", [(1.0, -0.1), (1.0, float("nan")), (float("nan"), 0.1), (np.array([1.0, 2.0]), np.array([0.1, -1e-9]))]
)
def test_bad_values_raise(semantics, x, sigma):
    with pytest.raises(TwinbenchError):
        uncertain(x, sigma, semantics)


def test_unknown_semantics_raises():
    with pytest.raises(TwinbenchError, match="paper"):
        uncertain(1.0, 0.1, "exact")  # type: ignore[arg-type]


def test_twinbench_error_is_one_line_value_error():
    with pytest.raises(ValueError) as info:
        uncertain(1.0, -0.5)
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------------------------------
# comparisons


def test_paper_example_exact_and_crossing():
    a, b = uncertain(2.0, 0.3), uncertain(2.5, 0.25)
    assert abs(float(prob_lt(a, b).confidence) - 0.900) < 1e-3
    assert abs(float(prob_lt(a, b, method="crossing").confidence) - 0.639) < 1e-3
    assert abs(float((a < b).confidence) - 0.900) < 1e-3
    # the exact answer is Φ(Δμ / sqrt(σa² + σb²))
    assert close((a < b).confidence, scipy.stats.norm.cdf(0.5 / math.hypot(0.3, 0.25)))


@given(xs, pos_sigmas, xs)
def test_prob_against_crisp_is_normal_cdf(ax, asg, c):
    a = uncertain(ax, asg)
    expected = scipy.stats.norm.cdf(c, loc=ax, scale=asg)
    assert close(prob_lt(a, c).confidence, expected, atol=1e-15)
    assert close(prob_le(a, c).confidence, expected, atol=1e-15)
    assert close((a > c).confidence, 1.0 - expected, atol=1e-12)
    assert close(prob_lt(c, a).confidence, 1.0 - expected, atol=1e-12)


def test_crisp_comparisons_are_zero_or_one():
    one, two = uncertain(1.0, 0.0), uncertain(2.0, 0.0)
    for method in ("exact", "crossing"):
        assert float(prob_lt(one, two, method).confidence) == 1.0
        assert float(prob_lt(two, one, method).confidence) == 0.0
        assert float(prob_lt(one, 1.0, method).confidence) == 0.0
        assert float(prob_le(one, 1.0, method).confidence) == 1.0
        assert float(prob_le(two, 1.0, method).confidence) == 0.0
    assert float(prob_lt(1.0, 2.0).confidence) == 1.0
    assert float((one <= two).confidence) == 1.0 and float((one >= two).confidence) == 0.0


def test_linear_comparison_uses_correlation():
    x = uncertain(2.0, 0.3, "linear")
    assert float((x < x + 0.01).confidence) == 1.0  # x - (x + 0.01) is -0.01 ± 0 exactly
    p = uncertain(2.0, 0.3)
    assert 0.5 < float((p < p + 0.01).confidence) < 0.6  # paper: treated as independent


def test_prob_lt_monte_carlo():
    """Sample X, Y; the empirical P(X < Y) agrees with the exact answer within 4 standard errors."""
    rng = np.random.default_rng(20240601)
    n = 200_000
    for (mx, sx), (my, sy) in [((2.0, 0.3), (2.5, 0.25)), ((35.0, 0.2), (34.9, 0.5)), ((0.0, 1.0), (0.0, 1.0))]:
        x = rng.normal(mx, sx, n)
        y = rng.normal(my, sy, n)
        p_hat = float(np.mean(x < y))
        p = float(prob_lt(uncertain(mx, sx), uncertain(my, sy)).confidence)
        se = math.sqrt(p * (1.0 - p) / n)
        assert abs(p_hat - p) < 4.0 * se


@given(xs, sigmas, xs, sigmas)
def test_crossing_probabilities_partition_one(ax, asg, bx, bsg):
    a, b = uncertain(ax, asg), uncertain(bx, bsg)
    lt = float(prob_lt(a, b, "crossing").confidence)
    le = float(prob_le(a, b, "crossing").confidence)
    gt = float(prob_lt(b, a, "crossing").confidence)
    assert 0.0 <= lt <= le <= 1.0
    # lt + eq + gt = 1
    assert abs(le + gt - 1.0) < 1e-9


def test_ubool_logic():
    a, b = UBool(0.9), UBool(0.5)
    assert close((a & b).confidence, 0.45)
    assert close((a | b).confidence, 0.95)
    assert close((~a).confidence, 0.1)
    assert bool(a.holds(0.9)) and not bool(b.holds(0.9))
    assert float(UBool(1.5).confidence) == 1.0 and float(UBool(-1.0).confidence) == 0.0


def test_unknown_comparison_method_raises():
    with pytest.raises(TwinbenchError):
        prob_lt(uncertain(1.0, 0.1), 2.0, method="fast")  # type: ignore[arg-type]
    with pytest.raises(TwinbenchError):
        prob_le(uncertain(1.0, 0.1), 2.0, method="fast")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# fusion


@given(xs, pos_sigmas, xs, pos_sigmas)
def test_fuse_closed_form(xp, sp, xd, sd):
    x, s = fuse_arrays(np.array(xp), np.array(sp), np.array(xd), np.array(sd))
    assert close(x, (sd**2 * xp + sp**2 * xd) / (sp**2 + sd**2), atol=1e-9)
    assert close(s, math.sqrt(sp**2 * sd**2 / (sp**2 + sd**2)))
    assert float(s) <= min(sp, sd) * (1.0 + 1e-12)
    assert min(xp, xd) - 1e-9 <= float(x) <= max(xp, xd) + 1e-9


@given(xs, pos_sigmas, xs, pos_sigmas)
def test_fuse_is_symmetric(xp, sp, xd, sd):
    x1, s1 = fuse_arrays(np.array(xp), np.array(sp), np.array(xd), np.array(sd))
    x2, s2 = fuse_arrays(np.array(xd), np.array(sd), np.array(xp), np.array(sp))
    assert close(x1, x2, atol=1e-9) and close(s1, s2)


def test_fuse_equal_sigmas_is_the_mean():
    x, s = fuse_arrays(np.array(1.0), np.array(0.2), np.array(2.0), np.array(0.2))
    assert close(x, 1.5) and close(s, 0.2 / math.sqrt(2.0))


def test_fuse_both_sigma_zero_is_the_mean_without_warnings():
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        x, s = fuse_arrays(np.array([1.0, 3.0]), np.array([0.0, 0.0]), np.array([2.0, 3.0]), np.array([0.0, 0.0]))
        f = fuse(uncertain(np.array([1.0]), 0.0), uncertain(np.array([2.0]), 0.0))
        lf = fuse(uncertain(np.array([1.0]), 0.0, "linear"), uncertain(np.array([2.0]), 0.0, "linear"))
    assert np.array_equal(x, [1.5, 3.0]) and np.array_equal(s, [0.0, 0.0])
    assert not np.isnan(x).any() and not np.isnan(s).any()
    assert np.array_equal(f.x, [1.5]) and np.array_equal(f.sigma, [0.0])
    assert np.array_equal(lf.x, [1.5]) and np.array_equal(lf.sigma, [0.0])


@given(xs, xs, pos_sigmas)
def test_fuse_one_sigma_zero_takes_that_value(xp, xd, sd):
    """σ = 0 on one side: the result is that value (to rounding) with σ = 0."""
    x, s = fuse_arrays(np.array(xp), np.array(0.0), np.array(xd), np.array(sd))
    assert float(s) == 0.0
    assert close(x, xp, rtol=4e-16, atol=1e-300)
    x, s = fuse_arrays(np.array(xd), np.array(sd), np.array(xp), np.array(0.0))
    assert float(s) == 0.0
    assert close(x, xp, rtol=4e-16, atol=1e-300)


def test_fuse_one_sigma_zero_takes_that_value_exactly():
    x, s = fuse_arrays(np.array(0.1), np.array(0.0), np.array(5.0), np.array(0.3))
    assert float(s) == 0.0
    assert float(x) == 0.1


def test_fuse_objects():
    p, d = uncertain(20.0, 0.2), uncertain(21.0, 0.1)
    f = fuse(p, d)
    x, s = fuse_arrays(np.array(20.0), np.array(0.2), np.array(21.0), np.array(0.1))
    assert isinstance(f, PaperUncertain)
    assert close(f.x, x) and close(f.sigma, s)
    lp, ld = uncertain(20.0, 0.2, "linear"), uncertain(21.0, 0.1, "linear")
    lf = fuse(lp, ld)
    assert isinstance(lf, LinearUncertain)
    assert close(lf.x, x) and close(lf.sigma, s)
    # linear fusion stays correlated with its inputs: fused - w*p - (1-w)*d is exactly 0 ± 0
    w = 0.1**2 / (0.2**2 + 0.1**2)
    assert close((lf - lp * w - ld * (1.0 - w)).sigma, 0.0, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# consistency


def c_(xa, sa, xb, sb, k=2.0) -> float:
    return float(consistency_arrays(np.array(xa), np.array(sa), np.array(xb), np.array(sb), k))


def test_consistency_cases():
    assert c_(0.0, 1.0, 0.0, 0.5) == 1.0  # containment
    assert c_(0.0, 0.5, 0.1, 2.0) == 1.0  # containment, other way
    assert c_(0.0, 1.0, 0.0, 1.0) == 1.0  # identical
    assert c_(0.0, 1.0, 10.0, 1.0) == 0.0  # disjoint
    assert c_(0.0, 1.0, 4.0, 1.0) == 0.0  # touching: [-2, 2] and [2, 6]
    # partial overlap: [-2, 2] and [-1, 3]: intersection 3, union 5
    assert close(c_(0.0, 1.0, 1.0, 1.0), 3.0 / 5.0)
    # [-2, 2] and [1, 5] (x=3, s=1): intersection 1, union 7
    assert close(c_(0.0, 1.0, 3.0, 1.0), 1.0 / 7.0)
    assert c_(5.0, 0.0, 5.0, 0.0) == 1.0  # both crisp, equal
    assert c_(5.0, 0.0, 6.0, 0.0) == 0.0  # both crisp, different


def test_consistency_k():
    # k = 1: [-1, 1] and [0, 2] -> 1/3; k = 2: [-2, 2] and [-1, 3] -> 3/5; k = 0: crisp points
    assert close(c_(0.0, 1.0, 1.0, 1.0, k=1.0), 1.0 / 3.0)
    assert close(c_(0.0, 1.0, 1.0, 1.0, k=2.0), 3.0 / 5.0)
    assert c_(0.0, 1.0, 1.0, 1.0, k=0.0) == 0.0
    a, b = uncertain(0.0, 1.0), uncertain(1.0, 1.0)
    assert close(consistency(a, b, k=1.0), 1.0 / 3.0)
    assert close(consistency(a, b), 3.0 / 5.0)
    with pytest.raises(TwinbenchError):
        consistency(a, b, k=-1.0)
    with pytest.raises(TwinbenchError):
        consistency(a, b, k=float("nan"))


@given(xs, sigmas, xs, sigmas, st.floats(0.0, 5.0))
def test_consistency_symmetric_and_bounded(xa, sa, xb, sb, k):
    ab = c_(xa, sa, xb, sb, k)
    ba = c_(xb, sb, xa, sa, k)
    assert ab == ba
    assert 0.0 <= ab <= 1.0

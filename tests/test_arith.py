"""The single definitions of the paper's arithmetic (twinbench.core.arith): closed forms and algebraic laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import expm

from twinbench.core import arith
from twinbench.system import plants, sensors

finite = st.floats(-1e3, 1e3, allow_nan=False)
sigma = st.floats(1e-3, 1e2, allow_nan=False)


def test_ureal_operations_closed_forms() -> None:
    assert arith.u_add(1.0, 0.3, 2.0, 0.4) == (3.0, pytest.approx(0.5, rel=1e-15))
    assert arith.u_sub(1.0, 0.3, 2.0, 0.4) == (-1.0, pytest.approx(0.5, rel=1e-15))
    x, s = arith.u_mul(2.0, 0.1, 3.0, 0.2)
    assert x == 6.0 and s == pytest.approx(math.sqrt(9 * 0.01 + 4 * 0.04), rel=1e-15)
    assert arith.u_scale(2.0, 0.1, -3.0) == (-6.0, pytest.approx(0.3, rel=1e-15))


def test_division_keeps_the_ureal_quirks() -> None:
    # crisp numerator: sigma = sigma_b / b^2, without |a| (right for a = 1 only)
    assert arith.u_div(1.0, 0.0, 20.0, 0.006) == (0.05, pytest.approx(0.006 / 400.0, rel=1e-15))
    assert arith.u_div(5.0, 0.0, 20.0, 0.006)[1] == pytest.approx(0.006 / 400.0, rel=1e-15)
    # crisp denominator: |sigma_a / b|
    assert arith.u_div(1.0, 0.3, -2.0, 0.0) == (-0.5, 0.15)
    # both uncertain: sigma^2 = sa^2/|b| + a^2 sb^2 / b^4
    assert arith.u_div(1.0, 0.3, 2.0, 0.4)[1] == pytest.approx(math.sqrt(0.09 / 2 + 0.16 / 16), rel=1e-15)


@given(finite, sigma, finite, sigma)
def test_ureal_array_forms_equal_the_compiled_scalars(ax: float, au: float, bx: float, bu: float) -> None:
    for op in (arith.u_add, arith.u_sub, arith.u_mul):
        arr = op.py_func(np.array([ax]), np.array([au]), np.array([bx]), np.array([bu]))
        np.testing.assert_array_equal([arr[0][0], arr[1][0]], op(ax, au, bx, bu))  # NaN == NaN here
    if bx != 0.0:
        d = arith.u_div_arrays(ax, au, bx, bu)
        np.testing.assert_array_equal([float(d[0]), float(d[1])], arith.u_div(ax, au, bx, bu))


def test_probabilities_are_the_normal_cdf() -> None:
    assert arith.prob_le(35.0, 1.0, 36.0) == pytest.approx(scipy.stats.norm.cdf(1.0), rel=1e-14)
    assert arith.prob_ge(36.0, 1.0, 35.0) == pytest.approx(scipy.stats.norm.cdf(1.0), rel=1e-14)
    assert arith.prob_le(35.0, 0.0, 35.0) == 1.0 and arith.prob_lt(35.0, 0.0, 35.0) == 0.0
    assert arith.prob_ge(35.0, 0.0, 35.0) == 1.0


@given(finite, sigma, finite)
def test_prob_le_and_ge_are_complements(x: float, s: float, c: float) -> None:
    assert arith.prob_le(x, s, c) + arith.prob_ge(x, s, c) == pytest.approx(1.0, abs=1e-12)
    assert arith.prob_lt(x, s, c) == arith.prob_le(x, s, c)


def test_fusion_closed_form() -> None:
    x, s = arith.fuse(2.0, 0.3, 2.5, 0.4)
    assert x == pytest.approx((0.16 * 2.0 + 0.09 * 2.5) / 0.25, rel=1e-15)
    assert s == pytest.approx(math.sqrt(0.09 * 0.16 / 0.25), rel=1e-15)
    assert arith.fuse(2.0, 0.0, 2.5, 0.4) == (2.0, 0.0)
    assert arith.fuse(2.0, 0.3, 2.5, 0.0) == (2.5, 0.0)
    assert arith.fuse(2.0, 0.0, 2.5, 0.0) == (2.25, 0.0)


@given(finite, sigma, finite, sigma)
def test_fusion_is_symmetric_and_sharper_than_both(xp: float, sp: float, xd: float, sd: float) -> None:
    x, s = arith.fuse(xp, sp, xd, sd)
    x2, s2 = arith.fuse(xd, sd, xp, sp)
    assert x == x2 and s == s2
    assert s < min(sp, sd) * (1 + 1e-12)
    assert min(xp, xd) - 1e-9 <= x <= max(xp, xd) + 1e-9


@given(finite, sigma, finite, sigma)
def test_weighted_fusion_is_the_same_estimate(xd: float, sd: float, y: float, sp: float) -> None:
    x, var, w = arith.fuse_weighted(xd, sd * sd, y, sp * sp)
    fx, fs = arith.fuse(y, sp, xd, sd)
    assert w == pytest.approx(sd * sd / (sd * sd + sp * sp), rel=1e-12)
    assert x == pytest.approx(fx, rel=1e-12, abs=1e-9)
    assert math.sqrt(var) == pytest.approx(fs, rel=1e-12)


def test_consistency_degree_closed_forms() -> None:
    assert arith.consistency_degree(30.0, 0.5, 31.0, 0.5, 2.0) == pytest.approx(1.0 / 3.0, rel=1e-15)
    assert arith.consistency_degree(30.0, 1.0, 30.1, 0.1, 2.0) == 1.0
    assert arith.consistency_degree(30.0, 0.25, 31.0, 0.25, 2.0) == 0.0


@given(finite, sigma, finite, sigma, st.floats(0.5, 3.0))
def test_consistency_is_symmetric_and_in_0_1(xa: float, sa: float, xb: float, sb: float, k: float) -> None:
    d = arith.consistency_degree(xa, sa, xb, sb, k)
    assert d == arith.consistency_degree(xb, sb, xa, sa, k)
    assert 0.0 <= d <= 1.0
    assert float(arith.consistency_arrays(xa, sa, xb, sb, k)) == d


def test_sensor_read_is_the_mean_of_the_sensors() -> None:
    u = np.array([0.25, 1.0])  # errors -0.25, +0.5 for a = 0.5
    assert arith.sensor_read(40.0, u, 0.5, 0.0) == (40.0 + 0.125, 0.125)
    reading, err = arith.sensor_read(40.01, u, 0.5, 0.0625)
    assert reading == (40.0 - 0.25 + 40.5) / 2 and err == 0.125


@given(st.lists(st.floats(0.0, 0.999), min_size=1, max_size=12), st.floats(-10.0, 80.0), st.sampled_from([0.0, 0.0625]))
def test_sensor_class_reads_with_the_one_definition(u: list[float], t: float, q: float) -> None:
    s = sensors.AveragedSensor(0.5, len(u), q)
    assert float(s.read(np.array([t]), np.array([u]))[0]) == arith.sensor_read(t, np.array(u), 0.5, q)[0]


def test_sensor_faults() -> None:
    nan = float("nan")
    assert arith.sensor_fault(30.0, 5, 3, 1.5, -1, nan) == (31.5, 31.5)
    assert arith.sensor_fault(30.0, 2, 3, 1.5, -1, nan) == (30.0, 30.0)
    assert arith.sensor_fault(30.0, 5, -1, 0.0, 4, 29.0) == (29.0, 29.0)
    assert arith.sensor_fault(30.0, 5, -1, 0.0, 4, nan) == (30.0, 30.0)
    last = np.array([29.0, nan])
    out = arith.sensor_fault_arrays(np.array([30.0, 31.0]), 5, -1, 0.0, 4, last)
    assert out.tolist() == [29.0, 31.0] and last.tolist() == [29.0, 31.0]


@given(st.booleans(), finite, st.floats(0.0, 5.0), st.booleans())
def test_switch_is_a_hysteresis(heating: bool, x: float, s: float, aware: bool) -> None:
    new = arith.switch(heating, x, s, 35.0, 55.0, aware, 0.95)
    if 35.0 + 2 * s < x < 55.0 - 2 * s:  # well inside the band: keep the state
        assert new == heating
    if x < 35.0 - 2 * s:
        assert new
    if x > 55.0 + 2 * s:
        assert not new


def test_incubator_matrices_and_zoh() -> None:
    p = plants.paper().truth
    a, b = plants.continuous_matrices(p)
    assert a[0, 0] == -(0.87 + 0.74) / 20.0 and b[1, 0] == 12.0 * 10.45 / 243.46
    ad, bd = plants.zoh_matrices(p, 3.0)
    e = expm(plants.augmented_matrix(a, b) * 3.0)
    assert np.array_equal(ad, e[:2, :2]) and np.array_equal(bd, e[:2, 2:])
    closed = np.array(arith.expm2(a[0, 0], a[0, 1], a[1, 0], a[1, 1], 3.0)).reshape(2, 2)
    np.testing.assert_allclose(closed, ad, rtol=1e-13)


@given(st.floats(0.01, 100.0))
def test_expm2_has_the_group_property(dt: float) -> None:
    a = plants.continuous_matrices(plants.paper().twin)[0]
    one = np.array(arith.expm2(a[0, 0], a[0, 1], a[1, 0], a[1, 1], dt)).reshape(2, 2)
    two = np.array(arith.expm2(a[0, 0], a[0, 1], a[1, 0], a[1, 1], 2 * dt)).reshape(2, 2)
    np.testing.assert_allclose(one @ one, two, rtol=1e-11, atol=1e-14)


def test_zoh_is_what_control_c2d_computes_bit_for_bit() -> None:
    import control

    for preset in (plants.paper(), plants.incubator(), plants.incubator_2021()):
        for dt in (0.001, 2.97, 3.0):
            sysd = control.c2d(plants.state_space(preset.twin), dt, method="zoh")
            ad, bd = plants.zoh_matrices(preset.twin, dt)
            assert np.array_equal(ad, sysd.A) and np.array_equal(bd, sysd.B)


# --- the variance twins of the UReal operations --------------------------------------------------

value = st.floats(-1e3, 1e3, allow_nan=False).filter(lambda v: abs(v) > 1e-3 or v == 0.0)
sig0 = st.one_of(st.just(0.0), sigma)
_ULPS = 8 * np.finfo(float).eps  # a few ulps: σ² rounds once per operation, σ's square twice more


def _same(u: tuple[float, float], v: tuple[float, float]) -> None:
    """The value bit for bit, the variance the σ's square to a few ulps (both 0, inf or NaN alike)."""
    assert v[0] == u[0] or (math.isnan(v[0]) and math.isnan(u[0]))
    want = u[1] * u[1]
    if math.isnan(want) or math.isinf(want) or want == 0.0:
        assert v[1] == want or (math.isnan(v[1]) and math.isnan(want))
    else:
        assert v[1] == pytest.approx(want, rel=_ULPS, abs=0.0)


@given(value, sig0, value, sig0)
def test_variance_twins_square_the_sigma_rules(ax: float, au: float, bx: float, bu: float) -> None:
    for name in ("u_add", "u_sub", "u_mul"):
        _same(getattr(arith, name)(ax, au, bx, bu), arith.V_OPS[name](ax, au * au, bx, bu * bu))
    _same(arith.u_scale(ax, au, bx), arith.v_scale(ax, au * au, bx))
    _same(arith.u_abs(ax, au), arith.v_abs(ax, au * au))
    if bx != 0.0:  # all three branches of UReal.divideBy, quirks included
        _same(arith.u_div(ax, au, bx, bu), arith.v_div(ax, au * au, bx, bu * bu))
        _same(arith.u_div(1.0, 0.0, bx, bu), arith.v_div(1.0, 0.0, bx, bu * bu))
        _same(arith.u_div(ax, au, bx, 0.0), arith.v_div(ax, au * au, bx, 0.0))


@given(st.floats(0.0, 1e3, allow_nan=False), sig0)
def test_variance_sqrt_squares_the_first_order_sigma(ax: float, au: float) -> None:
    _same(arith.u_sqrt(ax, au), arith.v_sqrt(ax, au * au))


def test_variance_twins_keep_the_edge_cases() -> None:
    assert arith.v_sqrt(0.0, 0.0) == (0.0, 0.0)  # the exact-zero case
    assert arith.v_sqrt(0.0, 0.01) == (0.0, math.inf)  # infinite first-order σ at 0, as u_sqrt
    assert all(math.isnan(v) for v in arith.v_sqrt(-1.0, 0.01)) and math.isnan(arith.u_sqrt(-1.0, 0.1)[1])
    assert arith.v_div(2.0, 0.0, 4.0, 0.25) == (0.5, 0.25 / 256.0)  # σa = 0: σb²/b⁴, no a²
    assert arith.v_div(2.0, 0.09, 4.0, 0.25) == (0.5, 0.09 / 4.0 + 4.0 * 0.25 / 256.0)  # σa²/|b|
    assert arith.v_abs(-2.0, 0.04) == (2.0, 0.04)
    assert set(arith.V_OPS) == set(arith.SIGMA_OPERANDS)


def test_mdts_reset_hidden_is_the_average_with_the_read_true_state() -> None:
    """((x ± σ) + (true + e ± σ_y)) / 2 = ((x + true + e)/2 ± √(σ² + σ_y²)/2), elementwise the same."""
    import math

    from twinbench.core.arith import mdts_reset_hidden, mdts_reset_hidden_arrays

    x, s = mdts_reset_hidden(40.0, 0.3, 44.0, -0.1, 0.2)
    assert x == (40.0 + (44.0 - 0.1)) / 2.0 and s == math.sqrt(0.3**2 + 0.2**2) / 2.0
    xs, ss = mdts_reset_hidden_arrays(np.array([40.0, 1.0]), np.array([0.3, 0.0]), np.array([44.0, 2.0]), -0.1, 0.2)
    assert (xs[0], ss[0]) == (x, s) and xs[1] == (1.0 + 1.9) / 2.0 and ss[1] == 0.1

"""A plant's right-hand side written once (:mod:`twinbench.system.expr`): the generated crisp,
UReal and variance forms against the tanks' former hand-written pairs (kept here as the oracle, bit
for bit), the analytic Jacobians against closed forms and finite differences, and the load-time
check that a plant's two forms agree at σ = 0."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from twinbench import cli
from twinbench.core.arith import u_abs, u_div, u_mul, u_scale, u_sqrt, u_sub
from twinbench.core.errors import TwinbenchError
from twinbench.engines import model_loop as ml
from twinbench.estimators import model_linear
from twinbench.system import expr, model, tanks
from twinbench.system import model_kernels as mk
from twinbench.system.model import derivative, derivative_ureal

from .conftest import CUP_PLUGIN

# --- the oracle: the tanks' hand-written pairs as they were before the single-source definitions ---

G_M_S2 = 9.81
RHO = 1.0
_TWO_G = 2.0 * G_M_S2


@derivative
def hand_water_tank_f(x: np.ndarray, c: float, th: np.ndarray, out: np.ndarray) -> None:
    inv_a = 1.0 / th[1]
    a = th[0] * inv_a
    b = (1.0 / th[2]) * (G_M_S2 * RHO)
    drain = (b * x[0]) * c
    leak = th[3] * x[0]
    out[0] = (a - drain) - leak


@derivative_ureal
def hand_water_tank_fu(
    xm: np.ndarray, xs: np.ndarray, c: float, tm: np.ndarray, ts: np.ndarray, om: np.ndarray, os: np.ndarray
) -> None:
    ia_x, ia_u = u_div(1.0, 0.0, tm[1], ts[1])
    a_x, a_u = u_mul(tm[0], ts[0], ia_x, ia_u)
    ir_x, ir_u = u_div(1.0, 0.0, tm[2], ts[2])
    b_x, b_u = u_scale(ir_x, ir_u, G_M_S2 * RHO)
    bh_x, bh_u = u_mul(b_x, b_u, xm[0], xs[0])
    d_x, d_u = u_scale(bh_x, bh_u, c)
    l_x, l_u = u_mul(tm[3], ts[3], xm[0], xs[0])
    s_x, s_u = u_sub(a_x, a_u, d_x, d_u)
    om[0], os[0] = u_sub(s_x, s_u, l_x, l_u)


@njit(cache=True, inline="always", error_model="numpy")
def _sign(d: float) -> float:
    return 1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def _pos(h: float) -> float:
    """max(h, 0.0), as Python and numba evaluate it (h unless 0 > h: NaN and −0.0 stay), written
    as a compare so it inlines into a loop over runs (numba's ``max`` is a call LLVM's loop
    vectoriser sees before it is inlined, which kept such loops scalar)."""
    return 0.0 if 0.0 > h else h


@njit(cache=True, inline="always", error_model="numpy")
def _u_pipe(kx: float, ku: float, dx: float, du: float) -> tuple[float, float]:
    """k · sgn(d) √(2g|d|) in UReal arithmetic (k = a·S_n)."""
    ax, au = u_abs(dx, du)
    sx, su = u_scale(ax, au, _TWO_G)
    rx, ru = u_sqrt(sx, su)
    rx, ru = u_scale(rx, ru, _sign(dx))
    return u_mul(kx, ku, rx, ru)


@njit(cache=True, inline="always", error_model="numpy")
def _u_outlet(kx: float, ku: float, hx: float, hu: float) -> tuple[float, float]:
    """k √(2g max(h, 0)) in UReal arithmetic."""
    sx, su = u_scale(_pos(hx), hu, _TWO_G)
    rx, ru = u_sqrt(sx, su)
    return u_mul(kx, ku, rx, ru)


@derivative
def hand_three_tank_f(x: np.ndarray, c: float, th: np.ndarray, out: np.ndarray) -> None:
    # th = [A, S_n, a12, a23, a3, Q_p, k_L]
    inv_a = 1.0 / th[0]
    q12 = (th[2] * th[1]) * (math.sqrt(abs(x[0] - x[1]) * _TWO_G) * _sign(x[0] - x[1]))
    q23 = (th[3] * th[1]) * (math.sqrt(abs(x[1] - x[2]) * _TWO_G) * _sign(x[1] - x[2]))
    q3 = (th[4] * th[1]) * math.sqrt(_pos(x[2]) * _TWO_G)
    ql = (th[6] * th[1]) * math.sqrt(_pos(x[0]) * _TWO_G)
    pump = th[5] * c
    out[0] = inv_a * ((pump - q12) - ql)
    out[1] = inv_a * (q12 - q23)
    out[2] = inv_a * (q23 - q3)


@derivative_ureal
def hand_three_tank_fu(
    xm: np.ndarray, xs: np.ndarray, c: float, tm: np.ndarray, ts: np.ndarray, om: np.ndarray, os: np.ndarray
) -> None:
    ia_x, ia_u = u_div(1.0, 0.0, tm[0], ts[0])
    k12_x, k12_u = u_mul(tm[2], ts[2], tm[1], ts[1])
    k23_x, k23_u = u_mul(tm[3], ts[3], tm[1], ts[1])
    k3_x, k3_u = u_mul(tm[4], ts[4], tm[1], ts[1])
    kl_x, kl_u = u_mul(tm[6], ts[6], tm[1], ts[1])
    d12_x, d12_u = u_sub(xm[0], xs[0], xm[1], xs[1])
    d23_x, d23_u = u_sub(xm[1], xs[1], xm[2], xs[2])
    q12_x, q12_u = _u_pipe(k12_x, k12_u, d12_x, d12_u)
    q23_x, q23_u = _u_pipe(k23_x, k23_u, d23_x, d23_u)
    q3_x, q3_u = _u_outlet(k3_x, k3_u, xm[2], xs[2])
    ql_x, ql_u = _u_outlet(kl_x, kl_u, xm[0], xs[0])
    p_x, p_u = u_scale(tm[5], ts[5], c)
    n1_x, n1_u = u_sub(p_x, p_u, q12_x, q12_u)
    n1_x, n1_u = u_sub(n1_x, n1_u, ql_x, ql_u)
    n2_x, n2_u = u_sub(q12_x, q12_u, q23_x, q23_u)
    n3_x, n3_u = u_sub(q23_x, q23_u, q3_x, q3_u)
    om[0], os[0] = u_mul(ia_x, ia_u, n1_x, n1_u)
    om[1], os[1] = u_mul(ia_x, ia_u, n2_x, n2_u)
    om[2], os[2] = u_mul(ia_x, ia_u, n3_x, n3_u)


HAND = {"water-tank": (hand_water_tank_f, hand_water_tank_fu), "three-tank": (hand_three_tank_f, hand_three_tank_fu)}
MODELS = {"water-tank": tanks.water_tank, "three-tank": tanks.three_tank}


def _points(m: model.PlantModel, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """n random rows (x, σ_x, c, θ, σ_θ): levels from below 0 to above the band, some equal (the
    sign's 0), some σ's zero, parameters ±50 % of the twin's (a zero one up to 0.5)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.1, 2.5 if m.n_x == 1 else 0.7, (n, m.n_x))
    if m.n_x > 1:
        x[::7, 1] = x[::7, 0]
        x[::11, 2] = x[::11, 1]
    x[::13, 0] = 0.0
    xs = rng.uniform(0.0, 0.02, (n, m.n_x)) * (rng.random((n, m.n_x)) > 0.2)
    tw = m.twin_params()
    th = np.where(tw != 0.0, tw, 0.5) * rng.uniform(0.5, 1.5, (n, len(tw)))
    ts = np.abs(th) * rng.uniform(0.0, 0.05, th.shape) * (rng.random(th.shape) > 0.2)
    c = (rng.random(n) > 0.5).astype(float)
    return x, xs, c, th, ts


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_generated_forms_are_the_hand_written_ones_bit_for_bit(name: str) -> None:
    m = MODELS[name]()
    f, fu = HAND[name]
    x, xs, c, th, ts = _points(m, 4000, 11)
    assert _same(mk.rhs_rows(m.derivative, x, c, th), mk.rhs_rows(f, x, c, th))
    gm, gs = mk.ureal_rhs_rows(m.derivative_ureal, x, xs, c, th, ts)
    hm, hs = mk.ureal_rhs_rows(fu, x, xs, c, th, ts)
    assert _same(gm, hm) and _same(gs, hs)
    assert np.isfinite(gm).mean() > 0.5  # most rows are real numbers, not all NaN


@pytest.mark.parametrize("name", sorted(MODELS))
def test_generated_variance_form_is_variance_form_of_the_ureal_one(name: str) -> None:
    """The trace's own v-op form equals what the fast kernel's rewrite makes of the generated UReal
    form and of the hand-written one, bit for bit; and the rewrite accepts the generated form."""
    m = MODELS[name]()
    rhs = m.rhs
    assert isinstance(rhs, expr.RightHandSide)
    jit = njit(error_model="numpy")
    forms = [jit(rhs.variance), jit(ml.variance_form(m.derivative_ureal)), jit(ml.variance_form(HAND[name][1]))]
    x, xs, c, th, ts = _points(m, 300, 5)
    outs = []
    for fv in forms:
        om, ov = np.empty_like(x), np.empty_like(x)
        for i in range(x.shape[0]):
            fv(x[i], xs[i], c[i], th[i], ts[i], om[i], ov[i])
        outs.append((om, ov))
    for om, ov in outs[1:]:
        assert _same(om, outs[0][0]) and _same(ov, outs[0][1])


def test_generated_three_tank_hoists_the_parameter_only_statements() -> None:
    """Parameter-only operations come first: the lane rewrite hoists the same ten floats of the
    UReal form (1/A and the four k = a S_n) and five of the crisp one."""
    lanes = ml.lane_functions(tanks.three_tank_fu, 2, (3, 4), variance=True)
    assert lanes is not None and lanes.n_inv == 10 and lanes.pre is not None
    crisp = ml.lane_functions(tanks.three_tank_f, 1, (2,))
    assert crisp is not None and crisp.n_inv == 5


def test_tracer_rules() -> None:
    """Each operation's UReal rule by operand kind, and what a right-hand side may not do."""

    def rhs(x, c, th):  # type: ignore[no-untyped-def]
        return [2.0 / th[0] + x[0] / 4.0 - (1.0 - x[0]) * c, -x[0] * th[0], c * 3.0, x[0]]

    text = expr.source(expr.trace(rhs, 4, 1), "t")
    fu = text[text.index("def t_fu") : text.index("def t_fv")]
    for line in (
        "u_div(2.0, 0.0, tm[0], ts[0])",
        "u_div(xm[0], xs[0], 4.0, 0.0)",
        "u_add(",
        "u_sub(1.0, 0.0, xm[0], xs[0])",
        "u_scale(v3_x, v3_u, c)",
        "u_scale(xm[0], xs[0], -1.0)",
        "u_mul(v6_x, v6_u, tm[0], ts[0])",
        "om[2] = c * 3.0",
        "os[2] = 0.0",
        "om[3] = xm[0]",
        "os[3] = xs[0]",
    ):
        assert line in fu, line
    with pytest.raises(TwinbenchError, match="no truth value"):
        expr.trace(lambda x, c, th: [x[0] if x[0] > 0.0 else 0.0], 1, 0)
    with pytest.raises(TwinbenchError, match="out of range"):
        expr.trace(lambda x, c, th: [x[1]], 1, 0)
    with pytest.raises(TwinbenchError, match="2 derivatives for 1 states"):
        expr.trace(lambda x, c, th: [x[0], x[0]], 1, 0)
    with pytest.raises(TwinbenchError, match="not a finite number"):
        expr.trace(lambda x, c, th: [x[0] * math.inf], 1, 0)


# --- Jacobians ----------------------------------------------------------------------------------


def test_water_tank_jacobians_closed_form() -> None:
    """(W1): ∂f/∂h = −c gρ/r − k, ∂f/∂θ = [1/A, −q/A², c gρ h/r², −h]; the Euler map is linear in
    h with constant slope, so F = (1 + h_e ∂f/∂h)^n exactly."""
    m = tanks.water_tank()
    x, _, c, th, _ = _points(m, 50, 3)
    f, a, b = m.rhs.jacobians(x, c, th)
    q, area, r, k = th.T
    h = x[:, 0]
    assert np.allclose(f[:, 0], q / area - c * 9.81 / r * h - k * h, rtol=1e-13, atol=1e-15)
    assert np.allclose(a[:, 0, 0], -c * 9.81 / r - k, rtol=1e-14, atol=0.0)
    want = np.stack([1.0 / area, -q / area**2, c * 9.81 * h / r**2, -h], axis=1)
    assert np.allclose(b[:, 0, :], want, rtol=1e-13, atol=1e-16)
    phi, big_f, _ = expr.euler_jacobians(m.rhs, x, c, th, 10, 0.01)
    assert np.allclose(big_f[:, 0, 0], (1.0 + 0.01 * a[:, 0, 0]) ** 10, rtol=1e-13, atol=0.0)
    assert np.allclose(phi, model_linear.tick_map(m, x, c, th, 0.1, 10), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_tick_map_jacobians_match_finite_differences(name: str) -> None:
    """The one-tick map's Jacobians composed from the analytic ∂f/∂x, ∂f/∂θ through the Euler
    substeps equal :func:`twinbench.estimators.model_linear.jacobians`' central differences."""
    m = MODELS[name]()
    rng = np.random.default_rng(2)
    n = 12
    lo, hi = (1.0, 2.0) if m.n_x == 1 else (0.1, 0.6)
    x = rng.uniform(lo, hi, (n, m.n_x))
    th = m.twin_params() * rng.uniform(0.9, 1.1, (n, len(m.parameters)))
    c = np.arange(n) % 2.0
    act = model_linear.active_params(m)
    interval = m.control_period_s
    k = model_linear.n_sub(m, interval)
    phi, big_f, big_g = expr.euler_jacobians(m.rhs, x, c, th, k, interval / k)
    fd_phi, fd_f, fd_g = model_linear.jacobians(m, x, c, th, interval, act)
    assert np.allclose(phi, fd_phi, rtol=1e-13, atol=0.0)
    scale_f = np.abs(fd_f).max(axis=(1, 2), keepdims=True)
    scale_g = np.abs(fd_g).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(big_f - fd_f) <= 1e-6 * scale_f)
    assert np.all(np.abs(big_g[:, :, act] - fd_g) <= 1e-6 * scale_g)


# --- the load-time check ------------------------------------------------------------------------


def test_shipped_plants_pass_the_check() -> None:
    for make in MODELS.values():
        m = make()
        model._CHECKED.clear()
        model.check_derivatives(m)  # raises on disagreement


def test_a_plant_written_once_without_parameters() -> None:
    """n_θ = 0: the generated forms, the check and the Jacobians take an empty parameter vector."""
    import dataclasses

    d = expr.define("decay_test", lambda x, c, th: [c - 0.5 * x[0]], 1, 0)
    m = dataclasses.replace(
        tanks.water_tank(),
        parameters=(),
        faults=(),
        derivative=d.derivative,
        derivative_ureal=d.derivative_ureal,
        rhs=d,
    )
    f, a, b = d.jacobians(np.array([[2.0]]), np.array([1.0]), np.zeros((1, 0)))
    assert m.n_x == 1 and f[0, 0] == 0.0 and a[0, 0, 0] == -0.5 and b.shape == (1, 1, 0)
    assert m.rhs is d
    swapped = dataclasses.replace(tanks.water_tank(), derivative=hand_water_tank_f)
    assert swapped.rhs is None  # the definition is not that of the functions any more


def test_check_names_the_state_and_command() -> None:
    """A three-tank whose UReal form has h2's outflow with the wrong sign is refused, naming h2."""

    def wrong(x, c, th):  # type: ignore[no-untyped-def]
        out = tanks.three_tank_rhs(x, c, th)
        return [out[0], -out[1], out[2]]

    bad = expr.define("three_tank_wrong_sign", wrong, 3, 7)
    good = tanks.three_tank()
    with pytest.raises(TwinbenchError) as err:
        model.PlantModel(**{**good.__dict__, "derivative_ureal": bad.derivative_ureal, "rhs": None})
    msg = str(err.value)
    assert msg.startswith(
        "plant three-tank: derivative_ureal disagrees with derivative at σ = 0 for state h2 (command 0"
    )
    assert "\n" not in msg and "(derivative_ureal) vs" in msg


def test_a_plug_in_with_a_sign_error_is_refused_in_one_line(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    wrong = CUP_PLUGIN.replace("u_sub(px, pu, lx, lu)", "u_sub(lx, lu, px, pu)")
    assert wrong != CUP_PLUGIN
    (tmp_path / "mycup_wrong.py").write_text(wrong, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    exp = tmp_path / "cup.toml"
    exp.write_text(
        textwrap.dedent(
            """\
            name = "cup"
            runs = 2
            approaches = ["UADT"]
            [plant]
            model = "mycup_wrong:cup"
            """
        ),
        encoding="utf-8",
    )
    assert cli.main(["run", str(exp), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert "plant cup: derivative_ureal disagrees with derivative at σ = 0 for state T (command 0" in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("make", [tanks.water_tank, tanks.three_tank, tanks.dts200])
def test_generated_jacobian_function_is_the_forward_mode_reference(make) -> None:  # type: ignore[no-untyped-def]
    """``<name>_fj`` (compiled) against :meth:`RightHandSide.jacobians` (numpy), at random points and
    every command code; and the chained one-tick map against :func:`expr.euler_jacobians`."""
    from twinbench.system import model_kernels as mk
    from twinbench.system.expr import euler_jacobians

    m = make()
    rhs = m.rhs
    rng = np.random.default_rng(7)
    codes = np.arange(2**m.n_actuators, dtype=float)
    for _ in range(10):
        x = np.asarray(m.truth_x0) * (1.0 + 0.2 * rng.random(m.n_x))
        th = m.twin_params() * (1.0 + 0.05 * rng.random(len(m.parameters)))
        for c in codes:
            out, jx, jth = np.empty(m.n_x), np.empty((m.n_x, m.n_x)), np.empty((m.n_x, len(th)))
            rhs.jacobian(x, float(c), th, out, jx, jth)
            f, ax, ath = rhs.jacobians(x[None, :], np.array([c]), th[None, :])
            assert np.array_equal(out, mk.rhs_batch(m, x[None, :], np.array([c]), th[None, :])[0])
            np.testing.assert_allclose(jx, ax[0], rtol=1e-13, atol=1e-300)
            np.testing.assert_allclose(jth, ath[0], rtol=1e-13, atol=1e-300)
    act = np.arange(len(th), dtype=np.int64)
    xs = np.tile(np.asarray(m.truth_x0, dtype=float), (2, 1))
    ths = np.tile(m.twin_params(), (2, 1))
    cs = np.array([0.0, codes[-1]])
    phi, big_f, big_g = mk.euler_jacobian_rows(rhs.jacobian, xs, cs, ths, act, 5, 0.01)
    ref = euler_jacobians(rhs, xs, cs, ths, 5, 0.01)
    assert np.array_equal(phi, mk.euler_batch(m, xs, cs, ths, 5, 0.01))
    np.testing.assert_allclose(big_f, ref[1], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(big_g, ref[2], rtol=1e-12, atol=1e-300)

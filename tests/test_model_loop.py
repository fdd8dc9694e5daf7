"""The generic closed loop on the tank plants: faults, the controller rule, streams, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import norm

from twinbench.core.errors import TwinbenchError
from twinbench.engines import model_loop as ml
from twinbench.estimators.approaches import approach
from twinbench.system import tanks


def _short(make, duration: float, **kw) -> ml.ModelScenario:  # type: ignore[no-untyped-def]
    m = make()
    return ml.ModelScenario(m, duration, m.reliability_limit, **kw)


@pytest.mark.parametrize(
    "make,fault",
    [
        (tanks.water_tank, "leak"),
        (tanks.water_tank, "stuck-valve"),
        (tanks.three_tank, "clogged-pipe"),
        (tanks.three_tank, "pump-loss"),
    ],
)
def test_faults_change_only_the_true_plant(make, fault) -> None:  # type: ignore[no-untyped-def]
    """UADT never reads the plant: with a fault its twin, commands and perceived values are unchanged;
    only the true state departs, and only after the fault time."""
    m = make()
    dur = 20.0 if m.name == "water-tank" else 120.0
    t_f = dur / 2
    a = approach("UADT")
    clean = ml.run(_short(make, dur), a, 2, 5)
    bad = ml.run(_short(make, dur, fault=fault, fault_start_s=t_f), a, 2, 5)
    assert np.array_equal(clean.perceived_t, bad.perceived_t)
    assert np.array_equal(clean.command, bad.command)
    assert np.array_equal(clean.model_t, bad.model_t)
    before = clean.time_s < t_f
    assert np.array_equal(clean.true_t[:, before], bad.true_t[:, before])
    assert not np.allclose(clean.true_t[:, ~before], bad.true_t[:, ~before])


@pytest.mark.parametrize("make", [tanks.water_tank, tanks.three_tank])
def test_uncertainty_aware_controller_switches_at_the_documented_probability(make) -> None:  # type: ignore[no-untyped-def]
    """UAPT's controller state turns on only where P(X <= lower) >= 0.95, off only where
    P(X >= upper) >= 0.95, X ~ N(reading, sigma_reading^2): x <= lower - 1.645 sigma, x >= upper + 1.645 sigma."""
    m = make()
    tr = ml.run(_short(make, 30.0 if m.name == "water-tank" else 300.0), approach("UAPT"), 3, 2)
    s = m.sigma_reading
    on = (tr.command[:, 1:] == 1) & (tr.command[:, :-1] == 0)
    off = (tr.command[:, 1:] == 0) & (tr.command[:, :-1] == 1)
    x = tr.perceived_t[:, 1:]
    assert on.any() and off.any()
    assert np.all(norm.cdf((m.lower - x[on]) / s) >= 0.95)
    assert np.all(norm.sf((m.upper - x[off]) / s) >= 0.95)
    # and the valve plant's actuator is the inverse of the controller state
    assert (m.command(np.array([True]))[0] == 1.0) == m.command_raises


@pytest.mark.parametrize("name", ["MDTS", "EKF", "MDTS-L"])
def test_runs_do_not_depend_on_batching(name: str) -> None:
    sc = _short(tanks.water_tank, 10.0)
    a = approach(name)
    whole = ml.run(sc, a, 4, 9)
    if a.code is not None:
        part = ml.run_model(sc, a.name, a.code, None, np.array([2, 3]), 9, None, a.uncertainty_aware)
    else:
        part = ml.run_model(sc, a.name, None, a.make_model_estimator(sc.model), np.array([2, 3]), 9)
    assert np.array_equal(whole.perceived_t[2:], part.perceived_t)
    assert np.array_equal(whole.command[2:], part.command)


def test_mdts_resets_and_fuses_below_both() -> None:
    tr = ml.run(_short(tanks.three_tank, 200.0), approach("MDTS"), 2, 1)
    assert tr.syncs.sum() > 0
    ok = np.isfinite(tr.sigma_fused)
    assert np.all(tr.sigma_fused[ok] <= np.minimum(tr.sigma_model[ok], tr.sigma_reading[ok]))


def test_incubator_only_approaches_say_so_in_one_line() -> None:
    sc = _short(tanks.three_tank, 10.0)
    for name in ("KF", "EnKF", "PF", "BUKF"):
        with pytest.raises(TwinbenchError, match=f"approach {name} does not apply to plant three-tank"):
            ml.run(sc, approach(name), 1, 0)
    from twinbench.detectors import base as detectors

    with pytest.raises(TwinbenchError, match="has no model"):
        ml.run(sc, approach("PT"), 1, 0, detectors.detector("nis"))


def test_a_detector_latches_the_safe_state_after_a_fault() -> None:
    from twinbench.detectors import base as detectors

    sc = _short(tanks.water_tank, 60.0, fault="stuck-valve", fault_start_s=30.0)
    tr = ml.run(sc, approach("EKF"), 3, 4, detectors.detector("nis"))
    assert np.all(tr.alarm_tick >= 0)
    assert np.all(tr.alarm_tick * sc.model.control_period_s >= 30.0)
    for r in range(3):
        assert np.all(tr.command[r, tr.alarm_tick[r] :] == 0)  # raising off: the drain valve open


def test_bad_scenarios_are_one_line_errors() -> None:
    m = tanks.water_tank()
    with pytest.raises(TwinbenchError, match="unknown fault"):
        ml.ModelScenario(m, 10.0, 0.01, fault="flood")
    with pytest.raises(TwinbenchError, match="not inside the run"):
        ml.ModelScenario(m, 10.0, 0.01, fault="leak", fault_start_s=20.0)
    with pytest.raises(TwinbenchError, match="lower"):
        dataclasses.replace(m, lower=3.0)


@pytest.mark.parametrize("code_name", ["GT", "PT", "UAPT", "UADT", "MDTS"])
@pytest.mark.parametrize("make", [tanks.water_tank, tanks.three_tank])
def test_compiled_paper_loop_equals_the_stepwise_loop(make, code_name: str) -> None:  # type: ignore[no-untyped-def]
    from twinbench.detectors import base as detectors

    m = make()
    sc = _short(
        make,
        20.0 if m.name == "water-tank" else 200.0,
        fault=m.faults[0].name,
        fault_start_s=10.0 if m.name == "water-tank" else 100.0,
    )
    a = approach(code_name)
    det = detectors.detector("nis") if a.uses_twin else None
    fast = ml.run_model(sc, a.name, a.code, None, np.arange(3), 3, det, a.uncertainty_aware)
    slow = ml.run_model(sc, a.name, a.code, None, np.arange(3), 3, det, a.uncertainty_aware, stepwise=True)
    for f in ("true_t", "perceived_t", "perceived_sigma", "command", "syncs", "model_t", "alarm_tick", "reading"):
        assert np.allclose(getattr(fast, f), getattr(slow, f), rtol=1e-12, atol=1e-12, equal_nan=True), f


_FIELDS = (
    "true_t",
    "perceived_t",
    "perceived_sigma",
    "command",
    "syncs",
    "model_t",
    "sigma_model",
    "sigma_fused",
    "alarm_tick",
    "reading",
    "final_twin_sigma",
)


_DECISIONS = ("command", "syncs", "alarm_tick", "true_t", "reading")
_TWIN = ("perceived_t", "perceived_sigma", "model_t", "sigma_model", "sigma_fused", "final_twin_sigma")


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Max |a − b| / |b| over the finite entries (NaN where one is must be NaN in the other)."""
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(b)
    return float(np.max(np.abs(a[ok] - b[ok]) / np.maximum(np.abs(b[ok]), 1e-300), initial=0.0))


@pytest.mark.parametrize(
    "make,fault,dur,code_name",
    [
        (tanks.water_tank, "clogged-drain", 20.0, "PT"),
        (tanks.water_tank, "clogged-drain", 20.0, "UADT"),
        (tanks.water_tank, "clogged-drain", 20.0, "MDTS"),
        (tanks.three_tank, "clogged-pipe", 60.0, "UADT"),
        (tanks.three_tank, "clogged-pipe", 60.0, "MDTS"),
    ],
)
def test_specialised_kernel_makes_the_cfunc_kernels_decisions_and_sigmas_to_rounding(
    make, fault, dur, code_name: str
) -> None:  # type: ignore[no-untyped-def]
    """The generated kernel (lanes vectorised, parameter-only work hoisted and redone at the
    fault's parameter change, the twin's σ's carried as variances) against the cfunc kernel (σ
    operation by operation): the same decisions (commands, syncs, alarms, between-tick readings
    used), the same truth and readings, UADT's twin means bit for bit, σ's and MDTS's fused
    means within 1e-12 relative (observed: at most 3e-15, most σ's bit for bit)."""
    import sys

    from twinbench.detectors import base as detectors

    sc = _short(make, dur, fault=fault, fault_start_s=dur / 2)
    kernel = ml.specialised_kernel(sc.model)
    assert kernel is not None and sys.modules[kernel.__module__]._twin_euler is ml._twin_euler_variance
    a = approach(code_name)
    det = detectors.detector("nis") if a.uses_twin else None
    runs = np.arange(19)  # a full block of 16 lanes, a part block padded to 4 lanes (one share)
    pool = sc.n_ticks
    fast, fast_used = ml._run_paper(sc, a.name, a.code, runs, 5, det, a.uncertainty_aware, pool, True)
    generic, generic_used = ml._run_paper(sc, a.name, a.code, runs, 5, det, a.uncertainty_aware, pool, False)
    assert fast_used == generic_used
    for f in _DECISIONS:
        assert np.array_equal(getattr(fast, f), getattr(generic, f), equal_nan=True), f
    for f in _TWIN:
        assert _rel(getattr(fast, f), getattr(generic, f)) <= 1e-12, f
    if code_name == "UADT":  # σ does not feed the mean without resets
        assert np.array_equal(fast.model_t, generic.model_t) and np.array_equal(fast.perceived_t, generic.perceived_t)
    assert code_name != "MDTS" or fast.syncs.sum() > 0


def test_a_plant_without_importable_functions_runs_the_generic_kernel() -> None:
    from twinbench.core.arith import u_scale, u_sub
    from twinbench.system.model import derivative, derivative_ureal

    @derivative
    def f(x, c, th, out):  # type: ignore[no-untyped-def]  # fu's model (the σ = 0 check at load)
        out[0] = th[0] - x[0] * (c / 9.0)

    @derivative_ureal
    def fu(xm, xs, c, tm, ts, om, os):  # type: ignore[no-untyped-def]
        dx, du = u_scale(xm[0], xs[0], c / 9.0)
        om[0], os[0] = u_sub(tm[0], ts[0], dx, du)

    m = dataclasses.replace(tanks.water_tank(), derivative=f, derivative_ureal=fu)
    assert ml.specialised_kernel(m) is None
    sc = ml.ModelScenario(m, 5.0, m.reliability_limit)
    a = approach("MDTS")
    fast = ml.run_model(sc, a.name, a.code, None, np.arange(3), 1, None, False)
    slow = ml.run_model(sc, a.name, a.code, None, np.arange(3), 1, None, False, stepwise=True)
    for name in ("true_t", "perceived_t", "perceived_sigma", "syncs"):
        assert np.allclose(getattr(fast, name), getattr(slow, name), rtol=1e-12, atol=1e-12), name


_PLANT = """
from twinbench.core.arith import u_scale
from twinbench.system.model import derivative, derivative_ureal


@derivative
def f(x, c, th, out):
    out[0] = th[0] * c - {k} * x[0]


@derivative_ureal
def fu(xm, xs, c, tm, ts, om, os):
    px, s = u_scale(tm[0], ts[0], c)
    om[0] = px - {k} * xm[0]
    os[0] = {sigma}
"""


def test_the_generated_module_is_keyed_by_the_plant_source(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import importlib
    import sys

    monkeypatch.setenv("TWINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.syspath_prepend(str(tmp_path))
    files = []
    # the second plant's fu is refused by the variance form (arithmetic on a σ): it keeps the σ
    # form and runs the cfunc kernel's bits
    for i, (k, sigma) in enumerate((("0.1", "s"), ("0.2", "1.0 * s"))):
        (tmp_path / f"plant_src_{i}.py").write_text(_PLANT.format(k=k, sigma=sigma), encoding="utf-8")
        mod = importlib.import_module(f"plant_src_{i}")
        m = dataclasses.replace(tanks.water_tank(), derivative=mod.f, derivative_ureal=mod.fu)
        kernel = ml.specialised_kernel(m)
        assert kernel is not None and ml.specialised_kernel(m) is kernel  # loaded once per process
        generated = sys.modules[kernel.__module__]
        assert generated._twin_euler is (ml._twin_euler if i else ml._twin_euler_variance)
        files.append(generated.__file__)
        if i:
            sc = ml.ModelScenario(m, 4.0, m.reliability_limit, fault="clogged-drain", fault_start_s=2.0)
            a = approach("MDTS")
            fast = ml.run_model(sc, a.name, a.code, None, np.arange(5), 1, None, True)
            generic = ml.run_model(sc, a.name, a.code, None, np.arange(5), 1, None, True, specialised=False)
            assert fast.syncs.sum() > 0
            for f in _DECISIONS + _TWIN:
                assert np.array_equal(getattr(fast, f), getattr(generic, f), equal_nan=True), f
        sys.modules.pop(f"plant_src_{i}")
    generated = sorted((tmp_path / "cache" / "kernels").glob("paper_*.py"))
    assert len(generated) == 2 and sorted(files) == [str(p) for p in generated]
    text = generated[0].read_text(encoding="utf-8")
    assert "from plant_src_" in text and "import f as _f_cfunc" in text and "import fu as _fu_cfunc" in text


def test_lane_functions_hoist_the_parameter_only_statements() -> None:
    """The three-tank's UReal right-hand side: 1/A and the four k = a S_n (ten floats) move to
    ``pre``; the pipe flows, which read the levels, stay; the lane rewrite gives its numbers."""
    lanes = ml.lane_functions(tanks.three_tank_fu, 2, (3, 4))
    assert lanes is not None and lanes.n_inv == 10 and lanes.pre is not None
    assert lanes.pre.__code__.co_varnames[:4] == ("tm", "ts", "_lane_inv", "_lane_j")
    hoisted = {f"v{k}_{s}" for k in range(5) for s in "xu"}  # generated first (twinbench.system.expr)
    assert hoisted <= set(lanes.pre.__code__.co_varnames)
    q12 = "v12_x"  # the pipe flow 1 -> 2 of the generated form: reads the levels
    assert q12 in lanes.main.__code__.co_varnames and q12 not in lanes.pre.__code__.co_varnames
    m = tanks.three_tank()
    rng = np.random.default_rng(3)
    xm, xs = rng.uniform(0.1, 0.5, (3, 4)), rng.uniform(0.0, 0.01, (3, 4))
    tm, ts = np.tile(m.twin_params()[:, None], (1, 4)), np.tile(m.twin_sigmas()[:, None], (1, 4))
    inv, om, os = np.zeros((10, 4)), np.zeros((3, 4)), np.zeros((3, 4))
    for j in range(4):
        lanes.pre(tm, ts, inv, j)  # type: ignore[operator]
        lanes.main(xm, xs, 1.0, tm, ts, om, os, inv, j)  # type: ignore[operator]
        want_m, want_s = np.zeros(3), np.zeros(3)
        tanks.three_tank_fu._pyfunc(xm[:, j], xs[:, j], 1.0, tm[:, j], ts[:, j], want_m, want_s)
        assert np.array_equal(om[:, j], want_m) and np.array_equal(os[:, j], want_s)


def test_lane_functions_refuse_what_they_cannot_rewrite() -> None:
    """An array passed on whole keeps the column views (None); a function without parameter-only
    statements has no ``pre``."""

    def passes_on(x, c, th, out):  # type: ignore[no-untyped-def]
        out[0] = helper(x) * c  # noqa: F821

    def state_only(xm, xs, c, tm, ts, om, os):  # type: ignore[no-untyped-def]
        om[0] = xm[0] * c
        os[0] = xs[0] * c

    from types import SimpleNamespace

    assert ml.lane_functions(SimpleNamespace(_pyfunc=passes_on), 1, (2,)) is None
    lanes = ml.lane_functions(SimpleNamespace(_pyfunc=state_only), 2, (3, 4))
    assert lanes is not None and lanes.pre is None and lanes.n_inv == 0


def test_variance_form_takes_both_tanks() -> None:
    """Both tanks' UReal right-hand sides (generated by twinbench.system.expr; the hand-written
    pairs with helpers are tested in tests/test_expr.py) in variance form: the same values bit for bit, σ² the σ form's square to a few ulps;
    the lane rewrite of it hoists the same ten parameter-only floats of the three-tank."""
    from numba import njit

    rng = np.random.default_rng(7)
    for make, fu in ((tanks.water_tank, tanks.water_tank_fu), (tanks.three_tank, tanks.three_tank_fu)):
        m = make()
        vf = ml.variance_form(fu)
        assert vf is not None
        vj = njit(vf)
        tm, ts = m.twin_params(), m.twin_sigmas()
        for c in (0.0, 1.0):
            xm, xs = rng.uniform(0.05, 0.5, m.n_x), rng.uniform(0.0, 0.01, m.n_x)
            om, os, vm, vv = (np.zeros(m.n_x) for _ in range(4))
            fu._pyfunc(xm, xs, c, tm, ts, om, os)
            vj(xm, xs, c, tm, ts, vm, vv)
            assert np.array_equal(vm, om)
            assert np.allclose(vv, os * os, rtol=1e-14, atol=0.0)
    lanes = ml.lane_functions(tanks.three_tank_fu, 2, (3, 4), variance=True)
    assert lanes is not None and lanes.n_inv == 10 and lanes.pre is not None


def _sigma_twice(d: float, s: float) -> tuple[float, float]:
    return d, 2.0 * s


def _pair(x: float) -> tuple[float, float]:
    from twinbench.core import arith

    return arith.u_add(x, 0.01, x, 0.01)


def test_variance_form_refuses_a_sigma_it_cannot_follow() -> None:
    """A σ used other than as a σ operand, in a rename or stored to ``os`` gives None: the kernel
    keeps the σ form (tested bit for bit in the generated-module test)."""
    import math

    from numba import njit

    from twinbench.core.arith import u_add, u_mul, u_scale

    helper, pair = njit(_sigma_twice), njit(_pair)
    glb = {"u_add": u_add, "u_mul": u_mul, "u_scale": u_scale, "helper": helper, "pair": pair, "math": math}

    def fn(body: str):  # type: ignore[no-untyped-def]
        src = "def fu(xm, xs, c, tm, ts, om, os):\n" + "".join(f"    {line.strip()}\n" for line in body.split(";"))
        import linecache

        name = f"<variance-test-{abs(hash(src))}>"
        linecache.cache[name] = (len(src), None, src.splitlines(True), name)
        ns = dict(glb)
        exec(compile(src, name, "exec"), ns)
        return ns["fu"]

    ok = fn("x, s = u_add(xm[0], xs[0], tm[0], ts[0]); t = s; om[0], os[0] = u_scale(x, t, c)")
    assert ml.variance_form(ok) is not None
    refused = {
        "arithmetic on a σ": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); om[0] = x; os[0] = 2.0 * s",
        "a σ in a value position": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); om[0], os[0] = u_mul(s, 0.0, x, s)",
        "a σ as the crisp factor": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); om[0], os[0] = u_scale(x, s, s)",
        "a σ passed to a function": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); om[0] = x; os[0] = math.fabs(s)",
        "a helper computing on a σ": "x, s = helper(xm[0], xs[0]); om[0] = x; os[0] = s",
        "a σ array read as a value": "om[0] = xm[0] * xs[0]; os[0] = ts[0]",
        "a σ name reused for a value": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); s = x; om[0] = x; os[0] = 0.0",
        "control flow on a σ": "x, s = u_add(xm[0], xs[0], tm[0], ts[0]); om[0] = x if s > 0.0 else 0.0; os[0] = s",
        "a value stored to os": "om[0] = xm[0]; os[0] = xm[0]",
        "a helper's σ read as a value": "om[0] = pair(xm[0])[1]; os[0] = ts[0]",
    }
    for why, body in refused.items():
        assert ml.variance_form(fn(body)) is None, why

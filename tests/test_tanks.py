"""The plant-model protocol and the two tank plants: closed forms, the reference solver, UReal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinbench.core.arith import u_sqrt
from twinbench.core.errors import TwinbenchError
from twinbench.system import model_kernels as mk
from twinbench.system import plants, tanks
from twinbench.system.model import reference_solution

MODELS = (tanks.water_tank, tanks.three_tank)


def test_u_sqrt_first_order_rule() -> None:
    assert u_sqrt.py_func(4.0, 0.4) == (2.0, 0.1)
    assert u_sqrt.py_func(0.0, 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("make", MODELS)
def test_ureal_form_with_zero_sigma_is_the_crisp_model(make) -> None:  # type: ignore[no-untyped-def]
    m = make()
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = np.asarray(m.truth_x0) * (1 + 0.3 * rng.random(m.n_x))
        th = m.truth_params() * (1 + 0.1 * rng.random(len(m.parameters)))
        th[-1] = 0.1 * rng.random()  # the leak parameter, nominally 0
        for c in (0.0, 1.0):
            crisp = mk.rhs_batch(m, x[None, :], np.array([c]), th[None, :])[0]
            xm, xs = x[None, :].copy(), np.zeros((1, m.n_x))
            mk.ureal_euler_rows(
                m.derivative_ureal, xm, xs, np.array([c]), th[None, :], np.zeros((1, len(th))), 1, 1e-3, 0.0
            )
            euler = mk.euler_batch(m, x[None, :], np.array([c]), th[None, :], 1, 1e-3)
            assert np.array_equal(xm, euler)
            assert np.all(xs == 0.0)
            assert np.all(np.isfinite(crisp))


def test_water_tank_closed_form() -> None:
    """(W1) with the valve held: h(t) = h_inf + (h0 - h_inf) e^(-a t), a = g rho / r, h_inf = q / (A a)."""
    m = tanks.water_tank()
    th = m.truth_params()
    a = 9.81 / th[2]
    h_inf = th[0] / (th[1] * a)
    ref = reference_solution(m, np.array([1.5]), th, np.ones(20))
    t = np.arange(1, 21) * m.control_period_s
    assert np.allclose(ref[:, 0], h_inf + (1.5 - h_inf) * np.exp(-a * t), rtol=0, atol=1e-9)


@pytest.mark.parametrize("make", MODELS)
def test_euler_converges_to_the_reference_solver(make) -> None:  # type: ignore[no-untyped-def]
    m = make()
    th = m.truth_params()
    cmds = np.array([1.0] * 10 + [0.0] * 10)
    ref = reference_solution(m, np.asarray(m.truth_x0), th, cmds)
    errs = []
    for h in (m.control_period_s / 10, m.control_period_s / 20, m.control_period_s / 40):
        x = np.asarray(m.truth_x0, dtype=float)[None, :]
        out = []
        for c in cmds:
            x = mk.euler_batch(m, x, np.array([c]), th[None, :], int(round(m.control_period_s / h)), h)
            out.append(x[0])
        errs.append(np.abs(np.array(out) - ref).max())
    assert errs[0] > errs[1] > errs[2]
    assert 1.7 < errs[0] / errs[1] < 2.3 and 1.7 < errs[1] / errs[2] < 2.3  # first order
    # at the solver step itself the error is far below the sensor's
    x = np.asarray(m.truth_x0, dtype=float)[None, :]
    for c in cmds:
        x = mk.euler_batch(m, x, np.array([c]), th[None, :], m.steps_per_tick, m.solver_step_s)
    assert np.abs(x[0] - ref[-1]).max() < 0.1 * m.sigma_reading


def test_registry_lists_the_plants_and_refuses_mixups() -> None:
    names = plants.REGISTRY.names()
    assert {"paper", "incubator", "water-tank", "three-tank"} <= set(names)
    assert plants.plant_model("three-tank").n_x == 3
    with pytest.raises(TwinbenchError, match="generic plant model"):
        plants.preset("water-tank")
    inc = plants.plant_model("paper")  # a preset is a parameter set of the incubator model
    assert inc.state_names == ("T", "Th") and inc.solver_step_s == plants.paper().solver_step_s
    with pytest.raises(TwinbenchError, match="unknown fault"):
        tanks.three_tank().fault("meteor")


def test_sources_and_sigmas_are_stated() -> None:
    for make in MODELS:
        m = make()
        assert m.source and all(p.source for p in m.parameters)
        assert all(p.twin_sigma >= 0 for p in m.parameters)
        assert math.isclose(m.sigma_reading, m.sensor.half_width_c / math.sqrt(3) / math.sqrt(2))

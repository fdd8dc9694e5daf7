"""twinbench.analysis.solver_error: Richardson vs the true Euler error, the budget, and the paper's h² term."""

from __future__ import annotations

import numpy as np
import pytest

from twinbench.analysis import solver_error as se
from twinbench.estimators import linear_twin as lt


@pytest.mark.parametrize("step_s", [0.1, 0.001])
def test_richardson_estimate_matches_true_euler_error(paper_preset, step_s):
    heater = np.r_[np.ones(20), np.zeros(20)]
    dts = np.full(heater.size, 3.0)
    est = se.solver_error(paper_preset, heater, dts, step_s)
    true, rich = est.true_error[1:], est.richardson[1:]
    big = np.abs(true) > 0.05 * np.abs(true).max()  # skip the sign changes of the error
    assert big.mean() > 0.5
    np.testing.assert_allclose(rich[big], true[big], rtol=0.10)
    # first order: halving h halves the error
    assert np.abs(est.euler_half - est.exact)[-1, 0] == pytest.approx(0.5 * abs(true[-1, 0]), rel=0.05)


def test_richardson_formula_orders():
    # x_h = x* + C h^p: the estimate is exact for a pure power law
    for p in (1, 2, 4):
        x_star, c, h = 3.0, 0.7, 0.1
        assert se.richardson_error(x_star + c * h**p, x_star + c * (h / 2) ** p, p) == pytest.approx(c * h**p)


def test_paper_dt2_term():
    assert se.paper_dt2_term(np.array([2500.0]), 0.001)[0] == pytest.approx(2.500001)
    assert se.paper_dt2_term(np.array([0.0]), 0.001)[0] == pytest.approx(1e-6)


def test_error_budget_components_add_in_variance(paper_preset):
    heater = np.r_[np.ones(30), np.zeros(30)]
    dts = np.full(heater.size, 3.0)
    b = se.error_budget(paper_preset, heater, dts, lt.LinearTwinConfig(q_model_t_c2=1e-4))
    np.testing.assert_allclose(
        b.sigma_linear**2, b.sigma_params**2 + b.sigma_initial**2 + b.sigma_process**2, rtol=1e-9
    )
    assert b.sigma_process[-1] > 0
    assert b.solver_error.max() < 1e-3  # Euler at 1 ms: far below the paper's h² term
    assert b.paper_dt2[-1] == pytest.approx((180.0 / 0.001 + 1) * 1e-6)
    np.testing.assert_allclose(b.sigma_linear_euler, b.sigma_linear, rtol=1e-4)
    b0 = se.error_budget(paper_preset, heater, dts)
    assert np.all(b0.sigma_process == 0.0)

"""Solver error of the twin, estimated and exact, and the error budget of its σ(t).

Forward Euler at step h is first order: its global error at a fixed time is
e(h) = x_h − x* = C h + O(h²). With a second run at h/2 (step doubling),
x_h − x_{h/2} = C h (1 − 1/2) + O(h²), so the a-posteriori (Richardson) estimates are::

    e(h)   ≈ 2 (x_h − x_{h/2}),       e(h/2) ≈ x_h − x_{h/2},       x* ≈ 2 x_{h/2} − x_h       (S1)

(for order p: e(h) ≈ 2^p / (2^p − 1) · (x_h − x_{h/2})). The reference with zero numerical error
is the exact zero-order-hold solution (the heater is constant between control ticks, which fall
on step boundaries, so ZOH is the exact solution of equations (1)-(2)).

The budget separates what makes up the twin's σ_T(t):

* parameter σ: the linear twin (exact solver) with only the parameter uncertainty;
* initial-state σ: the same with only the initial-state uncertainty (the two add in variance);
* process noise: the same with only Q_model (0 by default);
* solver error: |T_Euler(h) − T_exact| along the twin's mean, and its Richardson estimate (S1);
* the paper's term: the reference adds h² to σ after every one of its Euler steps, t/h + 1 steps
  by time t (steps at 0, h, ..., t), so n h² = (t/h + 1) h² — 2.5 °C at 2500 s for h = 1 ms.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from twinbench.core.errors import require_positive
from twinbench.engines.montecarlo import simulate
from twinbench.estimators import linear_twin as lt
from twinbench.system.plants import PlantPreset


def richardson_error(x_h: np.ndarray, x_half: np.ndarray, order: int = 1) -> np.ndarray:
    """(S1): the estimated global error of the step-h solution from the step-h/2 one."""
    f = 2.0**order
    return f / (f - 1.0) * (np.asarray(x_h) - np.asarray(x_half))


def paper_dt2_term(time_s: np.ndarray, step_s: float) -> np.ndarray:
    """The authors' accumulated 'numerical error' added to σ by time t: (t/h + 1) h² (°C)."""
    require_positive("step_s", step_s)
    return (np.round(np.asarray(time_s, dtype=float) / step_s) + 1.0) * step_s**2


@dataclass(frozen=True)
class SolverError:
    """The twin's mean trajectory three ways: exact, Euler at h and at h/2, each (K+1, 2)."""

    time_s: np.ndarray
    step_s: float
    exact: np.ndarray
    euler: np.ndarray
    euler_half: np.ndarray

    @property
    def true_error(self) -> np.ndarray:
        """x_Euler(h) − x_exact, (K+1, 2)."""
        return self.euler - self.exact

    @property
    def richardson(self) -> np.ndarray:
        """(S1) estimate of x_Euler(h) − x*, (K+1, 2)."""
        return richardson_error(self.euler, self.euler_half)


def solver_error(
    preset: PlantPreset, heater: np.ndarray, intervals_s: np.ndarray, step_s: float | None = None
) -> SolverError:
    """Euler (h and h/2) against the exact solution along the twin's mean parameters and x0."""
    h = preset.solver_step_s if step_s is None else require_positive("step_s", step_s)
    theta = preset.twin.as_array()[None, :]
    x0 = np.array([[preset.twin_initial.t_c, preset.twin_initial.th_c]])

    def run(solver: lt.Solver, step: float | None) -> np.ndarray:
        return simulate(theta, x0, heater, intervals_s, preset.t_room_c, solver, step)[0]

    return SolverError(
        time_s=np.concatenate([[0.0], np.cumsum(np.asarray(intervals_s, dtype=float))]),
        step_s=float(h),
        exact=run("zoh", None),
        euler=run("euler", h),
        euler_half=run("euler", h / 2.0),
    )


@dataclass(frozen=True)
class ErrorBudget:
    """Components of the twin's σ_T(t) (°C), each (K+1,); see the module docstring."""

    time_s: np.ndarray
    sigma_params: np.ndarray
    sigma_initial: np.ndarray
    sigma_process: np.ndarray
    sigma_linear: np.ndarray
    """All of the above together (exact solver): √(sum of the three variances)."""
    sigma_linear_euler: np.ndarray
    """The same with the Euler-at-h discretisation (the solver's effect on σ itself)."""
    solver_error: np.ndarray
    """|T_Euler(h) − T_exact| along the mean."""
    solver_error_richardson: np.ndarray
    """|(S1) estimate| of the same."""
    paper_dt2: np.ndarray
    """The authors' accumulated h² term."""
    step_s: float


def error_budget(
    preset: PlantPreset,
    heater: np.ndarray,
    intervals_s: np.ndarray,
    config: lt.LinearTwinConfig = lt.LinearTwinConfig(),
    step_s: float | None = None,
) -> ErrorBudget:
    """The budget of σ_T(t) under a heater schedule (exact solver unless noted)."""
    h = preset.solver_step_s if step_s is None else require_positive("step_s", step_s)
    exact_cfg = dataclasses.replace(config, solver="zoh", solver_step_s=None)
    twin = lt.linear_twin(preset, exact_cfg)
    zero6, zero2, zero22 = np.zeros(6), np.zeros(2), np.zeros((2, 2))

    def sig(t: lt.LinearTwin) -> np.ndarray:
        return lt.open_loop(t, heater, intervals_s).t_sigma[0]

    s_par = sig(dataclasses.replace(twin, x0_sigma=zero2, q_model=zero22))
    s_ini = sig(dataclasses.replace(twin, param_sigma=zero6, q_model=zero22))
    s_q = sig(dataclasses.replace(twin, param_sigma=zero6, x0_sigma=zero2))
    s_all = sig(twin)
    s_eul = sig(lt.linear_twin(preset, dataclasses.replace(config, solver="euler", solver_step_s=h)))
    se = solver_error(preset, heater, intervals_s, h)
    return ErrorBudget(
        time_s=se.time_s,
        sigma_params=s_par,
        sigma_initial=s_ini,
        sigma_process=s_q,
        sigma_linear=s_all,
        sigma_linear_euler=s_eul,
        solver_error=np.abs(se.true_error[:, 0]),
        solver_error_richardson=np.abs(se.richardson[:, 0]),
        paper_dt2=paper_dt2_term(se.time_s, h),
        step_s=float(h),
    )

"""``DT``: the model-based classical controller of the paper's Fig. 7 (Sec. 4.1's "model-based control
system (Digital Twin)"): the twin stepped with its crisp parameter means, no σ, classical controller.

The twin is the incubator model of :mod:`twinbench.system.plants` (equations (1)-(2)) at the
preset's ``twin`` parameter means, stepped by forward Euler at the solver step in the reference's
order of operations (that of :func:`twinbench.engines.lockstep._truth_step`), so its temperature is
the mean of UADT's UReal twin (whose means follow the same crisp arithmetic) under the same heater
commands. As in the paper's loop (:mod:`twinbench.engines.lockstep`: plant and twin step before
each tick's reading), the twin takes one solver step at the first tick and ``interval_s / dt``
steps at each later one, with the heater command held since the previous tick. It never looks at
the plant: ``synced`` is always False, σ is 0 and the controller is the classical one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from twinbench.core.errors import TwinbenchError
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of

if TYPE_CHECKING:
    from twinbench.system.scenario import Scenario


@njit(cache=True, error_model="numpy")
def _euler_steps(
    t: np.ndarray,
    th: np.ndarray,
    heat: np.ndarray,
    room: np.ndarray,
    params: np.ndarray,
    n_steps: int,
    dt: float,
) -> None:
    """``n_steps`` forward-Euler steps of every run in place; params (C_air, G_box, C_heater,
    G_heater, V, I). Operation order of the reference's crisp plant step."""
    inv_ca = 1.0 / params[0]
    gb = params[1]
    inv_ch = 1.0 / params[2]
    gh = params[3]
    p_on = params[4] * params[5]
    for r in range(t.shape[0]):
        x, xh, h, tr = t[r], th[r], heat[r], room[r]
        for _ in range(n_steps):
            pth = gh * (xh - x)
            pob = gb * (x - tr)
            d_t = inv_ca * (pth - pob) * dt
            d_th = inv_ch * (h * p_on - pth) * dt
            x, xh = x + d_t, xh + d_th
        t[r] = x
        th[r] = xh


class CrispTwinState(NamedTuple):
    """Per run: the twin's box and heater temperature (°C), and whether a tick has been seen."""

    t: np.ndarray
    th: np.ndarray
    started: bool


@dataclass(frozen=True)
class CrispTwin:
    """The DT estimator (module docstring): the twin's parameter means (PARAM_NAMES order), initial
    (T, Th) °C, solver step s, the reading's σ (°C, for the detectors' innovation variance) and the
    room temperature used when ``step`` gets a bare heater array."""

    params: tuple[float, float, float, float, float, float]
    t0_c: float
    th0_c: float
    solver_step_s: float
    sigma_reading: float
    t_room_c: float
    name: str = "DT"
    uncertainty_aware: bool = False

    def init(self, n_runs: int) -> CrispTwinState:
        return CrispTwinState(np.full(n_runs, self.t0_c), np.full(n_runs, self.th0_c), False)

    def step(
        self, state: CrispTwinState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[CrispTwinState, TickEstimate]:
        """Advance the twin over the interval with the held heater; perceive its T with σ = 0."""
        n_steps = 1 if not state.started else int(round(interval_s / self.solver_step_s))
        if state.started and abs(n_steps * self.solver_step_s - interval_s) > 1e-9 * max(interval_s, 1.0):
            raise TwinbenchError(
                f"DT: the interval {interval_s!r} s is not a whole number of solver steps ({self.solver_step_s!r} s)"
            )
        heat = np.ascontiguousarray(heater_of(inputs), dtype=float)
        n = heat.shape[0]
        room = (
            np.ascontiguousarray(inputs.room_c, dtype=float)
            if isinstance(inputs, KnownInputs)
            else np.full(n, self.t_room_c)  # a bare heater array: the scenario's constant room
        )
        t, th = state.t.copy(), state.th.copy()
        _euler_steps(t, th, heat, room, np.asarray(self.params, dtype=float), n_steps, float(self.solver_step_s))
        zero = np.zeros(n)
        est = TickEstimate(
            x=t.copy(),
            sigma=zero,
            synced=np.zeros(n, dtype=bool),
            prior_x=t.copy(),
            prior_sigma=zero.copy(),
            innovation_var=np.full(n, self.sigma_reading**2),
        )
        return CrispTwinState(t, th, True), est


def make_dt(scenario: Scenario) -> CrispTwin:
    """The DT estimator for a scenario (factory of ``approaches.APPROACHES['DT']``)."""
    p = scenario.plant
    tw = p.twin.as_array()
    return CrispTwin(
        params=(float(tw[0]), float(tw[1]), float(tw[2]), float(tw[3]), float(tw[4]), float(tw[5])),
        t0_c=float(p.twin_initial.t_c),
        th0_c=float(p.twin_initial.th_c),
        solver_step_s=float(p.solver_step_s),
        sigma_reading=float(scenario.sensor.sigma_c),
        t_room_c=float(p.t_room_c),
    )

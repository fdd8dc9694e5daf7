"""The tick-level exact engine: MDTS-L / UADT-L for very many runs, one matrix product per period.

With the heater held over a control period, the true plant and the linear twin (mean and
covariance, :mod:`twinbench.linear_twin`) advance one period at a time with the exact
zero-order-hold discretisation, so the cost scales with control ticks, not solver steps. The
covariance propagation (L5) is written out in blocks, using that the parameters are constant and
their covariance P_θθ = diag(σ_θ²) is never changed (the MDTS-L reset touches only T's row and
column)::

    Pxx' = Ad Pxx Adᵀ + Ad Pxθ Jᵀ + J Pθx Adᵀ + J Pθθ Jᵀ,    Pxθ' = Ad Pxθ + J Pθθ          (E1)

with J (2 × 6) of (L4). Per tick and run: read the sensor, fuse and (MDTS-L) reset as (R1)-(R2),
decide the heater, accumulate the per-run metrics, predict to the next tick. Nothing per tick is
kept, so memory does not grow with the horizon, and runs are processed in chunks, so it does not
grow with the number of runs either. The sensor uniforms come from the harness's per-run streams,
so the engine sees the same sensor errors as every other approach of the same runs.

Differences from the per-tick harness (documented, deliberate): the true plant is the exact
solution (the harness integrates it by 1 ms Euler and reads it one solver step after the tick),
faults are not supported, and no detector runs. With ``solver="euler"`` the same kernel runs the
Euler discretisation (L2) of plant and twin: as the Euler step → 0 it converges to the exact
engine (tests/test_exact_engine.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from twinbench import harness, plants
from twinbench.harness import Scenario
from twinbench.linear_twin import discretise, incubator_model

N_PARAMS = 6


@dataclass(frozen=True)
class ExactResult:
    """Per-run metrics, each (n_runs,)."""

    sum_abs_switch_error_c: np.ndarray
    switches: np.ndarray
    syncs: np.ndarray
    covered_ticks: np.ndarray
    sum_sq_error_c2: np.ndarray
    final_true_t_c: np.ndarray
    final_twin_t_c: np.ndarray
    final_twin_sigma_c: np.ndarray
    n_ticks: int

    @property
    def mean_abs_switch_error_c(self) -> np.ndarray:
        return self.sum_abs_switch_error_c / np.maximum(self.switches, 1)

    @property
    def coverage_2sigma(self) -> np.ndarray:
        return self.covered_ticks / self.n_ticks

    @property
    def rmse_c(self) -> np.ndarray:
        return np.sqrt(self.sum_sq_error_c2 / self.n_ticks)


@njit(parallel=True, cache=True, error_model="numpy")
def _run(
    n_ticks: int, ad_t: np.ndarray, bd_t: np.ndarray, x0_t: np.ndarray,
    ad: np.ndarray, bd: np.ndarray, dad: np.ndarray, dbd: np.ndarray,
    x0: np.ndarray, var0: np.ndarray, var_theta: np.ndarray, t_room: float,
    sigma_reading: float, half_width: float, limit: float, mitigate: bool,
    lower: float, upper: float, conf: float, schedule: np.ndarray, uniforms: np.ndarray,
    o_sum_abs: np.ndarray, o_switches: np.ndarray, o_syncs: np.ndarray, o_cov: np.ndarray,
    o_sq: np.ndarray, o_true: np.ndarray, o_twin: np.ndarray, o_sigma: np.ndarray,
) -> None:
    n_runs = uniforms.shape[0]
    n_s = uniforms.shape[2]
    var_p = sigma_reading * sigma_reading
    sqrt2 = math.sqrt(2.0)
    for r in prange(n_runs):
        tt0 = x0_t[0]
        tt1 = x0_t[1]
        m0 = x0[0]
        m1 = x0[1]
        p00 = var0[0]
        p01 = 0.0
        p11 = var0[1]
        pxt = np.zeros((2, N_PARAMS))
        jac = np.zeros((2, N_PARAMS))
        heating = False
        sum_abs = 0.0
        switches = 0
        syncs = 0
        cov = 0
        sq = 0.0
        for n in range(n_ticks):
            # sensor: T + mean of uniform errors (sensors.AveragedSensor, unquantised)
            e = 0.0
            for i in range(n_s):
                e += -half_width + 2.0 * half_width * uniforms[r, n, i]
            y = tt0 + e / n_s
            # fuse (R1); reset (R2)
            if mitigate:
                tot = p00 + var_p
                w = p00 / tot if tot > 0.0 else 0.5
                fx = (1.0 - w) * m0 + w * y
                fvar = p00 * var_p / tot if tot > 0.0 else 0.0
                if math.sqrt(p00) > limit:
                    s = 1.0 - w
                    m0 = fx
                    p00 = s * s * p00 + w * w * var_p
                    p01 = s * p01
                    for i in range(N_PARAMS):
                        pxt[0, i] = s * pxt[0, i]
                    syncs += 1
            else:
                fx = m0
                fvar = p00
            sig = math.sqrt(fvar)
            # controller (uncertainty-aware, exact CDF) or a fixed schedule
            if schedule.shape[0] > 0:
                new = schedule[n] > 0.5
            elif not heating:
                p_on = 0.5 * math.erfc(-((lower - fx) / sig) / sqrt2) if sig > 0.0 else (1.0 if fx <= lower else 0.0)
                new = p_on >= conf
            else:
                p_off = 0.5 * math.erfc(-((fx - upper) / sig) / sqrt2) if sig > 0.0 else (1.0 if fx >= upper else 0.0)
                new = not (p_off >= conf)
            err = fx - tt0
            if new != heating:
                sum_abs += abs(err)
                switches += 1
            heating = new
            if abs(err) <= 2.0 * sig:
                cov += 1
            sq += err * err
            if n == n_ticks - 1:
                break
            h = 1.0 if heating else 0.0
            # true plant, exact
            a0 = ad_t[0, 0] * tt0 + ad_t[0, 1] * tt1 + bd_t[0, 0] * h + bd_t[0, 1] * t_room
            a1 = ad_t[1, 0] * tt0 + ad_t[1, 1] * tt1 + bd_t[1, 0] * h + bd_t[1, 1] * t_room
            tt0 = a0
            tt1 = a1
            # twin: J (L4), then (E1)
            for i in range(N_PARAMS):
                jac[0, i] = dad[i, 0, 0] * m0 + dad[i, 0, 1] * m1 + dbd[i, 0, 0] * h + dbd[i, 0, 1] * t_room
                jac[1, i] = dad[i, 1, 0] * m0 + dad[i, 1, 1] * m1 + dbd[i, 1, 0] * h + dbd[i, 1, 1] * t_room
            # Ad Pxx Adᵀ
            q00 = ad[0, 0] * p00 + ad[0, 1] * p01
            q01 = ad[0, 0] * p01 + ad[0, 1] * p11
            q10 = ad[1, 0] * p00 + ad[1, 1] * p01
            q11 = ad[1, 0] * p01 + ad[1, 1] * p11
            n00 = q00 * ad[0, 0] + q01 * ad[0, 1]
            n01 = q00 * ad[1, 0] + q01 * ad[1, 1]
            n11 = q10 * ad[1, 0] + q11 * ad[1, 1]
            # cross terms and J Pθθ Jᵀ; new Pxθ
            for i in range(N_PARAMS):
                c0 = ad[0, 0] * pxt[0, i] + ad[0, 1] * pxt[1, i]  # (Ad Pxθ)[0, i]
                c1 = ad[1, 0] * pxt[0, i] + ad[1, 1] * pxt[1, i]
                j0 = jac[0, i]
                j1 = jac[1, i]
                v = var_theta[i]
                n00 += 2.0 * c0 * j0 + j0 * v * j0
                n01 += c0 * j1 + j0 * c1 + j0 * v * j1
                n11 += 2.0 * c1 * j1 + j1 * v * j1
                pxt[0, i] = c0 + j0 * v
                pxt[1, i] = c1 + j1 * v
            p00 = n00
            p01 = n01
            p11 = n11
            b0 = ad[0, 0] * m0 + ad[0, 1] * m1 + bd[0, 0] * h + bd[0, 1] * t_room
            b1 = ad[1, 0] * m0 + ad[1, 1] * m1 + bd[1, 0] * h + bd[1, 1] * t_room
            m0 = b0
            m1 = b1
        o_sum_abs[r] = sum_abs
        o_switches[r] = switches
        o_syncs[r] = syncs
        o_cov[r] = cov
        o_sq[r] = sq
        o_true[r] = tt0
        o_twin[r] = m0
        o_sigma[r] = math.sqrt(p00)


def run(
    scenario: Scenario, n_runs: int, entropy: int, mitigate: bool = True, chunk_runs: int = 20_000,
    solver: str = "zoh", solver_step_s: float | None = None, schedule: np.ndarray | None = None,
) -> ExactResult:
    """MDTS-L (``mitigate``) or UADT-L for ``n_runs`` runs, in chunks of ``chunk_runs``.

    ``solver="euler"`` with ``solver_step_s`` runs plant and twin by Euler instead (the
    convergence check); ``schedule`` (n_ticks,) in {0, 1} replaces the controller (open loop).
    """
    n_runs = harness.check_runs(n_runs)
    p = scenario.plant
    period = p.control_period_s
    twin_disc = discretise(incubator_model(p.twin), period, solver, solver_step_s)  # type: ignore[arg-type]
    if solver == "zoh":
        ad_t, bd_t = plants.zoh_matrices(p.truth, period)
    else:
        truth_disc = discretise(incubator_model(p.truth), period, "euler", solver_step_s)
        ad_t, bd_t = truth_disc.ad, truth_disc.bd
    tw = p.twin_initial
    nt = scenario.n_ticks
    sched = np.zeros(0) if schedule is None else np.asarray(schedule, dtype=float)
    outs = {k: np.empty(n_runs) for k in ("abs", "sw", "sy", "cov", "sq", "true", "twin", "sig")}
    for start in range(0, n_runs, chunk_runs):
        runs = np.arange(start, min(start + chunk_runs, n_runs))
        u = harness.tick_uniforms(int(entropy), runs, nt, scenario.sensor.n_sensors)
        sl = slice(start, start + len(runs))
        _run(
            nt, ad_t, bd_t, np.array([p.truth_initial.t_c, p.truth_initial.th_c]),
            twin_disc.ad, twin_disc.bd, twin_disc.dad, twin_disc.dbd,
            np.array([tw.t_c, tw.th_c]), np.array([tw.t_sigma_c**2, tw.th_sigma_c**2]),
            p.twin_sigma.as_array() ** 2, float(p.t_room_c), float(scenario.sensor.sigma_c),
            float(scenario.sensor.half_width_c), float(scenario.reliability_limit_c), bool(mitigate),
            float(scenario.controller.lower_c), float(scenario.controller.upper_c),
            float(scenario.controller.confidence), sched, u,
            outs["abs"][sl], outs["sw"][sl], outs["sy"][sl], outs["cov"][sl], outs["sq"][sl],
            outs["true"][sl], outs["twin"][sl], outs["sig"][sl],
        )
    return ExactResult(outs["abs"], outs["sw"], outs["sy"], outs["cov"], outs["sq"], outs["true"], outs["twin"],
                       outs["sig"], nt)


def timed(scenario: Scenario, n_runs: int, entropy: int, chunk_runs: int) -> tuple[ExactResult, float]:
    """:func:`run` and its wall time (s)."""
    t0 = time.perf_counter()
    res = run(scenario, n_runs, entropy, True, chunk_runs)
    return res, time.perf_counter() - t0

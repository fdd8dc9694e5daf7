"""The tick-level exact engine: MDTS-L / UADT-L for very many runs, one matrix product per period.

With the heater held over a control period, the true plant and the linear twin (mean and
covariance, :mod:`twinbench.estimators.linear_twin`) advance one period at a time with the exact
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

The sensor read, the fusion and the controller rule are :func:`twinbench.core.arith.sensor_read`,
:func:`twinbench.core.arith.fuse_weighted` and :func:`twinbench.core.arith.switch` (a quantised sensor is
quantised here too; before they were shared this engine ignored ``quantisation_c``).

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
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from twinbench.core.arith import fuse_weighted, sensor_read, switch
from twinbench.engines import harness
from twinbench.estimators.linear_twin import discretise, incubator_model
from twinbench.system import plants
from twinbench.system.scenario import Scenario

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


class ExactModel(NamedTuple):
    """The true plant's and the linear twin's per-period maps (:mod:`twinbench.estimators.linear_twin`)."""

    ad_t: np.ndarray
    """(2, 2) Ad of the true plant over one period."""
    bd_t: np.ndarray
    x0_t: np.ndarray
    """(2,) the true initial [T, Th]."""
    ad: np.ndarray
    """(2, 2) Ad of the twin."""
    bd: np.ndarray
    dad: np.ndarray
    """(6, 2, 2) ∂Ad/∂θ of the twin."""
    dbd: np.ndarray
    x0: np.ndarray
    """(2,) the twin's initial mean."""
    var0: np.ndarray
    """(2,) its initial variances."""
    var_theta: np.ndarray
    """(6,) the parameters' variances."""
    t_room: float


class ExactRule(NamedTuple):
    """Sensor, fusion/reset and controller settings, and an optional fixed heater schedule."""

    sigma_reading: float
    half_width: float
    quant: float
    limit: float
    mitigate: bool
    lower: float
    upper: float
    conf: float
    schedule: np.ndarray
    """(n_ticks,) in {0, 1} replacing the controller, or empty."""


class ExactOut(NamedTuple):
    """Per-run metrics written by :func:`_run`, each (n_runs,)."""

    sum_abs: np.ndarray
    switches: np.ndarray
    syncs: np.ndarray
    cov: np.ndarray
    sq: np.ndarray
    true: np.ndarray
    twin: np.ndarray
    sigma: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def _predict(
    md: ExactModel,
    h: float,
    m0: float,
    m1: float,
    p00: float,
    p01: float,
    p11: float,
    pxt: np.ndarray,
    jac: np.ndarray,
) -> tuple[float, float, float, float, float]:
    """The twin over one period, heater h held: J (L4), then (E1) and the mean (L3); updates Pxθ
    in place and returns (m0, m1, p00, p01, p11)."""
    ad, dad, dbd, t_room = md.ad, md.dad, md.dbd, md.t_room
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
        v = md.var_theta[i]
        n00 += 2.0 * c0 * j0 + j0 * v * j0
        n01 += c0 * j1 + j0 * c1 + j0 * v * j1
        n11 += 2.0 * c1 * j1 + j1 * v * j1
        pxt[0, i] = c0 + j0 * v
        pxt[1, i] = c1 + j1 * v
    bd = md.bd
    b0 = ad[0, 0] * m0 + ad[0, 1] * m1 + bd[0, 0] * h + bd[0, 1] * t_room
    b1 = ad[1, 0] * m0 + ad[1, 1] * m1 + bd[1, 0] * h + bd[1, 1] * t_room
    return b0, b1, n00, n01, n11


@njit(parallel=True, cache=True, error_model="numpy")
def _run(n_ticks: int, md: ExactModel, rule: ExactRule, uniforms: np.ndarray, out: ExactOut) -> None:
    """Every run (in parallel) over ``n_ticks`` ticks; ``uniforms`` (n_runs, n_ticks, n_sensors).

    The per-run work is a separate (not inlined) function: numba 0.68 drops stores made directly
    inside a prange body through the member arrays of a NamedTuple argument (numba/numba#7135,
    #10338, open); :func:`twinbench.engines.lockstep.run_lockstep` does the same for that reason.
    """
    for r in prange(uniforms.shape[0]):
        _run_one(r, n_ticks, md, rule, uniforms, out)


@njit(cache=True, error_model="numpy")
def _run_one(r: int, n_ticks: int, md: ExactModel, rule: ExactRule, uniforms: np.ndarray, out: ExactOut) -> None:
    """Run r of :func:`_run`: per tick read, fuse and reset (R1)-(R2), decide, score, predict."""
    var_p = rule.sigma_reading * rule.sigma_reading
    ad_t, bd_t, t_room = md.ad_t, md.bd_t, md.t_room
    tt0 = md.x0_t[0]
    tt1 = md.x0_t[1]
    m0 = md.x0[0]
    m1 = md.x0[1]
    p00 = md.var0[0]
    p01 = 0.0
    p11 = md.var0[1]
    pxt = np.zeros((2, N_PARAMS))
    jac = np.zeros((2, N_PARAMS))
    heating = False
    sum_abs = 0.0
    switches = 0
    syncs = 0
    cov = 0
    sq = 0.0
    for n in range(n_ticks):
        y = sensor_read(tt0, uniforms[r, n], rule.half_width, rule.quant)[0]
        # fuse (R1); reset (R2)
        if rule.mitigate:
            fx, fvar, w = fuse_weighted(m0, p00, y, var_p)
            if math.sqrt(p00) > rule.limit:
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
        # controller (uncertainty-aware) or a fixed schedule
        if rule.schedule.shape[0] > 0:
            new = rule.schedule[n] > 0.5
        else:
            new = switch(heating, fx, sig, rule.lower, rule.upper, True, rule.conf)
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
        m0, m1, p00, p01, p11 = _predict(md, h, m0, m1, p00, p01, p11, pxt, jac)
    out.sum_abs[r] = sum_abs
    out.switches[r] = switches
    out.syncs[r] = syncs
    out.cov[r] = cov
    out.sq[r] = sq
    out.true[r] = tt0
    out.twin[r] = m0
    out.sigma[r] = math.sqrt(p00)


def run(
    scenario: Scenario,
    n_runs: int,
    entropy: int,
    mitigate: bool = True,
    chunk_runs: int = 20_000,
    solver: str = "zoh",
    solver_step_s: float | None = None,
    schedule: np.ndarray | None = None,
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
    md = ExactModel(
        ad_t,
        bd_t,
        np.array([p.truth_initial.t_c, p.truth_initial.th_c]),
        twin_disc.ad,
        twin_disc.bd,
        twin_disc.dad,
        twin_disc.dbd,
        np.array([tw.t_c, tw.th_c]),
        np.array([tw.t_sigma_c**2, tw.th_sigma_c**2]),
        p.twin_sigma.as_array() ** 2,
        float(p.t_room_c),
    )
    ctl, sensor = scenario.controller, scenario.sensor
    rule = ExactRule(
        float(sensor.sigma_c),
        float(sensor.half_width_c),
        float(sensor.quantisation_c),
        float(scenario.reliability_limit_c),
        bool(mitigate),
        float(ctl.lower_c),
        float(ctl.upper_c),
        float(ctl.confidence),
        sched,
    )
    for start in range(0, n_runs, chunk_runs):
        runs = np.arange(start, min(start + chunk_runs, n_runs))
        u = harness.tick_uniforms(int(entropy), runs, nt, sensor.n_sensors)
        sl = slice(start, start + len(runs))
        _run(nt, md, rule, u, ExactOut(*(outs[k][sl] for k in ("abs", "sw", "sy", "cov", "sq", "true", "twin", "sig"))))
    return ExactResult(
        outs["abs"], outs["sw"], outs["sy"], outs["cov"], outs["sq"], outs["true"], outs["twin"], outs["sig"], nt
    )


def timed(scenario: Scenario, n_runs: int, entropy: int, chunk_runs: int) -> tuple[ExactResult, float]:
    """:func:`run` and its wall time (s)."""
    t0 = time.perf_counter()
    res = run(scenario, n_runs, entropy, True, chunk_runs)
    return res, time.perf_counter() - t0

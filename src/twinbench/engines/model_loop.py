"""The closed loop of any :class:`~twinbench.system.model.PlantModel`: one engine for every approach.

Per control tick n (times n·Δ, Δ the control period), for every run at once:

1. the true plant advances by forward Euler at the solver step with the actuator held (one step
   before the first tick, then Δ / h steps; :func:`twinbench.system.model_kernels.advance_truth_rows`,
   faults of the true plant applied); a paper-semantics twin (UADT, MDTS) advances with it step by
   step in UReal arithmetic, and MDTS resets it at any step where its σ of x_m exceeds the
   reliability limit, reading the sensor between ticks (:func:`_advance_paper`: the lock-step
   semantics of :mod:`twinbench.engines.lockstep`, for any plant);
2. the averaged sensor reads x_m (the shared read and sensor faults of :mod:`twinbench.core.arith`);
3. the approach forms the perceived x_m ± σ: the reading (PT, UAPT), the twin (UADT), the fused
   value (MDTS), or a per-tick estimator's ``step`` (:mod:`twinbench.estimators.base`; its
   ``inputs`` is :class:`~twinbench.estimators.base.PlantInputs`, the held actuator command);
4. the detector watches (prior, reading); its alarm latches the safe state (controller state
   "raising" off: heater/pump off, drain valve open) and stops MDTS's fusion and resets;
5. the bang-bang controller (classical or uncertainty-aware) decides the next command.

Random streams are those of :mod:`twinbench.engines.harness` (tick readings, between-tick
readings, estimator stream) keyed by (seed, run index): common random numbers across approaches,
independent of batching. The MDTS reset rule for unmeasured states generalises the reference's
quirk (its heater temperature is averaged with the *true* heater temperature plus the box
sensor's error): each unmeasured state j is set to ((x_j ± σ_j) + (true x_j + e ± σ_y)) / 2 in UReal
arithmetic. The numerical-error term (the paper's dt² added to every σ after each Euler step, in
the state's unit) is on by default, as in the incubator's paper semantics.
"""

from __future__ import annotations

import ast
import dataclasses
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np
from numba import njit
from numba.extending import overload

from twinbench.core import arith
from twinbench.core.arith import (
    fuse,
    mdts_may_fuse,
    mdts_reset_hidden,
    sensor_fault,
    sensor_read,
    switch,
    u_add,
    u_scale,
    v_add,
    v_scale,
)
from twinbench.core.errors import TwinbenchError
from twinbench.detectors import base as detectors
from twinbench.detectors.base import AnyDetector, DetectorSignals, detector_tick
from twinbench.engines import lockstep
from twinbench.engines.codegen import importable
from twinbench.engines.harness import Trace, estimator_streams, event_uniforms, tick_uniforms
from twinbench.engines.model_scenario import ModelScenario as ModelScenario  # re-exported: the public home
from twinbench.engines.model_scenario import TickOutputs as TickOutputs
from twinbench.engines.model_scenario import TruthSpec, schedule, sensor_steps, tick_outputs, trace_of
from twinbench.engines.model_scenario import default_scenario as default_scenario
from twinbench.engines.threads import run_split
from twinbench.estimators.base import PlantInputs, TickEstimate, TickEstimator, initial_state
from twinbench.system import controllers
from twinbench.system.controllers import BangBang
from twinbench.system.model import PlantModel
from twinbench.system.model_kernels import advance_truth_rows, stuck_command, ureal_euler

if TYPE_CHECKING:
    from twinbench.estimators.approaches import Approach

PAPER_CODES = (lockstep.GT, lockstep.PT, lockstep.UAPT, lockstep.UADT, lockstep.MDTS)


class PaperSpec(NamedTuple):
    """The paper-semantics twin and the MDTS rule of :func:`_advance_paper`."""

    mean: np.ndarray
    """(n_runs, n_θ) parameter estimates."""
    sigma: np.ndarray
    numerical_error: float
    mdts: bool
    limit: float
    check_first: bool
    """MDTS fuses only consistent pairs (:func:`~twinbench.core.arith.mdts_may_fuse`)."""
    measured: int
    sigma_reading: float
    half_width: float
    quant: float
    bias_step: int
    bias_c: float
    stuck_step: int
    event_u: np.ndarray
    """(n_runs, n_events, n_sensors) uniforms of between-tick readings."""


class Channels(NamedTuple):
    """The outputs and actuators of :func:`_advance_paper` and :func:`_run` (y ∈ ℝ^m, u ∈ {0, 1}^p)."""

    outputs: np.ndarray
    """(m,) int64 state index of each output; the first is the primary (sensor faults, hidden resets)."""
    limits: np.ndarray
    """(m,) MDTS's reliability limit of each output (state unit)."""
    n_sensors: int
    """Sensors averaged per output: output j's uniforms are columns j·n .. (j+1)·n − 1."""


class RunState(NamedTuple):
    """What :func:`_advance_paper` advances in place, run axis first."""

    x: np.ndarray
    """(n, n_x) true states."""
    cmd: np.ndarray
    """(n,) held command code."""
    tm: np.ndarray
    """(n, n_x) twin means."""
    ts: np.ndarray
    """(n, n_x) twin σ's."""
    last_reading: np.ndarray
    """(n,) the primary output's last reading (stuck-sensor fault)."""
    events: np.ndarray
    """(n,) between-tick readings drawn."""
    resets: np.ndarray
    """(n,) resets in the current interval (any output)."""
    hold: np.ndarray
    """(n, m) MDTS found output j's reading inconsistent with the twin at its last check: no
    reset of it before the next tick (``check_first`` only)."""


@njit(cache=True, error_model="numpy")
def _advance_paper(  # type: ignore[no-untyped-def]
    f,
    fu,
    st: RunState,
    truth: TruthSpec,
    twin: PaperSpec,
    chans: Channels,
    mitigating: np.ndarray,
    k0: int,
    n_steps: int,
    h: float,
) -> None:
    """Truth and paper twin of every run over steps k0 .. k0 + n_steps − 1, MDTS resets between ticks.

    At any step (but the tick's) where the twin's σ of output j exceeds its limit, output j is
    read (its sensors, the sensor faults on the primary output only) and reset to the fused value;
    a reset of the primary output also resets the states no output reads
    (:func:`~twinbench.core.arith.mdts_reset_hidden` with its error). The last step is the tick's:
    its reset (if any) is the caller's, with the tick's reading.
    """
    x, tm, ts = st.x, st.tm, st.ts
    nx = x.shape[1]
    nq = truth.change_steps.shape[0]
    ns = chans.n_sensors
    d = np.empty(nx)
    dm = np.empty(nx)
    ds = np.empty(nx)
    read = np.ones(nx, dtype=np.bool_)
    for j in range(nx):
        read[j] = False
    for o in chans.outputs:
        read[o] = True
    for r in range(x.shape[0]):
        xr = x[r]
        q = 0
        while q < nq and truth.change_steps[q] <= k0:
            q += 1
        th = truth.theta[r] if q == 0 else truth.change_params[r, q - 1]
        c = st.cmd[r]
        for k in range(k0, k0 + n_steps):
            if q < nq and k >= truth.change_steps[q]:
                th = truth.change_params[r, q]
                q += 1
            stuck = truth.stuck_step >= 0 and k >= truth.stuck_step
            c_true = stuck_command(c, truth.stuck_cmd, truth.stuck_mask) if stuck else c
            f(xr, c_true, th, d)
            for j in range(nx):
                xr[j] = xr[j] + h * d[j]
            ureal_euler(fu, tm[r], ts[r], c, twin.mean[r], twin.sigma[r], h, twin.numerical_error, dm, ds)
            if not (twin.mdts and mitigating[r] and k < k0 + n_steps - 1):
                continue
            for jo in range(chans.outputs.shape[0]):
                o = chans.outputs[jo]
                if not ts[r, o] > chans.limits[jo] or st.hold[r, jo]:
                    continue
                e_idx = st.events[r]
                st.events[r] += 1
                if e_idx < twin.event_u.shape[1]:
                    y, err = sensor_read(
                        xr[o], twin.event_u[r, e_idx, jo * ns : (jo + 1) * ns], twin.half_width, twin.quant
                    )
                else:
                    y, err = xr[o], 0.0
                if jo == 0:
                    y, st.last_reading[r] = sensor_fault(
                        y, k, twin.bias_step, twin.bias_c, twin.stuck_step, st.last_reading[r]
                    )
                if not mdts_may_fuse(y, twin.sigma_reading, tm[r, o], ts[r, o], twin.check_first):
                    st.hold[r, jo] = True
                    continue
                fx, fs = fuse(y, twin.sigma_reading, tm[r, o], ts[r, o])
                if jo == 0:
                    for j in range(nx):
                        if not read[j]:
                            tm[r, j], ts[r, j] = mdts_reset_hidden(tm[r, j], ts[r, j], xr[j], err, twin.sigma_reading)
                tm[r, o] = fx
                ts[r, o] = fs
                st.resets[r] += 1


class PaperLoop(NamedTuple):
    """Clock, controller and approach of :func:`_paper_kernel`."""

    code: int
    n_steps: int
    steps_per_tick: int
    h: float
    lower: float
    upper: float
    aware: bool
    confidence: float
    command_raises: bool


PaperOut = TickOutputs
"""The paper kernel's outputs (:class:`~twinbench.engines.model_scenario.TickOutputs`; its
``final_sigma`` and ``events_used`` are the paper twin's)."""


LANES = lockstep.LANES
"""Runs advanced together in :func:`_paper_block` (a compile-time constant: lanes of one
(rows, 16) state array, four AVX2 vectors of doubles per quantity, as the incubator's kernel)."""


@njit(inline="always", error_model="numpy")
def _dims(nx: int, nth: int) -> tuple[int, int, int, int]:
    """(n_x, n_θ, rows of :func:`_pre`'s values, of :func:`_pre_ureal`'s) of :func:`_paper_block`:
    the arrays' sizes and none (a generated module's are its constants)."""
    return nx, nth, 0, 0


def _rhs(f, x, c, th, d, j, xr, tr, dr, inv):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled only
    """d[:, j] = f(x[:, j], c, th[:, j]) for a block stored run-last, (n_x, nb) (see the overload);
    ``inv``: rows of values :func:`_pre` computed (a generated module's; none here)."""


def _rhs_ureal(fu, xm, xs, c, tm, ts, dm, ds, j, rows, inv):  # type: ignore[no-untyped-def]  # pragma: no cover
    """dm[:, j], ds[:, j] = fu(xm[:, j], xs[:, j], c, tm[:, j], ts[:, j]) (see the overload; ``rows``: the
    scratch rows (mean, σ, θ mean, θ σ, out mean, out σ) a cfunc call copies through)."""


@njit(inline="always", error_model="numpy")
def _pre(f, th, inv, j):  # type: ignore[no-untyped-def]
    """Lane j's values of ``f`` that depend on the parameters only, into rows ``inv`` (a generated
    module's hoisted statements, :func:`lane_functions`; nothing here)."""


@njit(inline="always", error_model="numpy")
def _pre_ureal(fu, tm, ts, inv, j):  # type: ignore[no-untyped-def]
    """As :func:`_pre`, for the UReal right-hand side and the twin's parameters."""


@overload(_rhs, inline="always")
def _rhs_impl(f, x, c, th, d, j, xr, tr, dr, inv):  # type: ignore[no-untyped-def]
    """A cfunc takes contiguous rows: column j copied in and out (a generated module replaces
    this with a direct, inlined call on the column views: :func:`specialised_kernel`)."""

    def copied(f, x, c, th, d, j, xr, tr, dr, inv):  # type: ignore[no-untyped-def]
        nx, nth = x.shape[0], th.shape[0]
        for i in range(nx):
            xr[i] = x[i, j]
        for i in range(nth):
            tr[i] = th[i, j]
        f(xr, c, tr, dr)
        for i in range(nx):
            d[i, j] = dr[i]

    return copied


@overload(_rhs_ureal, inline="always")
def _rhs_ureal_impl(fu, xm, xs, c, tm, ts, dm, ds, j, rows, inv):  # type: ignore[no-untyped-def]
    """As :func:`_rhs_impl`, for the UReal right-hand side."""

    def copied(fu, xm, xs, c, tm, ts, dm, ds, j, rows, inv):  # type: ignore[no-untyped-def]
        mr, sr, pr, ur, omr, osr = rows
        nx, nth = xm.shape[0], tm.shape[0]
        for i in range(nx):
            mr[i] = xm[i, j]
            sr[i] = xs[i, j]
        for i in range(nth):
            pr[i] = tm[i, j]
            ur[i] = ts[i, j]
        fu(mr, sr, c, pr, ur, omr, osr)
        for i in range(nx):
            dm[i, j] = omr[i]
            ds[i, j] = osr[i]

    return copied


@njit(inline="always", error_model="numpy")
def _twin_euler(tm, ts, dm, ds, nx, nl, h, ne):  # type: ignore[no-untyped-def]
    """The twin's Euler step of every lane, σ form (:func:`twinbench.system.model_kernels.ureal_euler`):
    x + h·f ± (√(σ² + (h σ_f)²) + numerical error), by :func:`u_scale` then :func:`u_add`."""
    for i in range(nx):
        for j in range(nl):
            ax, au = u_scale(dm[i, j], ds[i, j], h)
            tm[i, j], sg = u_add(tm[i, j], ts[i, j], ax, au)
            ts[i, j] = sg + ne


@njit(inline="always", error_model="numpy")
def _twin_euler_variance(tm, ts, dm, ds, nx, nl, h, ne):  # type: ignore[no-untyped-def]
    """:func:`_twin_euler` with the right-hand side's σ's given as variances (``ds`` holds σ_f²,
    :func:`variance_form`): the same rule, :func:`~twinbench.core.arith.v_scale` then
    :func:`~twinbench.core.arith.v_add`, one √ per state, σ_new = √(σ² + h² σ_f²) + numerical
    error (the paper's linear term, where it was). Same means, bit for bit; σ to a few ulps."""
    for i in range(nx):
        for j in range(nl):
            ax, av = v_scale(dm[i, j], ds[i, j], h)
            tm[i, j], vg = v_add(tm[i, j], ts[i, j] * ts[i, j], ax, av)
            ts[i, j] = np.sqrt(vg) + ne


class PaperStarts(NamedTuple):
    """Each run's initial states, (n_runs, n_x): the true plant's and the twin's mean and σ."""

    truth_x0: np.ndarray
    twin_mean0: np.ndarray
    twin_sigma0: np.ndarray


class PaperLanes(NamedTuple):
    """A block's state in :func:`_paper_block`: the lanes' rows (run-last, (n_x, LANES); column j is
    run r0 + j) and each run's loop state ((nb,)), read and written by :func:`_block_tick`."""

    x: np.ndarray
    """True states."""
    tm: np.ndarray
    """Twin means."""
    ts: np.ndarray
    """Twin σ's."""
    cmd: np.ndarray
    """(LANES,) the command applied."""
    raising: np.ndarray
    alarmed: np.ndarray
    last: np.ndarray
    """The last reading (a stuck sensor repeats it)."""
    events: np.ndarray
    """Event uniforms used (reads between ticks)."""
    count: np.ndarray
    gp: np.ndarray
    """CUSUM g⁺."""
    gn: np.ndarray
    """CUSUM g⁻."""
    hold: np.ndarray
    """MDTS found reading and twin inconsistent at its last check: no reset before the next tick."""


@njit(inline="always", error_model="numpy")
def _block_tick(  # type: ignore[no-untyped-def]
    k: int,
    r0: int,
    nb: int,
    lanes: PaperLanes,
    twin: PaperSpec,
    loop: PaperLoop,
    tick_u: np.ndarray,
    det: lockstep.DetectorSpec,
    out: PaperOut,
) -> None:
    """Steps 2-5 of the block's runs at solver step ``k`` (a tick, or a step between ticks where an
    MDTS twin's σ crossed the limit): the sensor read, the paper twin's fusion and MDTS reset, the
    detector (latching), the controller, the tick's record. The same for every plant (no
    right-hand side here); inlined (called out of line it costs the water tank's MDTS ~10 %)."""
    x, tm, ts, cmd = lanes.x, lanes.tm, lanes.ts, lanes.cmd
    raising, alarmed, last, events = lanes.raising, lanes.alarmed, lanes.last, lanes.events
    count, gp, gn, hold = lanes.count, lanes.gp, lanes.gn, lanes.hold
    nx = x.shape[0]
    meas = twin.measured
    code = loop.code
    twin_on = code == lockstep.UADT or code == lockstep.MDTS
    mdts = code == lockstep.MDTS
    spt, limit, sr = loop.steps_per_tick, twin.limit, twin.sigma_reading
    tick = k % spt == 0
    kt = k // spt
    for j in range(nb):
        r = r0 + j
        mitigating = mdts and not alarmed[j]
        reset = mitigating and (tick or not hold[j]) and ts[meas, j] > limit
        if not (tick or reset):
            continue
        if tick:
            y, err = sensor_read(x[meas, j], tick_u[r, kt], twin.half_width, twin.quant)
        else:
            if events[j] < twin.event_u.shape[1]:
                y, err = sensor_read(x[meas, j], twin.event_u[r, events[j]], twin.half_width, twin.quant)
            else:
                y, err = x[meas, j], 0.0
            events[j] += 1
        y, last[j] = sensor_fault(y, k, twin.bias_step, twin.bias_c, twin.stuck_step, last[j])
        if mitigating and not mdts_may_fuse(y, sr, tm[meas, j], ts[meas, j], twin.check_first):
            mitigating = False  # inconsistent: no fusion, no reset, no reset reads before the next tick
            reset = False
            hold[j] = True
        elif tick:
            hold[j] = False
        fx, fs = fuse(y, sr, tm[meas, j], ts[meas, j]) if twin_on else (0.0, 0.0)
        if tick:
            if code == lockstep.GT:
                px, ps = x[meas, j], 0.0
            elif code == lockstep.PT:
                px, ps = y, 0.0
            elif code == lockstep.UAPT:
                px, ps = y, sr
            elif code == lockstep.UADT or not mitigating:
                px, ps = tm[meas, j], ts[meas, j]
            else:
                px, ps = fx, fs
            if not alarmed[j]:
                a, count[j], gp[j], gn[j] = detector_tick(
                    det.kind,
                    det.p1,
                    det.p2,
                    det.n_consecutive,
                    tm[meas, j] if twin_on else np.nan,
                    ts[meas, j],
                    y,
                    sr,
                    ts[meas, j] * ts[meas, j] + sr * sr,
                    count[j],
                    gp[j],
                    gn[j],
                )
                if a:
                    alarmed[j] = True
                    out.alarm_tick[r] = kt
                    if mdts:
                        px, ps = tm[meas, j], ts[meas, j]
                        mitigating = False
                        reset = False
            raising[j] = (
                False if alarmed[j] else switch(raising[j], px, ps, loop.lower, loop.upper, loop.aware, loop.confidence)
            )
            cmd[j] = 1.0 if (raising[j] == loop.command_raises) else 0.0
            out.true_x[r, kt] = x[meas, j]
            out.reading[r, kt] = y
            out.model[r, kt] = tm[meas, j] if twin_on else np.nan
            out.model_sigma[r, kt] = ts[meas, j] if twin_on else np.nan
            out.perceived[r, kt] = px
            out.sigma[r, kt] = ps
            out.fused[r, kt] = fs if mitigating else np.nan
            out.command[r, kt] = 1 if raising[j] else 0
        if reset:
            for i in range(nx):
                if i != meas:
                    tm[i, j], ts[i, j] = mdts_reset_hidden(tm[i, j], ts[i, j], x[i, j], err, sr)
            tm[meas, j] = fx
            ts[meas, j] = fs
            out.syncs[r, kt] += 1


@njit(error_model="numpy")
def _fill_lanes(r0, nb, states, params, rest, starts, truth, twin, loop):  # type: ignore[no-untyped-def]
    """A block's lanes at the start: column j is run r0 + j (lanes nb .. LANES − 1 copy run r0;
    their results are discarded). ``states`` = (x, tm, ts, d, dm, ds), ``params`` = (θ, twin's
    mean, σ), ``rest``: the command row, then the hoisted values' rows (zero)."""
    x, tm, ts, d, dm, ds = states
    th, pm, pu = params
    nx, nth = x.shape[0], th.shape[0]
    for j in range(LANES):
        r = r0 + j if j < nb else r0
        for i in range(nx):
            x[i, j] = starts.truth_x0[r, i]
            tm[i, j] = starts.twin_mean0[r, i]
            ts[i, j] = starts.twin_sigma0[r, i]
            d[i, j] = 0.0
            dm[i, j] = 0.0
            ds[i, j] = 0.0
        for i in range(nth):
            th[i, j] = truth.theta[r, i]
            pm[i, j] = twin.mean[r, i]
            pu[i, j] = twin.sigma[r, i]
        rest[0, j] = 0.0 if loop.command_raises else 1.0  # the command of raising = False
        for i in range(1, rest.shape[0]):
            rest[i, j] = 0.0


@njit(error_model="numpy")
def _new_lanes(x, tm, ts, cmd, r0, nb, out):  # type: ignore[no-untyped-def]
    """The block's :class:`PaperLanes` at the start (not raising, no alarm: ``out.alarm_tick`` −1)."""
    for j in range(nb):
        out.alarm_tick[r0 + j] = -1
    return PaperLanes(
        x,
        tm,
        ts,
        cmd,
        np.zeros(nb, dtype=np.bool_),
        np.zeros(nb, dtype=np.bool_),
        np.full(nb, np.nan),
        np.zeros(nb, dtype=np.int64),
        np.zeros(nb, dtype=np.int64),
        np.zeros(nb),
        np.zeros(nb),
        np.zeros(nb, dtype=np.bool_),
    )


@njit(inline="always", error_model="numpy")
def _paper_block(  # type: ignore[no-untyped-def]
    f,
    fu,
    r0: int,
    nb: int,
    starts: PaperStarts,
    truth: TruthSpec,
    twin: PaperSpec,
    loop: PaperLoop,
    tick_u: np.ndarray,
    det: lockstep.DetectorSpec,
    out: PaperOut,
) -> None:
    """Runs r0 .. r0 + nb − 1 of the whole closed loop of a paper code (steps 1-5 of the module
    docstring, every solver step): the lock-step semantics of :mod:`twinbench.engines.lockstep` for
    any plant, the runs of the block interleaved step by step as in its ``_run_block``. Same numbers
    as stepping :func:`_advance_paper` tick by tick (each run's operations are in the same order).

    ``f``/``fu`` are the plant's right-hand sides: its cfuncs (:func:`_paper_kernel`, any plant) or
    plain jitted functions of them (:func:`specialised_kernel`; inlined, as this function is into
    its caller, so no dispatcher is ever passed as a value, which numba could not cache). Block
    state is one (rows, :data:`LANES`) array, run-last: column j is run r0 + j (:func:`_rhs`); a
    part block steps its runs padded to whole AVX2 vectors with copies of run r0 (results
    discarded). With a generated module's lane functions and constant sizes (:func:`_dims`), the
    loops over lanes vectorise (packed square roots and divisions) and :func:`_pre` /
    :func:`_pre_ureal` evaluate the parameter-only work once per run and parameter change; with a
    variance-form twin (:func:`variance_form`) ``ds`` holds σ_f² and :func:`_twin_euler` is bound to
    :func:`_twin_euler_variance`: the same decisions and UADT means, the σ's to ~1e-15 relative.
    """
    nx, nth, ni, niu = _dims(starts.truth_x0.shape[1], truth.theta.shape[1])
    nq = truth.change_steps.shape[0]
    meas = twin.measured
    code = loop.code
    twin_on = code == lockstep.UADT or code == lockstep.MDTS
    mdts = code == lockstep.MDTS
    h, spt, ne, limit = loop.h, loop.steps_per_tick, twin.numerical_error, twin.limit
    # one (rows, LANES) array holds the block's state (one base pointer; with the generated
    # module's constant n_x, n_θ every row is at a constant offset, so LLVM proves the lanes
    # independent and vectorises the loops over them)
    s = np.empty((6 * nx + 3 * nth + 1 + ni + niu, LANES))
    x = s[0:nx]
    tm = s[nx : 2 * nx]
    ts = s[2 * nx : 3 * nx]
    d = s[3 * nx : 4 * nx]
    dm = s[4 * nx : 5 * nx]
    ds = s[5 * nx : 6 * nx]
    th = s[6 * nx : 6 * nx + nth]
    pm = s[6 * nx + nth : 6 * nx + 2 * nth]
    pu = s[6 * nx + 2 * nth : 6 * nx + 3 * nth]
    cmd = s[6 * nx + 3 * nth]
    inv = s[6 * nx + 3 * nth + 1 : 6 * nx + 3 * nth + 1 + ni]  # the true plant's hoisted values
    invu = s[6 * nx + 3 * nth + 1 + ni : 6 * nx + 3 * nth + 1 + ni + niu]  # the twin's
    # scratch rows of a cfunc call (_rhs, _rhs_ureal)
    xr, sr_, dr, omr, osr = np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx)
    tr, ur = np.empty(nth), np.empty(nth)
    nl = min(LANES, (nb + 3) // 4 * 4)  # lanes stepped: the runs, padded to whole AVX2 vectors
    _fill_lanes(r0, nb, (x, tm, ts, d, dm, ds), (th, pm, pu), s[6 * nx + 3 * nth :], starts, truth, twin, loop)
    for j in range(nl):
        _pre(f, th, inv, j)
        _pre_ureal(fu, pm, pu, invu, j)
    lanes = _new_lanes(x, tm, ts, cmd, r0, nb, out)
    alarmed = lanes.alarmed
    q = 0
    for k in range(loop.n_steps):
        if q < nq and k >= truth.change_steps[q]:
            for j in range(LANES):
                for i in range(nth):
                    th[i, j] = truth.change_params[r0 + j if j < nb else r0, q, i]
            for j in range(nl):
                _pre(f, th, inv, j)
            q += 1
        stuck = truth.stuck_step >= 0 and k >= truth.stuck_step
        for j in range(nl):
            _rhs(f, x, truth.stuck_cmd if stuck else cmd[j], th, d, j, xr, tr, dr, inv)
        for i in range(nx):
            for j in range(nl):
                x[i, j] = x[i, j] + h * d[i, j]
        if twin_on:
            for j in range(nl):
                _rhs_ureal(fu, tm, ts, cmd[j], pm, pu, dm, ds, j, (xr, sr_, tr, ur, omr, osr), invu)
            _twin_euler(tm, ts, dm, ds, nx, nl, h, ne)
        tick = k % spt == 0
        if not tick:
            if not mdts:
                continue
            over = False
            for j in range(nb):
                over = over | ((ts[meas, j] > limit) & (not alarmed[j]) & (not lanes.hold[j]))  # no branch per lane
            if not over:
                continue
        _block_tick(k, r0, nb, lanes, twin, loop, tick_u, det, out)
    for j in range(nb):
        for i in range(nx):
            out.final_sigma[r0 + j, i] = ts[i, j] if twin_on else np.nan
        out.events_used[r0 + j] = lanes.events[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _paper_kernel(  # type: ignore[no-untyped-def]
    f,
    fu,
    a: int,
    b: int,
    starts: PaperStarts,
    truth: TruthSpec,
    twin: PaperSpec,
    loop: PaperLoop,
    tick_u: np.ndarray,
    det: lockstep.DetectorSpec,
    out: PaperOut,
) -> None:
    """The closed loop of a paper code on any plant (its right-hand sides called through their
    cfunc pointers): runs a .. b − 1 (one thread's share, :func:`run_paper_shares`) in blocks of
    :data:`LANES` runs (:func:`_paper_block`)."""
    for r0 in range(a, b, LANES):
        _paper_block(f, fu, r0, min(r0 + LANES, b) - r0, starts, truth, twin, loop, tick_u, det, out)


_GENERATED = '''"""Generated by twinbench.engines.model_loop.specialised_kernel (key {key}); do not edit.

The paper loop of :func:`twinbench.engines.model_loop._paper_block` with the plant's right-hand
sides {f_mod}.{f_name} and {fu_mod}.{fu_name} as module globals, so numba inlines them into the
block and caches this kernel (a kernel given a jitted function as an argument, or closed over one,
would be compiled again in every process).
"""

from numba import njit

from twinbench.engines import model_loop as _ml
from {f_mod} import {f_name} as _f_cfunc
from {fu_mod} import {fu_name} as _fu_cfunc

LANES = _ml.LANES
_f = njit(inline="always", error_model="numpy")(_f_cfunc._pyfunc)
_fu = njit(inline="always", error_model="numpy")(_fu_cfunc._pyfunc)


_f_lanes = _ml.lane_functions(_f_cfunc, 1, (2,))
_fu_lanes = _ml.lane_functions(_fu_cfunc, 2, (3, 4), variance=True)  # os gets variances
_twin_euler = _ml._twin_euler_variance
if _fu_lanes is None:  # the variance form refused: the sigma form, as the cfunc kernel
    _fu_lanes = _ml.lane_functions(_fu_cfunc, 2, (3, 4))
    _twin_euler = _ml._twin_euler
_NI = 0 if _f_lanes is None else _f_lanes.n_inv
_NIU = 0 if _fu_lanes is None else _fu_lanes.n_inv
_pre, _pre_ureal = _ml._pre, _ml._pre_ureal

if _f_lanes is not None:
    _fl = njit(inline="always", error_model="numpy")(_f_lanes.main)

    @njit(inline="always", error_model="numpy")
    def _rhs(f, x, c, th, d, j, xr, tr, dr, inv):
        _fl(x, c, th, d, inv, j)

    if _f_lanes.pre is not None:
        _flp = njit(inline="always", error_model="numpy")(_f_lanes.pre)

        @njit(inline="always", error_model="numpy")
        def _pre(f, th, inv, j):
            _flp(th, inv, j)

else:

    @njit(inline="always", error_model="numpy")
    def _rhs(f, x, c, th, d, j, xr, tr, dr, inv):
        _f(x[:, j], c, th[:, j], d[:, j])


if _fu_lanes is not None:
    _ful = njit(inline="always", error_model="numpy")(_fu_lanes.main)

    @njit(inline="always", error_model="numpy")
    def _rhs_ureal(fu, xm, xs, c, tm, ts, dm, ds, j, rows, inv):
        _ful(xm, xs, c, tm, ts, dm, ds, inv, j)

    if _fu_lanes.pre is not None:
        _fulp = njit(inline="always", error_model="numpy")(_fu_lanes.pre)

        @njit(inline="always", error_model="numpy")
        def _pre_ureal(fu, tm, ts, inv, j):
            _fulp(tm, ts, inv, j)

else:

    @njit(inline="always", error_model="numpy")
    def _rhs_ureal(fu, xm, xs, c, tm, ts, dm, ds, j, rows, inv):
        _fu(xm[:, j], xs[:, j], c, tm[:, j], ts[:, j], dm[:, j], ds[:, j])


@njit(inline="always", error_model="numpy")
def _dims(nx, nth):
    return {nx}, {nth}, _NI, _NIU


_paper_block = njit(inline="always", error_model="numpy")(
    _ml.rebound(_ml._paper_block, __name__, _rhs, _rhs_ureal, {{"_dims": _dims, "_pre": _pre, "_pre_ureal": _pre_ureal, "_twin_euler": _twin_euler}})
)


@njit(cache=True, nogil=True, error_model="numpy")
def kernel(a, b, starts, truth, twin, loop, tick_u, det, out):
    for r0 in range(a, b, LANES):
        _paper_block(None, None, r0, min(r0 + LANES, b) - r0, starts, truth, twin, loop, tick_u, det, out)
'''


def rebound(fn: object, module: str, rhs: object, rhs_ureal: object, more: dict[str, object] | None = None) -> object:
    """The Python function of the jitted ``fn`` (:func:`_paper_block`) with its globals ``_rhs`` and
    ``_rhs_ureal`` replaced (a generated module's, calling its plant's functions directly), and
    any others named in ``more`` (:func:`_dims`: the plant's constant sizes)."""
    import types as pytypes

    py = fn.py_func  # type: ignore[attr-defined]
    ns = dict(py.__globals__, __name__=module, _rhs=rhs, _rhs_ureal=rhs_ureal)
    ns.update(more or {})
    return pytypes.FunctionType(py.__code__, ns, py.__name__, py.__defaults__, py.__closure__)


_LANE = "_lane_j"
"""The lane-index parameter :func:`lane_functions` appends."""
_INV = "_lane_inv"
"""The rows of hoisted values :func:`lane_functions` adds."""
_HOISTABLE_CALLS = ("u_add", "u_sub", "u_mul", "u_scale", "u_div", "u_sqrt", "u_abs")
"""UReal operations of :mod:`twinbench.core.arith` (pure; float operands give two floats)."""


_UREAL_SIGMA_IN = (1, 4)
"""Positions of the σ arrays (``xs``, ``ts``) in a UReal right-hand side ``fu(xm, xs, c, tm, ts, om, os)``."""
_UREAL_SIGMA_OUT = 6
"""Position of its σ output (``os``)."""
_V_NAMES = {"_tb_" + arith.V_OPS[n].__name__: arith.V_OPS[n] for n in _HOISTABLE_CALLS}
"""The variance operations under the names :func:`variance_form` calls them by (``_tb_v_add``, ...:
names a plant module does not use)."""
_HELPER_DEPTH = 4
"""Nesting of UReal helper functions :func:`variance_form` follows before it refuses."""


class _Refused(Exception):
    """A σ used where the variance form cannot follow it (:func:`variance_form`)."""


def _function_tree(py: object) -> ast.FunctionDef | None:
    """The parsed definition of the plain Python function ``py`` (no closure, no defaults), or None."""
    import inspect
    import textwrap
    import types as pytypes

    if not isinstance(py, pytypes.FunctionType) or py.__closure__ or py.__defaults__ or py.__kwdefaults__:
        return None
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(py)))
    except (OSError, TypeError, SyntaxError):
        return None
    fdef = tree.body[0] if len(tree.body) == 1 else None
    if not isinstance(fdef, ast.FunctionDef):
        return None
    a = fdef.args
    if a.posonlyargs or a.vararg or a.kwonlyargs or a.kwarg:
        return None
    return fdef


def _sigma_free(disp: object, depth: int) -> bool:
    """Whether the compiled helper ``disp`` is a plain value function (``_sign``, ``_pos`` of the
    tanks): it calls only ``abs``/``min``/``max``/``float``, ``math.*``/``np.*`` and σ-free helpers;
    False if unknown."""
    import builtins
    import math

    py = getattr(disp, "py_func", None)
    fdef = _function_tree(py)
    if fdef is None or depth >= _HELPER_DEPTH:
        return False
    glb = py.__globals__  # type: ignore[union-attr]
    for n in (n for st in fdef.body for n in ast.walk(st)):  # the body: not the decorator's call
        if not isinstance(n, ast.Call):
            continue
        fn = n.func
        if isinstance(fn, ast.Attribute) and isinstance(fn.value, ast.Name):
            if glb.get(fn.value.id) not in (math, np):
                return False
        elif isinstance(fn, ast.Name):
            target = glb.get(fn.id, getattr(builtins, fn.id, None))
            if target in (abs, min, max, float):
                continue
            if any(target is getattr(arith, u) for u in _HOISTABLE_CALLS):  # a UReal operation
                return False
            if not (hasattr(target, "py_func") and _sigma_free(target, depth + 1)):
                return False
        else:
            return False
    return True


class _VarianceForm:
    """One function's variance rewrite (:func:`variance_form`): which names hold a σ, and the new tree.

    ``kinds`` maps each local name to "sigma" (it holds a σ: the second result of a UReal
    operation, a σ parameter of a helper, a rename of either) or "value"; one kind per name over
    the whole function, or it is refused. After the rewrite a "sigma" name holds σ².
    """

    def __init__(self, glb: dict[str, object], sig_arrays: set[str], sig_out: str | None, depth: int) -> None:
        self.glb = dict(glb)
        self.sig_arrays = sig_arrays
        self.sig_out = sig_out
        self.depth = depth
        self.kinds: dict[str, str] = {}
        self.params: set[str] = set()
        self.helpers: dict[tuple[int, tuple[int, ...]], tuple[str, tuple[bool, ...]]] = {}

    # --- what an expression is
    def sigma_related(self, e: ast.AST) -> bool:
        """Whether ``e`` reads a σ name or any σ array, or calls a UReal operation or helper."""
        for n in ast.walk(e):
            if isinstance(n, ast.Name) and (
                self.kinds.get(n.id) == "sigma" or n.id in self.sig_arrays or n.id == self.sig_out
            ):
                return True
            if isinstance(n, ast.Call) and self.ureal_call(n) is not None:
                return True
        return False

    def ureal_call(self, e: ast.AST) -> tuple[str, object] | None:
        """:meth:`pair_call`, except a σ-free helper (a plain value function, :func:`_sigma_free`)."""
        what = self.pair_call(e)
        if what is not None and what[0] == "helper" and _sigma_free(what[1], self.depth):
            return None
        return what

    def pair_call(self, e: ast.AST) -> tuple[str, object] | None:
        """("op", name) for a UReal operation of :mod:`twinbench.core.arith`, ("helper", function)
        for a compiled helper (a numba dispatcher of a plain function), else None."""
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name)):
            return None
        name = e.func.id
        if name in self.kinds or name in self.params:
            return None
        target = self.glb.get(name)
        if name in _HOISTABLE_CALLS and target is getattr(arith, name):
            return "op", name
        if (
            target is not None
            and hasattr(target, "py_func")
            and not any(target is getattr(arith, n) for n in _HOISTABLE_CALLS)
        ):
            return "helper", target
        return None

    def value(self, e: ast.expr) -> ast.expr:
        """A value position: no σ in it."""
        if self.sigma_related(e):
            raise _Refused
        return e

    def sigma_operand(self, e: ast.expr) -> ast.expr:
        """A σ operand, rewritten to its variance: a σ name (already σ²), ``xs[i]`` → ``xs[i] * xs[i]``,
        a numeric constant c → c²."""
        import copy

        if isinstance(e, ast.Name) and self.kinds.get(e.id) == "sigma":
            return e
        if (
            isinstance(e, ast.Subscript)
            and isinstance(e.value, ast.Name)
            and e.value.id in self.sig_arrays
            and not self.sigma_related(e.slice)
        ):
            return ast.copy_location(ast.BinOp(e, ast.Mult(), copy.deepcopy(e)), e)
        if isinstance(e, ast.Constant) and type(e.value) in (int, float):
            return ast.copy_location(ast.Constant(float(e.value) * float(e.value)), e)
        raise _Refused

    # --- calls
    def call(self, e: ast.Call) -> tuple[ast.Call, tuple[bool, ...]]:
        """A UReal operation or helper call rewritten; its results' σ mask."""
        what = self.pair_call(e)
        if what is None or e.keywords or any(isinstance(x, ast.Starred) for x in e.args):
            raise _Refused
        kind, obj = what
        if kind == "op":
            name = str(obj)
            arity = 3 if name == "u_scale" else 2 if name in ("u_sqrt", "u_abs") else 4
            if len(e.args) != arity:
                raise _Refused
            sig = arith.SIGMA_OPERANDS[name]
            args = [self.sigma_operand(x) if i in sig else self.value(x) for i, x in enumerate(e.args)]
            fname = "_tb_" + arith.V_OPS[name].__name__
            self.glb[fname] = _V_NAMES[fname]
            return ast.copy_location(ast.Call(ast.Name(fname, ast.Load()), args, []), e), (False, True)
        args, sig_pos = [], []
        for i, x in enumerate(e.args):
            if isinstance(x, ast.Constant):  # a constant argument is a value (its σ, if any, refused)
                args.append(x)
                continue
            try:
                args.append(self.sigma_operand(x))
                sig_pos.append(i)
            except _Refused:
                args.append(self.value(x))
        memo = (id(obj), tuple(sig_pos))
        if memo not in self.helpers:
            self.helpers[memo] = self.helper(obj, tuple(sig_pos))
        fname, mask = self.helpers[memo]
        return ast.copy_location(ast.Call(ast.Name(fname, ast.Load()), args, []), e), mask

    def helper(self, disp: object, sig_pos: tuple[int, ...]) -> tuple[str, tuple[bool, ...]]:
        """The variance form of a compiled helper with σ parameters at ``sig_pos``: its name in
        these globals (compiled inline, as the helper) and its results' σ mask."""
        import types as pytypes

        py = getattr(disp, "py_func", None)
        fdef = _function_tree(py)
        if fdef is None or self.depth >= _HELPER_DEPTH:
            raise _Refused
        names = [p.arg for p in fdef.args.args]
        if any(i >= len(names) for i in sig_pos):
            raise _Refused
        sub = _VarianceForm(py.__globals__, set(), None, self.depth + 1)  # type: ignore[union-attr]
        sub.params = set(names)
        for i, n in enumerate(names):
            sub.kinds[n] = "sigma" if i in sig_pos else "value"
        body = fdef.body
        if not body or not isinstance(body[-1], ast.Return) or body[-1].value is None:
            raise _Refused
        new_body = [s for st in body[:-1] for s in sub.stmt(st)]
        ret = body[-1].value
        if isinstance(ret, ast.Call) and sub.ureal_call(ret) is not None:
            rv, mask = sub.call(ret)
        elif isinstance(ret, ast.Tuple):
            elts, bits = [], []
            for x in ret.elts:
                if isinstance(x, ast.Name) and sub.kinds.get(x.id) == "sigma":
                    elts.append(x)
                    bits.append(True)
                else:
                    elts.append(sub.value(x))
                    bits.append(False)
            rv, mask = ast.Tuple(elts, ast.Load()), tuple(bits)
        else:
            raise _Refused
        new_body.append(ast.copy_location(ast.Return(rv), body[-1]))
        fname = f"_tb_v{len(self.helpers)}_{py.__name__}"  # type: ignore[union-attr]
        fdef.body = new_body
        fdef.name = fname
        fdef.decorator_list = []
        mod = ast.fix_missing_locations(ast.Module(body=[fdef], type_ignores=[]))
        code = compile(mod, py.__code__.co_filename, "exec")  # type: ignore[union-attr]
        fcode = next(c for c in code.co_consts if isinstance(c, pytypes.CodeType))
        self.glb[fname] = njit(inline="always", error_model="numpy")(pytypes.FunctionType(fcode, sub.glb, fname))
        return fname, mask

    # --- statements
    def bind(self, name: str, kind: str) -> None:
        if self.kinds.get(name, kind) != kind:
            raise _Refused
        if name in self.sig_arrays or name == self.sig_out:
            raise _Refused
        self.kinds[name] = kind

    def store(self, t: ast.expr, sigma: bool) -> None:
        """Check an assignment target receiving a σ (now σ²) or a value."""
        if isinstance(t, ast.Name):
            self.bind(t.id, "sigma" if sigma else "value")
            return
        if isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name) and not self.sigma_related(t.slice):
            arr = t.value.id
            if sigma and arr == self.sig_out:
                return
            if not sigma and arr != self.sig_out and arr not in self.sig_arrays and self.kinds.get(arr) != "sigma":
                return
        raise _Refused

    def stmt(self, st: ast.stmt) -> list[ast.stmt]:
        """The statement rewritten (σ operands read as variances, UReal operations as theirs)."""
        if isinstance(st, ast.Pass) or (isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant)):
            return [st]
        if isinstance(st, ast.Assign) and len(st.targets) == 1:
            t, v = st.targets[0], st.value
            if isinstance(v, ast.Call) and self.ureal_call(v) is not None:
                if not isinstance(t, ast.Tuple):
                    raise _Refused
                nv, mask = self.call(v)
                if len(mask) != len(t.elts):
                    raise _Refused
                for x, bit in zip(t.elts, mask):
                    self.store(x, bit)
                st.value = nv
                return [st]
            if isinstance(v, ast.Name) and self.kinds.get(v.id) == "sigma":  # a rename
                self.store(t, True)
                return [st]
            if isinstance(v, ast.Constant) and type(v.value) in (int, float) and isinstance(t, ast.Subscript):
                if isinstance(t.value, ast.Name) and t.value.id == self.sig_out:  # os[i] = c
                    self.store(t, True)
                    st.value = self.sigma_operand(v)
                    return [st]
            self.value(v)
            for x in t.elts if isinstance(t, ast.Tuple) else [t]:
                self.store(x, False)
            return [st]
        if isinstance(st, (ast.Global, ast.Nonlocal, ast.Return)) or self.sigma_related(st):
            raise _Refused
        for n in ast.walk(st):  # a statement with no σ in it: whatever it binds is a value
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                self.bind(n.id, "value")
            if isinstance(n, ast.Subscript) and isinstance(n.ctx, ast.Store):
                self.store(n, False)
        return [st]


def _variance_tree(
    fdef: ast.FunctionDef, glb: dict[str, object], sig_in: tuple[int, ...], sig_out: int
) -> tuple[ast.FunctionDef, dict[str, object]] | None:
    """The variance form of a UReal right-hand side's parsed definition (:func:`variance_form`) and
    the globals it needs (the plant module's, plus the variance operations and helpers), or None."""
    import copy

    names = [p.arg for p in fdef.args.args]
    if len(names) <= max(*sig_in, sig_out):
        return None
    fdef = copy.deepcopy(fdef)
    vf = _VarianceForm(glb, {names[i] for i in sig_in}, names[sig_out], 0)
    vf.params = set(names)
    for i, n in enumerate(names):
        if i not in sig_in and i != sig_out:
            vf.kinds[n] = "value"
    try:
        fdef.body = [s for st in fdef.body for s in vf.stmt(st)]
    except _Refused:
        return None
    return fdef, vf.glb


def variance_form(fn: object) -> object | None:
    """The UReal right-hand side ``fu(xm, xs, c, tm, ts, om, os)`` (a cfunc of
    :func:`twinbench.system.model.derivative_ureal`, or its Python function) with every σ carried as
    a variance: each :mod:`twinbench.core.arith` UReal operation becomes its variance twin
    (:func:`twinbench.core.arith.v_add` ...), each σ operand ``xs[i]``, ``ts[i]`` is read as
    ``xs[i] * xs[i]``, a constant σ c as c², and ``os[i]`` receives σ². The same first-order rules
    and independence assumptions, without the square roots of the σ's (the values' √ of
    :func:`~twinbench.core.arith.u_sqrt` stay); rounded once per operation on σ² instead of σ, so
    σ² agrees with the σ form's square to a few ulps per operation, and the values are the same bits.

    Conservative: a name holds a σ if it is the second result of a UReal operation, a σ parameter
    of a helper or a rename of one. A σ may be used only as a σ operand of a UReal operation, as an
    argument of a compiled helper (a numba function of plain Python whose body follows the same
    rules and ends in ``return u_op(...)`` or ``return x, s``: rewritten the same way), in a plain
    rename, or stored by ``os[i] = s`` / ``om[i], os[i] = u_op(...)``. Anything else — arithmetic
    on a σ (``2.0 * s``), a σ in a value position, a σ passed to any other function, a σ array
    used other than ``xs[i]`` at a σ operand, control flow around σ's — gives None (the caller
    keeps the σ form).
    """
    import inspect
    import types as pytypes

    py = getattr(fn, "_pyfunc", fn)
    fdef = _function_tree(py)
    if fdef is None:
        return None
    form = _variance_tree(fdef, py.__globals__, _UREAL_SIGMA_IN, _UREAL_SIGMA_OUT)  # type: ignore[union-attr]
    if form is None:
        return None
    vdef, glb = form
    vdef.decorator_list = []
    mod = ast.fix_missing_locations(ast.Module(body=[vdef], type_ignores=[]))
    code = compile(mod, inspect.getsourcefile(py) or "<variance>", "exec")  # type: ignore[arg-type]
    fcode = next(c for c in code.co_consts if isinstance(c, pytypes.CodeType))
    return pytypes.FunctionType(fcode, glb, vdef.name)


class LaneFunctions(NamedTuple):
    """A right-hand side rewritten for the lanes of a block (:func:`lane_functions`)."""

    pre: object | None
    """``pre(*invariant arrays, _lane_inv, _lane_j)``: the hoisted statements, their values stored
    in rows of ``_lane_inv`` (None: nothing to hoist)."""
    main: object
    """``main(*parameters, _lane_inv, _lane_j)``: the rest, the hoisted values read from the rows."""
    n_inv: int
    """Rows of ``_lane_inv``."""


def lane_functions(
    fn: object, scalar: int, invariant: tuple[int, ...] = (), variance: bool = False
) -> LaneFunctions | None:
    """The Python function of the right-hand side ``fn`` (a cfunc of
    :mod:`twinbench.system.model`) rewritten for one lane of a block: each of its array parameters
    becomes 2-D, (n, lanes), every ``a[i]`` of them reads or writes ``a[i, _lane_j]``, and the lane
    index ``_lane_j`` is a last parameter; ``scalar`` is the position of the one float parameter
    (the command). The same operations in the same order on the same numbers, so the same bits.

    Called on views of the block's state array made once, no view is made per lane and step (a
    view's reference count is a call LLVM cannot vectorise), so the loop over a block's lanes
    vectorises (:func:`specialised_kernel`).

    Loop-invariant work is split off into ``pre``: a top-level statement ``name = e`` or
    ``a, b = u_op(...)`` whose names are bound once, whose expression reads only the parameter
    arrays at positions ``invariant`` (never written), float constants, earlier such names, and
    ``+ − × /`` and :data:`_HOISTABLE_CALLS` of them, and so is a float (or two) that is the same
    at every step while those arrays are (the twin's parameters, the true plant's between fault
    changes). The caller evaluates ``pre`` once per run (and per parameter change) and ``main``
    every step: the same computation done less often, so the same bits. LLVM cannot hoist it
    itself (the parameter and state rows are one array it sees written every step).

    None, and the caller keeps its column views, when the function's source is not available or
    uses an array other than by one subscript (passed on, sliced, ``len``), or has defaults, a
    closure or a nested function or lambda.

    ``variance=True`` (a UReal right-hand side ``fu(xm, xs, c, tm, ts, om, os)`` only) first
    rewrites it into its variance form (:func:`variance_form`): ``os`` receives σ², not σ; None if
    that form refuses the function.
    """
    py = getattr(fn, "_pyfunc", None)
    fdef = _function_tree(py)
    if fdef is None:
        return None
    glb: dict[str, object] = py.__globals__
    if variance:
        form = _variance_tree(fdef, glb, _UREAL_SIGMA_IN, _UREAL_SIGMA_OUT)
        if form is None:
            return None
        fdef, glb = form
    a = fdef.args
    names = [p.arg for p in a.args]
    if a.posonlyargs or a.vararg or a.kwonlyargs or a.kwarg or not 0 <= scalar < len(names):
        return None
    fixed = {names[i] for i in invariant if 0 <= i < len(names) and i != scalar}
    pre_body, main_body, hoisted_names = _Invariants(fdef, glb, names, fixed).split()
    lanes = _Lanes(set(names) - {names[scalar]})
    pre_body = [lanes.visit(stmt) for stmt in pre_body]
    main_body = [lanes.visit(stmt) for stmt in main_body]
    if not lanes.clean:
        return None
    loads = [ast.Assign([ast.Name(n, ast.Store())], _inv_row(i, ast.Load())) for i, n in enumerate(hoisted_names)]
    stores = [ast.Assign([_inv_row(i, ast.Store())], ast.Name(n, ast.Load())) for i, n in enumerate(hoisted_names)]
    main = _build(py, glb, py.__name__, names, loads + main_body)
    if not hoisted_names:
        return LaneFunctions(None, main, 0)
    pre = _build(py, glb, py.__name__ + "_pre", [names[i] for i in sorted(invariant)], pre_body + stores)
    return LaneFunctions(pre, main, len(hoisted_names))


class _Lanes(ast.NodeTransformer):
    """Every ``a[i]`` of the array parameters ``arrays`` becomes ``a[i, _lane_j]``; ``clean`` turns
    False where an array is used other than by one subscript, or a lambda or nested function is met."""

    def __init__(self, arrays: set[str]) -> None:
        self.arrays = arrays
        self.clean = True

    def visit_Subscript(self, node: ast.Subscript) -> ast.AST:
        if isinstance(node.value, ast.Name) and node.value.id in self.arrays:
            if isinstance(node.slice, (ast.Slice, ast.Tuple)):
                self.clean = False
                return node
            node.slice = ast.Tuple([self.visit(node.slice), ast.Name(_LANE, ast.Load())], ast.Load())
            return node
        return self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in self.arrays or node.id in (_LANE, _INV):  # an array used other than by one subscript
            self.clean = False
        return node

    def visit_Lambda(self, node: ast.Lambda) -> ast.AST:
        self.clean = False
        return node

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.AST:
        self.clean = False
        return node


class _Invariants:
    """Which top-level statements of a right-hand side are loop-invariant (:func:`lane_functions`):
    bound once, reading only the never-written parameter arrays ``fixed``, float constants and
    earlier such names, through ``+ − × /`` and :data:`_HOISTABLE_CALLS`."""

    def __init__(self, fdef: ast.FunctionDef, glb: dict[str, object], names: list[str], fixed: set[str]) -> None:
        from collections import Counter

        self.fdef, self.glb, self.names, self.fixed = fdef, glb, names, fixed
        self.bound = Counter(n.id for n in ast.walk(fdef) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store))
        self.written = any(
            isinstance(n, ast.Subscript)
            and isinstance(n.ctx, ast.Store)
            and isinstance(n.value, ast.Name)
            and n.value.id in fixed
            for n in ast.walk(fdef)
        )
        self.hoisted: list[str] = []

    def kind(self, e: ast.expr) -> str | None:
        """'float', 'const' (a Python float) or None (not known invariant and float)."""
        if isinstance(e, ast.Constant):
            return "const" if type(e.value) is float else None
        if isinstance(e, ast.Name):
            if e.id in self.hoisted:
                return "float"
            if e.id not in self.bound and e.id not in self.names and type(self.glb.get(e.id)) is float:
                return "const"
            return None
        if isinstance(e, ast.Subscript):
            ok = isinstance(e.value, ast.Name) and e.value.id in self.fixed
            idx = e.slice
            return "float" if ok and isinstance(idx, ast.Constant) and type(idx.value) is int else None
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            return self.kind(e.operand)
        if isinstance(e, ast.BinOp) and isinstance(e.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
            k1, k2 = self.kind(e.left), self.kind(e.right)
            if k1 is None or k2 is None:
                return None
            return "float" if "float" in (k1, k2) else "const"
        return None

    def is_pair_call(self, e: ast.expr) -> bool:
        """A UReal (or variance) operation of invariant floats, at least one not a constant."""
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and not e.keywords):
            return False
        target = self.glb.get(e.func.id)
        ureal = e.func.id in _HOISTABLE_CALLS and getattr(arith, e.func.id, None) is target
        if e.func.id in self.bound or not (ureal or (target is not None and _V_NAMES.get(e.func.id) is target)):
            return False
        ks = [self.kind(x) for x in e.args]
        return all(k is not None for k in ks) and "float" in ks

    def hoistable(self, stmt: ast.stmt) -> list[str]:
        """The names ``stmt`` binds if it is loop-invariant, else []."""
        target = stmt.targets[0] if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 else None
        if isinstance(target, ast.Name):
            tnames = [target.id]
        elif isinstance(target, ast.Tuple) and all(isinstance(t, ast.Name) for t in target.elts):
            tnames = [t.id for t in target.elts]  # type: ignore[attr-defined]
        else:
            return []
        if not self.fixed or self.written or not all(self.bound[n] == 1 and n not in self.names for n in tnames):
            return []
        value = stmt.value  # type: ignore[attr-defined]
        if (len(tnames) == 1 and self.kind(value) == "float") or (len(tnames) == 2 and self.is_pair_call(value)):
            return tnames
        return []

    def split(self) -> tuple[list[ast.stmt], list[ast.stmt], list[str]]:
        """(the hoisted statements, the others, the hoisted names in order)."""
        pre_body: list[ast.stmt] = []
        main_body: list[ast.stmt] = []
        for stmt in self.fdef.body:
            tnames = self.hoistable(stmt)
            if tnames:
                pre_body.append(stmt)
                self.hoisted.extend(tnames)
            else:
                main_body.append(stmt)
        return pre_body, main_body, self.hoisted


def _inv_row(i: int, ctx: ast.expr_context) -> ast.Subscript:
    """``_lane_inv[i, _lane_j]``: the row of the i-th hoisted value."""
    slot = ast.Tuple([ast.Constant(i), ast.Name(_LANE, ast.Load())], ast.Load())
    return ast.Subscript(ast.Name(_INV, ast.Load()), slot, ctx)


def _build(py: object, glb: dict[str, object], name: str, params: list[str], body: list[ast.stmt]) -> object:
    """A function ``name(*params, _lane_inv, _lane_j)`` with ``body``, in the globals ``glb`` (``py``'s
    source file named for its tracebacks)."""
    import inspect
    import types as pytypes

    args = [ast.arg(p) for p in params + [_INV, _LANE]]
    f = ast.FunctionDef(
        name=name,
        args=ast.arguments(posonlyargs=[], args=args, kwonlyargs=[], kw_defaults=[], defaults=[]),
        body=body or [ast.Pass()],
        decorator_list=[],
        returns=None,
    )
    if "type_params" in ast.FunctionDef._fields:  # Python >= 3.12
        f.type_params = []
    mod = ast.fix_missing_locations(ast.Module(body=[f], type_ignores=[]))
    code = compile(mod, inspect.getsourcefile(py) or "<lanes>", "exec")  # type: ignore[arg-type]
    fcode = next(c for c in code.co_consts if isinstance(c, pytypes.CodeType))
    return pytypes.FunctionType(fcode, glb, name)


_SPECIALISED: dict[tuple[int, int], tuple[object, object, object | None]] = {}
"""Memo of :func:`specialised_kernel`: (id, id) of (derivative, derivative_ureal) -> (derivative,
derivative_ureal, kernel); holding the functions keeps their ids from being reused."""


def specialised_kernel(m: PlantModel) -> object | None:
    """The paper loop compiled for this plant's own right-hand sides, or None (then
    :func:`_paper_kernel` calls them through their cfunc pointers, σ operation by operation:
    the same decisions, slower). Its twin carries the σ's as variances where :func:`variance_form`
    takes the UReal right-hand side (σ's within ~1e-15 of the cfunc kernel's), else the σ form
    (bit for bit).

    Both right-hand sides must be module-level cfuncs of an importable module (as
    :func:`twinbench.system.model.derivative` makes them). A small module naming them is written
    to ``<user cache>/kernels/paper_<key>.py`` (:func:`twinbench.core.paths.user_cache_dir`) and
    imported; its kernel is cached by numba like twinbench's own. The key is a SHA-256 of the
    generated text, the plant modules' source files and :func:`twinbench.core.paths.source_key`
    (all twinbench sources), so any change of either compiles afresh. Any failure to write or
    import it gives None.
    """
    memo = (id(m.derivative), id(m.derivative_ureal))
    if memo not in _SPECIALISED:
        _SPECIALISED[memo] = (m.derivative, m.derivative_ureal, _load_specialised(m))
    return _SPECIALISED[memo][2]


def _load_specialised(m: PlantModel) -> object | None:
    from twinbench.engines import codegen

    f, fu = importable(m.derivative), importable(m.derivative_ureal)
    if f is None or fu is None:
        return None
    text = _GENERATED.format(
        key="{key}", f_mod=f[0], f_name=f[1], fu_mod=fu[0], fu_name=fu[1], nx=m.n_x, nth=len(m.parameters)
    )
    module = codegen.load_generated("paper", text, (f[0], fu[0]))
    return None if module is None else module.kernel


def _run_paper(
    sc: ModelScenario,
    name: str,
    code: int,
    runs: np.ndarray,
    entropy: int,
    detector: AnyDetector | None,
    aware: bool,
    pool: int,
    specialised: bool = True,
) -> tuple[Trace, int]:
    """A paper code through :func:`specialised_kernel` if the plant allows it, else
    :func:`_paper_kernel` (built-in detectors only, as the incubator's kernel)."""
    from twinbench.detectors.base import Detector

    m = sc.model
    det = detectors.no_detector() if detector is None else detector
    if not isinstance(det, Detector):
        raise TwinbenchError(
            f"detector {det.name} is a plug-in: it runs on per-tick estimators, not on {name}'s compiled kernel "
            "(paper semantics); use a per-tick approach (e.g. MDTS-L, EKF)"
        )
    n, nt = len(runs), sc.n_ticks
    sensor, sr = m.sensor, m.sigma_reading
    spec = _paper_spec(sc, code, n, event_uniforms(entropy, runs, pool, sensor.n_sensors))
    loop = PaperLoop(
        int(code),
        sc.n_steps,
        m.steps_per_tick,
        float(m.solver_step_s),
        float(m.lower),
        float(m.upper),
        bool(aware),
        float(m.confidence),
        bool(m.command_raises),
    )
    out = tick_outputs(n, nt, m.n_x)
    tile = lambda v: np.ascontiguousarray(np.tile(np.asarray(v, dtype=float), (n, 1)))
    args = (
        PaperStarts(tile(m.truth_x0), tile(m.twin_x0), tile(m.twin_x0_sigma)),
        schedule(sc, n),
        spec,
        loop,
        tick_uniforms(entropy, runs, nt, sensor.n_sensors),
        lockstep.DetectorSpec(int(det.kind), float(det.p1), float(det.p2), int(det.n_consecutive)),
        out,
    )
    kernel = specialised_kernel(m) if specialised else None
    # the runs shared over numba's thread count (runs are independent: the same bits whatever the
    # split); serial nogil kernels compile in a fraction of a parfors one's time
    if kernel is not None:
        run_split(n, numba.get_num_threads(), lambda a, b: kernel(a, b, *args))  # type: ignore[operator]
    else:
        run_split(n, numba.get_num_threads(), lambda a, b: _paper_kernel(m.derivative, m.derivative_ureal, a, b, *args))
    twin_on = code in (lockstep.UADT, lockstep.MDTS)
    uses_reading = code in (lockstep.PT, lockstep.UAPT, lockstep.MDTS)
    if twin_on:
        out.innovation_var[:] = out.model_sigma**2 + sr**2
    trace = trace_of(sc, name, out, det.name, m.actuator, sr if uses_reading else np.nan)
    return trace, int(out.events_used.max(initial=0))


def run_model(
    sc: ModelScenario,
    name: str,
    code: int | None,
    estimator: TickEstimator | None,
    runs: np.ndarray,
    entropy: int,
    detector: AnyDetector | None = None,
    aware: bool = False,
    stepwise: bool = False,
    specialised: bool = True,
) -> Trace:
    """The given runs of one approach on ``sc``: a paper code (GT, PT, UAPT, UADT, MDTS) or an estimator.

    A paper code runs in the compiled :func:`_paper_kernel`; ``stepwise=True`` runs it through the
    per-tick Python loop instead (:func:`_advance_paper` between ticks, plug-in detectors allowed):
    the same numbers, tested. ``specialised=False`` keeps the compiled loop on the plant's cfunc
    pointers (:func:`_paper_kernel`) instead of :func:`specialised_kernel`: the same decisions and
    UADT means, the twin's σ's (and MDTS's fused values) to ~1e-15 relative where the generated
    kernel carries them as variances (:func:`variance_form`), else bit for bit.
    A built-in per-tick estimator (EKF, UKF, UADT-L, MDTS-L, VKF, IKF, PKF) with a built-in
    detector runs in the plant's compiled tick loop (:func:`twinbench.engines.tick_loop.run_compiled`);
    ``stepwise=True``, and every case that loop does not cover, runs the per-tick numpy loop.

    ``aware`` is the controller of a paper code (the estimator's own ``uncertainty_aware`` otherwise).
    A paper-semantics MDTS that draws more between-tick readings than pre-drawn reruns with a larger
    pool; its first pool is one reading per tick, which covers the shipped plants (the draws are a
    prefix of one stream per run, so the pool's size never changes a number, only whether a rerun is needed).
    """
    pool = max(64, sc.n_ticks) if code == lockstep.MDTS else 64
    stepwise = stepwise or not sc.model.single_channel  # several outputs or actuators: the reference loop
    while True:
        runs = np.asarray(runs, dtype=np.int64)
        if code is not None and not stepwise:
            trace, used = _run_paper(sc, name, code, runs, int(entropy), detector, aware, pool, specialised)
        elif (
            code is None
            and not stepwise
            and (fast := _run_compiled(sc, name, estimator, runs, entropy, detector)) is not None
        ):
            return fast
        else:
            trace, used = _run(sc, name, code, estimator, runs, int(entropy), detector, aware, pool)
        if used <= pool:
            return trace
        pool = 2 * used


def _run_compiled(
    sc: ModelScenario,
    name: str,
    estimator: TickEstimator | None,
    runs: np.ndarray,
    entropy: int,
    detector: AnyDetector | None,
) -> Trace | None:
    """:func:`twinbench.engines.tick_loop.run_compiled`, or None where it does not apply."""
    from twinbench.engines import tick_loop

    return tick_loop.run_compiled(sc, name, estimator, runs, int(entropy), detector)


def channels(m: PlantModel, limit: float) -> Channels:
    """The :class:`Channels` of a plant: its outputs, every output at the run's reliability limit."""
    return Channels(
        np.asarray(m.output_states, dtype=np.int64), np.full(m.n_outputs, float(limit)), int(m.sensor.n_sensors)
    )


class _Tick(NamedTuple):
    """One tick of :func:`_run`, every array (n, m): per output."""

    raw: np.ndarray
    reading: np.ndarray
    prior_x: np.ndarray
    prior_s: np.ndarray
    innov: np.ndarray
    fx: np.ndarray
    fs: np.ndarray


def _read(
    m: PlantModel, faults: tuple[int, float, int], x: np.ndarray, u: np.ndarray, step_k: int, last: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(raw, reading) of every output at solver step ``step_k``, (n, m): output j's sensors read
    its uniforms ``u[:, j·n_s .. (j+1)·n_s − 1]``; the sensor faults (``faults``: :func:`sensor_steps`)
    act on the primary output."""
    ns = m.sensor.n_sensors
    raw = np.stack([m.sensor.read(x[:, o], u[:, j * ns : (j + 1) * ns]) for j, o in enumerate(m.output_states)], axis=1)
    bias_step, bias_c, stuck_step = faults
    reading = raw.copy()
    reading[:, 0] = arith.sensor_fault_arrays(raw[:, 0], step_k, bias_step, bias_c, stuck_step, last)
    return raw, reading


def _paper_tick(code: int, st: RunState, raw: np.ndarray, reading: np.ndarray, m: PlantModel) -> _Tick:
    """Step 3's inputs for a paper code: the twin's prior per output and the fused values."""
    n, nm = reading.shape
    sr = m.sigma_reading
    if code in (lockstep.UADT, lockstep.MDTS):
        outs = list(m.output_states)
        prior_x, prior_s = st.tm[:, outs].copy(), st.ts[:, outs].copy()
        fx, fs = arith.fuse_arrays(reading, np.full((n, nm), sr), prior_x, prior_s)
    else:
        prior_x = prior_s = fx = fs = np.full((n, nm), np.nan)
    return _Tick(raw, reading, prior_x, prior_s, prior_s**2 + sr**2, fx, fs)


def _estimator_tick(
    estimator: TickEstimator, state: object, raw: np.ndarray, reading: np.ndarray, cmd: np.ndarray, interval_s: float
) -> tuple[object, _Tick, TickEstimate]:
    """One step of a per-tick estimator: its readings (n,) for one output, else (n, m)."""
    n, nm = reading.shape
    state, est = estimator.step(
        state, reading[:, 0] if nm == 1 else reading, PlantInputs(command=cmd.copy()), interval_s
    )
    col = lambda a: np.asarray(a, dtype=float).reshape(n, nm)
    nan = np.full((n, nm), np.nan)
    return state, _Tick(raw, reading, col(est.prior_x), col(est.prior_sigma), col(est.innovation_var), nan, nan), est


def _detect(det: AnyDetector, det_state: object, k: int, m: PlantModel, t: _Tick) -> tuple[object, np.ndarray]:
    """The detector on every run's outputs as n·m lanes (its state was made for n·m); an alarm of
    any output is the run's, (n,)."""
    n, nm = t.reading.shape
    flat = lambda a: np.ascontiguousarray(a).reshape(n * nm)
    signals = DetectorSignals(
        tick=k,
        time_s=float(k * m.control_period_s),
        reading=flat(t.reading),
        sigma_reading=m.sigma_reading,
        prior_x=flat(t.prior_x),
        prior_sigma=flat(t.prior_s),
        innovation_var=flat(t.innov),
    )
    det_state, alarm = det.step(det_state, signals)
    return det_state, np.asarray(alarm, dtype=bool).reshape(n, nm).any(axis=1)


def _run(
    sc: ModelScenario,
    name: str,
    code: int | None,
    estimator: TickEstimator | None,
    runs: np.ndarray,
    entropy: int,
    detector: AnyDetector | None,
    aware: bool,
    pool: int,
) -> tuple[Trace, int]:
    """The per-tick numpy reference loop of a paper code or an estimator, any number of outputs
    and actuators (the module docstring's steps 1-5): the trace and the between-tick readings drawn."""
    m = sc.model
    det = detectors.no_detector() if detector is None else detector
    n, nt, spt, h, nm = len(runs), sc.n_ticks, m.steps_per_tick, m.solver_step_s, m.n_outputs
    ticks = tick_uniforms(entropy, runs, nt, m.sensor.n_sensors * nm)
    truth = schedule(sc, n)
    chans = channels(m, sc.reliability_limit)
    paper = code is not None
    st = _start(m, n)
    faults = sensor_steps(sc)
    ctrls = tuple((ctrl, m.actuator_output(a)) for a, ctrl in enumerate(sc.controllers))
    if paper:
        spec = _paper_spec(sc, code, n, event_uniforms(entropy, runs, pool, m.sensor.n_sensors * nm))
    else:
        assert estimator is not None
        state = initial_state(estimator, n, lambda: estimator_streams(entropy, runs))
        aware = bool(estimator.uncertainty_aware)
    raising = np.zeros((n, m.n_actuators), dtype=bool)
    alarmed = np.zeros(n, dtype=bool)
    det_state = det.init(n * nm)
    outs = [tick_outputs(n, nt, m.n_x) for _ in range(m.n_actuators)]
    for k in range(nt):
        k0, steps = (0, 1) if k == 0 else ((k - 1) * spt + 1, spt)
        st.resets[:] = 0
        if paper:
            _advance_paper(m.derivative, m.derivative_ureal, st, truth, spec, chans, ~alarmed & spec.mdts, k0, steps, h)
            if k > 0:  # between-tick resets count at the tick before them (k // steps_per_tick, as lockstep)
                for out in outs:
                    out.syncs[:, k - 1] += st.resets
            st.resets[:] = 0
        else:
            advance_truth_rows(
                m.derivative,
                st.x,
                st.cmd,
                truth.theta,
                truth.change_steps,
                truth.change_params,
                truth.stuck_step,
                truth.stuck_cmd,
                truth.stuck_mask,
                k0,
                steps,
                h,
            )
        raw, reading = _read(m, faults, st.x, ticks[:, k], k * spt, st.last_reading)
        if paper:
            t = _paper_tick(code, st, raw, reading, m)  # type: ignore[arg-type]
        else:
            state, t, est = _estimator_tick(
                estimator,  # type: ignore[arg-type]
                state,
                raw,
                reading,
                st.cmd,
                0.0 if k == 0 else float(m.control_period_s),
            )
        det_state, alarm_now = _detect(det, det_state, k, m, t)
        fresh = alarm_now & ~alarmed
        for out in outs:
            out.alarm_tick[fresh] = k
        alarmed |= fresh
        if paper:
            fusing = ~alarmed[:, None] & arith.mdts_may_fuse_arrays(
                t.reading, m.sigma_reading, t.prior_x, t.prior_s, spec.check_first
            )
            px, ps, fused_sigma = _paper_perceived(code, st.x[:, list(m.output_states)], t, m.sigma_reading, fusing)  # type: ignore[arg-type]
            if code == lockstep.MDTS:
                st.hold[:] = ~alarmed[:, None] & ~fusing  # an inconsistent pair: no reset before the next tick
                reset = fusing & (t.prior_s > chans.limits)
                _tick_reset(reset, st, t, chans, m.sigma_reading)
                st.resets[:] = reset.sum(axis=1)
        else:
            px, ps = (np.asarray(v, dtype=float).reshape(n, nm) for v in (est.x, est.sigma))
            fused_sigma = np.where(np.asarray(est.synced).reshape(n, -1), ps, np.nan)
            st.resets[:] = np.asarray(est.synced).reshape(n, -1).any(axis=1)
        st.cmd[:] = _control(m, ctrls, raising, px, ps, aware, alarmed)
        for a, (out, (_, j)) in enumerate(zip(outs, ctrls, strict=True)):
            _record(out, k, st.x[:, m.output_states[j]], px[:, j], ps[:, j], t, j, fused_sigma[:, j], raising[:, a])
            out.syncs[:, k] = st.resets
    final = st.ts.copy() if code in (lockstep.UADT, lockstep.MDTS) else np.full((n, m.n_x), np.nan)
    uses_reading = not paper or code in (lockstep.UAPT, lockstep.MDTS, lockstep.PT)
    traces = []
    for a, out in enumerate(outs):
        out.final_sigma[:] = final
        sr = m.sigma_reading if uses_reading else np.nan
        traces.append(trace_of(sc, name, out, det.name, m.actuator_list[a].name, sr))
    return dataclasses.replace(traces[0], channels=tuple(traces[1:])), int(st.events.max(initial=0))


def _control(
    m: PlantModel,
    ctrls: tuple[tuple[BangBang, int], ...],
    raising: np.ndarray,
    px: np.ndarray,
    ps: np.ndarray,
    aware: bool,
    alarmed: np.ndarray,
) -> np.ndarray:
    """Step 5: each actuator's controller (``ctrls``: its band and the index of its output) on its
    output's perceived value (``raising`` (n, p) updated in place; an alarm holds every actuator in
    the safe state); the new command code."""
    for a, (ctrl, j) in enumerate(ctrls):
        raising[:, a] = controllers.step(raising[:, a], px[:, j], ps[:, j], ctrl, aware) & ~alarmed
    return m.command_code(raising)


def _start(m: PlantModel, n: int) -> RunState:
    """``n`` runs at the start: truth and twin at their initial states, every actuator off."""
    tile = lambda v: np.ascontiguousarray(np.tile(np.asarray(v, dtype=float), (n, 1)))
    return RunState(
        tile(m.truth_x0),
        m.command_code(np.zeros((n, m.n_actuators), dtype=bool)),
        tile(m.twin_x0),
        tile(m.twin_x0_sigma),
        np.full(n, np.nan),
        np.zeros(n, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        np.zeros((n, m.n_outputs), dtype=np.bool_),
    )


def _paper_spec(sc: ModelScenario, code: int | None, n: int, event_u: np.ndarray) -> PaperSpec:
    """The paper twin of ``n`` runs (its parameter estimates and σ's, the MDTS rule's sensor)."""
    m = sc.model
    bias_step, bias_c, stuck_step = sensor_steps(sc)
    return PaperSpec(
        np.ascontiguousarray(np.tile(m.twin_params(), (n, 1))),
        np.ascontiguousarray(np.tile(m.twin_sigmas(), (n, 1))),
        float(m.solver_step_s * m.solver_step_s) if sc.numerical_error else 0.0,
        code == lockstep.MDTS,
        float(sc.reliability_limit),
        sc.fuse_when == "consistent",
        m.measured,
        m.sigma_reading,
        float(m.sensor.half_width_c),
        float(m.sensor.quantisation_c),
        bias_step,
        bias_c,
        stuck_step,
        event_u,
    )


def _record(
    out: TickOutputs,
    k: int,
    true_x: np.ndarray,
    px: np.ndarray,
    ps: np.ndarray,
    t: _Tick,
    j: int,
    fused_sigma: np.ndarray,
    raising: np.ndarray,
) -> None:
    """Tick k of one actuator's channel: its output ``j``'s values."""
    out.true_x[:, k] = true_x
    out.perceived[:, k] = px
    out.sigma[:, k] = ps
    out.reading[:, k] = t.reading[:, j]
    out.model[:, k] = t.prior_x[:, j]
    out.model_sigma[:, k] = t.prior_s[:, j]
    out.fused[:, k] = fused_sigma
    out.innovation_var[:, k] = t.innov[:, j]
    out.command[:, k] = raising


def _paper_perceived(
    code: int, true_x: np.ndarray, t: _Tick, sr: float, fusing: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 3 for a paper code, per output (n, m): (perceived, σ, fused σ or NaN); MDTS perceives
    the fused value where ``fusing`` (n, m) (no alarm, the pair may be fused), else the twin's."""
    nan = np.full(t.reading.shape, np.nan)
    if code == lockstep.GT:
        return true_x.copy(), np.zeros(t.reading.shape), nan
    if code == lockstep.PT:
        return t.reading.copy(), np.zeros(t.reading.shape), nan
    if code == lockstep.UAPT:
        return t.reading.copy(), np.full(t.reading.shape, sr), nan
    if code == lockstep.UADT:
        return t.prior_x.copy(), t.prior_s.copy(), nan
    return np.where(fusing, t.fx, t.prior_x), np.where(fusing, t.fs, t.prior_s), np.where(fusing, t.fs, np.nan)


def _tick_reset(reset: np.ndarray, st: RunState, t: _Tick, chans: Channels, sr: float) -> None:
    """MDTS's reset at a tick (the rule of :func:`_advance_paper`), in place: output j of the runs
    ``reset[:, j]`` to its fused value; with the primary output, the states no output reads."""
    outs = [int(o) for o in chans.outputs]
    for jo, o in enumerate(outs):
        r = reset[:, jo]
        if not r.any():
            continue
        if jo == 0:
            err = t.raw[r, 0] - st.x[r, o]
            for j in range(st.tm.shape[1]):
                if j not in outs:
                    st.tm[r, j], st.ts[r, j] = arith.mdts_reset_hidden_arrays(
                        st.tm[r, j], st.ts[r, j], st.x[r, j], err, sr
                    )
        st.tm[r, o] = t.fx[r, jo]
        st.ts[r, o] = t.fs[r, jo]


def model_work(sc: ModelScenario, n_runs: int) -> int:
    """Run-steps of one approach (the cost figure the benchmark divides by)."""
    return int(n_runs) * sc.n_steps


def run(sc: ModelScenario, approach: Approach, n_runs: int, entropy: int, detector: AnyDetector | None = None) -> Trace:
    """All ``n_runs`` runs of a registered approach on a plant model (one-line error if it does not apply)."""
    from twinbench.engines.harness import check_runs

    runs = np.arange(check_runs(n_runs))
    if detector is not None and getattr(detector, "kind", None) != detectors.NONE and not approach.uses_twin:
        raise TwinbenchError(f"approach {approach.name} has no model for detector {detector.name} to watch")
    if approach.code is not None:
        return run_model(
            sc, approach.name, approach.code, None, runs, int(entropy), detector, approach.uncertainty_aware
        )
    return run_model(sc, approach.name, None, approach.make_model_estimator(sc.model), runs, int(entropy), detector)

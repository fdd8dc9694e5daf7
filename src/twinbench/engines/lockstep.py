"""The paper-semantics closed loop, compiled: truth and twin advance in lock-step at solver resolution.

In the paper's semantics (reference: atenearesearchgroup/uncertainty-mitigation-dts,
``comparison/to/measurand/*ToMeasurand.java``) one loop iteration at time t = k·dt does, in order:

1. the true plant takes one forward-Euler step with the current heater command;
2. the digital twin (UADT, MDTS) takes one Euler step in UReal arithmetic (independent,
   root-sum-square propagation) and, as the authors' "numerical error", adds dt² to the σ of
   both states (``tempT.setU(tempT.getU() + timeStep*timeStep)``);
3. on a control tick (k a multiple of control_period/dt) the sensor is read, the approach forms
   the perceived temperature, the controller decides, and a switch error is logged if the command
   changed;
4. MDTS only: if the twin's σ_T exceeds the reliability limit, its T is reset to the fused value
   and its Th to the plain average (Th_twin + Th_read)/2 in UReal arithmetic, where Th_read is the
   true heater temperature plus the same sensor error as the box reading of that instant.

Faults (:mod:`twinbench.system.faults`) change the *true* parameters at scheduled steps and bias or
freeze the reading; a detector (:mod:`twinbench.detectors.base`) watches (twin T ± σ, reading ± σ) at
every tick, and its alarm latches safe mode: heater off to the end, and MDTS stops fusing and
resetting (its perceived value is then the twin's own T ± σ).

The reference evaluates ``time % 3 < dt`` on a float clock; here ticks fall on exact step indices.
Sensor readings are drawn from per-run pre-drawn uniforms: ``tick_u`` (one set per control tick)
and ``event_u`` (one set per reset that falls between ticks), so every approach of a run sees the
same sensor errors at the same ticks (common random numbers).

A sensor period (``SensorSpec.sample_steps`` > 0; the paper's DS18S20 "can be read only once every
two seconds", Sec. 3.1) changes step 3 and 4: the sensor samples the true plant at every multiple of
the period (``tick_u`` then holds one set per sample), a tick reads the latest sample (taken up to a
period earlier), and MDTS's between-tick resets wait for the next sample instant and read it; the
heater "reading" of a reset is the true heater temperature of that sample. 0 (the default): the
sensor is read at any step the loop asks, as in the authors' code.

All arrays have the run axis first. The kernel is pure: it writes only its output arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from twinbench.core.arith import (
    fuse,
    mdts_may_fuse,
    mdts_reset_hidden,
    sensor_fault,
    sensor_read,
    switch,
    u_add,
    u_div,
    u_mul,
    u_scale,
    u_sub,
)
from twinbench.detectors.base import detector_tick
from twinbench.engines.threads import run_split

GT, PT, UAPT, UADT, MDTS = 0, 1, 2, 3, 4
"""Approach codes understood by :func:`run_lockstep`."""

BLOCK = 8
"""Runs advanced together in the inner (vectorised) loop."""


@njit(cache=True, inline="always", error_model="numpy")
def _truth_step(
    t: float,
    th: float,
    heat: float,
    inv_ca: float,
    gb: float,
    inv_ch: float,
    gh: float,
    p_on: float,
    t_room: float,
    dt: float,
) -> tuple[float, float]:
    """One forward-Euler step of the crisp plant, in the reference's order of operations."""
    pth = gh * (th - t)
    pob = gb * (t - t_room)
    d_t = inv_ca * (pth - pob) * dt
    d_th = inv_ch * (heat * p_on - pth) * dt
    return t + d_t, th + d_th


class TwinParams(NamedTuple):
    """The twin's parameters as UReal pairs (x, u), as the reference builds them (:func:`twin_params`)."""

    inv_ca_x: float
    inv_ca_u: float
    gb_x: float
    gb_u: float
    inv_ch_x: float
    inv_ch_u: float
    gh_x: float
    gh_u: float
    p_x: float
    p_u: float


@njit(cache=True, inline="always", error_model="numpy")
def twin_params(mean: np.ndarray, sigma: np.ndarray) -> TwinParams:
    """A parameter row (PARAM_NAMES order) ± its σ's as UReal pairs: 1/C_air and 1/C_heater as
    ``(1,0).divideBy(C)`` gives them (x = 1/C, u = u_C/C², :func:`~twinbench.core.arith.u_div`),
    G_box, G_heater, and P_on = ``V.mult(I)`` (:func:`~twinbench.core.arith.u_mul`)."""
    ca_x, ca_u = u_div(1.0, 0.0, mean[0], sigma[0])
    ch_x, ch_u = u_div(1.0, 0.0, mean[2], sigma[2])
    p_x, p_u = u_mul(mean[4], sigma[4], mean[5], sigma[5])
    return TwinParams(ca_x, ca_u, mean[1], sigma[1], ch_x, ch_u, mean[3], sigma[3], p_x, p_u)


@njit(cache=True, inline="always", error_model="numpy")
def twin_step_paper(
    heat: float,
    mt: float,
    st: float,
    mth: float,
    sth: float,
    tp: TwinParams,
    t_room: float,
    dt: float,
    numerical_error: float,
    same_object: bool,
) -> tuple[float, float, float, float]:
    """One Euler step of the twin in UReal arithmetic (``UncertainPlantModel.doStep``).

    Inputs: heater 0/1, the states (T ± σ, Th ± σ), the parameters (:func:`twin_params`), T_room
    crisp, the step, and the numerical-error term added to both σ's (dt² in the paper).
    ``same_object``: T and Th are one UReal object (the reference's first step), so Th − T has
    σ = 0. Returns (T, σ_T, Th, σ_Th) after the step. Every operation is a
    :mod:`twinbench.core.arith` UReal operation; the heater power h·P_on (h ∈ {0, 1}) is h·x ± h·u.
    """
    px = heat * tp.p_x
    pu = heat * tp.p_u
    if same_object:
        dx, du = mth - mt, 0.0
    else:
        dx, du = u_sub(mth, sth, mt, st)
    pth_x, pth_u = u_mul(tp.gh_x, tp.gh_u, dx, du)
    tph_x, tph_u = u_sub(px, pu, pth_x, pth_u)
    pob_x, pob_u = u_mul(tp.gb_x, tp.gb_u, mt - t_room, st)
    tpb_x, tpb_u = u_sub(pth_x, pth_u, pob_x, pob_u)
    a_x, a_u = u_mul(tp.inv_ca_x, tp.inv_ca_u, tpb_x, tpb_u)
    dtx, dtu = u_scale(a_x, a_u, dt)
    b_x, b_u = u_mul(tp.inv_ch_x, tp.inv_ch_u, tph_x, tph_u)
    dthx, dthu = u_scale(b_x, b_u, dt)
    t_x, t_u = u_add(mt, st, dtx, dtu)
    th_x, th_u = u_add(mth, sth, dthx, dthu)
    return t_x, t_u + numerical_error, th_x, th_u + numerical_error


@njit(cache=True, inline="always", error_model="numpy")
def _load_truth(params: np.ndarray) -> tuple[float, float, float, float, float]:
    """(1/C_air, G_box, 1/C_heater, G_heater, P_on) of a parameter row."""
    return 1.0 / params[0], params[1], 1.0 / params[2], params[3], params[4] * params[5]


@njit(cache=True, inline="always", error_model="numpy")
def _advance_run(
    x: np.ndarray,
    heat: np.ndarray,
    truth: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    k0: int,
    n_steps: int,
    t_room: float,
    dt: float,
    r: int,
) -> None:
    """Run r of :func:`advance_truth`."""
    n_changes = change_steps.shape[0]
    t = x[r, 0]
    th = x[r, 1]
    c = 0
    while c < n_changes and change_steps[c] <= k0:
        c += 1
    if c == 0:
        inv_ca, gb, inv_ch, gh, p_on = _load_truth(truth[r])
    else:
        inv_ca, gb, inv_ch, gh, p_on = _load_truth(change_params[r, c - 1])
    for k in range(k0, k0 + n_steps):
        if c < n_changes and k >= change_steps[c]:
            inv_ca, gb, inv_ch, gh, p_on = _load_truth(change_params[r, c])
            c += 1
        t, th = _truth_step(t, th, heat[r], inv_ca, gb, inv_ch, gh, p_on, t_room, dt)
    x[r, 0] = t
    x[r, 1] = th


@njit(cache=True, error_model="numpy")
def _advance_truth_serial(
    x: np.ndarray,
    heat: np.ndarray,
    truth: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    k0: int,
    n_steps: int,
    t_room: float,
    dt: float,
) -> None:
    """Reference: :func:`advance_truth` one run after the other (kept for the tests)."""
    for r in range(x.shape[0]):
        _advance_run(x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt, r)


@njit(cache=True, inline="always", error_model="numpy")
def _advance_block(
    x: np.ndarray,
    heat: np.ndarray,
    truth: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    k0: int,
    n_steps: int,
    t_room: float,
    dt: float,
    r0: int,
    nb: int,
) -> None:
    """Runs r0 .. r0 + nb - 1 of :func:`advance_truth`, interleaved: the same steps as
    :func:`_advance_run` for each run (same parameter changes at the same steps), with the
    runs of the block advanced together in the inner loop so their independent Euler chains
    overlap in the CPU (the step is latency-bound). Bit-identical to :func:`_advance_run`."""
    n_changes = change_steps.shape[0]
    tt = np.empty(BLOCK)
    th = np.empty(BLOCK)
    hh = np.zeros(BLOCK)
    pr = np.zeros((5, BLOCK))
    c = 0
    while c < n_changes and change_steps[c] <= k0:
        c += 1
    for j in range(nb):
        r = r0 + j
        tt[j] = x[r, 0]
        th[j] = x[r, 1]
        hh[j] = heat[r]
        if c == 0:
            _set_truth(pr, j, truth[r])
        else:
            _set_truth(pr, j, change_params[r, c - 1])
    k = k0
    end = k0 + n_steps
    while k < end:
        if c < n_changes and k >= change_steps[c]:  # one change per step, as _advance_run
            for j in range(nb):
                _set_truth(pr, j, change_params[r0 + j, c])
            c += 1
        stop = end
        if c < n_changes:
            stop = min(end, max(change_steps[c], k + 1))
        for _ in range(k, stop):
            for j in range(nb):
                tt[j], th[j] = _truth_step(
                    tt[j], th[j], hh[j], pr[0, j], pr[1, j], pr[2, j], pr[3, j], pr[4, j], t_room, dt
                )
        k = stop
    for j in range(nb):
        x[r0 + j, 0] = tt[j]
        x[r0 + j, 1] = th[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _advance_truth_runs(
    r_start: int,
    r_stop: int,
    x: np.ndarray,
    heat: np.ndarray,
    truth: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    k0: int,
    n_steps: int,
    t_room: float,
    dt: float,
) -> None:
    """Runs r_start .. r_stop - 1 of :func:`advance_truth` (one thread's share), without the GIL,
    in blocks of :data:`BLOCK` (:func:`_advance_block`; the last one partial)."""
    for r0 in range(r_start, r_stop, BLOCK):
        _advance_block(
            x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt, r0, min(r0 + BLOCK, r_stop) - r0
        )


PARALLEL_MIN_RUN_STEPS = 20_000_000
"""Below this many run-steps per call, :func:`advance_truth` stays on one thread: the per-tick
engine calls it once per control period (3000 steps), where a thread hand-off costs more than the
work. Measured 2026-12-15 on the 2-core machine under load, 100 runs × one period: 0.88 ms on one
thread against 2.0–3.9 ms on two. Use processes (``--workers``) for both cores there."""


def advance_truth(
    x: np.ndarray,
    heat: np.ndarray,
    truth: np.ndarray,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    k0: int,
    n_steps: int,
    t_room: float,
    dt: float,
) -> None:
    """Advance the true plant of every run over steps k0 .. k0 + n_steps - 1 in place, heater held.

    ``x`` (n_runs, 2) = [T, Th]; ``heat`` (n_runs,) in {0, 1}; ``truth`` (n_runs, 6) parameters
    before any fault; from step ``change_steps[c]`` on the parameters are ``change_params[r, c]``.
    Bit-identical to the truth inside :func:`run_lockstep` (same function, same order), and the
    same whether it runs on one thread or several (runs are independent): above
    :data:`PARALLEL_MIN_RUN_STEPS` the runs are split into equal shares over :func:`~twinbench.engines.threads.default_threads`
    threads (:func:`~twinbench.engines.threads.run_split`).
    """
    run_split(
        x.shape[0],
        None if x.shape[0] * n_steps >= PARALLEL_MIN_RUN_STEPS else 1,
        lambda a, b: _advance_truth_runs(a, b, x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt),
    )


class TruePlant(NamedTuple):
    """The true plant of every run (run axis first; parameters in PARAM_NAMES order)."""

    params: np.ndarray
    """(n_runs, 6) parameters before any fault."""
    x0: np.ndarray
    """(n_runs, 2) initial [T, Th]."""
    change_steps: np.ndarray
    """(n_changes,) int64: from step change_steps[c] on the parameters are ..."""
    change_params: np.ndarray
    """(n_runs, n_changes, 6): ... change_params[r, c] (the fault schedule, :mod:`twinbench.system.faults`)."""
    t_room: float


class PaperTwin(NamedTuple):
    """The digital twin's belief (UADT, MDTS) for every run."""

    mean: np.ndarray
    """(n_runs, 6) parameter estimates."""
    sigma: np.ndarray
    """(n_runs, 6) their σ's."""
    x0: np.ndarray
    """(n_runs, 2) initial [T, Th]."""
    s0: np.ndarray
    """(n_runs, 2) their σ's."""
    shared_initial: bool
    """T and Th start as one UReal object (:func:`twinbench.system.plants.paper`)."""
    numerical_error: float
    """Added to both σ's after every step (dt² in the paper, 0 to drop it)."""


class LoopSpec(NamedTuple):
    """The approach, the clock, the controller and the reliability limit."""

    approach: int
    """:data:`GT`, :data:`PT`, :data:`UAPT`, :data:`UADT` or :data:`MDTS`."""
    dt: float
    n_steps: int
    steps_per_tick: int
    lower: float
    upper: float
    aware: bool
    confidence: float
    reliability_limit: float
    check_first: bool
    """MDTS fuses only consistent pairs (``fuse_when = "consistent"``,
    :func:`~twinbench.core.arith.mdts_may_fuse`); False: at every reading (the authors' code)."""


class SensorSpec(NamedTuple):
    """The averaged sensor, its faults and the per-run uniforms it reads."""

    half_width: float
    quant: float
    sigma: float
    """σ of the averaged reading (U′)."""
    bias_step: int
    """-1: never."""
    bias_c: float
    stuck_step: int
    """-1: never."""
    tick_u: np.ndarray
    """(n_runs, n_ticks, n_sensors) uniforms on [0, 1) read at the ticks."""
    event_u: np.ndarray
    """(n_runs, n_events, n_sensors) uniforms read between ticks (MDTS resets), in order."""
    sample_steps: int
    """Solver steps between the sensor's samples (the module docstring); 0: read whenever asked."""


class DetectorSpec(NamedTuple):
    """A detector as :func:`twinbench.detectors.base.detector_tick` takes it."""

    kind: int
    p1: float
    p2: float
    n_consecutive: int


class LockstepOut(NamedTuple):
    """The kernel's outputs (written, never read): per tick (n_runs, n_ticks) unless said."""

    true_t: np.ndarray
    perceived: np.ndarray
    perceived_sigma: np.ndarray
    command: np.ndarray
    """int8 heater command decided at the tick."""
    sigma_model: np.ndarray
    sigma_fused: np.ndarray
    resets: np.ndarray
    """int32 MDTS resets in (tick n − 1, tick n]; must start at 0."""
    final_sigma: np.ndarray
    """(n_runs, 2) twin σ of (T, Th) after the last step."""
    events_used: np.ndarray
    """(n_runs,) between-tick readings drawn; > n_events means the pool ran out."""
    reading: np.ndarray
    model_t: np.ndarray
    alarm_tick: np.ndarray
    """(n_runs,) tick of the latching alarm, -1: none."""
    sigma_hidden: np.ndarray
    """The twin's σ_Th at the tick (NaN without a twin): the unmeasured state's reliability."""


class _Block(NamedTuple):
    """State of a block of runs r0 .. r0 + nb - 1 (index j = r - r0)."""

    tt: np.ndarray
    th: np.ndarray
    mt: np.ndarray
    mth: np.ndarray
    st: np.ndarray
    sth: np.ndarray
    heat: np.ndarray
    heating: np.ndarray
    events: np.ndarray
    last_reading: np.ndarray
    det_count: np.ndarray
    det_gp: np.ndarray
    det_gn: np.ndarray
    alarmed: np.ndarray
    truth: np.ndarray
    """(5, nb): 1/C_air, G_box, 1/C_heater, G_heater, P_on of the true plant now."""
    twin: np.ndarray
    """(10, nb): the twin's :class:`TwinParams`."""
    hold: np.ndarray
    """MDTS found reading and twin inconsistent at its last check: no reset before the next tick."""
    held_t: np.ndarray
    """The true T and Th at the sensor's last sample (a sensor period only)."""
    held_th: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def _set_truth(truth: np.ndarray, j: int, params: np.ndarray) -> None:
    truth[0, j], truth[1, j], truth[2, j], truth[3, j], truth[4, j] = _load_truth(params)


@njit(cache=True, error_model="numpy")
def _measure(j: int, r: int, k: int, n: int, tick: bool, b: _Block, sensor: SensorSpec) -> tuple[float, float]:
    """The reading of run r at step k (tick n, or a between-tick reset) after the sensor faults,
    and the mean sensor error (the reference reuses it for its heater "reading")."""
    reading = 0.0
    err = 0.0
    fault_step = k
    if sensor.sample_steps > 0:
        i = k // sensor.sample_steps
        reading, err = sensor_read(b.held_t[j], sensor.tick_u[r, i], sensor.half_width, sensor.quant)
        fault_step = i * sensor.sample_steps
    elif tick:
        reading, err = sensor_read(b.tt[j], sensor.tick_u[r, n], sensor.half_width, sensor.quant)
    else:
        e_idx = b.events[j]
        b.events[j] += 1
        if e_idx < sensor.event_u.shape[1]:
            reading, err = sensor_read(b.tt[j], sensor.event_u[r, e_idx], sensor.half_width, sensor.quant)
        else:
            reading, err = b.tt[j], 0.0
    reading, b.last_reading[j] = sensor_fault(
        reading, fault_step, sensor.bias_step, sensor.bias_c, sensor.stuck_step, b.last_reading[j]
    )
    return reading, err


@njit(cache=True, error_model="numpy")
def _tick_run(
    j: int,
    r: int,
    k: int,
    n: int,
    flags: tuple[bool, bool, bool, bool],
    b: _Block,
    loop: LoopSpec,
    sensor: SensorSpec,
    det: DetectorSpec,
    out: LockstepOut,
) -> None:
    """Step 3 and 4 of the module docstring for run r = r0 + j at step k (tick n if ``tick``);
    ``flags`` = (tick, mitigating, reset, twin_on)."""
    tick, mitigating, reset, twin_on = flags
    reading, err = _measure(j, r, k, n, tick, b, sensor)
    if mitigating and not mdts_may_fuse(reading, sensor.sigma, b.mt[j], b.st[j], loop.check_first):
        mitigating = False  # inconsistent: no fusion, no reset, no reset reads before the next tick
        reset = False
        b.hold[j] = True
    elif tick:
        b.hold[j] = False
    fx = 0.0
    fs = 0.0
    if mitigating:
        fx, fs = fuse(reading, sensor.sigma, b.mt[j], b.st[j])
    if tick:
        approach = loop.approach
        if approach == GT:
            px, ps = b.tt[j], 0.0
        elif approach == PT:
            px, ps = reading, 0.0
        elif approach == UAPT:
            px, ps = reading, sensor.sigma
        elif approach == UADT or not mitigating:
            px, ps = b.mt[j], b.st[j]
        else:
            px, ps = fx, fs
        if not b.alarmed[j]:
            a, b.det_count[j], b.det_gp[j], b.det_gn[j] = detector_tick(
                det.kind,
                det.p1,
                det.p2,
                det.n_consecutive,
                b.mt[j] if twin_on else np.nan,
                b.st[j],
                reading,
                sensor.sigma,
                b.st[j] * b.st[j] + sensor.sigma * sensor.sigma,
                b.det_count[j],
                b.det_gp[j],
                b.det_gn[j],
            )
            if a:
                b.alarmed[j] = True
                out.alarm_tick[r] = n
                if approach == MDTS:
                    px, ps = b.mt[j], b.st[j]
                    mitigating = False
                    reset = False
        if b.alarmed[j]:
            new = False
        else:
            new = switch(b.heating[j], px, ps, loop.lower, loop.upper, loop.aware, loop.confidence)
        b.heating[j] = new
        b.heat[j] = 1.0 if new else 0.0
        out.true_t[r, n] = b.tt[j]
        out.reading[r, n] = reading
        out.model_t[r, n] = b.mt[j] if twin_on else np.nan
        out.perceived[r, n] = px
        out.perceived_sigma[r, n] = ps
        out.command[r, n] = 1 if new else 0
        out.sigma_model[r, n] = b.st[j] if twin_on else np.nan
        out.sigma_hidden[r, n] = b.sth[j] if twin_on else np.nan
        out.sigma_fused[r, n] = fs if mitigating else np.nan
    if reset:
        # 4. MDTS reliability reset. Th_read = (Th + e) ± sigma_reading; Th := (Th_twin + Th_read) / 2
        th_true = b.held_th[j] if sensor.sample_steps > 0 else b.th[j]
        b.mth[j], b.sth[j] = mdts_reset_hidden(b.mth[j], b.sth[j], th_true, err, sensor.sigma)
        b.mt[j] = fx
        b.st[j] = fs
        out.resets[r, n] += 1


# rows of a block's state array (:func:`_new_lanes`): one (N_ROWS, LANES) array, so the hot loop
# reads and writes one base pointer at constant offsets (no aliasing for LLVM to check at run time)
_TT, _TH, _MT, _MTH, _ST, _STH, _HEAT = 0, 1, 2, 3, 4, 5, 6
_TRUTH = 7
"""Rows 7..11: 1/C_air, G_box, 1/C_heater, G_heater, P_on of the true plant now."""
_TWIN = 12
"""Rows 12..21: the twin's :class:`TwinParams`."""
_N_ROWS = 22
"""Rows of the hot loop; five more hold the tick work's floats (last reading, CUSUM sums, the
sensor's last sample of T and Th)."""

LANES = 16
"""Runs per block of :func:`_run_block` (a compile-time constant: the block's state is one
(rows, 16) array, four AVX2 vectors of doubles per quantity). A last block of fewer runs steps
them padded to whole vectors of 4 with copies of its first run, whose results are discarded."""


@njit(cache=True, error_model="numpy")
def _new_lanes(r0: int, nb: int, plant: TruePlant, twin: PaperTwin) -> tuple[np.ndarray, _Block]:
    """A block's state: the (N_ROWS, LANES) array of the hot loop and the :class:`_Block` of the
    tick work, whose members are views of its rows and of two small arrays (integers, flags).
    Lanes nb .. LANES - 1 copy run r0."""
    s = np.zeros((_N_ROWS + 5, LANES))
    s[_N_ROWS] = np.nan  # last reading: none yet
    counts = np.zeros((2, LANES), dtype=np.int64)
    flags = np.zeros((3, LANES), dtype=np.bool_)
    b = _Block(
        s[_TT],
        s[_TH],
        s[_MT],
        s[_MTH],
        s[_ST],
        s[_STH],
        s[_HEAT],
        flags[0],
        counts[0],
        s[_N_ROWS],
        counts[1],
        s[_N_ROWS + 1],
        s[_N_ROWS + 2],
        flags[1],
        s[_TRUTH : _TRUTH + 5],
        s[_TWIN : _TWIN + 10],
        flags[2],
        s[_N_ROWS + 3],
        s[_N_ROWS + 4],
    )
    for j in range(LANES):
        r = r0 + j if j < nb else r0
        s[_TT, j] = plant.x0[r, 0]
        s[_TH, j] = plant.x0[r, 1]
        _set_truth(s[_TRUTH : _TRUTH + 5], j, plant.params[r])
        s[_MT, j] = twin.x0[r, 0]
        s[_MTH, j] = twin.x0[r, 1]
        s[_ST, j] = twin.s0[r, 0]
        s[_STH, j] = twin.s0[r, 1]
        tp = twin_params(twin.mean[r], twin.sigma[r])
        for i in range(10):
            s[_TWIN + i, j] = tp[i]
    return s, b


@njit(cache=True, inline="always", error_model="numpy")
def _lane_truth(s: np.ndarray, j: int, t_room: float, dt: float) -> None:
    """The true plant's Euler step (:func:`_truth_step`) for lane j of the state array."""
    s[_TT, j], s[_TH, j] = _truth_step(
        s[_TT, j],
        s[_TH, j],
        s[_HEAT, j],
        s[_TRUTH, j],
        s[_TRUTH + 1, j],
        s[_TRUTH + 2, j],
        s[_TRUTH + 3, j],
        s[_TRUTH + 4, j],
        t_room,
        dt,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _lanes_step(s: np.ndarray, nl: int, twin_on: bool, same_object: bool, t_room: float, dt: float, ne: float) -> None:
    """Steps 1-2 of the module docstring for every lane: the true plant's Euler step, then the
    twin's (:func:`_truth_step` and :func:`twin_step_paper`, in their operation order)."""
    if twin_on:
        for j in range(nl):
            _lane_truth(s, j, t_room, dt)
            s[_MT, j], s[_ST, j], s[_MTH, j], s[_STH, j] = twin_step_paper(
                s[_HEAT, j],
                s[_MT, j],
                s[_ST, j],
                s[_MTH, j],
                s[_STH, j],
                TwinParams(
                    s[_TWIN, j],
                    s[_TWIN + 1, j],
                    s[_TWIN + 2, j],
                    s[_TWIN + 3, j],
                    s[_TWIN + 4, j],
                    s[_TWIN + 5, j],
                    s[_TWIN + 6, j],
                    s[_TWIN + 7, j],
                    s[_TWIN + 8, j],
                    s[_TWIN + 9, j],
                ),
                t_room,
                dt,
                ne,
                same_object,
            )
    else:
        for j in range(nl):
            _lane_truth(s, j, t_room, dt)


@njit(cache=True, error_model="numpy")
def _run_block(
    r0: int,
    nb: int,
    plant: TruePlant,
    twin: PaperTwin,
    loop: LoopSpec,
    sensor: SensorSpec,
    det: DetectorSpec,
    out: LockstepOut,
) -> None:
    """Runs r0 .. r0 + nb - 1 (nb <= :data:`LANES`) of :func:`run_lockstep`: steps 0-2 for every
    lane, then the per-run tick work only on ticks and MDTS resets, for the real runs only."""
    approach = loop.approach
    twin_on = approach == UADT or approach == MDTS
    n_changes = plant.change_steps.shape[0]
    t_room, dt, ne, limit, spt = (
        plant.t_room,
        loop.dt,
        twin.numerical_error,
        loop.reliability_limit,
        loop.steps_per_tick,
    )
    s, b = _new_lanes(r0, nb, plant, twin)
    nl = min(LANES, (nb + 3) // 4 * 4)  # lanes stepped: the runs, padded to whole AVX2 vectors
    tr = b.truth
    for j in range(nb):
        out.alarm_tick[r0 + j] = -1
    c = 0
    first_shared = twin.shared_initial
    for k in range(loop.n_steps):
        # 0. faults of the true plant scheduled for this step
        if c < n_changes and k >= plant.change_steps[c]:
            for j in range(LANES):
                _set_truth(tr, j, plant.change_params[r0 + j if j < nb else r0, c])
            c += 1
        # 1-2. true plant and twin, one Euler step each (same_object only at the very first step)
        _lanes_step(s, nl, twin_on, first_shared and k == 0, t_room, dt, ne)
        # 3. control tick (and MDTS resets): skip the per-run work on the other steps
        tick = k % spt == 0
        if sensor.sample_steps > 0:
            sample = k % sensor.sample_steps == 0
            if sample:
                for j in range(nb):
                    b.held_t[j] = s[_TT, j]
                    b.held_th[j] = s[_TH, j]
            if not (tick or sample):
                continue
        if not tick:
            if approach != MDTS:
                continue
            over = False
            for j in range(nb):
                over |= (s[_ST, j] > limit) & (not b.hold[j])
            if not over:
                continue
        n = k // spt
        for j in range(nb):
            mitigating = approach == MDTS and not b.alarmed[j]
            reset = mitigating and (tick or not b.hold[j]) and s[_ST, j] > limit
            if tick or reset:
                _tick_run(j, r0 + j, k, n, (tick, mitigating, reset, twin_on), b, loop, sensor, det, out)
    for j in range(nb):
        r = r0 + j
        out.final_sigma[r, 0] = s[_ST, j] if twin_on else np.nan
        out.final_sigma[r, 1] = s[_STH, j] if twin_on else np.nan
        out.events_used[r] = b.events[j]


@njit(cache=True, nogil=True, error_model="numpy")
def run_lockstep_runs(
    r_start: int,
    r_stop: int,
    plant: TruePlant,
    twin: PaperTwin,
    loop: LoopSpec,
    sensor: SensorSpec,
    det: DetectorSpec,
    out: LockstepOut,
) -> None:
    """Runs r_start .. r_stop - 1 of :func:`run_lockstep` in blocks of :data:`LANES` (the last one
    partial), without the GIL."""
    for r0 in range(r_start, r_stop, LANES):
        _run_block(r0, min(r0 + LANES, r_stop) - r0, plant, twin, loop, sensor, det, out)


def run_lockstep(
    plant: TruePlant,
    twin: PaperTwin,
    loop: LoopSpec,
    sensor: SensorSpec,
    det: DetectorSpec,
    out: LockstepOut,
    threads: int | None = None,
) -> None:
    """Run ``loop.n_steps`` Euler steps of one approach for every run (see the module docstring).

    Runs may differ in every per-run array. The runs are split into ``threads`` contiguous shares
    of equal size (±1) run on a thread pool (default: :func:`twinbench.engines.threads.default_threads`),
    and each share advances in blocks of :data:`LANES` runs (:func:`run_lockstep_runs`): splitting
    runs rather than whole blocks keeps the threads' work equal (100 runs on 2 threads: 3 blocks
    and 2 runs each, not 4 blocks against 3).
    Runs are independent, so the numbers are the same bits whatever the split. The sensor is read
    at every tick whatever the approach (``out.reading``: an approach that ignores it still has a
    sensor, which detectors may watch); ``out.model_t`` is the twin's mean. ``out.events_used[r]``
    > n_events means the event pool ran out (the caller redraws a larger one).
    """
    run_split(plant.params.shape[0], threads, lambda a, b: run_lockstep_runs(a, b, plant, twin, loop, sensor, det, out))

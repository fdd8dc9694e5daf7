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

Faults (:mod:`twinbench.faults`) change the *true* parameters at scheduled steps and bias or
freeze the reading; a detector (:mod:`twinbench.detectors`) watches (twin T ± σ, reading ± σ) at
every tick, and its alarm latches safe mode: heater off to the end, and MDTS stops fusing and
resetting (its perceived value is then the twin's own T ± σ).

The reference evaluates ``time % 3 < dt`` on a float clock; here ticks fall on exact step indices.
Sensor readings are drawn from per-run pre-drawn uniforms: ``tick_u`` (one set per control tick)
and ``event_u`` (one set per reset that falls between ticks), so every approach of a run sees the
same sensor errors at the same ticks (common random numbers).

All arrays have the run axis first. The kernel is pure: it writes only its output arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from twinbench.detectors import detector_tick

GT, PT, UAPT, UADT, MDTS = 0, 1, 2, 3, 4
"""Approach codes understood by :func:`run_lockstep`."""

BLOCK = 8
"""Runs advanced together in the inner (vectorised) loop."""


@njit(cache=True, inline="always", error_model="numpy")
def _read(true_t: float, u: np.ndarray, half_width: float, quant: float) -> tuple[float, float]:
    """Averaged reading T + mean(e_i) and the mean error, e_i = -a + 2a·u_i (sensors.AveragedSensor)."""
    n = u.shape[0]
    if quant > 0.0:
        total = 0.0
        err_total = 0.0
        for i in range(n):
            e = -half_width + 2.0 * half_width * u[i]
            total += np.round((true_t + e) / quant) * quant
            err_total += e
        return total / n, err_total / n
    err_total = 0.0
    for i in range(n):
        err_total += -half_width + 2.0 * half_width * u[i]
    e = err_total / n
    return true_t + e, e


@njit(cache=True, inline="always", error_model="numpy")
def _prob_le(x: float, s: float, c: float) -> float:
    """P(X ≤ c) for X ~ N(x, s²), exact; crisp (s = 0): 1 if x ≤ c else 0."""
    if s > 0.0:
        return 0.5 * math.erfc(-((c - x) / s) / math.sqrt(2.0))
    return 1.0 if x <= c else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _prob_ge(x: float, s: float, c: float) -> float:
    """P(X ≥ c) for X ~ N(x, s²), exact; crisp (s = 0): 1 if x ≥ c else 0."""
    if s > 0.0:
        return 0.5 * math.erfc(-((x - c) / s) / math.sqrt(2.0))
    return 1.0 if x >= c else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _control(heating: bool, x: float, s: float, lower: float, upper: float, aware: bool, conf: float) -> bool:
    """Bang-bang CoolingDown ⇄ Heating; classical compares x, aware compares P(·) ≥ conf."""
    if not heating:
        if aware:
            return _prob_le(x, s, lower) >= conf
        return x <= lower
    if aware:
        return not (_prob_ge(x, s, upper) >= conf)
    return not (x >= upper)


@njit(cache=True, inline="always", error_model="numpy")
def _truth_step(
    t: float, th: float, heat: float, inv_ca: float, gb: float, inv_ch: float, gh: float, p_on: float,
    t_room: float, dt: float,
) -> tuple[float, float]:
    """One forward-Euler step of the crisp plant, in the reference's order of operations."""
    pth = gh * (th - t)
    pob = gb * (t - t_room)
    d_t = inv_ca * (pth - pob) * dt
    d_th = inv_ch * (heat * p_on - pth) * dt
    return t + d_t, th + d_th


@njit(cache=True, inline="always", error_model="numpy")
def twin_step_paper(
    heat: float, mt: float, st: float, mth: float, sth: float,
    inv_ca_x: float, inv_ca_u: float, gb_x: float, gb_u: float, inv_ch_x: float, inv_ch_u: float,
    gh_x: float, gh_u: float, p_x: float, p_u: float,
    t_room: float, dt: float, numerical_error: float, same_object: bool,
) -> tuple[float, float, float, float]:
    """One Euler step of the twin in UReal arithmetic (``UncertainPlantModel.doStep``).

    Inputs: heater 0/1, the states (T ± σ, Th ± σ), the parameters as UReal pairs — 1/C_air and
    1/C_heater as ``(1,0).divideBy(C)`` gives them (x = 1/C, u = u_C/C²), G_box, G_heater, and
    P_on = V·I (u² = I²u_V² + V²u_I²) — T_room crisp, the step, and the numerical-error term added
    to both σ's (dt² in the paper). ``same_object``: T and Th are one UReal object (the reference's
    first step), so Th − T has σ = 0. Returns (T, σ_T, Th, σ_Th) after the step.
    """
    px = heat * p_x
    pu = heat * p_u
    dx = mth - mt
    du = 0.0 if same_object else math.sqrt(sth * sth + st * st)
    pth_x = gh_x * dx
    pth_u = math.sqrt(dx * dx * gh_u * gh_u + gh_x * gh_x * du * du)
    tph_x = px - pth_x
    tph_u = math.sqrt(pu * pu + pth_u * pth_u)
    ex = mt - t_room
    pob_x = gb_x * ex
    pob_u = math.sqrt(ex * ex * gb_u * gb_u + gb_x * gb_x * st * st)
    tpb_x = pth_x - pob_x
    tpb_u = math.sqrt(pth_u * pth_u + pob_u * pob_u)
    a_x = inv_ca_x * tpb_x
    a_u = math.sqrt(tpb_x * tpb_x * inv_ca_u * inv_ca_u + inv_ca_x * inv_ca_x * tpb_u * tpb_u)
    dtx = a_x * dt
    dtu = math.sqrt(dt * dt * a_u * a_u)
    b_x = inv_ch_x * tph_x
    b_u = math.sqrt(tph_x * tph_x * inv_ch_u * inv_ch_u + inv_ch_x * inv_ch_x * tph_u * tph_u)
    dthx = b_x * dt
    dthu = math.sqrt(dt * dt * b_u * b_u)
    return (
        mt + dtx,
        math.sqrt(st * st + dtu * dtu) + numerical_error,
        mth + dthx,
        math.sqrt(sth * sth + dthu * dthu) + numerical_error,
    )


@njit(cache=True, inline="always", error_model="numpy")
def _load_truth(params: np.ndarray) -> tuple[float, float, float, float, float]:
    """(1/C_air, G_box, 1/C_heater, G_heater, P_on) of a parameter row."""
    return 1.0 / params[0], params[1], 1.0 / params[2], params[3], params[4] * params[5]


@njit(cache=True, inline="always", error_model="numpy")
def _advance_run(
    x: np.ndarray, heat: np.ndarray, truth: np.ndarray, change_steps: np.ndarray, change_params: np.ndarray,
    k0: int, n_steps: int, t_room: float, dt: float, r: int,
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
    x: np.ndarray, heat: np.ndarray, truth: np.ndarray, change_steps: np.ndarray, change_params: np.ndarray,
    k0: int, n_steps: int, t_room: float, dt: float,
) -> None:
    for r in range(x.shape[0]):
        _advance_run(x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt, r)


@njit(parallel=True, cache=True, error_model="numpy")
def _advance_truth_parallel(
    x: np.ndarray, heat: np.ndarray, truth: np.ndarray, change_steps: np.ndarray, change_params: np.ndarray,
    k0: int, n_steps: int, t_room: float, dt: float,
) -> None:
    for r in prange(x.shape[0]):
        _advance_run(x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt, r)


PARALLEL_MIN_RUN_STEPS = 200_000
"""Below this many run-steps per call, :func:`advance_truth` stays on one thread (a thread launch
per control tick costs more than the work; milliseconds on a busy machine)."""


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
    same whether it runs on one thread or several (runs are independent).
    """
    kernel = _advance_truth_parallel if x.shape[0] * n_steps >= PARALLEL_MIN_RUN_STEPS else _advance_truth_serial
    kernel(x, heat, truth, change_steps, change_params, k0, n_steps, t_room, dt)


@njit(parallel=True, cache=True, error_model="numpy")
def run_lockstep(
    approach: int,
    truth: np.ndarray,
    truth_x0: np.ndarray,
    twin_mean: np.ndarray,
    twin_sigma: np.ndarray,
    twin_x0: np.ndarray,
    twin_s0: np.ndarray,
    t_room: float,
    dt: float,
    n_steps: int,
    steps_per_tick: int,
    lower: float,
    upper: float,
    aware: bool,
    confidence: float,
    half_width: float,
    quant: float,
    sigma_reading: float,
    reliability_limit: float,
    shared_initial: bool,
    numerical_error: float,
    change_steps: np.ndarray,
    change_params: np.ndarray,
    bias_step: int,
    bias_c: float,
    stuck_step: int,
    det_kind: int,
    det_p1: float,
    det_p2: float,
    det_n: int,
    tick_u: np.ndarray,
    event_u: np.ndarray,
    out_true: np.ndarray,
    out_perceived: np.ndarray,
    out_perceived_sigma: np.ndarray,
    out_command: np.ndarray,
    out_sigma_model: np.ndarray,
    out_sigma_fused: np.ndarray,
    out_resets: np.ndarray,
    out_final_sigma: np.ndarray,
    out_events_used: np.ndarray,
    out_reading: np.ndarray,
    out_model_t: np.ndarray,
    out_alarm_tick: np.ndarray,
) -> None:
    """Run ``n_steps`` Euler steps of one approach for every run (see the module docstring).

    Parameter arrays are in :data:`twinbench.plants.PARAM_NAMES` order, shape (n_runs, 6), so runs
    may differ; ``change_steps``/``change_params`` are the fault schedule of the true parameters
    (see :func:`advance_truth`); ``bias_step``/``stuck_step`` (-1: never) the sensor faults;
    ``det_*`` the detector (:func:`twinbench.detectors.detector_tick`). ``tick_u`` (n_runs,
    n_ticks, n_sensors) and ``event_u`` (n_runs, n_events, n_sensors) are uniforms on [0, 1).
    Outputs per tick have shape (n_runs, n_ticks). ``out_events_used[r]`` > n_events means the
    event pool ran out (the caller redraws a larger one). The sensor is read at every tick whatever
    the approach (``out_reading``: an approach that ignores it still has a sensor, which detectors
    may watch); ``out_model_t`` is the twin's mean; ``out_alarm_tick[r]`` the tick of the alarm
    (-1: none).
    """
    n_runs = truth.shape[0]
    n_events = event_u.shape[1]
    n_changes = change_steps.shape[0]
    twin_on = approach == UADT or approach == MDTS
    n_blocks = (n_runs + BLOCK - 1) // BLOCK
    for blk in prange(n_blocks):
        r0 = blk * BLOCK
        r1 = min(r0 + BLOCK, n_runs)
        nb = r1 - r0
        # true plant (crisp), Euler
        tt = np.empty(nb)
        th = np.empty(nb)
        # twin: means and UReal sigmas
        mt = np.empty(nb)
        mth = np.empty(nb)
        st = np.empty(nb)
        sth = np.empty(nb)
        heat = np.zeros(nb)
        heating = np.zeros(nb, dtype=np.bool_)
        events = np.zeros(nb, dtype=np.int64)
        last_reading = np.full(nb, np.nan)
        det_count = np.zeros(nb, dtype=np.int64)
        det_gp = np.zeros(nb)
        det_gn = np.zeros(nb)
        alarmed = np.zeros(nb, dtype=np.bool_)
        # per-run constants
        t_inv_ca = np.empty(nb)
        t_inv_ch = np.empty(nb)
        t_gb = np.empty(nb)
        t_gh = np.empty(nb)
        t_p = np.empty(nb)
        m_ca_x = np.empty(nb)
        m_ca_u = np.empty(nb)
        m_ch_x = np.empty(nb)
        m_ch_u = np.empty(nb)
        m_gb_x = np.empty(nb)
        m_gb_u = np.empty(nb)
        m_gh_x = np.empty(nb)
        m_gh_u = np.empty(nb)
        m_p_x = np.empty(nb)
        m_p_u = np.empty(nb)
        for j in range(nb):
            r = r0 + j
            tt[j] = truth_x0[r, 0]
            th[j] = truth_x0[r, 1]
            t_inv_ca[j], t_gb[j], t_inv_ch[j], t_gh[j], t_p[j] = _load_truth(truth[r])
            mt[j] = twin_x0[r, 0]
            mth[j] = twin_x0[r, 1]
            st[j] = twin_s0[r, 0]
            sth[j] = twin_s0[r, 1]
            # UReal: (1,0).divideBy(C): this is crisp -> x = 1/C, u = u_C / C^2
            m_ca_x[j] = 1.0 / twin_mean[r, 0]
            m_ca_u[j] = twin_sigma[r, 0] / (twin_mean[r, 0] * twin_mean[r, 0])
            m_gb_x[j] = twin_mean[r, 1]
            m_gb_u[j] = twin_sigma[r, 1]
            m_ch_x[j] = 1.0 / twin_mean[r, 2]
            m_ch_u[j] = twin_sigma[r, 2] / (twin_mean[r, 2] * twin_mean[r, 2])
            m_gh_x[j] = twin_mean[r, 3]
            m_gh_u[j] = twin_sigma[r, 3]
            # V.mult(I): u^2 = I^2 uV^2 + V^2 uI^2
            v, i, uv, ui = twin_mean[r, 4], twin_mean[r, 5], twin_sigma[r, 4], twin_sigma[r, 5]
            m_p_x[j] = v * i
            m_p_u[j] = math.sqrt(i * i * uv * uv + v * v * ui * ui)
            out_alarm_tick[r] = -1
        c = 0
        for k in range(n_steps):
            # 0. faults of the true plant scheduled for this step
            if c < n_changes and k >= change_steps[c]:
                for j in range(nb):
                    t_inv_ca[j], t_gb[j], t_inv_ch[j], t_gh[j], t_p[j] = _load_truth(change_params[r0 + j, c])
                c += 1
            # 1. true plant, one Euler step
            for j in range(nb):
                tt[j], th[j] = _truth_step(
                    tt[j], th[j], heat[j], t_inv_ca[j], t_gb[j], t_inv_ch[j], t_gh[j], t_p[j], t_room, dt
                )
            # 2. the twin, one Euler step in UReal arithmetic
            if twin_on and shared_initial and k == 0:
                for j in range(nb):
                    mt[j], st[j], mth[j], sth[j] = twin_step_paper(
                        heat[j], mt[j], st[j], mth[j], sth[j], m_ca_x[j], m_ca_u[j], m_gb_x[j], m_gb_u[j],
                        m_ch_x[j], m_ch_u[j], m_gh_x[j], m_gh_u[j], m_p_x[j], m_p_u[j],
                        t_room, dt, numerical_error, True,
                    )
            elif twin_on:  # the hot loop: same_object is a constant False here
                for j in range(nb):
                    mt[j], st[j], mth[j], sth[j] = twin_step_paper(
                        heat[j], mt[j], st[j], mth[j], sth[j], m_ca_x[j], m_ca_u[j], m_gb_x[j], m_gb_u[j],
                        m_ch_x[j], m_ch_u[j], m_gh_x[j], m_gh_u[j], m_p_x[j], m_p_u[j],
                        t_room, dt, numerical_error, False,
                    )
            # 3. control tick (and MDTS resets): skip the per-run work on the other steps
            tick = k % steps_per_tick == 0
            if not tick:
                if approach != MDTS:
                    continue
                over = False
                for j in range(nb):
                    over = over or st[j] > reliability_limit
                if not over:
                    continue
            n = k // steps_per_tick
            for j in range(nb):
                r = r0 + j
                mitigating = approach == MDTS and not alarmed[j]
                reset = mitigating and st[j] > reliability_limit
                if not (tick or reset):
                    continue
                reading = 0.0
                err = 0.0
                if tick:
                    reading, err = _read(tt[j], tick_u[r, n], half_width, quant)
                else:
                    e_idx = events[j]
                    events[j] += 1
                    if e_idx < n_events:
                        reading, err = _read(tt[j], event_u[r, e_idx], half_width, quant)
                    else:
                        reading, err = tt[j], 0.0
                if bias_step >= 0 and k >= bias_step:
                    reading = reading + bias_c
                if stuck_step >= 0 and k >= stuck_step:
                    if math.isnan(last_reading[j]):
                        last_reading[j] = reading
                    reading = last_reading[j]
                else:
                    last_reading[j] = reading
                fx = 0.0
                fs = 0.0
                if mitigating:
                    vp = sigma_reading * sigma_reading
                    vd = st[j] * st[j]
                    tot = vp + vd
                    if vp == 0.0 or vd == 0.0:  # a crisp side wins exactly (uncertain.fuse_arrays)
                        fx = 0.5 * (reading + mt[j]) if tot == 0.0 else (reading if vp == 0.0 else mt[j])
                        fs = 0.0
                    else:
                        fx = (reading * vd + mt[j] * vp) / tot
                        fs = math.sqrt((vp * vd) / tot)
                if tick:
                    if approach == GT:
                        px, ps = tt[j], 0.0
                    elif approach == PT:
                        px, ps = reading, 0.0
                    elif approach == UAPT:
                        px, ps = reading, sigma_reading
                    elif approach == UADT or not mitigating:
                        px, ps = mt[j], st[j]
                    else:
                        px, ps = fx, fs
                    if not alarmed[j]:
                        a, det_count[j], det_gp[j], det_gn[j] = detector_tick(
                            det_kind, det_p1, det_p2, det_n,
                            mt[j] if twin_on else np.nan, st[j], reading, sigma_reading,
                            st[j] * st[j] + sigma_reading * sigma_reading,
                            det_count[j], det_gp[j], det_gn[j],
                        )
                        if a:
                            alarmed[j] = True
                            out_alarm_tick[r] = n
                            if approach == MDTS:
                                px, ps = mt[j], st[j]
                                mitigating = False
                                reset = False
                    if alarmed[j]:
                        new = False
                    else:
                        new = _control(heating[j], px, ps, lower, upper, aware, confidence)
                    heating[j] = new
                    heat[j] = 1.0 if new else 0.0
                    out_true[r, n] = tt[j]
                    out_reading[r, n] = reading
                    out_model_t[r, n] = mt[j] if twin_on else np.nan
                    out_perceived[r, n] = px
                    out_perceived_sigma[r, n] = ps
                    out_command[r, n] = 1 if new else 0
                    out_sigma_model[r, n] = st[j] if twin_on else np.nan
                    out_sigma_fused[r, n] = fs if mitigating else np.nan
                # 4. MDTS reliability reset
                if reset:
                    # Th_read = (Th + e, sigma_reading); (Th_twin + Th_read) / 2 in UReal arithmetic
                    th_read = th[j] + err
                    mth[j] = (mth[j] + th_read) / 2.0
                    sth[j] = math.sqrt(sth[j] * sth[j] + sigma_reading * sigma_reading) / 2.0
                    mt[j] = fx
                    st[j] = fs
                    out_resets[r, n] += 1
        for j in range(nb):
            r = r0 + j
            out_final_sigma[r, 0] = st[j] if twin_on else np.nan
            out_final_sigma[r, 1] = sth[j] if twin_on else np.nan
            out_events_used[r] = events[j]

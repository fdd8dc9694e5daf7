"""Replay's Kalman filters compiled: one pass over a recording per approach and detector setting.

The per-sample Python filters of :mod:`twinbench.studies.replay` (``run_kf``: ``baselines/batch_kf.py``
called once per sample; ``run_ukf``: filterpy's ``UnscentedKalmanFilter``) stay as the reference;
these kernels do the same arithmetic in the same order, with the built-in detectors
(:func:`twinbench.detectors.base.detector_tick`) and the re-arm rule inside the loop, and are tested
against them to 1e-9 (``tests/test_replay_fast.py``).

* :func:`kf_replay` — (K1)-(K3) of ``baselines/batch_kf.py`` with Q = (M3) of ``baselines/model.py``,
  spelled out as :mod:`twinbench.core.batchops` spells them (same multiply-add order), and the
  update taken where a trigger fires (``baselines/triggered_kf.py``): every sample (KF), (T1)
  P⁻₀₀ ≥ c (VKF), (T2) |y − x⁻| ≥ c (IKF), (T4) (k + 1) mod N = 0 (PKF).
* :func:`ukf_replay` — the filterpy UKF step of ``baselines/batch_ukf.py`` ((S1)-(S2), (P1)-(P2),
  (U1)-(U3); its kernels ``unscented_predict`` / ``unscented_update``), predicting over each actual
  interval with the recorded room temperature.

Models per interval: the Kalman matrices are built once per distinct interval rounded to
``ReplayConfig.kf_interval_resolution_s`` (the reference's ``_ModelCache``) and passed stacked, with
``key[k]`` the model of the interval ending at sample k (k ≥ 1).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from twinbench.baselines.batch_ukf import (
    SigmaWeights,
    _sigma_points,
    q_block,
    q_full,
    ukf_work,
    unscented_predict,
    unscented_update,
)
from twinbench.core.arith import fuse_weighted, mdtsl_reset
from twinbench.detectors.base import detector_tick
from twinbench.engines.lockstep import DetectorSpec

TRIGGER_EVERY = 0
"""KF: the update at every sample."""
TRIGGER_VARIANCE = 1
"""VKF (T1): update iff P⁻₀₀ ≥ the threshold (°C²)."""
TRIGGER_INNOVATION = 2
"""IKF (T2): update iff |y − x⁻₀| ≥ the threshold (°C)."""
TRIGGER_PERIODIC = 3
"""PKF (T4): update at samples k with (k + 1) mod N = 0 (N the threshold, a whole number)."""


class Samples(NamedTuple):
    """A recording as the replay kernels read it: sample times (s), readings (°C), heater and room
    of each sample, and ``key`` the model index of the interval ending at each sample."""

    time_s: np.ndarray
    y: np.ndarray
    heater: np.ndarray
    room: np.ndarray
    key: np.ndarray


class ReplayOut(NamedTuple):
    """What a replay kernel writes per sample (n,)."""

    prior_x: np.ndarray
    prior_s: np.ndarray
    innov: np.ndarray
    px: np.ndarray
    ps: np.ndarray
    alarm: np.ndarray
    events: np.ndarray
    """1 where the filter's own update took the reading (KF) or the twin reset (MDTS-L); unused by the UKF."""


class KalmanModels(NamedTuple):
    """The Kalman models of a recording's intervals, stacked (``Samples.key`` indexes them): F, B
    (n_models, 2, 2) and ∂F/∂θ, ∂B/∂θ (n_models, 6, 2, 2); Σ_θ's diagonal (6,), Q_model (2, 2) and
    whether Q_param is added are the same for every interval."""

    f: np.ndarray
    b: np.ndarray
    df: np.ndarray
    db: np.ndarray
    theta_var: np.ndarray
    q_model: np.ndarray
    param_noise: bool


class KFSpec(NamedTuple):
    """The KF of :func:`kf_replay`: its models per interval, noise, start and trigger."""

    models: KalmanModels
    x0: np.ndarray
    p0: np.ndarray
    r: float
    sigma_reading: float
    trigger: int
    trigger_value: float


class UKFSpec(NamedTuple):
    """The UKF of :func:`ukf_replay`: models (Q_param's derivatives; F and B unused), the random
    walks, the twin's parameters, sigma-point weights, start and noise."""

    models: KalmanModels
    q_rw: np.ndarray
    theta: np.ndarray
    augment_c_air: bool
    weights: SigmaWeights
    x0: np.ndarray
    p0: np.ndarray
    r: float
    sigma_reading: float


class LinearSpec(NamedTuple):
    """The linear twin of :func:`linear_replay` (MDTS-L when ``mdts``): models, noise, start, limit."""

    mdts: bool
    ad: np.ndarray
    bd: np.ndarray
    dad: np.ndarray
    dbd: np.ndarray
    q_t: np.ndarray
    q_th: np.ndarray
    m0: np.ndarray
    p0: np.ndarray
    sigma_reading: float
    limit: float


@njit(cache=True, inline="always", error_model="numpy")
def _sandwich2(a: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """a p aᵀ for 2×2 (``batchops.sandwich``'s order: (a p) then (a p) aᵀ)."""
    ap00 = a[0, 0] * p[0, 0] + a[0, 1] * p[1, 0]
    ap01 = a[0, 0] * p[0, 1] + a[0, 1] * p[1, 1]
    ap10 = a[1, 0] * p[0, 0] + a[1, 1] * p[1, 0]
    ap11 = a[1, 0] * p[0, 1] + a[1, 1] * p[1, 1]
    out[0, 0] = ap00 * a[0, 0] + ap01 * a[0, 1]
    out[0, 1] = ap00 * a[1, 0] + ap01 * a[1, 1]
    out[1, 0] = ap10 * a[0, 0] + ap11 * a[0, 1]
    out[1, 1] = ap10 * a[1, 0] + ap11 * a[1, 1]


@njit(cache=True, inline="always", error_model="numpy")
def _tick(
    det: DetectorSpec, px: float, sd: float, y: float, sigma_reading: float, s: float, count: int, gp: float, gn: float
) -> tuple[bool, int, float, float]:
    """The built-in detector ``det`` on one sample (:func:`twinbench.detectors.base.detector_tick`):
    prior x⁻ = ``px`` ± ``sd``, reading ``y``, S = ``s``; (alarm, the detector's next state)."""
    return detector_tick(det.kind, det.p1, det.p2, det.n_consecutive, px, sd, y, sigma_reading, s, count, gp, gn)


@njit(cache=True, inline="always", error_model="numpy")
def _rearm(x: np.ndarray, p: np.ndarray, y: float, px: float, var: float) -> tuple[int, float, float]:
    """The re-arm rule in place: T := y, Th shifted by y − T⁻ (= ``px``), the T row and column of
    P := (``var``, 0); returns the re-armed detector state (count, g⁺, g⁻)."""
    x[1] = x[1] + (y - px)
    x[0] = y
    for a in range(x.shape[0]):
        p[0, a] = 0.0
        p[a, 0] = 0.0
    p[0, 0] = var
    return 0, 0.0, 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _fires(trigger: int, value: float, prior_var: float, innov: float, k: int) -> bool:
    """Whether the KF takes the reading at sample k (module docstring: KF, (T1), (T2), (T4))."""
    if trigger == TRIGGER_EVERY:
        return True
    if trigger == TRIGGER_VARIANCE:
        return prior_var >= value
    if trigger == TRIGGER_INNOVATION:
        return abs(innov) >= value
    return (k + 1) % int(value) == 0


@njit(cache=True, error_model="numpy")
def kf_replay(samples: Samples, spec: KFSpec, det: DetectorSpec, out: ReplayOut) -> None:
    """The KF (or a triggered KF) over the samples with detector ``det`` and the re-arm rule.

    ``spec.models`` the models per interval; ``samples.key`` (n,) the model index of the interval
    ending at each sample (key[0] unused). Writes ``out``; ``out.events`` 1 where the filter's own
    update took the reading. (The per-sample work is spelled out here, arrays unpacked once: an
    array handed to a helper costs a reference count per call, a measurable share of this loop.)
    """
    y, heater, room, key = samples.y, samples.heater, samples.room, samples.key
    f, b, df, db, theta_var, q_model, param_noise = spec.models
    out_prior_x, out_prior_s, out_innov, out_px, out_ps, out_alarm, out_syncs = out
    r, sr = spec.r, spec.sigma_reading
    x = np.empty(2)
    x[0] = spec.x0[0]
    x[1] = spec.x0[1]
    p = spec.p0.copy()
    q = np.empty((2, 2))
    fp = np.empty((2, 2))
    ikh = np.empty((2, 2))
    count, gp, gn = 0, 0.0, 0.0
    for k in range(y.shape[0]):
        if k > 0:  # (K1)
            m = key[k]
            u0 = heater[k - 1]
            u1 = room[k - 1]
            q_block(x[0], x[1], u0, u1, df[m], db[m], theta_var, q_model, param_noise, q)
            n0 = (f[m, 0, 0] * x[0] + f[m, 0, 1] * x[1]) + (b[m, 0, 0] * u0 + b[m, 0, 1] * u1)
            n1 = (f[m, 1, 0] * x[0] + f[m, 1, 1] * x[1]) + (b[m, 1, 0] * u0 + b[m, 1, 1] * u1)
            x[0] = n0
            x[1] = n1
            _sandwich2(f[m], p, fp)
            for i in range(2):
                for j in range(2):
                    p[i, j] = fp[i, j] + q[i, j]
        px = x[0]
        s = p[0, 0] + r
        out_prior_x[k] = px
        out_prior_s[k] = math.sqrt(p[0, 0])
        out_innov[k] = s
        alarm, count, gp, gn = _tick(det, px, out_prior_s[k], y[k], sr, s, count, gp, gn)
        out_alarm[k] = alarm
        out_syncs[k] = 0
        if alarm:
            count, gp, gn = _rearm(x, p, y[k], px, r)
        elif _fires(spec.trigger, spec.trigger_value, p[0, 0], y[k] - px, k):  # (K2)-(K3)
            k0 = p[0, 0] / s
            k1 = p[1, 0] / s
            nu = y[k] - x[0]
            x[0] = x[0] + k0 * nu
            x[1] = x[1] + k1 * nu
            ikh[0, 0] = 1.0 - k0
            ikh[0, 1] = 0.0
            ikh[1, 0] = 0.0 - k1
            ikh[1, 1] = 1.0
            _sandwich2(ikh, p, fp)
            p[0, 0] = fp[0, 0] + r * k0 * k0
            p[0, 1] = fp[0, 1] + r * k0 * k1
            p[1, 0] = fp[1, 0] + r * k1 * k0
            p[1, 1] = fp[1, 1] + r * k1 * k1
            out_syncs[k] = 1
        out_px[k] = x[0]
        out_ps[k] = math.sqrt(p[0, 0])


@njit(cache=True, error_model="numpy")
def ukf_replay(samples: Samples, spec: UKFSpec, det: DetectorSpec, out: ReplayOut) -> None:
    """The UKF (T, Th, G_box[, C_air]) over the samples with detector ``det`` and the re-arm rule.

    Prediction over the actual interval time_s[k] − time_s[k−1] with heater and room of sample
    k − 1 (:func:`twinbench.baselines.batch_ukf.unscented_predict`); Q_param from the rounded
    interval's model ``key[k]`` at the posterior (T, Th), plus the random walks ``q_rw`` (the
    reference's ``f.Q``, :func:`twinbench.baselines.batch_ukf.q_full`).
    """
    time_s, y, heater, room, key = samples.time_s, samples.y, samples.heater, samples.room, samples.key
    _, _, df, db, theta_var, q_model, param_noise = spec.models
    out_prior_x, out_prior_s, out_innov, out_px, out_ps, out_alarm, _ = out
    w, r, sr, q_rw, theta = spec.weights, spec.r, spec.sigma_reading, spec.q_rw, spec.theta
    x = spec.x0.copy()
    p = spec.p0.copy()
    work = ukf_work(x.shape[0])
    q = work.q
    chi = work.chi
    count, gp, gn = 0, 0.0, 0.0
    for k in range(y.shape[0]):
        if k > 0:
            m = key[k]
            h = heater[k - 1]
            t_room = room[k - 1]
            q_full(x[0], x[1], h, t_room, df[m], db[m], theta_var, q_model, param_noise, q_rw, q)
            unscented_predict(x, p, h, t_room, time_s[k] - time_s[k - 1], theta, spec.augment_c_air, w, work)
        _sigma_points(x, p, w.scale, chi)  # (P2), or from (x0, P0) at the first sample
        px = x[0]
        sv = p[0, 0] + r
        out_prior_x[k] = px
        out_prior_s[k] = math.sqrt(p[0, 0])
        out_innov[k] = sv
        alarm, count, gp, gn = _tick(det, px, out_prior_s[k], y[k], sr, sv, count, gp, gn)
        out_alarm[k] = alarm
        if alarm:
            count, gp, gn = _rearm(x, p, y[k], px, r)
        else:
            unscented_update(x, p, y[k], r, w, work)
        out_px[k] = x[0]
        out_ps[k] = math.sqrt(p[0, 0])


@njit(cache=True, error_model="numpy")
def first_alarm(
    det_kind: int,
    det_p1: float,
    det_p2: float,
    det_n: int,
    prior_x: np.ndarray,
    prior_sigma: np.ndarray,
    reading: np.ndarray,
    sigma_reading: float,
    innovation_var: np.ndarray,
) -> int:
    """Index of the first sample where the built-in detector fires on the signals (-1: never)."""
    count = 0
    gp = 0.0
    gn = 0.0
    for k in range(prior_x.shape[0]):
        alarm, count, gp, gn = detector_tick(
            det_kind,
            det_p1,
            det_p2,
            det_n,
            prior_x[k],
            prior_sigma[k],
            reading[k],
            sigma_reading,
            innovation_var[k],
            count,
            gp,
            gn,
        )
        if alarm:
            return k
    return -1


@njit(cache=True, inline="always", error_model="numpy")
def _sandwich_n(g: np.ndarray, p: np.ndarray, tmp: np.ndarray, out: np.ndarray) -> None:
    """g p gᵀ, n×n, in ``batchops.sandwich``'s order (inner index ascending, first term first)."""
    n = g.shape[0]
    for i in range(n):
        for j in range(n):
            acc = g[i, 0] * p[0, j]
            for t in range(1, n):
                acc = acc + g[i, t] * p[t, j]
            tmp[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = tmp[i, 0] * g[j, 0]
            for t in range(1, n):
                acc = acc + tmp[i, t] * g[j, t]
            out[i, j] = acc


@njit(cache=True, error_model="numpy")
def linear_replay(samples: Samples, spec: LinearSpec, det: DetectorSpec, out: ReplayOut) -> None:
    """UADT-L / MDTS-L (``estimators/linear_twin.py`` (L3)-(L5), (R1)-(R2)) over the samples, z = [T, Th, θ].

    ad, bd (n_models, 2, 2), dad, dbd (n_models, 6, 2, 2): the exact ZOH and its derivatives per
    interval model; q_t, q_th (n_models,) Q_model's diagonal over each. At an alarm the re-arm rule:
    T := y, the T row/column of P := (σ_y², 0), Th shifted by y − T⁻.
    """
    y, heater, room, key = samples.y, samples.heater, samples.room, samples.key
    ad, bd, dad, dbd, q_t, q_th = spec.ad, spec.bd, spec.dad, spec.dbd, spec.q_t, spec.q_th
    out_prior_x, out_prior_s, out_innov, out_px, out_ps, out_alarm, out_resets = out
    sr = spec.sigma_reading
    nz = spec.m0.shape[0]
    npar = nz - 2
    z = spec.m0.copy()
    p = spec.p0.copy()
    g = np.zeros((nz, nz))
    for i in range(2, nz):
        g[i, i] = 1.0
    tmp = np.empty((nz, nz))
    newp = np.empty((nz, nz))
    vp = sr * sr
    count, gp, gn = 0, 0.0, 0.0
    for k in range(y.shape[0]):
        if k > 0:  # (L3)-(L5): z⁻ = [Ad x + Bd u, θ], P⁻ = G P Gᵀ + Q_model, symmetrised
            m = key[k]
            u0 = heater[k - 1]
            u1 = room[k - 1]
            x0 = z[0]
            x1 = z[1]
            for a in range(2):
                g[a, 0] = ad[m, a, 0]
                g[a, 1] = ad[m, a, 1]
                for i in range(npar):
                    g[a, 2 + i] = (dad[m, i, a, 0] * x0 + dad[m, i, a, 1] * x1) + (
                        dbd[m, i, a, 0] * u0 + dbd[m, i, a, 1] * u1
                    )
            z[0] = (ad[m, 0, 0] * x0 + ad[m, 0, 1] * x1) + (bd[m, 0, 0] * u0 + bd[m, 0, 1] * u1)
            z[1] = (ad[m, 1, 0] * x0 + ad[m, 1, 1] * x1) + (bd[m, 1, 0] * u0 + bd[m, 1, 1] * u1)
            _sandwich_n(g, p, tmp, newp)
            if q_t[m] != 0.0 or q_th[m] != 0.0:
                newp[0, 0] += q_t[m]
                newp[1, 1] += q_th[m]
            for i in range(nz):
                for j in range(nz):
                    p[i, j] = 0.5 * (newp[i, j] + newp[j, i])
        px = z[0]
        vd = p[0, 0]
        tot = vd + vp
        out_prior_x[k] = px
        out_prior_s[k] = math.sqrt(vd)
        out_innov[k] = tot
        alarm, count, gp, gn = _tick(det, px, out_prior_s[k], y[k], sr, tot, count, gp, gn)
        out_alarm[k] = alarm
        out_resets[k] = 0
        if alarm:
            count, gp, gn = _rearm(z, p, y[k], px, vp)
            out_px[k] = y[k]
            out_ps[k] = sr
        elif spec.mdts:
            fx, fv, w = fuse_weighted(px, vd, y[k], vp)  # (R1)
            out_px[k] = fx
            out_ps[k] = math.sqrt(fv)
            if math.sqrt(vd) > spec.limit:  # (R2)
                mdtsl_reset(z, p, 0, fx, w, vp)
                out_resets[k] = 1
        else:
            out_px[k] = px
            out_ps[k] = math.sqrt(vd)

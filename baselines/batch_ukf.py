"""BUKF: the UKF of :mod:`twinbench.baselines.ukf`, batched over runs in one compiled pass per tick.

The same filter as filterpy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` (filterpy
2.0.0, ``kalman/UKF.py`` and ``kalman/sigma_points.py``), step for step, for every run at once
(x: (n_runs, n), P: (n_runs, n, n), n = 3 or 4; batch axis first)::

    λ = α²(n + κ) − n,  U = chol((λ + n) P) (upper, Uᵀ U = (λ + n) P)
    χ₀ = x,  χ_k = x + U_k,  χ_{n+k} = x − U_k              (rows U_k of U)          (S1)
    W_m0 = λ/(n+λ),  W_c0 = W_m0 + 1 − α² + β,  W_mk = W_ck = 1 / (2(n+λ))            (S2)
    predict:  χ_f = f(χ, Δ);  x⁻ = Σ W_m χ_f;  P⁻ = Σ W_c (χ_f − x⁻)(χ_f − x⁻)ᵀ + Q  (P1)
              then the sigma points are redrawn from (x⁻, P⁻) by (S1), as filterpy does (P2)
    update:   z_i = χ_i[0];  ẑ = Σ W_m z;  S = Σ W_c (z − ẑ)² + R                     (U1)
              P_xz = Σ W_c (χ_i − x⁻)(z_i − ẑ);  K = P_xz / S                          (U2)
              x = x⁻ + K (y − ẑ);  P = P⁻ − K S Kᵀ                                      (U3)

f is the exact zero-order hold (U1)-(U2) of :mod:`twinbench.baselines.ukf` with the sigma point's
G_box (and C_air); Q is built exactly as there (Q_param of the non-augmented parameters at the
posterior mean, Q_model, the random walks). Each run is computed on its own in a fixed order, so
its numbers do not depend on the batch size. :class:`twinbench.baselines.ukf.FilterpyUKF` stays
as the reference this one is tested against (to 1e-9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from twinbench.baselines import model as mdl
from twinbench.baselines.model import LinearModel
from twinbench.baselines.ukf import UKFConfig, make_ukf, scaled, state_block_mask, ukf_config
from twinbench.core.arith import expm2_terms, incubator_ab
from twinbench.estimators.base import KnownInputs, TickEstimate, heater_of
from twinbench.system.scenario import Scenario


class UKFState(NamedTuple):
    """Posterior of every run: x (n_runs, n), P (n_runs, n, n)."""

    x: np.ndarray
    p: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def _zoh(
    t: float,
    th: float,
    heater: float,
    t_room: float,
    c_air: float,
    g_box: float,
    c_heater: float,
    g_heater: float,
    p_on: float,
    dt: float,
) -> tuple[float, float]:
    """:func:`twinbench.baselines.ukf.zoh_propagate` compiled: the same A, B
    (:func:`twinbench.core.arith.incubator_ab`) and exponential (:func:`twinbench.core.arith.expm2_terms`),
    combined in the same order (the filterpy UKF runs that function interpreted, per sigma point)."""
    a00, a01, a10, a11, b01, b10 = incubator_ab(c_air, g_box, c_heater, g_heater, p_on)
    b0 = b01 * t_room
    b1 = b10 * heater
    det = a00 * a11 - a01 * a10
    ss0 = -(a11 * b0 - a01 * b1) / det
    ss1 = -(-a10 * b0 + a00 * b1) / det
    e, ch, sh, tau = expm2_terms(a00, a01, a10, a11, dt)
    d0 = t - ss0
    d1 = th - ss1
    return ss0 + e * (ch * d0 + sh * ((a00 - tau) * d0 + a01 * d1)), ss1 + e * (
        ch * d1 + sh * (a10 * d0 + (a11 - tau) * d1)
    )


@njit(cache=True, inline="always", error_model="numpy")
def _sigma_points(x: np.ndarray, p: np.ndarray, scale: float, out: np.ndarray) -> None:
    """(S1): out (2n+1, n) from x (n,), P (n, n); upper Cholesky of scale·P, row by row."""
    n = x.shape[0]
    u = np.zeros((n, n))
    for j in range(n):  # Cholesky–Banachiewicz on the transpose: u[i, j] for i <= j
        s = scale * p[j, j]
        for k in range(j):
            s -= u[k, j] * u[k, j]
        d = math.sqrt(s)
        u[j, j] = d
        for i in range(j + 1, n):
            s = scale * p[j, i]
            for k in range(j):
                s -= u[k, j] * u[k, i]
            u[j, i] = s / d
    for i in range(n):
        out[0, i] = x[i]
    for k in range(n):
        for i in range(n):
            out[k + 1, i] = x[i] + u[k, i]
            out[n + k + 1, i] = x[i] - u[k, i]


class QModel(NamedTuple):
    """Q of one tick (M3 of :mod:`twinbench.baselines.model`, augmented by the random walks)."""

    df: np.ndarray
    """∂F/∂θ (6, 2, 2)."""
    db: np.ndarray
    """∂B/∂θ (6, 2, 2)."""
    theta_var: np.ndarray
    """diag Σ_θ (6,), zero for the augmented parameters."""
    q_model: np.ndarray
    """Q_model (2, 2)."""
    q_rw: np.ndarray
    """Random-walk variances of the augmented parameters (n − 2,)."""
    param_noise: bool


@njit(cache=True, inline="always", error_model="numpy")
def _q(xr: np.ndarray, heater: float, t_room: float, qm: QModel, out: np.ndarray) -> None:
    """Q = J Σ_θ Jᵀ + Q_model at the posterior (T, Th), u = (heater, T_room), then the random walks;
    the operations and their order of ``LinearModel.q`` (batchops), so the numbers are the same."""
    n = out.shape[0]
    for a in range(n):
        for b in range(n):
            out[a, b] = 0.0
    for a in range(2):
        for b in range(2):
            out[a, b] = qm.q_model[a, b]
    if qm.param_noise:
        j = np.empty((2, qm.df.shape[0]))
        for i in range(qm.df.shape[0]):
            for a in range(2):
                jx = qm.df[i, a, 0] * xr[0] + qm.df[i, a, 1] * xr[1]
                ju = qm.db[i, a, 0] * heater + qm.db[i, a, 1] * t_room
                j[a, i] = jx + ju
        for i in range(qm.df.shape[0]):
            for a in range(2):
                for b in range(2):
                    out[a, b] = out[a, b] + qm.theta_var[i] * j[a, i] * j[b, i]
    for k in range(qm.q_rw.shape[0]):
        out[2 + k, 2 + k] = qm.q_rw[k]


@njit(cache=True, error_model="numpy")
def ukf_tick(
    x: np.ndarray,
    p: np.ndarray,
    qm: QModel,
    heater: np.ndarray,
    reading: np.ndarray,
    theta: np.ndarray,
    t_room: float,
    dt: float,
    augment_c_air: bool,
    wm: np.ndarray,
    wc: np.ndarray,
    scale: float,
    r: float,
    prior_x: np.ndarray,
    prior_var: np.ndarray,
    innov_var: np.ndarray,
) -> None:
    """One tick for every run, in place: (P1)-(P2) when ``dt`` > 0, then (U1)-(U3).

    x (m, n), P (m, n, n), heater and reading (m,); theta the twin's six parameters; ``qm`` the
    model of Q over ``dt``; writes the prior T, its variance and H P⁻ Hᵀ + R (as the filterpy UKF
    reports it) into the (m,) outputs.
    """
    m, n = x.shape
    k_pts = 2 * n + 1
    chi = np.empty((k_pts, n))
    chi_f = np.empty((k_pts, n))
    q = np.empty((n, n))
    for run in range(m):
        xr = x[run]
        pr = p[run]
        if dt > 0.0:
            _q(xr, heater[run], t_room, qm, q)
            _sigma_points(xr, pr, scale, chi)
            for i in range(k_pts):
                ca = chi[i, 3] if augment_c_air else theta[0]
                t, th = _zoh(
                    chi[i, 0],
                    chi[i, 1],
                    heater[run],
                    t_room,
                    ca,
                    chi[i, 2],
                    theta[2],
                    theta[3],
                    theta[4] * theta[5],
                    dt,
                )
                for j in range(n):
                    chi_f[i, j] = chi[i, j]
                chi_f[i, 0] = t
                chi_f[i, 1] = th
            for j in range(n):
                acc = 0.0
                for i in range(k_pts):
                    acc += wm[i] * chi_f[i, j]
                xr[j] = acc
            for a in range(n):
                for b in range(n):
                    acc = 0.0
                    for i in range(k_pts):
                        acc += (chi_f[i, a] - xr[a]) * wc[i] * (chi_f[i, b] - xr[b])
                    pr[a, b] = acc + q[a, b]
        _sigma_points(xr, pr, scale, chi)  # (P2), or straight from (x0, P0) at the first tick
        prior_x[run] = xr[0]
        prior_var[run] = pr[0, 0]
        zp = 0.0
        for i in range(k_pts):
            zp += wm[i] * chi[i, 0]
        s = 0.0
        for i in range(k_pts):
            s += (chi[i, 0] - zp) * wc[i] * (chi[i, 0] - zp)
        s += r
        innov_var[run] = pr[0, 0] + r  # what the filterpy UKF reports: H P⁻ Hᵀ + R
        gain = np.empty(n)
        for a in range(n):
            acc = 0.0
            for i in range(k_pts):
                acc += wc[i] * (chi[i, a] - xr[a]) * (chi[i, 0] - zp)
            gain[a] = acc * (1.0 / s)
        innov = reading[run] - zp
        for a in range(n):
            xr[a] = xr[a] + gain[a] * innov
        for a in range(n):
            for b in range(n):
                pr[a, b] = pr[a, b] - gain[a] * (s * gain[b])


@dataclass(frozen=True)
class BatchUKF:
    """The UKF for all runs at once (TickEstimator protocol); same filter as ``UKF``."""

    scenario: Scenario
    config: UKFConfig
    model: LinearModel
    """The linear model with the augmented parameters removed from Σ_θ (for Q_param), as UKF's."""
    x0: np.ndarray
    """Initial state (n,), as the filterpy UKF's."""
    p0: np.ndarray
    """Initial covariance (n, n), as the filterpy UKF's."""
    q_rw: np.ndarray
    """Random-walk variances of the augmented parameters per tick."""
    name: str = "BUKF"
    uncertainty_aware: bool = True

    def weights(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(S2): W_m, W_c and λ + n."""
        c, n = self.config, self.config.dim_x
        lam = c.alpha**2 * (n + c.kappa) - n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wc[0] = lam / (n + lam) + (1 - c.alpha**2 + c.beta)
        wm[0] = lam / (n + lam)
        return wm, wc, lam + n

    def init(self, n_runs: int) -> UKFState:
        return UKFState(np.tile(self.x0, (n_runs, 1)), np.tile(self.p0, (n_runs, 1, 1)))

    def step(
        self, state: UKFState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[UKFState, TickEstimate]:
        x, p = state.x.copy(), state.p.copy()
        n_runs, nx = x.shape
        heater = np.asarray(heater_of(inputs), dtype=float)
        m = model_over(self.scenario, self.config, self.model, interval_s)
        qm = q_model(m, self.q_rw)
        wm, wc, scale = self.weights()
        prior_x, prior_var, s = np.empty(n_runs), np.empty(n_runs), np.empty(n_runs)
        plant = self.scenario.plant
        t_room = float(m.t_room_c)
        ukf_tick(
            x,
            p,
            qm,
            heater,
            np.asarray(reading, dtype=float),
            plant.twin.as_array(),
            t_room,
            float(interval_s),
            self.config.augment_c_air,
            wm,
            wc,
            float(scale),
            float(self.model.r_c2),
            prior_x,
            prior_var,
            s,
        )
        est = TickEstimate(
            x=x[:, 0].copy(),
            sigma=np.sqrt(p[:, 0, 0]),
            synced=np.ones(n_runs, dtype=bool),
            prior_x=prior_x,
            prior_sigma=np.sqrt(prior_var),
            innovation_var=s,
        )
        return UKFState(x, p), est


class UKFStart(NamedTuple):
    """What every filter on the UKF's model starts from (BUKF, EnKF, PF): the filterpy UKF's."""

    model: LinearModel
    """The linear model with the augmented parameters removed from Σ_θ (for Q_param)."""
    x0: np.ndarray
    """Initial state (n,)."""
    p0: np.ndarray
    """Initial covariance (n, n)."""
    q_rw: np.ndarray
    """Random-walk variances of the augmented parameters per tick."""


def ukf_start(scenario: Scenario, config: UKFConfig) -> UKFStart:
    """The filterpy UKF's model, initial state, covariance and random walks for ``scenario``."""
    ref = make_ukf(scenario, config)
    f = ref.new_filter()
    return UKFStart(ref.model, np.array(f.x, dtype=float), np.array(f.P, dtype=float), ref.q_params())


def model_over(scenario: Scenario, config: UKFConfig, model: LinearModel, interval_s: float) -> LinearModel:
    """``model`` (built for the control period), or the same model rebuilt for another interval."""
    if interval_s > 0 and abs(interval_s - model.dt_s) > 1e-12 * model.dt_s:
        return mdl.build(scenario, config.kf, interval_s, state_block_mask(config))
    return model


def q_model(m: LinearModel, q_rw: np.ndarray) -> QModel:
    """The kernels' record of Q for model ``m`` and the augmented parameters' walks ``q_rw``."""
    return QModel(m.df, m.db, m.theta_var, m.q_model, q_rw, bool(m.param_noise))


def make_batch_ukf(
    scenario: Scenario, config: UKFConfig | None = None, q_scale: float = 1.0, r_scale: float = 1.0
) -> BatchUKF:
    """The BUKF approach's estimator: the filterpy UKF's model, initial state and noise, batched
    (``q_scale`` / ``r_scale`` as for :func:`~twinbench.baselines.ukf.make_ukf`)."""
    config = scaled(ukf_config(scenario.plant) if config is None else config, q_scale, r_scale)
    start = ukf_start(scenario, config)
    return BatchUKF(scenario, config, start.model, start.x0, start.p0, start.q_rw)

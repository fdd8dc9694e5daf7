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
from functools import cached_property
from typing import Generic, NamedTuple, TypeVar

import numpy as np
from numba import njit

from twinbench.baselines import model as mdl
from twinbench.baselines.model import LinearModel
from twinbench.baselines.ukf import UKFConfig, make_ukf, model_over, scaled, ukf_config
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


class TickModel(NamedTuple):
    """What the tick kernels of BUKF, EnKF and PF read of the model over one interval."""

    qm: QModel
    theta: np.ndarray
    """The twin's six parameters (PARAM_NAMES order); augmented ones are taken from the state."""
    t_room: float
    dt: float
    """The interval, s (0: no prediction, the first tick)."""
    augment_c_air: bool
    r: float
    """R = σ_reading², °C²."""


class SigmaWeights(NamedTuple):
    """(S2): W_m, W_c (2n + 1,) and the scale λ + n of (S1)."""

    wm: np.ndarray
    wc: np.ndarray
    scale: float


class TickOut(NamedTuple):
    """What a tick kernel writes per run (m,): the prior T, its variance and H P⁻ Hᵀ + R."""

    prior_x: np.ndarray
    prior_var: np.ndarray
    innov_var: np.ndarray


class UKFWork(NamedTuple):
    """Scratch arrays of one UKF: sigma points χ and f(χ) (2n + 1, n), Q (n, n), gain (n,)."""

    chi: np.ndarray
    chi_f: np.ndarray
    q: np.ndarray
    gain: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def q_block(
    x0: float,
    x1: float,
    u0: float,
    u1: float,
    df: np.ndarray,
    db: np.ndarray,
    theta_var: np.ndarray,
    q_model: np.ndarray,
    param_noise: bool,
    out: np.ndarray,
) -> None:
    """The [T, Th] block out[:2, :2] = J Σ_θ Jᵀ + Q_model (M3) at x, u; the operations and their
    order of ``LinearModel.q`` (batchops), so the numbers are the same."""
    for a in range(2):
        for b in range(2):
            out[a, b] = q_model[a, b]
    if param_noise:
        for i in range(df.shape[0]):
            j0 = (df[i, 0, 0] * x0 + df[i, 0, 1] * x1) + (db[i, 0, 0] * u0 + db[i, 0, 1] * u1)
            j1 = (df[i, 1, 0] * x0 + df[i, 1, 1] * x1) + (db[i, 1, 0] * u0 + db[i, 1, 1] * u1)
            out[0, 0] = out[0, 0] + theta_var[i] * j0 * j0
            out[0, 1] = out[0, 1] + theta_var[i] * j0 * j1
            out[1, 0] = out[1, 0] + theta_var[i] * j1 * j0
            out[1, 1] = out[1, 1] + theta_var[i] * j1 * j1


@njit(cache=True, inline="always", error_model="numpy")
def q_full(
    x0: float,
    x1: float,
    u0: float,
    u1: float,
    df: np.ndarray,
    db: np.ndarray,
    theta_var: np.ndarray,
    q_model: np.ndarray,
    param_noise: bool,
    q_rw: np.ndarray,
    out: np.ndarray,
) -> None:
    """The whole Q (n, n): the [T, Th] block of :func:`q_block` at x, u, the random walks ``q_rw``
    of the augmented parameters on the rest of the diagonal, zero elsewhere."""
    n = out.shape[0]
    for a in range(n):
        for b in range(n):
            out[a, b] = 0.0
    q_block(x0, x1, u0, u1, df, db, theta_var, q_model, param_noise, out)
    for k in range(q_rw.shape[0]):
        out[2 + k, 2 + k] = q_rw[k]


@njit(cache=True, inline="always", error_model="numpy")
def _q(xr: np.ndarray, heater: float, t_room: float, qm: QModel, out: np.ndarray) -> None:
    """Q = J Σ_θ Jᵀ + Q_model at the posterior (T, Th), u = (heater, T_room), then the random walks
    (:func:`q_full` of the record ``qm``)."""
    q_full(xr[0], xr[1], heater, t_room, qm.df, qm.db, qm.theta_var, qm.q_model, qm.param_noise, qm.q_rw, out)


@njit(cache=True, inline="always", error_model="numpy")
def zoh_member(
    s: np.ndarray, i: int, heater: float, t_room: float, dt: float, theta: np.ndarray, augment_c_air: bool
) -> tuple[float, float]:
    """(T, Th) of the state s[i] (a sigma point, member or particle) after ``dt``: :func:`_zoh`
    with its own G_box (and C_air when augmented), the other parameters the twin's ``theta``."""
    ca = s[i, 3] if augment_c_air else theta[0]
    return _zoh(s[i, 0], s[i, 1], heater, t_room, ca, s[i, 2], theta[2], theta[3], theta[4] * theta[5], dt)


@njit(cache=True, error_model="numpy")
def ukf_work(n: int) -> UKFWork:
    """Scratch arrays for a UKF of n states."""
    return UKFWork(np.empty((2 * n + 1, n)), np.empty((2 * n + 1, n)), np.zeros((n, n)), np.empty(n))


@njit(cache=True, inline="always", error_model="numpy")
def unscented_predict(
    x: np.ndarray,
    p: np.ndarray,
    heater: float,
    t_room: float,
    dt: float,
    theta: np.ndarray,
    augment_c_air: bool,
    w: SigmaWeights,
    work: UKFWork,
) -> None:
    """(P1) in place: x, P (n,), (n, n) to the prior over ``dt``, Q the caller's ``work.q`` (at the
    posterior: :func:`_q`, :func:`q_full`)."""
    chi, chi_f, q = work.chi, work.chi_f, work.q
    k_pts, n = chi.shape
    _sigma_points(x, p, w.scale, chi)
    for i in range(k_pts):
        t, th = zoh_member(chi, i, heater, t_room, dt, theta, augment_c_air)
        for j in range(n):
            chi_f[i, j] = chi[i, j]
        chi_f[i, 0] = t
        chi_f[i, 1] = th
    for j in range(n):
        acc = 0.0
        for i in range(k_pts):
            acc += w.wm[i] * chi_f[i, j]
        x[j] = acc
    for a in range(n):
        for b in range(n):
            acc = 0.0
            for i in range(k_pts):
                acc += (chi_f[i, a] - x[a]) * w.wc[i] * (chi_f[i, b] - x[b])
            p[a, b] = acc + q[a, b]


@njit(cache=True, inline="always", error_model="numpy")
def unscented_update(x: np.ndarray, p: np.ndarray, reading: float, r: float, w: SigmaWeights, work: UKFWork) -> None:
    """(U1)-(U3) in place from the sigma points ``work.chi`` drawn from the prior (x, P)."""
    chi, gain = work.chi, work.gain
    k_pts, n = chi.shape
    zp = 0.0
    for i in range(k_pts):
        zp += w.wm[i] * chi[i, 0]
    s = 0.0
    for i in range(k_pts):
        s += (chi[i, 0] - zp) * w.wc[i] * (chi[i, 0] - zp)
    s += r
    for a in range(n):
        acc = 0.0
        for i in range(k_pts):
            acc += w.wc[i] * (chi[i, a] - x[a]) * (chi[i, 0] - zp)
        gain[a] = acc * (1.0 / s)
    innov = reading - zp
    for a in range(n):
        x[a] = x[a] + gain[a] * innov
    for a in range(n):
        for b in range(n):
            p[a, b] = p[a, b] - gain[a] * (s * gain[b])


@njit(cache=True, error_model="numpy")
def ukf_tick(
    x: np.ndarray,
    p: np.ndarray,
    tm: TickModel,
    heater: np.ndarray,
    reading: np.ndarray,
    w: SigmaWeights,
    out: TickOut,
) -> None:
    """One tick for every run, in place: (P1)-(P2) when ``tm.dt`` > 0, then (U1)-(U3).

    x (m, n), P (m, n, n), heater and reading (m,); ``tm`` the model over the interval; writes the
    prior T, its variance and H P⁻ Hᵀ + R (as the filterpy UKF reports it) into ``out``.
    """
    m, n = x.shape
    work = ukf_work(n)
    for run in range(m):
        xr = x[run]
        pr = p[run]
        if tm.dt > 0.0:
            _q(xr, heater[run], tm.t_room, tm.qm, work.q)
            unscented_predict(xr, pr, heater[run], tm.t_room, tm.dt, tm.theta, tm.augment_c_air, w, work)
        _sigma_points(xr, pr, w.scale, work.chi)  # (P2), or straight from (x0, P0) at the first tick
        out.prior_x[run] = xr[0]
        out.prior_var[run] = pr[0, 0]
        out.innov_var[run] = pr[0, 0] + tm.r  # what the filterpy UKF reports: H P⁻ Hᵀ + R
        unscented_update(xr, pr, reading[run], tm.r, w, work)


C = TypeVar("C")


@dataclass(frozen=True)
class OnUKFModel(Generic[C]):
    """What the filters on the UKF's model hold (BUKF, EnKF, PF): the scenario, their settings and
    the filterpy UKF's start (:func:`ukf_start`)."""

    scenario: Scenario
    config: C
    model: LinearModel
    """The linear model with the augmented parameters removed from Σ_θ (for Q_param), as UKF's."""
    x0: np.ndarray
    """Initial state (n,), as the filterpy UKF's."""
    p0: np.ndarray
    """Initial covariance (n, n), as the filterpy UKF's."""
    q_rw: np.ndarray
    """Random-walk variances of the augmented parameters per tick (the PF's: its jitter)."""


@dataclass(frozen=True)
class BatchUKF(OnUKFModel[UKFConfig]):
    """The UKF for all runs at once (TickEstimator protocol); same filter as ``UKF``."""

    name: str = "BUKF"
    uncertainty_aware: bool = True

    @cached_property
    def _weights(self) -> SigmaWeights:
        return self.weights()

    def weights(self) -> SigmaWeights:
        """(S2): W_m, W_c and λ + n."""
        c, n = self.config, self.config.dim_x
        lam = c.alpha**2 * (n + c.kappa) - n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wc[0] = lam / (n + lam) + (1 - c.alpha**2 + c.beta)
        wm[0] = lam / (n + lam)
        return SigmaWeights(wm, wc, float(lam + n))

    def init(self, n_runs: int) -> UKFState:
        return UKFState(np.tile(self.x0, (n_runs, 1)), np.tile(self.p0, (n_runs, 1, 1)))

    def step(
        self, state: UKFState, reading: np.ndarray, inputs: KnownInputs | np.ndarray, interval_s: float
    ) -> tuple[UKFState, TickEstimate]:
        x, p = state.x.copy(), state.p.copy()
        n_runs = x.shape[0]
        heater = np.asarray(heater_of(inputs), dtype=float)
        tm = tick_model(self.scenario, self.config, self.model, self.q_rw, interval_s)
        out = TickOut(np.empty(n_runs), np.empty(n_runs), np.empty(n_runs))
        ukf_tick(x, p, tm, heater, np.asarray(reading, dtype=float), self._weights, out)
        est = mdl.every_tick(x[:, 0].copy(), np.sqrt(p[:, 0, 0]), out.prior_x, np.sqrt(out.prior_var), out.innov_var)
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


def q_model(m: LinearModel, q_rw: np.ndarray) -> QModel:
    """The kernels' record of Q for model ``m`` and the augmented parameters' walks ``q_rw``."""
    return QModel(m.df, m.db, m.theta_var, m.q_model, q_rw, bool(m.param_noise))


def tick_model(
    scenario: Scenario, config: UKFConfig, model: LinearModel, q_rw: np.ndarray, interval_s: float
) -> TickModel:
    """The tick kernels' model over ``interval_s`` (:func:`model_over`) with the walks ``q_rw``;
    R that of ``model``."""
    m = model_over(scenario, config, model, interval_s)
    return TickModel(
        q_model(m, q_rw),
        scenario.plant.twin.as_array(),
        float(m.t_room_c),
        float(interval_s),
        config.augment_c_air,
        float(model.r_c2),
    )


def make_batch_ukf(
    scenario: Scenario, config: UKFConfig | None = None, q_scale: float = 1.0, r_scale: float = 1.0
) -> BatchUKF:
    """The BUKF approach's estimator: the filterpy UKF's model, initial state and noise, batched
    (``q_scale`` / ``r_scale`` as for :func:`~twinbench.baselines.ukf.make_ukf`)."""
    config = scaled(ukf_config(scenario.plant) if config is None else config, q_scale, r_scale)
    start = ukf_start(scenario, config)
    return BatchUKF(scenario, config, start.model, start.x0, start.p0, start.q_rw)
